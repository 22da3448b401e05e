"""The terminal's summary of a crowd (kinesync.terminal): one row per performer, the most
changed first, a line for the heights and for the turns, warnings of one kind as one;
a small scene's summary as before."""

from __future__ import annotations

import io

from rich.console import Console

from kinesync.cli import print_summary
from kinesync.terminal import CROWD_ROWS, GROUP_FROM, grouped_warnings, is_crowd


def _crowd(n: int) -> dict:
    names = [f"P{i}" for i in range(n)]
    performers = []
    for i, name in enumerate(names):
        speeds = [1.0 + 0.001 * i, 1.0 - 0.002 * i, 1.0 + 0.0005 * i]
        performers.append({
            "name": name, "source_fps": 120.0, "height_m": 1.5 + 0.005 * i,
            "timing": {"events": [1, 2, 3, 4], "segments": [
                {"from_event": k + 1, "to_event": k + 2, "speed": s, "fps": 120.0 * s,
                 "airborne": k == 1 and i == 3} for k, s in enumerate(speeds)]}})
    warnings = [{"code": "turn_loose", "performer": name, "uncertainty_deg": 10.0 + i,
                 "uncertainty_m": 0.1 + 0.01 * i, "message": f"the turn of {name} is loose",
                 "hint": f"add keyframes to {name}"} for i, name in enumerate(names)]
    return {"names": names, "performers": performers, "segments": [],
            "orientation": {name: {"yaw_deg": (-1) ** i * 0.5 * i}
                            for i, name in enumerate(names)},
            "warnings": warnings}


def _printed(rep: dict, width: int = 80) -> str:
    buf = io.StringIO()
    print_summary(rep, Console(file=buf, width=width, force_terminal=False,
                               color_system=None))
    return buf.getvalue()


def test_a_crowds_summary_is_a_screen_not_a_book() -> None:
    rep = _crowd(100)
    assert is_crowd(rep)
    text = _printed(rep)
    lines = text.splitlines()
    assert len(lines) < 50 and max(map(len, lines)) <= 80
    # the most changed performers (the last ones here), each with every own segment
    for i in range(100 - CROWD_ROWS, 100):
        p = rep["performers"][i]
        row = next(ln for ln in lines if ln.startswith(f"│ P{i} "))
        for sg in p["timing"]["segments"]:
            assert f"{sg['speed']:.3f}" in row
    assert not any(ln.startswith("│ P0 ") for ln in lines)
    assert f"and {100 - CROWD_ROWS} more performers" in text
    assert ("standing heights of 100 performers: 1.50 m (P0) to "
            f"{1.5 + 0.005 * 99:.2f} m (P99)") in text
    assert "orientation: 100 of 100 performers turned" in " ".join(lines)
    # one warning for the hundred loose turns, the loosest named first
    assert text.count("warning:") == 1
    flat = " ".join(text.split())
    assert "the turns of 100 performers are loosely determined" in flat
    assert flat.index("P99 ±109°") < flat.index("P98 ±108°")
    assert "report.json (warnings)" in flat


def test_a_small_scene_keeps_its_tables_and_lines() -> None:
    rep = _crowd(3)
    rep["segments"] = [{"index": 1, "kind": "inner", "duration_s": 1.0, "performers": {
        n: {"source_fps": 120.0, "fps": 121.0, "speed": 121 / 120, "airborne": False}
        for n in rep["names"]}}]
    rep["warnings"] = rep["warnings"][:GROUP_FROM - 1]
    text = _printed(rep)
    assert not is_crowd(rep)
    assert "orientation of P1: turned -0.5° to fit the relations" in text
    assert "standing heights: P0 1.50 m" in text
    # fewer than GROUP_FROM of one kind: each as it is
    assert text.count("warning: the turn of P") == GROUP_FROM - 1


def test_grouped_warnings_keep_order_and_the_others() -> None:
    ws = [{"code": "units", "performer": "A", "message": "m0", "hint": "h0"},
          *({"code": "turn_bound", "performer": n, "fitted_yaw_deg": y, "max_turn_deg": 45.0,
             "message": f"turn {n}", "hint": f"fix {n}"}
            for n, y in (("B", 50.0), ("C", -120.0), ("D", 46.0))),
          {"code": "overlap", "between": ["A", "B"], "message": "o1", "hint": "ho"},
          {"code": "overlap", "between": ["C", "D"], "message": "o2", "hint": "ho"},
          *({"code": "speed", "performer": n, "message": f"s{n}", "hint": "hs"}
            for n in "ABCDE")]
    got = grouped_warnings(ws)
    assert [w["code"] for w in got] == ["units", "turn_bound", "overlap", "overlap", "speed"]
    bound = got[1]
    assert bound["count"] == 3 and "max_turn_deg = 45" in bound["message"]
    assert bound["message"].index("C -120.0°") < bound["message"].index("B +50.0°")
    assert got[2] == ws[4] and got[3] == ws[5]   # two of a kind stay two
    speed = got[4]
    assert speed["count"] == 5 and "5 warnings of one kind (speed)" in speed["message"]
    assert "the first: sA" in speed["message"] and "and 1 more" in speed["message"]
    assert speed["hint"].startswith("hs") and "report.json (warnings)" in speed["hint"]
    assert grouped_warnings(ws[:3]) == ws[:3]
