"""The viewer marks the frames where two performers' bodies overlap (report.json's
clearance) on its timeline, per view, and can tint the bodies involved."""

from __future__ import annotations

import pytest

from kinesync import compose, load_scene, write_result
from kinesync.composition import Composition
from kinesync.viewer import export_html
from kinesync.viewer.scene_data import view_of

from ..method.test_clearance import _crossing_scene


@pytest.fixture
def crossing_result(tmp_path):
    """The walk-through scene composed without clearance (the torsos pass through each
    other between keyframes 2 and 3), written with warn_depth above its overlap."""
    res = compose(load_scene(_crossing_scene(tmp_path, False, clearance={"warn_depth": 0.3})))
    return write_result(res, tmp_path / "out")


def test_page_data_carries_the_overlaps(tmp_path):
    comp = Composition.of_result(compose(load_scene(_crossing_scene(tmp_path, False))))
    data, _ = view_of(comp)
    ov = data["overlaps"]
    assert ov["warn_depth_m"] == 0.05
    (pair,) = ov["after"]
    assert pair["between"] == ["A", "B"] and pair["max_depth_m"] > 0.1
    assert pair["frames"] and pair["deep"] and pair["torso"]
    first, last = pair["deep"][0]
    assert any(a <= first and last <= b for a, b in pair["frames"])
    assert "before" in ov


def test_far_apart_no_marks(tmp_path):
    comp = Composition.of_result(compose(load_scene(_crossing_scene(tmp_path, False,
                                                                  lateral=3.0))))
    data, _ = view_of(comp)
    assert all(not p["frames"] for p in data["overlaps"]["after"])


@pytest.mark.browser
def test_timeline_marks_and_highlight(browser, crossing_result, tmp_path):
    out = export_html(crossing_result, tmp_path / "scene.html")
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(out.as_uri())
    page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
    bands = page.eval_on_selector_all(
        "#overlaps .overlap-band.frames",
        "els => els.map(e => [+e.dataset.first, +e.dataset.last])")
    pair = page.evaluate("window.kinesync.overlaps().after[0]")
    assert bands == pair["frames"] and bands
    frame = bands[0][0]
    page.evaluate(f"window.kinesync.setFrame({frame})")
    assert page.evaluate("window.kinesync.highlighted") == []
    page.check("#overlap-highlight")
    page.evaluate(f"window.kinesync.setFrame({frame})")
    assert sorted(page.evaluate("window.kinesync.highlighted")) == ["A", "B"]
    page.evaluate("window.kinesync.setFrame(0)")
    assert page.evaluate("window.kinesync.highlighted") == []
    # the before view has its own marks
    page.evaluate("window.kinesync.toggleBefore()")
    before = page.eval_on_selector_all("#overlaps .overlap-band.frames",
                                       "els => els.map(e => +e.dataset.first)")
    want = [a for a, _ in page.evaluate("window.kinesync.overlaps().before[0].frames")]
    assert before == want
    assert not errors, errors
    page.close()
