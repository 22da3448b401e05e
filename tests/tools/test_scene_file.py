"""The scene builder writes scene files that read back as what was asked for, laid out as a
person writes them."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import tomlkit

from kinesync.errors import InputError
from kinesync.scene import _KEYS, load_scene
from kinesync.tools.scene_file import (
    PERFORMER_KEYS,
    Performer,
    relations_at,
    scene_document,
    write_document,
    write_scene,
)


def _every_key(tmp_path):
    """A scene that sets every key a scene file knows."""
    return write_scene(
        tmp_path / "scene.toml",
        [Performer(name="A", bvh="a.bvh", units="cm", keyframes=[0, 130, 260],
                   feet=["LeftToe", "RightToe"], floor=0.02, trim_first=1),
         Performer(name="B", bvh="b.bvh", mesh="m/f_%03d.obj", fps=25, units=0.05644,
                   root="skeleton", keyframes=np.array([0, 100, 240]),
                   place={"yaw_deg": 180.0, "translate": (2.0, 0.0, 0.0)},
                   comment="a 3D video")],
        relations_at([[0.9, 0.0, np.float64(0.1)], [0.8, 0.0, 0.0]], between=["A", "B"]),
        up="y", output_fps=50, preset="paper", floor=0.01,
        timing={"policy": "geometric", "airborne_height": 0.12, "round_rates": False,
                "ramp_s": 0.05, "max_speed_change": 0.5, "min_flight_s": 0.1},
        placement={"orient": True, "vary": True, "max_turn_rate": 12.0, "max_turn_deg": 30.0},
        path={"gamma": 0.4, "alpha": 4.0, "v_k": 0.5, "hold": 2.0},
        evaluation={"reference": {"A": "a_together.bvh", "B": "b_together.bvh"}},
        comment="every key\n\nof a scene file")


def test_every_key_reads_back(tmp_path):
    scene = load_scene(_every_key(tmp_path))
    a, b = scene.performers
    assert (scene.up, scene.output_fps, scene.preset, scene.floor) == (1, 50.0, "paper", 0.01)
    assert dataclasses.asdict(scene.timing) == {
        "policy": "geometric", "airborne_height": 0.12, "round_rates": False, "ramp_s": 0.05,
        "max_speed_change": 0.5, "min_flight_s": 0.1}
    assert (scene.orient, scene.vary, scene.max_turn_rate, scene.max_turn_deg) == (
        True, True, 12.0, 30.0)
    p = scene.path_params
    assert (p.gamma, p.alpha, p.v_k, p.hold) == (0.4, 4.0, 0.5, 2.0)
    assert (a.name, a.bvh, a.metres_per_unit, a.keyframes) == (
        "A", tmp_path / "a.bvh", 0.01, (0, 130, 260))
    assert (a.feet, a.floor, a.trim_first) == (("LeftToe", "RightToe"), 0.02, 1)
    assert (b.mesh, b.fps, b.metres_per_unit, b.root, b.keyframes) == (
        "m/f_%03d.obj", 25.0, 0.05644, "skeleton", (0, 100, 240))
    assert (b.place.yaw_deg, b.place.translate) == (180.0, (2.0, 0.0, 0.0))
    assert [(r.keyframe, r.offset, r.between) for r in scene.relations] == [
        (2, (0.9, 0.0, 0.1), ("A", "B")), (3, (0.8, 0.0, 0.0), ("A", "B"))]
    assert scene.reference == {"A": tmp_path / "a_together.bvh",
                               "B": tmp_path / "b_together.bvh"}


def test_the_builder_knows_every_key_of_a_scene_file():
    assert set(PERFORMER_KEYS) == _KEYS["performer"]
    params = set(scene_document.__kwdefaults__)
    assert _KEYS[""] - {"scene", "performers", "relations"} <= params
    assert _KEYS["scene"] <= params


def test_written_as_a_person_writes_it(tmp_path):
    text = _every_key(tmp_path).read_text()
    assert text.startswith("# every key\n\n# of a scene file\n\n[scene]\nup = \"y\"\n")
    assert text.endswith('B = "b_together.bvh" }\n')
    for line in ('name = "B"  # a 3D video', "keyframes = [0, 100, 240]", "output_fps = 50",
                 "place = { yaw_deg = 180.0, translate = [2.0, 0.0, 0.0] }",
                 'reference = { A = "a_together.bvh", B = "b_together.bvh" }',
                 "offset = [0.9, 0.0, 0.1]", "units = 0.05644", "[[performers]]",
                 "[[relations]]\nkeyframe = 2\nbetween = [\"A\", \"B\"]\n"):
        assert line in text
    # the README's order of the tables
    heads = [text.index(h) for h in ("[scene]", "[timing]", "[placement]", "[path]",
                                     "[[performers]]", "[[relations]]", "[evaluation]")]
    assert heads == sorted(heads)


def test_left_out_keys_are_not_written(tmp_path):
    path = write_scene(tmp_path / "s.toml",
                       [Performer(name="A", bvh="a.bvh", units="m", keyframes=[0, 5]),
                        {"name": "B", "mesh": "b/%02d.obj", "fps": 30, "units": "m",
                         "keyframes": [0, 5]}],
                       relations_at([[1.0, 0.0, 0.0]]), output_fps=None)
    data = tomllib.loads(path.read_text())
    assert data == {"scene": {"up": "y"},
                    "performers": [{"name": "A", "bvh": "a.bvh", "units": "m",
                                    "keyframes": [0, 5]},
                                   {"name": "B", "mesh": "b/%02d.obj", "fps": 30,
                                    "units": "m", "keyframes": [0, 5]}],
                    "relations": [{"keyframe": 2, "offset": [1.0, 0.0, 0.0]}]}
    assert load_scene(path).output_fps == 60.0


def test_values_are_not_checked_so_a_bad_scene_can_be_written(tmp_path):
    """The loader checks: a test writes the bad value and expects the loader's message."""
    path = write_scene(tmp_path / "bad.toml",
                       [Performer(name="A", bvh="a.bvh", units="furlong", keyframes=[0, 5]),
                        {"name": "B", "bvh": "b.bvh", "units": "m", "keyframes": [0, 5],
                         "colour": "red"}],
                       relations_at([[1.0, 0.0, 0.0]]))
    with pytest.raises(InputError, match=r"performers\[1\].units.*unknown unit"):
        load_scene(path)


def test_a_document_changed_before_writing(tmp_path):
    doc = scene_document([Performer(name=n, bvh=f"{n}.bvh", units="m", keyframes=[0, 5])
                          for n in "AB"], relations_at([[1.0, 0.0, 0.0]]))
    doc["performers"][1]["name"] = "A"
    with pytest.raises(InputError, match="two performers are named 'A'"):
        load_scene(write_document(tmp_path / "s.toml", doc))
    assert tomlkit.parse((tmp_path / "s.toml").read_text()) == doc


def test_merged_text_keeps_comments_of_events_and_reads_back(tmp_path):
    """The studio's Save path: an events scene a person wrote, changed as tables (an event's
    frame moved, an event added), merged into its own document: every comment stays and
    the text reads back as the tables."""
    import tomllib

    import tomlkit

    from kinesync.tools.scene_file import merged_text

    text = (
        "# the dance\n[scene]\nup = \"y\"\n\n"
        "[[performers]]\nname = \"A\"  # lead\nbvh = \"a.bvh\"\nunits = \"m\"\n\n"
        "[[performers]]\nname = \"B\"\nbvh = \"b.bvh\"\nunits = \"m\"\n\n"
        "[[events]]  # she takes his hand\nat = { A = 412, B = 430 }\n"
        "contact = { A = \"rHand\", B = \"lHand\" }\n")
    doc = tomlkit.parse(text)
    data = tomllib.loads(text)
    data["events"][0]["at"]["B"] = 433
    data["events"].append({"at": {"A": 600, "B": 610}, "offset": [0.812345678, 0.0, 0.0]})
    out = merged_text(doc, data)
    for line in ("# the dance", 'name = "A"  # lead', "[[events]]  # she takes his hand"):
        assert line in out
    back = tomllib.loads(out)
    assert back["events"][0]["at"] == {"A": 412, "B": 433}
    assert back["events"][1]["offset"] == [0.8123, 0.0, 0.0]    # saved to 0.1 mm
    (tmp_path / "s.toml").write_text(out)
    from kinesync.scene import load_scene

    assert [e.at for e in load_scene(tmp_path / "s.toml").all_events] == [
        (("A", 412), ("B", 433)), (("A", 600), ("B", 610))]
