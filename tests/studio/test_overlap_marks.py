"""The studio marks, on the composed scene's lane, the output frames where two performers'
bodies overlap (the compose's clearance measure), as the viewer's timeline does."""

from __future__ import annotations

import pytest

from kinesync.studio import start_server

from ..method.test_clearance import _crossing_scene

pytestmark = [pytest.mark.browser]


def _bands(page) -> list[tuple[int, int]]:
    return page.eval_on_selector_all(
        "#lane-out .overlap-band.frames",
        "els => els.map(e => [Number(e.dataset.first), Number(e.dataset.last)])")


@pytest.mark.parametrize("lateral, crossing", [(0.1, True), (3.0, False)])
def test_composed_lane_marks_the_overlaps(browser, tmp_path, lateral, crossing):
    scene = _crossing_scene(tmp_path, False, lateral=lateral)
    url, stop, _ = start_server(scene)
    try:
        ctx = browser.new_context(bypass_csp=True, viewport={"width": 1280, "height": 800})
        page = ctx.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        page.wait_for_function("window.studio && (window.studio.ready || window.studio.failed)",
                               timeout=30_000)
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composedFrame() !== null", timeout=30_000)
        page.evaluate("window.studio.settle()")
        bands = _bands(page)
        if crossing:
            # the bands are the frames the page data gives (the compose's clearance measure)
            view = page.evaluate("window.studio.overlaps().after")
            want = [tuple(r) for p in view for r in p["frames"]]
            assert want and [tuple(b) for b in bands] == want
            deep = page.eval_on_selector_all("#lane-out .overlap-band.deep", "els => els.length")
            assert deep >= 1
        else:
            assert bands == []
        assert errors == []
    finally:
        stop()
