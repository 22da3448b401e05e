"""Contacts in the viewer (headless Chromium): the exported page of a scene with a contact
event marks the two joints around the event's moment only, in the composed view only, and
`C` (frameContact) jumps to the moment and brings the joints into view."""

from __future__ import annotations

import pytest

import kinesync
from kinesync.tools.scene_file import Performer, write_scene

from ..inputs import CMU_PAIR

pytestmark = [pytest.mark.browser, pytest.mark.realdata]


@pytest.fixture(scope="module")
def contact_result(tmp_path_factory, data_dir):
    d = tmp_path_factory.mktemp("contact")
    scene = write_scene(
        d / "scene.toml",
        [Performer(name="A", bvh=CMU_PAIR / "18_01.bvh", units="cmu", trim_first=1),
         Performer(name="B", bvh=CMU_PAIR / "19_01.bvh", units="cmu", trim_first=1,
                   place={"yaw_deg": 20.0, "translate": [0.5, 0.0, 0.3]})],
        events=[{"at": {"A": 130, "B": 130}, "label": "the handshake",
                 "contact": {"A": "RightHand", "B": "RightHand"}, "gap": 0.1},
                {"at": {"A": 280, "B": 270}, "offset": [0.1, 0.0, -1.2]}],
        output_fps=60)
    kinesync.edit(scene, d / "result")
    from kinesync.viewer import export_html

    page = d / "scene.html"
    export_html(d / "result", page)
    return page


def test_contact_marks_and_framing_in_the_viewer(browser, contact_result):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    logs: list[str] = []
    page.on("pageerror", lambda e: logs.append(str(e)))
    page.goto(contact_result.as_uri())
    page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
    assert page.evaluate("window.kinesync.contactsShown()") == []       # frame 0: not yet
    got = page.evaluate("window.kinesync.frameContact()")
    assert got == {"event": 1, "joints": ["RightHand", "RightHand"], "between": ["A", "B"]}
    st = page.evaluate("window.kinesync.state()")
    assert st["mode"] == "after"
    assert page.evaluate("window.kinesync.contactsShown()") == [
        {"event": 1, "joints": ["RightHand", "RightHand"], "mode": "after"}]
    # the joints are on screen, near its middle
    box = page.evaluate("""() => {
      const out = []; for (const m of window.kinesync.contactMarks()) out.push(m); return out; }""")
    for x, y in box:
        assert -0.8 < x < 0.8 and -0.8 < y < 0.8
    # the unedited view has no contact moment: no mark there
    page.evaluate("window.kinesync.toggleBefore()")
    assert page.evaluate("window.kinesync.contactsShown()") == []
    # the checkbox hides them
    page.evaluate("window.kinesync.toggleBefore()")
    page.locator("#contacts").uncheck()
    assert page.evaluate("window.kinesync.contactsShown()") == []
    assert logs == []
