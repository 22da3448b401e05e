"""Events of any pair end to end on arrays (compose with [[events]])."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from kinesync.compose import compose
from kinesync.errors import InputError
from kinesync.scene import Event, PerformerSpec, Relation, Scene

from .test_compose import UP, make_scene, pair, walker


def events_scene(takes, events, **kw) -> Scene:
    specs = tuple(PerformerSpec(name=t.name, keyframes=(), metres_per_unit=1.0,
                                bvh=Path(f"{t.name}.bvh")) for t in takes)
    return Scene(path=Path("scene.toml"), up=UP, output_fps=60.0, performers=specs,
                 relations=(), events=tuple(events), **kw)


def offset(a, b, off):
    return Relation(keyframe=None, offset=tuple(float(x) for x in off), between=(a, b))


@pytest.mark.parametrize("kw", [{}, {"orient": True}])
def test_shared_keyframes_equal_the_same_scene_written_as_events(kw):
    """Shared keyframes are a shorthand: written as [[events]] (keyframe 1 an event without a
    relation), the composition is the same, bit for bit."""
    a, b, rel = pair()
    short = compose(make_scene([a, b], rel, **kw), takes=[a, b])
    evs = [Event(at=(("A", 0), ("B", 0)), where="events[1]")]
    for k in range(1, len(rel)):
        evs.append(Event(at=(("A", int(a.keyframes[k])), ("B", int(b.keyframes[k]))),
                         relations=(offset("A", "B", rel[k]),), where=f"events[{k + 1}]"))
    long = compose(events_scene([a, b], evs, **kw), takes=[a, b])
    for ps, pl in zip(short.performers, long.performers, strict=True):
        for which in ("after", "before"):
            es, el = getattr(ps, which), getattr(pl, which)
            assert np.array_equal(es.frame_times, el.frame_times)
            assert np.array_equal(es.displacement, el.displacement)
            assert np.array_equal(es.yaw, el.yaw) and np.array_equal(es.shift, el.shift)
    assert np.array_equal(short.timing.event_times, long.timing.event_times)


def four_walkers():
    ta = walker(200, 60.0, [-3, 0, 0], [0.4, 0, 0.0], "A", [0], 1)
    tb = walker(300, 50.0, [-1, 0, 1], [0.3, 0, -0.1], "B", [0], 2)
    tc = walker(260, 60.0, [2, 0, -1], [-0.3, 0, 0.1], "C", [0], 3)
    td = walker(240, 30.0, [4, 0, 0], [-0.5, 0, 0.0], "D", [0], 4)
    return [ta, tb, tc, td]


def test_events_of_disjoint_pairs():
    """"A meets B at one moment, C meets D at another, B meets C later": every relation
    holds to 1e-9 m at the frames named, each performer meets only in its own events, and
    one who meets once plays at its own speed (starting later or ending earlier)."""
    takes = four_walkers()
    evs = [Event(at=(("A", 120), ("B", 60)), relations=(offset("A", "B", [0.9, 0, 0.1]),)),
           Event(at=(("C", 50), ("D", 100)), relations=(offset("C", "D", [0.8, 0, 0]),)),
           Event(at=(("B", 200), ("C", 200)), relations=(offset("B", "C", [1.0, 0, -0.2]),))]
    res = compose(events_scene(takes, evs), takes=takes)
    pos = {p.name: p for p in res.performers}
    tm = res.timing
    for e, ev in enumerate(evs):
        (p, fp), (q, fq) = ev.at
        d = pos[q].edited_root[fq] - pos[p].edited_root[fp]
        assert d[[0, 2]] == pytest.approx(np.asarray(ev.relations[0].offset)[[0, 2]], abs=1e-9)
        # both play their frame at the event's one time
        assert pos[p].after.frame_times[fp] == pytest.approx(tm.event_times[e], abs=1e-12)
        assert pos[q].after.frame_times[fq] == pytest.approx(tm.event_times[e], abs=1e-12)
    assert res.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-7
    for p in res.performers:
        assert np.all(p.after.displacement[:, UP] == 0.0)
    # A and D meet once: their own speed all along, and a shared clock from the earliest start
    for name in ("A", "D"):
        ft = pos[name].after.frame_times
        assert np.diff(ft) == pytest.approx(np.full(len(ft) - 1, 1 / pos[name].take.fps))
    assert min(p.after.frame_times[0] for p in res.performers) == pytest.approx(0.0)
    starts = {p.name: p.after.frame_times[0] for p in res.performers}
    assert max(starts.values()) > 0.5                # someone starts later: absent before
    tl = res.timeline()
    late = max(starts, key=starts.get)
    i = res.names.index(late)
    assert np.isnan(tl.source_frames[i, 0])          # not yet playing at the start
    assert np.isfinite(tl.source_frames[i]).sum() == pytest.approx(
        (res.performers[i].after.duration - starts[late]) * 60.0, abs=2.0)


def test_groups_that_never_meet_are_an_error_naming_them():
    takes = four_walkers()
    evs = [Event(at=(("A", 120), ("B", 60)), relations=(offset("A", "B", [0.9, 0, 0.1]),)),
           Event(at=(("C", 50), ("D", 100)), relations=(offset("C", "D", [0.8, 0, 0]),))]
    with pytest.raises(InputError, match=r"groups that never meet: A, B \| C, D"):
        events_scene(takes, evs)


def test_distance_relation_holds_in_the_placements_direction():
    a, b, _ = pair()
    evs = [Event(at=(("A", 60), ("B", 40)),
                 relations=(Relation(keyframe=None, offset=None, between=("A", "B"),
                                     distance=1.2),)),
           Event(at=(("A", 150), ("B", 110)), relations=(offset("A", "B", [0.8, 0, 0]),))]
    res = compose(events_scene([a, b], evs), takes=[a, b])
    pa, pb = res.performers
    d = (pb.edited_root[40] - pa.edited_root[60])[[0, 2]]
    assert np.linalg.norm(d) == pytest.approx(1.2, abs=1e-9)
    placed = (b.root[40] - a.root[60])[[0, 2]]          # the direction as the scene places them
    assert d / 1.2 == pytest.approx(placed / np.linalg.norm(placed), abs=1e-9)


def test_a_time_only_event_synchronises_without_moving():
    """An event without a relation plays its frames at one instant and moves nobody."""
    a, b, rel = pair()
    evs = [Event(at=(("A", 60), ("B", 40))),
           Event(at=(("A", 150), ("B", 110)), relations=(offset("A", "B", [0.8, 0, 0]),))]
    res = compose(events_scene([a, b], evs), takes=[a, b])
    pa, pb = res.performers
    assert pa.after.frame_times[60] == pytest.approx(pb.after.frame_times[40], abs=1e-12)
    assert pa.after.frame_times[150] == pytest.approx(pb.after.frame_times[110], abs=1e-12)


def test_an_event_past_a_take_names_its_key():
    a, b, _ = pair()
    evs = [Event(at=(("A", 60), ("B", 400)), relations=(offset("A", "B", [0.8, 0, 0]),),
                 where="events[1]")]
    with pytest.raises(InputError, match=r"events\[1\]\.at\.B.*B's frame 400 is past its take"):
        compose(events_scene([a, b], evs), takes=[a, b])


def test_translating_the_whole_input_translates_the_output_with_events():
    takes = four_walkers()
    evs = [Event(at=(("A", 120), ("B", 60)), relations=(offset("A", "B", [0.9, 0, 0.1]),)),
           Event(at=(("C", 50), ("D", 100)), relations=(offset("C", "D", [0.8, 0, 0]),)),
           Event(at=(("B", 200), ("C", 200)), relations=(offset("B", "C", [1.0, 0, -0.2]),))]
    s = np.array([3.0, 0.0, -7.0])
    moved = [dataclasses.replace(t, source_root=t.source_root + s,
                                 source_feet=t.source_feet + s) for t in takes]
    r0 = compose(events_scene(takes, evs), takes=takes)
    r1 = compose(events_scene(moved, evs), takes=moved)
    for p0, p1 in zip(r0.performers, r1.performers, strict=True):
        assert p1.edited_root == pytest.approx(p0.edited_root + s, abs=1e-9)
        assert np.array_equal(p0.after.frame_times, p1.after.frame_times)
