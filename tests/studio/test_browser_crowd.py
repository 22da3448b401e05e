"""A crowd in the studio (headless Chromium): past ten performers the lanes fold into one
bar; a performer's lane shows on demand (the selected event's performers, or a filter by
name), as the viewer's legend folds."""

from __future__ import annotations

import pytest

from kinesync.cli import main
from kinesync.studio import start_server

from ..inputs import CMU_PAIR
from .test_browser import _open, _settle

pytestmark = [pytest.mark.browser, pytest.mark.realdata]


def test_a_crowd_s_lanes_fold_and_open_on_demand(browser, tmp_path, data_dir):
    scene = tmp_path / "crowd.toml"
    assert main(["new", str(CMU_PAIR / "18_01.bvh"), str(CMU_PAIR / "19_01.bvh"),
                 "--crowd", "12", "--units", "cmu", "--out", str(scene)]) == 0
    url, stop, _ = start_server(scene)
    try:
        page, logs = _open(browser, url)
        assert page.locator("#lane-bar").is_visible()
        assert page.evaluate("window.studio.lanesShown()") == []      # folded
        ms = page.evaluate("window.studio.moments()")
        page.evaluate("window.studio.selectKey(1)")
        _settle(page)
        assert sorted(page.evaluate("window.studio.lanesShown()")) == sorted(ms[0]["frames"])
        page.fill("#lane-filter", "A1, B2")
        assert sorted(page.evaluate("window.studio.lanesShown()")) == ["A1", "B2"]
        assert "2 of 12 lanes" in page.inner_text("#lane-bar")
        page.fill("#lane-filter", "")
        assert sorted(page.evaluate("window.studio.lanesShown()")) == sorted(ms[0]["frames"])
        assert logs == []
    finally:
        stop()
