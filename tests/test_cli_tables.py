"""Terminal tables at 80 columns without a TTY show every number."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from kinesync.cli import print_summary


def _report(names, n_seg=4):
    segs = []
    for k in range(n_seg):
        per = {}
        for i, n in enumerate(names):
            src = 120.0 if i % 2 == 0 else 29.97
            fps = src * (1.0 + 0.0137 * (k + 1) * (i + 1))
            per[n] = {"source_fps": src, "fps": fps, "speed": fps / src, "airborne": k == 1,
                      "frames": [10 * k, 10 * k + 10]}
        segs.append({"index": k + 1, "kind": "tail" if k == n_seg - 1 else "inner",
                     "duration_s": 0.5 + k, "performers": per})
    m = {"before": [12.345, 23.456, None, 4.5], "after": [1.234, 2.345, None, 0.5],
         "before_sum": 40.3, "after_sum": 4.08, "before_mean": 13.4, "after_mean": 1.36}
    return {"names": list(names), "segments": segs, "metrics": {"relative_error_cm": m},
            "orientation": {}, "warnings": []}


@pytest.mark.parametrize("names", [("A", "B"), ("Lead", "Follow", "Third"),
                                   ("dancer_one", "dancer_two", "C", "D")])
@pytest.mark.parametrize("width", [80, 60])
def test_every_number_shows(names, width):
    buf = io.StringIO()
    con = Console(file=buf, width=width, force_terminal=False, color_system=None)
    rep = _report(names)
    print_summary(rep, console=con)
    text = buf.getvalue()
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    for s in rep["segments"]:
        for n in names:
            p = s["performers"][n]
            assert f"{p['source_fps']:.4g}→{p['fps']:.4g}" in text, (n, s["index"])
            assert f"{p['speed']:.3f}" in text
    for x in ("12.3", "23.5", "1.2", "2.3", "40.3", "4.1"):
        assert x in text
    for n in names:
        assert n in text


def test_warnings_wrap_with_their_indentation_and_the_last_line_keeps_together():
    """At 80 columns a warning's continuation lines are indented (2, the hint's 4), no
    path or number is broken, and "wrote <folder>/ in <t> s" stays on one line."""
    from kinesync.cli import done_lines, warning_text

    w = {"message": "the relations ask for a turn of B by +104.6°, beyond [placement] "
                    "max_turn_deg = 45; it was turned +45.0° (the bound)",
         "hint": "if B faces another way in its capture, set its place.yaw_deg to about "
                 "105 so only a small turn is left to fit; if not, the keyframes or "
                 "relations disagree (check them)"}
    lines = warning_text(w, 80).plain.splitlines()
    assert lines[0].startswith("warning: ") and len(lines) >= 4
    hint = next(i for i, ln in enumerate(lines) if ln.startswith("  what to do: "))
    assert all(ln.startswith("  ") and not ln.startswith("   ") for ln in lines[1:hint])
    assert all(ln.startswith("    ") for ln in lines[hint + 1:])
    assert all(len(ln) <= 80 for ln in lines)
    assert "max_turn_deg" in " ".join(lines) and "place.yaw_deg" in " ".join(lines)
    first = "l (eq. 4) = [-0.017, 0.000, 0.072] m   preset = default"
    assert done_lines(first, "wrote demo/result/ in 3.3 s", 120) == [
        first + "   wrote demo/result/ in 3.3 s"]
    assert done_lines(first, "wrote demo/result/ in 3.3 s", 80) == [
        first, "wrote demo/result/ in 3.3 s"]


@pytest.mark.parametrize(("yaw", "shown"), [(-0.04, "+0.0°"), (0.04, "+0.0°"), (-12.34, "-12.3°")])
def test_orientation_line_never_says_minus_zero(yaw: float, shown: str) -> None:
    buf = io.StringIO()
    rep = {**_report(("A", "B")), "orientation": {"B": {"yaw_deg": yaw}}}
    print_summary(rep, Console(file=buf, width=80, force_terminal=False))
    assert f"orientation of B: turned {shown} to fit the relations" in buf.getvalue()
