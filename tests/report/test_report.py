"""The HTML report: written for the demo, self-contained, tables and embedded figures."""

from __future__ import annotations

import os
import re

from kinesync.report import write_report


def test_report_for_demo(tmp_path, monkeypatch, demo_composed):
    monkeypatch.delenv("DISPLAY", raising=False)  # runs with no display
    result = demo_composed
    out = tmp_path / "out"
    path = write_report(result, out)
    assert path == out / "report.html"
    html = path.read_text(encoding="utf-8")
    assert "Keyframe timing (paper Table 2)" in html
    assert "Relative position error (paper Table 3)" in html
    assert "Foot skate" in html and "Relation residual" in html
    assert html.count("<table>") >= 5
    imgs = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", html)
    assert len(imgs) == 2 + len(result.performers)     # scene, performers, clearance
    assert "http" not in html.replace("http-equiv", "")  # no external reference at all
    for name in ["scene.png", "clearance.png"] + [f"performer_{n}.png" for n in result.names]:
        png = out / name
        assert png.is_file() and png.stat().st_size > 20_000
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "DISPLAY" not in os.environ


def test_write_result_calls_report(demo_session):
    out = demo_session / "result"  # written by kinesync.write_result through `kinesync demo`
    assert (out / "report.html").is_file() and (out / "scene.png").is_file()


def test_a_pair_warning_is_shown_as_the_pairs(demo_session):
    """An overlap warning names both performers in the report; a performer's own names it."""
    import json

    from kinesync.report.html import render

    rep = json.loads((demo_session / "result" / "report.json").read_text())
    rep["warnings"] = [
        {"code": "overlap", "performer": "A", "between": ["A", "B"], "hint": "h",
         "message": "A and B overlap by up to 20 cm (limbs) in segment 1, output frame 0"},
        {"code": "speed", "performer": "B", "hint": "h", "message": "B plays at 3.00×"}]
    html = render(rep, [])
    assert "<li><b>A, B</b>: A and B overlap" in html
    assert "<li><b>B</b>: B plays" in html
