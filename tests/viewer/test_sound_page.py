"""The scene's sound where the scene is seen: the viewer (live and exported) and the studio
play the composition's mix under "after" and the takes' own under "before", in step with
the scrubber (the page's clock follows the sound's while it plays), in headless Chromium;
the export inlines the mixes within its budget or says it left them out."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from kinesync.io.sound import read_sound
from kinesync.viewer import server

pytestmark = [pytest.mark.browser]


def _open(browser, url: str, hook: str = "kinesync"):
    ctx = browser.new_context(bypass_csp=hook == "studio", viewport={"width": 1280,
                                                                     "height": 800})
    page = ctx.new_page()
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.goto(url)
    page.wait_for_function(f"window.{hook} && (window.{hook}.ready || window.{hook}.failed)",
                           timeout=90_000)
    return page, logs


def _loaded(page, hook: str = "kinesync") -> dict:
    page.wait_for_function(f"(() => {{ const s = window.{hook}.sound(); return s && "
                           "s.durations.after && s.durations.before; })()", timeout=30_000)
    return page.evaluate(f"window.{hook}.sound()")


def _in_step(page, fps: float, hook: str = "kinesync") -> tuple[float, float]:
    """While it plays: (the sound's time, the time of the frame the page showed for it) at
    the page's last refresh; and the sound keeps the wall clock's pace (software WebGL
    refreshes a few times a second here, so the frame shown is read with the time it was
    shown for)."""
    page.wait_for_function(f"(() => {{ const s = window.{hook}.sound(); return s.playing && "
                           f"s.time > 0.3 && window.{hook}.heard; }})()", timeout=30_000)
    t0 = page.evaluate(f"[window.{hook}.sound().time, performance.now()]")
    page.wait_for_timeout(400)
    t1 = page.evaluate(f"[window.{hook}.sound().time, performance.now()]")
    if t1[0] > t0[0]:   # not looped meanwhile
        assert t1[0] - t0[0] == pytest.approx((t1[1] - t0[1]) / 1000, abs=0.15)
    h = page.evaluate(f"window.{hook}.heard")
    return h["time"], h["frame"] / fps


def test_the_viewer_plays_the_sound_in_step(browser, demo_root: Path) -> None:
    url, stop = server.start_server(demo_root)
    try:
        page, logs = _open(browser, url)
        s = _loaded(page)
        after, _ = read_sound(demo_root / "scene.wav")
        assert s["durations"]["after"] == pytest.approx(len(after) / 48_000, abs=1e-3)
        assert not s["playing"] and page.locator("#sound").is_checked()
        page.click("#play")
        heard, shown = _in_step(page, 60.0)
        assert 0 <= heard - shown < 1 / 60.0             # the frame of the sound's instant
        assert page.evaluate("window.kinesync.sound().mode") == "after"
        page.keyboard.press("b")                    # the takes as captured, same instant
        st = page.evaluate("window.kinesync.sound()")
        assert st["mode"] == "before" and st["playing"]
        assert st["time"] == pytest.approx(st["frame"] / 60.0, abs=0.5)   # a refresh apart
        page.click("#play")                         # pause: silent
        st = page.evaluate("window.kinesync.sound()")
        assert not st["playing"] and st["mode"] is None
        page.keyboard.press("b")
        page.evaluate("window.kinesync.setFrame(150)")
        page.click("#play")                         # from the frame shown
        heard, shown = _in_step(page, 60.0)
        assert heard > 2.4 and 0 <= heard - shown < 1 / 60.0
        page.click("#sound")                        # the switch: silent, the picture plays
        st = page.evaluate("window.kinesync.sound()")
        assert not st["on"] and not st["playing"] and st["page_playing"]
        assert not logs, logs
    finally:
        stop()


def test_the_export_inlines_the_sound(browser, demo_root: Path, tmp_path: Path) -> None:
    out = server.export_html(demo_root, tmp_path / "scene.html")
    data = server.read_export(out)
    snd = data["sound"]
    for m in ("after", "before"):
        assert snd[m]["data"].startswith("data:audio/flac;base64,")
        assert snd[m]["rate"] == 48_000 and snd[m]["channels"] == 1
    assert snd["after"]["bytes"] + snd["before"]["bytes"] <= server.EXPORT_SOUND_BYTES
    page, logs = _open(browser, out.as_uri())
    s = _loaded(page)
    assert s["durations"]["after"] == pytest.approx(4.82, abs=0.01)
    page.click("#play")
    heard, shown = _in_step(page, 60.0)
    assert 0 <= heard - shown < 1 / 60.0
    assert not logs, logs


def test_over_its_budget_the_export_lowers_the_rate_or_says_it_left_the_sound_out(
        demo_root: Path, tmp_path: Path, monkeypatch) -> None:
    full = json.loads(json.dumps(server.read_export(
        server.export_html(demo_root, tmp_path / "a.html"))["sound"]))
    size = full["after"]["bytes"] + full["before"]["bytes"]
    monkeypatch.setattr(server, "EXPORT_SOUND_BYTES", size // 2)
    data = server.read_export(server.export_html(demo_root, tmp_path / "b.html"))
    assert data["sound"]["after"]["rate"] < 48_000
    assert any("holds the sound at" in w for w in data["warnings"])
    monkeypatch.setattr(server, "EXPORT_SOUND_BYTES", 1000)
    data = server.read_export(server.export_html(demo_root, tmp_path / "c.html"))
    assert "sound" not in data
    assert any("holds no sound" in w for w in data["warnings"])


def test_a_result_without_sound_has_no_player(demo_result: Path) -> None:
    from kinesync.viewer.scene_data import load_view

    rep = json.loads((demo_result / "report.json").read_text())
    del rep["sound"]
    for p in rep["performers"]:
        p["files"].pop("audio", None)
    (demo_result / "report.json").write_text(json.dumps(rep))
    data, arrays = load_view(demo_result)
    assert "sound" not in data and not arrays.sound


def test_the_studio_plays_the_composed_sound(browser, demo_session: Path,
                                             tmp_path: Path) -> None:
    from kinesync.studio import start_server

    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    url, stop, session = start_server(inp / "scene.toml")
    try:
        page, logs = _open(browser, url, "studio")
        assert page.evaluate("window.studio.sound()") is None     # nothing composed yet
        page.click("#compose")
        page.wait_for_function("window.studio.composedFrame() !== null", timeout=60_000)
        s = _loaded(page, "studio")
        assert s["durations"]["after"] == pytest.approx(4.82, abs=0.01)
        page.evaluate("window.studio.playComposed(true)")
        heard, shown = _in_step(page, 60.0, "studio")
        assert 0 <= heard - shown < 1 / 60.0
        page.check("input[name=show][value=before]")
        st = page.evaluate("window.studio.sound()")
        assert st["mode"] == "before" and st["playing"]
        page.evaluate("window.studio.playComposed(false)")       # the lane paused: silent
        assert not page.evaluate("window.studio.sound()")["playing"]
        assert not logs, logs
        # the WAV the page played is the one the result folder would hold
        wav = session.sound_wav("after")
        import kinesync

        kinesync.edit(inp / "scene.toml", tmp_path / "result")
        assert wav == (tmp_path / "result" / "scene.wav").read_bytes()
    finally:
        stop()
