"""Scene file validation: every bad input gets one clear error naming file and key."""

from __future__ import annotations

import pytest

from kinesync.errors import InputError
from kinesync.scene import load_scene
from kinesync.tools.scene_file import (
    Performer,
    relations_at,
    scene_document,
    scene_text,
    write_scene,
)

PERFORMERS = [
    Performer(name="A", bvh="a.bvh", units="cm", keyframes=[0, 130, 260]),
    Performer(name="B", bvh="b.bvh", units=0.05644, keyframes=[0, 100, 240],
              place={"yaw_deg": 180.0, "translate": [2.0, 0.0, 0.0]}),
]
RELATIONS = relations_at([[0.9, 0.0, 0.1], [0.8, 0.0, 0.0]])
OPTIONS = {"timing": {"policy": "paper", "airborne_height": 0.10},
           "path": {"gamma": 0.5, "alpha": 5.0, "v_k": 0.6}}
#: a good scene's text, which the cases below change line by line
GOOD = scene_text(scene_document(PERFORMERS, RELATIONS, **OPTIONS))


def write(tmp_path, text):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def test_good_scene(tmp_path):
    s = load_scene(write(tmp_path, GOOD))
    assert s.names == ("A", "B")
    assert s.performers[0].metres_per_unit == 0.01
    assert s.performers[1].place.yaw_deg == 180.0
    assert s.performers[1].bvh == tmp_path / "b.bvh"
    assert s.relations[0].keyframe == 2 and s.relations[0].between == ("A", "B")
    assert s.timing.round_rates is False
    assert load_scene(write(tmp_path, GOOD), preset="paper").timing.round_rates is True


@pytest.mark.parametrize(
    "old,new,match",
    [
        ('up = "y"', 'up = "w"', "scene.up"),
        ('units = "cm"', 'units = "furlong"', r"performers\[1\].units.*unknown unit"),
        ("keyframes = [0, 130, 260]", "keyframes = [0, 260, 130]", "not increasing"),
        ("keyframes = [0, 130, 260]", "keyframes = [0, 130, 130]", "zero length"),
        ("keyframes = [0, 130, 260]", "keyframes = [5, 130, 260]", "first keyframe must be"),
        ("keyframes = [0, 130, 260]", "keyframes = [0]", "at least two"),
        ("keyframes = [0, 130, 260]", "keyframes = [0, 130]", "different keyframe counts"),
        ('name = "B"', 'name = "A"', "two performers are named"),
        ('policy = "paper"', 'polcy = "paper"', "did you mean 'policy'"),
        ("gamma = 0.5", "gamma = 0.0", "path.gamma"),
        ("output_fps = 60", "output_fps = -1", "output_fps.*positive"),
        ("keyframe = 3\n", "keyframe = 2\n", "second relation for keyframe 2"),
        ("offset = [0.8, 0.0, 0.0]", 'offset = [0.8, "x", 0.0]', "3 finite numbers"),
        ("[scene]", "[scen]", "did you mean 'scene'"),
        ('bvh = "a.bvh"\n', "", "needs a 'bvh' or a 'mesh'"),
    ],
)
def test_bad_scene(tmp_path, old, new, match):
    assert old in GOOD
    with pytest.raises(InputError, match=match) as e:
        load_scene(write(tmp_path, GOOD.replace(old, new, 1)))
    assert "scene.toml" in str(e.value)


def test_missing_relation_named(tmp_path):
    scene = write_scene(tmp_path / "scene.toml", PERFORMERS, RELATIONS[:1], **OPTIONS)
    with pytest.raises(InputError, match="no relation for keyframe 3"):
        load_scene(scene)


@pytest.mark.parametrize("old,new,key", [
    ("offset = [0.8, 0.0, 0.0]", "offset = [0.17, -0.718]", r"relations\[2\]\.offset"),
    ("offset = [0.8, 0.0, 0.0]", "offset = [0.17, 0.0, -0.7, 1.0]", r"relations\[2\]\.offset"),
    ("translate = [2.0, 0.0, 0.0]", "translate = [2.0, 0.0]",
     r"performers\[2\]\.place\.translate"),
])
def test_vectors_are_exactly_three_numbers(tmp_path, old, new, key):
    """A two-number offset in a Y-up scene would put its second number into the ignored
    vertical: refuse it, naming the key."""
    assert old in GOOD
    with pytest.raises(InputError, match=key) as e:
        load_scene(write(tmp_path, GOOD.replace(old, new, 1)))
    assert "exactly 3 numbers" in str(e.value)


def test_not_toml_and_missing(tmp_path):
    with pytest.raises(InputError, match="not valid TOML"):
        load_scene(write(tmp_path, "[scene\n"))
    with pytest.raises(InputError, match="not found"):
        load_scene(tmp_path / "nope.toml")


def test_three_performers_need_connected_relations(tmp_path):
    three = [*PERFORMERS, Performer(name="C", bvh="c.bvh", units="m", keyframes=[0, 10, 20])]
    b_c = {"keyframe": 2, "between": ["B", "C"], "offset": [1.0, 0.0, 0.0]}
    c_a = {"keyframe": 3, "between": ["C", "A"], "offset": [1.0, 0.0, 0.0]}
    scene = write_scene(tmp_path / "scene.toml", three, [*RELATIONS, b_c], **OPTIONS)
    with pytest.raises(InputError, match="keyframe 3 do not connect every performer: A, B | C"):
        load_scene(scene)
    scene = write_scene(tmp_path / "scene.toml", three, [*RELATIONS, b_c, c_a], **OPTIONS)
    assert load_scene(scene).names == ("A", "B", "C")


def test_missing_file_names_the_key_the_path_and_the_base(tmp_path, capsys):
    """A performer's missing BVH names its scene key, the path it resolved to and that
    paths start at the scene file's folder; the CLI exits 2 with it."""
    from kinesync.cli import main
    from kinesync.scene import check_files

    (tmp_path / "a.bvh").write_text("")
    scene = load_scene(write(tmp_path, GOOD))
    with pytest.raises(InputError) as e:
        check_files(scene)
    err = e.value
    assert err.where == "performers[2].bvh"
    assert str((tmp_path / "b.bvh").resolve()) in err.message
    assert "relative to the folder of the scene file" in (err.hint or "")
    assert main(["edit", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "r")]) == 2
    out = " ".join(capsys.readouterr().err.split())
    assert "performers[2].bvh" in out and "relative to the folder of the scene file" in out
    # a mesh folder that is not there names its key too
    text = GOOD.replace('bvh = "b.bvh"', 'mesh = "frames/%04d.obj"\nfps = 30', 1)
    with pytest.raises(InputError, match=r"performers\[2\]\.mesh"):
        check_files(load_scene(write(tmp_path, text)))


# --- events and the kinds of relation ------------------------------------------------------

EVENTS_PERFORMERS = [Performer(name=n, bvh=f"{n.lower()}.bvh", units="m") for n in "ABCD"]


def _events_scene(tmp_path, events, performers=EVENTS_PERFORMERS):
    return load_scene(write_scene(tmp_path / "scene.toml", performers, events=events,
                                  **OPTIONS))


def test_events_of_any_pair_round_trip(tmp_path):
    evs = [{"at": {"A": 412, "B": 430}, "contact": {"A": "rHand", "B": "lHand"}, "gap": 0.1,
            "label": "she takes his hand"},
           {"at": {"C": 10, "D": 40}, "distance": 1.2},
           {"at": {"B": 600, "C": 90, "D": 300},
            "relations": [{"between": ["B", "C"], "offset": [0.8, 0.0, 0.0]},
                          {"between": ["D", "C"], "contact": ["root", "lHand"]}]},
           {"at": {"A": 500, "D": 400}}]
    s = _events_scene(tmp_path, evs)
    assert not s.shared_keyframes and len(s.all_events) == 4
    e1, e2, e3, e4 = s.all_events
    assert e1.at == (("A", 412), ("B", 430)) and e1.title == "she takes his hand"
    r = e1.relations[0]
    assert r.kind == "contact" and r.contact == ("rHand", "lHand") and r.gap == 0.1
    assert r.between == ("A", "B")
    assert e2.relations[0].kind == "distance" and e2.relations[0].distance == 1.2
    assert [x.between for x in e3.relations] == [("B", "C"), ("D", "C")]
    assert e3.relations[1].contact == ("root", "lHand")
    assert e4.relations == () and e4.where == "events[4]"


@pytest.mark.parametrize("events, match", [
    ([{"at": {"A": 1, "B": 2}, "offset": [1, 0, 0]}], r"groups that never meet: A, B \| C \| D"),
    ([{"at": {"A": 1, "E": 2}, "offset": [1, 0, 0]}], r"events\[1\]\.at\.E.*not a performer"),
    ([{"at": {"A": 1}, "offset": [1, 0, 0]}], r"events\[1\]\.at.*two or more"),
    ([{"at": {"A": -1, "B": 2}, "offset": [1, 0, 0]}], r"events\[1\]\.at\.A.*source frame"),
    ([{"at": {"A": 1, "B": 2, "C": 3}, "offset": [1, 0, 0]}], r"names the pair of each"),
    ([{"at": {"A": 1, "B": 2}, "offset": [1, 0, 0], "distance": 1.0}], "more than one of"),
    ([{"at": {"A": 1, "B": 2}, "distance": 1.0, "gap": 0.1}], "gap goes with a contact"),
    ([{"at": {"A": 1, "B": 2}, "contact": {"A": "rHand"}}], "must name a joint of A"),
    ([{"at": {"A": 1, "B": 2, "C": 3},
       "relations": [{"between": ["A", "B"], "offset": [1, 0, 0]}]}],
     r"do not link every performer of the event: A, B \| C"),
    ([{"at": {"A": 10, "B": 10}, "offset": [1, 0, 0]}, {"at": {"A": 20, "B": 5},
                                                         "offset": [1, 0, 0]},
      {"at": {"C": 1, "D": 1, "A": 30}, "relations": [
          {"between": ["A", "C"], "offset": [1, 0, 0]},
          {"between": ["C", "D"], "offset": [1, 0, 0]}]}],
     r"events\[1\] and events\[2\] come in opposite orders: A plays events\[1\] first"),
    ([{"at": {"A": 10, "B": 10}, "offset": [1, 0, 0]}, {"at": {"A": 10, "C": 5, "D": 3},
      "relations": [{"between": ["A", "C"], "offset": [1, 0, 0]},
                    {"between": ["C", "D"], "offset": [1, 0, 0]}]}],
     "A is at frame 10 in both events"),
])
def test_bad_events_name_their_key(tmp_path, events, match):
    with pytest.raises(InputError, match=match) as e:
        _events_scene(tmp_path, events)
    assert "scene.toml" in str(e.value)


def test_keyframes_on_some_performers_only_is_refused(tmp_path):
    perf = [PERFORMERS[0], Performer(name="B", bvh="b.bvh", units="m")]
    with pytest.raises(InputError, match=r"performers\[2\]\.keyframes.*A have keyframes and B"):
        load_scene(write_scene(tmp_path / "scene.toml", perf, RELATIONS, **OPTIONS))
    with pytest.raises(InputError, match="no keyframes and no"):
        load_scene(write_scene(tmp_path / "scene.toml", EVENTS_PERFORMERS[:2], **OPTIONS))


def test_shared_keyframes_with_contacts_and_extra_events(tmp_path):
    rels = [{"keyframe": 2, "contact": ["rHand", "lHand"], "gap": 0.05},
            {"keyframe": 3, "distance": 0.9}]
    extra = [{"at": {"A": 200, "B": 150}, "offset": [0.7, 0.0, 0.0]}]
    s = load_scene(write_scene(tmp_path / "scene.toml", PERFORMERS, rels, events=extra,
                               **OPTIONS))
    assert s.shared_keyframes
    kinds = [[r.kind for r in e.relations] for e in s.all_events]
    assert kinds == [[], ["contact"], ["distance"], ["offset"]]
    assert [e.keyframe for e in s.all_events] == [1, 2, 3, None]
