"""The studio page on a 3D video (the demo, B a mesh sequence with a fitted skeleton) in
headless Chromium: B is drawn as its mesh on its own timeline and dragged like a skeleton;
after compose a mesh frame on the page is the source frame under the reported transform
(read back from the page's own objects); accepting a suggestion then composing keeps the
relative error; the history survives a reload; names of 16 characters fit."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import kinesync
from kinesync.studio import start_server

from .test_browser import _drag, _open, _settle
from .test_scene_as_it_stands import placed_handshake as placed_handshake  # a fixture

pytestmark = [pytest.mark.browser]

PLACE = 'place = { yaw_deg = 30.0, translate = [0.5, 0.0, 0.2] }'


@pytest.fixture
def demo_input(demo_session: Path, tmp_path: Path) -> Path:
    """A private copy of the demo's inputs, B placed turned by 30° and shifted."""
    dst = tmp_path / "input"
    shutil.copytree(demo_session / "input", dst)
    scene = dst / "scene.toml"
    text = scene.read_text()
    old = 'place = { yaw_deg = 0.0, translate = [0.0, 0.0, 0.0] }'
    assert old in text
    scene.write_text(text.replace(old, PLACE))
    return scene


def _world(shown: dict) -> np.ndarray:
    """The page's mesh vertices as drawn: its positions under its object's matrix."""
    m = np.asarray(shown["matrix"], dtype=np.float64).reshape(4, 4).T   # column-major
    v = np.asarray(shown["positions"], dtype=np.float64).reshape(-1, 3)
    return v @ m[:3, :3].T + m[:3, 3]


def _source(scene_path: Path, frame: int) -> np.ndarray:
    """Source frame ``frame`` of B as read (metres, Y-up)."""
    from kinesync.viewer.meshframe import frame_parts

    sc = kinesync.load_scene(scene_path)
    spec = sc.performers[1]
    from kinesync.take import load_take

    t = load_take(spec, sc.up, sc.base_dir)
    return frame_parts(t.mesh_paths[frame], t.metres_per_unit, [0.0, 0.0, 0.0], "y").positions


def _shown(page, name: str, key: str) -> dict:
    page.wait_for_function(f"(() => {{ const s = window.studio.meshShown('{name}');"
                           f" return s && s.key === '{key}'; }})()", timeout=30_000)
    return page.evaluate(f"window.studio.meshShown('{name}', true)")


def test_a_3d_video_in_the_studio(browser, demo_input):
    from kinesync.geometry import yaw_matrix

    url, stop, _ = start_server(demo_input)
    try:
        page, logs = _open(browser, url)
        # on its own timeline: B's mesh at its current frame under the scene's place,
        # with its skeleton
        page.evaluate("window.studio.setFrame('B', 10)")
        shown = _shown(page, "B", "source:10")
        assert shown["bones"] and shown["vertices"] > 100
        want = _source(demo_input, 10) @ yaw_matrix(math.radians(30.0), 1).T + [0.5, 0.0, 0.2]
        np.testing.assert_allclose(_world(shown), want, atol=2e-3)
        page.evaluate("window.studio.setFrame('B', 11)")
        assert _shown(page, "B", "source:11")["key"] == "source:11"

        # dragged like a skeleton: on keyframe 2, B's ring moves the relation
        page.locator("#keytable tbody tr[data-key='2']").click()
        assert page.evaluate("window.studio.arranged()")
        old = np.array(page.evaluate("window.studio.scene().relations[0].offset"))
        p = page.evaluate("window.studio.screenOf('B')")
        _drag(page, p["x"], p["y"], 50, 20, 5)
        new = np.array(page.evaluate("window.studio.scene().relations[0].offset"))
        assert np.linalg.norm(new - old) > 0.05
        page.locator("#undo").click()
        _settle(page)

        # compose: a mesh frame on the page is the source frame under the reported
        # transform of that frame (the in-memory result's yaw and shift)
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 1", timeout=60_000)
        result = kinesync.compose(kinesync.load_scene(demo_input))
        pb = result.performers[1]
        i = 40
        sf = int(round(result.timeline("after").source_frames[1][i]))
        page.evaluate(f"window.studio.setOutFrame({i})")
        shown = _shown(page, "B", f"source:{sf}")
        want = _source(demo_input, sf) @ yaw_matrix(float(pb.after.yaw[sf]), 1).T \
            + pb.after.shift[sf]
        np.testing.assert_allclose(_world(shown), want, atol=2e-3)
        assert abs(math.degrees(pb.after.yaw[sf]) - 0.0) > 5   # the place's turn is in it

        # accept a suggestion: the relation of the composed scene at its frames, said in
        # the page (the relative error is checked on the handshake, below)
        sug = page.evaluate("window.studio.suggestions()")
        kf = page.evaluate("window.studio.scene().performers[0].keyframes")
        j = next(k for k, s in enumerate(sug) if s["frames"]["A"] not in kf)
        page.locator(f".accept[data-suggestion='{j}']").click()
        _settle(page)
        note = page.inner_text("#accept-note")
        assert "filled in B − A = (" in note and "composed scene" in note
        sc = page.evaluate("window.studio.scene()")
        k = sc["performers"][0]["keyframes"].index(sug[j]["frames"]["A"]) + 1
        fa, fb = sug[j]["frames"]["A"], sug[j]["frames"]["B"]
        pa = result.performers[0]
        want = (pb.take.root[fb] + pb.after.displacement[fb]) - (
            pa.take.root[fa] + pa.after.displacement[fa])
        got = next(r["offset"] for r in sc["relations"] if r["keyframe"] == k)
        np.testing.assert_allclose(got, [want[0], 0.0, want[2]], atol=1e-5)

        # the history survives a reload: undo the accepted keyframe after it
        h = page.evaluate("window.studio.history()")
        page.reload()
        page.wait_for_function("window.studio && window.studio.ready", timeout=30_000)
        assert page.evaluate("window.studio.history()") == h
        assert not page.locator("#undo").is_disabled()
        page.locator("#undo").click()
        _settle(page)
        assert page.evaluate("window.studio.scene().performers[0].keyframes") == kf
        assert not [x for x in logs if "favicon" not in x], logs
    finally:
        stop()


def test_names_of_16_characters_fit(browser, handshake):
    """Lane labels (the composed lane's too), the suggestions and the keyframe table hold
    names of 16 characters: nothing cut, nothing overlapping, nothing past the panel."""
    text = handshake.read_text().replace('name = "A"', 'name = "Alexandra_Grove1"') \
        .replace('name = "B"', 'name = "Bartholomew_Kidd"')
    handshake.write_text(text)
    url, stop, _ = start_server(handshake)
    try:
        page, logs = _open(browser, url)
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 1", timeout=60_000)
        cut = page.evaluate("""[...document.querySelectorAll('.lane .name')].filter((e) =>
            e.offsetParent && e.scrollWidth > e.clientWidth).map((e) => e.textContent)""")
        assert cut == []
        assert page.evaluate("[...document.querySelectorAll('.lane .name')].map((e) =>"
                             " e.textContent)") == ["Alexandra_Grove1", "Bartholomew_Kidd",
                                                    "composed"]
        boxes = page.evaluate("""[...document.querySelectorAll('.sugg')].map((s) =>
            [...s.children].map((c) => { const r = c.getBoundingClientRect();
              return [r.left, r.top, r.right, r.bottom]; }))""")
        assert boxes
        right = page.evaluate("document.getElementById('panel').getBoundingClientRect().right")
        for row in boxes:
            for k, a in enumerate(row):
                assert a[2] <= right + 0.5
                for b in row[k + 1:]:
                    overlap = min(a[2], b[2]) - max(a[0], b[0]) > 0.5 and \
                        min(a[3], b[3]) - max(a[1], b[1]) > 0.5
                    assert not overlap, (a, b)
        wide = page.evaluate("""(() => { const p = document.getElementById('panel');
            return document.getElementById('keytable').getBoundingClientRect().right
              <= p.getBoundingClientRect().right + 0.5; })()""")
        assert wide
    finally:
        stop()


@pytest.mark.realdata
def test_accept_then_compose_keeps_the_handshake(browser, placed_handshake):  # noqa: F811
    """The handshake of the issue in the page: keyframes 3-5 deleted, composed, the
    suggestion near "A 125, B 133" accepted and composed again: the relative error against
    the together-captured truth does not rise, no foot slide is added."""
    url, stop, _ = start_server(placed_handshake)
    try:
        page, logs = _open(browser, url)
        for k in (5, 4, 3):
            page.locator(f"#keytable tbody tr[data-key='{k}'] .del-key").click()
            _settle(page)
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 1", timeout=60_000)

        def measure():
            m = page.evaluate("window.studio.report.metrics")
            return (m["relative_error_cm"]["after_mean"],
                    {n: v["added_slide_cm"] for n, v in m["foot_skate"].items()})

        err0, slide0 = measure()
        sug = page.evaluate("window.studio.suggestions()")
        j = min(range(len(sug)), key=lambda i: abs(sug[i]["frames"]["A"] - 125)
                + abs(sug[i]["frames"]["B"] - 133))
        page.locator(f".accept[data-suggestion='{j}']").click()
        _settle(page)
        assert "filled in B − A" in page.inner_text("#accept-note")
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 2", timeout=60_000)
        err1, slide1 = measure()
        assert err1 <= err0 + 0.05, (err0, err1)
        for n in ("A", "B"):
            assert slide1[n] <= slide0[n] + 0.5
    finally:
        stop()
