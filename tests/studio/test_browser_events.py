"""Events and contacts in the studio (headless Chromium): a performer's own lane shows only
its events; a contact is made by picking a joint of each performer at the selected event;
Compose then holds it, the composed view marks it at its moment, and Save writes it."""

from __future__ import annotations

import tomllib

import pytest

from kinesync.studio import start_server

from .test_browser import _open, _settle

pytestmark = [pytest.mark.browser, pytest.mark.realdata]

EVENTS = """\
# the handshake as events; C (A's take again, elsewhere) meets B only
[scene]
up = "y"
output_fps = 60

[[performers]]
name = "A"
bvh = "A.bvh"
units = "cmu"

[[performers]]
name = "B"
bvh = "B.bvh"
units = "cmu"

[[performers]]
name = "C"
bvh = "A.bvh"
units = "cmu"
place = { yaw_deg = 0.0, translate = [3.0, 0.0, 0.0] }

[[events]]
label = "they meet"
at = { A = 140, B = 130 }
offset = [0.1, 0.0, -0.8]

[[events]]
at = { B = 250, C = 200 }
distance = 1.5
"""


@pytest.fixture
def events_scene(handshake):
    path = handshake.parent / "events.toml"
    path.write_text(EVENTS, encoding="utf-8")
    return path


def test_lanes_show_own_events_and_a_picked_contact_holds(browser, events_scene):
    url, stop, _ = start_server(events_scene)
    try:
        page, logs = _open(browser, url)
        ms = page.evaluate("window.studio.moments()")
        assert [m["frames"] for m in ms] == [{"A": 140, "B": 130}, {"B": 250, "C": 200}]
        # each lane marks its own events only
        for lane, want in (("A", ["1"]), ("B", ["1", "2"]), ("C", ["2"])):
            got = page.locator(f"#lane-{lane} .kmark").all_inner_texts()
            assert got == want, lane
        assert page.inner_text("#keytable thead th") == "event"
        # select event 1: A and B on their frames, arranged; C is not drawn meanwhile
        page.evaluate("window.studio.selectKey(1)")
        _settle(page)
        assert page.evaluate("window.studio.arranged()")
        assert page.evaluate("window.studio.frames()")["A"] == 140
        # pick A's right hand, then B's right hand, in the view
        page.evaluate("window.studio.startPicking(1, 0)")
        for name in ("A", "B"):
            p = page.evaluate(f"window.studio.screenOfJoint('{name}', 'RightHand')")
            page.mouse.click(p["x"], p["y"])
            _settle(page)
        rel = page.evaluate("window.studio.scene()")["events"][0]
        assert rel["contact"] == {"A": "RightHand", "B": "RightHand"} and "offset" not in rel
        assert page.evaluate("window.studio.moments()")[0]["rels"][0]["kind"] == "contact"
        assert page.evaluate("window.studio.valid()")
        # a gap, typed in the panel
        page.fill(".rel-gap", "0.1")
        page.locator(".rel-gap").dispatch_event("change")
        _settle(page)
        assert page.evaluate("window.studio.scene()")["events"][0]["gap"] == 0.1
        # compose: the contact holds, and the composed view marks it at its moment
        page.locator("#compose").click()
        page.wait_for_function("window.studio.composes === 1", timeout=30_000)
        rep = page.evaluate("window.studio.report")
        c = rep["events"][0]["relations"][0]["contact"]
        assert c["joints"] == ["RightHand", "RightHand"]
        assert c["distance_cm"]["after"] == pytest.approx(10.0, abs=0.1)
        f = round(rep["events"][0]["time_s"] * rep["output_fps"])
        page.evaluate(f"window.studio.setOutFrame({f})")
        assert page.evaluate("window.studio.composedContacts()") == [
            {"event": 1, "joints": ["RightHand", "RightHand"]}]
        page.evaluate(f"window.studio.setOutFrame({f + 120})")
        assert page.evaluate("window.studio.composedContacts()") == []
        # framing the contact: its moment again, the camera close to the joints
        page.locator("#frame-contact").click()
        assert page.evaluate("window.studio.composedFrame()") == f
        assert page.evaluate("window.studio.composedContacts()") == [
            {"event": 1, "joints": ["RightHand", "RightHand"]}]
        # Save writes the events as tables, comments kept
        page.locator("#save").click()
        _settle(page)
        page.wait_for_function("window.studio.saves === 1")
        text = events_scene.read_text()
        assert "# the handshake as events" in text
        saved = tomllib.loads(text)["events"][0]
        assert saved["contact"] == {"A": "RightHand", "B": "RightHand"} and saved["gap"] == 0.1
        assert logs == []
    finally:
        stop()
