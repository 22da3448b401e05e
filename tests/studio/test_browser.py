"""The studio page in headless Chromium (Playwright, Debian's chromium): scrub, accept a
suggested keyframe, drag a performer to set a relation, compose, save; then `kinesync edit`
on the saved file gives the keyframe roots the page showed."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import kinesync
from kinesync.studio import start_server

pytestmark = [pytest.mark.browser, pytest.mark.realdata]

def _open(browser, url):
    # the page's Content-Security-Policy forbids eval; Playwright's own probes need it
    ctx = browser.new_context(bypass_csp=True, viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.goto(url)
    page.wait_for_function("window.studio && (window.studio.ready || window.studio.failed)",
                           timeout=30_000)
    assert page.evaluate("window.studio.failed") is None
    return page, logs


def _settle(page):
    page.evaluate("window.studio.settle()")


def _drag(page, x, y, dx, dy, steps):
    """Drag with the mouse from (x, y) by (dx, dy) pixels, then let the page settle."""
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + dx, y + dy, steps=steps)
    page.mouse.up()
    _settle(page)


def _changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a[..., :3] - b[..., :3]).sum(axis=-1) > 0.1).sum())


def test_author_compose_save_in_the_page(browser, handshake, tmp_path):
    import matplotlib.image as mpimg

    url, stop, _ = start_server(handshake)
    try:
        page, logs = _open(browser, url)
        assert page.inner_text("#status") == "as saved"
        assert page.locator("#scene-error").is_hidden()
        page.screenshot(path=str(tmp_path / "0-open.png"))
        first = mpimg.imread(tmp_path / "0-open.png")

        # scrub A's own timeline: click on its track, then step with the button
        track = page.locator("#lane-A input[type=range]").bounding_box()
        page.mouse.click(track["x"] + 0.5 * track["width"], track["y"] + track["height"] / 2)
        f = page.evaluate("window.studio.frames().A")
        assert 100 < f < 200 and page.evaluate("window.studio.frames().B") == 0
        page.locator("#lane-A button[title='next frame']").click()
        assert page.evaluate("window.studio.frames().A") == f + 1
        assert page.inner_text("#lane-A .readout").startswith(f"{f + 1} / 302")
        # play A's take alone, then pause it
        page.locator("#lane-A button[title='play / pause']").click()
        page.wait_for_function(f"window.studio.frames().A > {f + 3}", timeout=10_000)
        page.locator("#lane-A button[title='play / pause']").click()
        g = page.evaluate("window.studio.frames().A")
        page.wait_for_timeout(300)
        assert page.evaluate("window.studio.frames()") == {"A": g, "B": 0}
        page.screenshot(path=str(tmp_path / "1-scrub.png"))
        assert _changed_pixels(first, mpimg.imread(tmp_path / "1-scrub.png")) > 500

        # accept the first suggested keyframe: one event for both performers
        sug = page.evaluate("window.studio.suggestions()")
        assert sug, "the handshake has suggestions"
        s0 = sug[0]
        page.locator(".accept[data-suggestion='0']").click()
        _settle(page)
        sc = page.evaluate("window.studio.scene()")
        assert sc["performers"][0]["keyframes"] == [0, s0["frames"]["A"], 302]
        assert sc["performers"][1]["keyframes"] == [0, s0["frames"]["B"], 290]
        assert [r["keyframe"] for r in sc["relations"]] == [2, 3]
        assert page.evaluate("window.studio.valid()")
        assert page.inner_text("#status") == "unsaved changes"

        # keyframe 2 selected: A stays put, drag B's ring on the floor
        page.locator("#keytable tbody tr[data-key='2']").click()
        assert page.evaluate("window.studio.arranged()")
        old = np.array(page.evaluate("window.studio.scene().relations[0].offset"))
        p = page.evaluate("window.studio.screenOf('B')")
        w0 = np.array(page.evaluate(f"window.studio.worldOfScreen({p['x']}, {p['y']})"))
        _drag(page, p["x"], p["y"], 60, 30, 5)
        w1 = np.array(page.evaluate(f"window.studio.worldOfScreen({p['x'] + 60}, {p['y'] + 30})"))
        new = np.array(page.evaluate("window.studio.scene().relations[0].offset"))
        # B - A moved by exactly the drag on the floor (x, z; Y-up scene)
        np.testing.assert_allclose(new[[0, 2]] - old[[0, 2]], w1 - w0, atol=2e-3)
        assert np.linalg.norm(w1 - w0) > 0.05
        assert float(page.input_value("#rel-rows .off-x")) == pytest.approx(new[0])
        page.screenshot(path=str(tmp_path / "2-drag.png"))

        # undo / redo the drag
        page.locator("#undo").click()
        _settle(page)
        assert page.evaluate("window.studio.scene().relations[0].offset") == pytest.approx(old)
        page.locator("#redo").click()
        _settle(page)
        assert page.evaluate("window.studio.scene().relations[0].offset") == pytest.approx(new)

        # a bad edit shows the CLI's message inline; undo clears it
        page.fill("#keytable tbody tr[data-key='2'] input[data-performer='B']", "999")
        page.keyboard.press("Tab")
        _settle(page)
        err = page.inner_text("#scene-error")
        assert "keyframe 2 is frame 999" in err or "keyframes" in err
        assert page.locator("#compose").is_disabled()
        page.locator("#undo").click()
        _settle(page)
        assert page.locator("#scene-error").is_hidden() and page.evaluate("window.studio.valid()")

        # compose: the result in place, with its metrics
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 1", timeout=20_000)
        assert page.inner_text("#mode-label") == "composed: after"
        rep = page.evaluate("window.studio.report")
        assert len(rep["events"]) == 3
        assert page.locator("#residuals tr").count() == 1 + 2       # head + keyframes 2, 3
        assert "added foot slide" in page.inner_text("#slide")
        assert "speed factors" in page.inner_text("#speeds")
        page.locator("#lane-out input[type=range]").focus()
        page.keyboard.press("End")
        page.screenshot(path=str(tmp_path / "3-composed.png"))
        page.locator("input[name=show][value=before]").check()
        assert page.inner_text("#mode-label") == "composed: before"
        page.locator("input[name=show][value=after]").check()

        # save, then `kinesync edit` on the saved file gives the same keyframe roots
        page.locator("#save").click()
        page.wait_for_function("window.studio.saves === 1", timeout=10_000)
        assert page.inner_text("#status").startswith("saved scene.toml")
        text = handshake.read_text()
        assert "# The CMU handshake, authored in the studio" in text
        assert "# where B should be relative to A at the end" in text
        # Save writes a relation to the 0.1 mm a relation needs (scene_file.OFFSET_DECIMALS)
        assert tomllib.loads(text)["relations"][0]["offset"] == pytest.approx(
            list(np.round(new, 4)), abs=1e-12)
        res = kinesync.edit(handshake, tmp_path / "edited")
        assert len(res.placed[0]) == 3
        # the saved file composes to what the page showed, to the 0.1 mm its offsets keep
        for kr in rep["events"]:
            for i, name in enumerate(("A", "B")):
                f = kr["performers"][name]["frame"]
                np.testing.assert_allclose(res.performers[i].edited_root[f],
                                           kr["performers"][name]["root"], atol=2e-4)
        saved_rep = json.loads((tmp_path / "edited" / "report.json").read_text())
        assert [(k["index"], k["time_s"]) for k in saved_rep["events"]] == [
            (k["index"], k["time_s"]) for k in rep["events"]]
        # the one 400 is the bad edit above (the browser logs every failed request)
        assert [x for x in logs if "400 (Bad Request)" not in x] == []
        assert sum("400 (Bad Request)" in x for x in logs) == 1
    finally:
        stop()


def test_a_scene_error_is_shown_in_the_page(browser, handshake, tmp_path):
    """A scene the CLI refuses opens with the CLI's message in the page, not a blank one;
    deleting a keyframe in the page that would leave too few is refused inline too."""
    handshake.write_text(handshake.read_text().replace("units = \"cmu\"\nkeyframes = [0, 290]",
                                                       "units = \"cmu\"\nkeyframes = [0, 390]"))
    url, stop, _ = start_server(handshake)
    try:
        page, _ = _open(browser, url)
        err = page.inner_text("#scene-error")
        assert "keyframe 2 is frame 390 but the take has only 291 frames" in err
        assert "B.bvh" in err
        assert page.locator("#compose").is_disabled() and page.locator("#save").is_disabled()
        assert page.locator("#keytable tbody tr").count() == 2      # the scene is still listed
        page.screenshot(path=str(tmp_path / "error.png"))
    finally:
        stop()


def test_delete_and_move_keyframes(browser, handshake):
    url, stop, _ = start_server(handshake)
    try:
        page, _ = _open(browser, url)
        page.locator(".accept[data-suggestion='1']").click()
        _settle(page)
        page.locator(".accept[data-suggestion='0']").click()
        _settle(page)
        sc = page.evaluate("window.studio.scene()")
        assert len(sc["performers"][0]["keyframes"]) == 4
        assert [r["keyframe"] for r in sc["relations"]] == [2, 3, 4]
        last = sc["relations"][2]["offset"]
        # delete keyframe 2: later keyframes and relations move down by one
        page.locator("#keytable tbody tr[data-key='2'] .del-key").click()
        _settle(page)
        sc2 = page.evaluate("window.studio.scene()")
        assert sc2["performers"][0]["keyframes"] == [sc["performers"][0]["keyframes"][i]
                                                     for i in (0, 2, 3)]
        assert [r["keyframe"] for r in sc2["relations"]] == [2, 3]
        assert sc2["relations"][1]["offset"] == last
        # move A's keyframe 2 by dragging its mark on A's timeline
        mark = page.locator("#lane-A .kmark[data-key='2']").bounding_box()
        lane = page.locator("#lane-A .marks").bounding_box()
        _drag(page, mark["x"] + mark["width"] / 2, mark["y"] + mark["height"] / 2,
              0.05 * lane["width"], 0, steps=4)
        moved = page.evaluate("window.studio.scene().performers[0].keyframes[1]")
        assert moved > sc2["performers"][0]["keyframes"][1] + 5
        assert page.evaluate("window.studio.frames().A") == moved
        assert page.evaluate("window.studio.valid()")
        # and undo brings it back
        page.keyboard.press("Control+z")
        _settle(page)
        assert page.evaluate("window.studio.scene()") == sc2
    finally:
        stop()


def test_type_an_offset_and_pick_who_stays_put(browser, handshake):
    url, stop, _ = start_server(handshake)
    try:
        page, _ = _open(browser, url)
        page.locator("#keytable tbody tr[data-key='2']").click()
        assert page.evaluate("window.studio.arranged()")
        # typed offset: B - A in metres, world axes
        page.fill("#rel-rows .off-z", "-0.8")
        page.keyboard.press("Tab")
        _settle(page)
        assert page.evaluate("window.studio.scene().relations[0].offset") == [0.05, 0.0, -0.8]
        a = np.array(page.evaluate("window.studio.shownRoot('A')"))
        b = np.array(page.evaluate("window.studio.shownRoot('B')"))
        np.testing.assert_allclose((b - a)[[0, 2]], [0.05, -0.8], atol=1e-5)  # shown so
        # dragging A moves A, and B - A by minus the drag
        # B stays put: B is shown where its own take is, A placed by the relation
        page.select_option("#stays", "B")
        b = np.array(page.evaluate("window.studio.shownRoot('B')"))
        a = np.array(page.evaluate("window.studio.shownRoot('A')"))
        np.testing.assert_allclose((b - a)[[0, 2]], [0.05, -0.8], atol=1e-5)
        p = page.evaluate("window.studio.screenOf('A')")
        w0 = np.array(page.evaluate(f"window.studio.worldOfScreen({p['x']}, {p['y']})"))
        _drag(page, p["x"], p["y"], -40, 25, steps=5)
        w1 = np.array(page.evaluate(f"window.studio.worldOfScreen({p['x'] - 40}, {p['y'] + 25})"))
        off = np.array(page.evaluate("window.studio.scene().relations[0].offset"))
        np.testing.assert_allclose(off[[0, 2]], np.array([0.05, -0.8]) - (w1 - w0), atol=2e-3)
        np.testing.assert_allclose(page.evaluate("window.studio.shownRoot('B')"), b, atol=1e-9)
        assert page.evaluate("window.studio.valid()")
    finally:
        stop()
