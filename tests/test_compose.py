"""The method end to end on arrays: invariants of compose (spec §2.2-2.5)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.compose import compose
from kinesync.scene import PerformerSpec, Placement, Relation, Scene
from kinesync.take import Take

UP = 1


def walker(n: int, fps: float, start, velocity, name: str, keyframes, seed: int = 0) -> Take:
    """A synthetic take: root moving at constant velocity with a little sway, feet on the
    floor (no flight)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    root = np.asarray(start, float) + np.outer(t, velocity)
    root[:, 0] += 0.02 * np.sin(2 * np.pi * t) + rng.normal(scale=1e-3, size=n)
    root[:, 1] = 0.9 + 0.01 * np.sin(4 * np.pi * t)
    feet = np.repeat(root[:, None, :], 2, axis=1)
    feet[:, :, 1] = 0.02
    return Take(
        name=name,
        fps=fps,
        source_root=root,
        keyframes=np.asarray(keyframes),
        place=Placement(),
        up=UP,
        source_feet=feet,
        foot_names=("l", "r"),
    )


def make_scene(takes, rel, output_fps=60.0, **kw) -> Scene:
    specs = tuple(
        PerformerSpec(
            name=t.name,
            keyframes=tuple(int(k) for k in t.keyframes),
            metres_per_unit=1.0,
            bvh=Path(f"{t.name}.bvh"),
        )
        for t in takes
    )
    rels = tuple(
        Relation(
            keyframe=k + 1, offset=tuple(map(float, rel[k])), between=(takes[0].name, takes[1].name)
        )
        for k in range(1, len(rel))
    )
    return Scene(
        path=Path("scene.toml"),
        up=UP,
        output_fps=output_fps,
        performers=specs,
        relations=rels,
        **kw,
    )


def pair(seed=0):
    a = walker(241, 60.0, [-2, 0, 0], [0.5, 0, 0.05], "A", [0, 60, 150, 200], seed)
    b = walker(201, 50.0, [2, 0, 0.3], [-0.4, 0, 0.0], "B", [0, 40, 110, 160], seed + 1)
    rel = np.array([[0, 0, 0], [1.0, 0, 0.1], [0.8, 0, 0.0], [0.7, 0, -0.1]])
    return a, b, rel


def test_keyframe_constraints_hold_exactly_and_vertical_untouched():
    a, b, rel = pair()
    res = compose(make_scene([a, b], rel), takes=[a, b])
    pa, pb = res.performers
    for k in range(1, 4):
        d = pb.edited_root[b.keyframes[k]] - pa.edited_root[a.keyframes[k]]
        assert d[[0, 2]] == pytest.approx(rel[k][[0, 2]], abs=1e-9)
    # keyframes meet in time
    assert res.timing.keyframe_times[0] == pytest.approx(res.timing.keyframe_times[1])
    for p in res.performers:
        assert np.all(p.after.displacement[:, UP] == 0.0)
        assert np.array_equal(p.edited_root[:, UP], p.take.root[:, UP])


def test_aligned_scene_is_left_unchanged():
    a, b, _ = pair()
    # B's keyframes at the same times as A's, relations equal to the actual B - A
    # keyframes at 0, 1.0, 2.5, 3.3 s in both takes (60 fps and 50 fps)
    a = dataclasses.replace(a, keyframes=np.array([0, 60, 150, 198]))
    b = dataclasses.replace(b, keyframes=np.array([0, 50, 125, 165]))
    rel = b.root[b.keyframes] - a.root[a.keyframes]
    res = compose(make_scene([a, b], rel), takes=[a, b])
    for p in res.performers:
        assert np.abs(p.after.displacement).max() < 1e-9
        assert res.timing.speed[res.names.index(p.name)] == pytest.approx(1.0)
    assert res.translations[0] == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-3, 3))
def test_global_translation_moves_output_by_same_vector(sx, sz, sy):
    a, b, rel = pair()
    res = compose(make_scene([a, b], rel), takes=[a, b])
    s = np.array([sx, sy, sz])
    a2 = dataclasses.replace(a, source_root=a.source_root + s, source_feet=a.source_feet + s)
    b2 = dataclasses.replace(b, source_root=b.source_root + s, source_feet=b.source_feet + s)
    assert a2.bottom == pytest.approx(a.bottom + sy)   # the lowest point follows the feet
    res2 = compose(make_scene([a2, b2], rel), takes=[a2, b2])
    for p, p2 in zip(res.performers, res2.performers, strict=True):
        assert p2.edited_root == pytest.approx(p.edited_root + s, abs=1e-8)
        assert p2.after.frame_times == pytest.approx(p.after.frame_times)


def test_before_is_original_timing_and_eq4_shift():
    a, b, rel = pair()
    res = compose(make_scene([a, b], rel), takes=[a, b])
    pa, pb = res.performers
    assert pa.before.frame_times == pytest.approx(np.arange(a.n_frames) / 60.0)
    k2a, k2b = a.keyframes[1], b.keyframes[1]
    rel2 = (pb.take.root[k2b] + pb.before.displacement[k2b]) - (
        pa.take.root[k2a] + pa.before.displacement[k2a]
    )
    assert rel2[[0, 2]] == pytest.approx(rel[1][[0, 2]])
    assert np.all(pb.before.displacement == 0)


def test_tail_keeps_rate_and_constant_displacement():
    a, b, rel = pair()
    res = compose(make_scene([a, b], rel), takes=[a, b])
    for p in res.performers:
        k = p.take.keyframes[-1]
        tail = p.after.displacement[k:]
        assert np.ptp(tail, axis=0) == pytest.approx(0.0, abs=1e-12)
        dt = np.diff(p.after.frame_times[k:])
        assert dt == pytest.approx(1.0 / p.take.fps)


def test_slower_performer_is_sped_up_in_paper_policy():
    a, b, rel = pair()
    res = compose(make_scene([a, b], rel), takes=[a, b])
    t = res.timing
    # segment 1: t_A = 1.0 s, t_B = 0.8 s -> both play it in 0.8 s
    assert t.durations[0] == pytest.approx(0.8)
    assert t.rates[0, 0] == pytest.approx(60 / 0.8)
    assert t.rates[1, 0] == pytest.approx(50.0)


def test_rate_ramp_keeps_keyframes_and_smooths_rate():
    from kinesync.method.timing import max_rate_jump
    from kinesync.scene import TimingParams

    a, b, rel = pair()
    hard = compose(make_scene([a, b], rel), takes=[a, b])
    soft = compose(make_scene([a, b], rel, timing=TimingParams(ramp_s=0.1)), takes=[a, b])
    for ph, ps in zip(hard.performers, soft.performers, strict=True):
        k = ph.take.keyframes
        assert ps.after.frame_times[k] == pytest.approx(ph.after.frame_times[k], abs=1e-12)
        assert np.all(np.diff(ps.after.frame_times) > 0)
    ja = max_rate_jump(hard.performers[0].after.frame_times)
    assert max_rate_jump(soft.performers[0].after.frame_times) < 0.25 * ja


def test_z_up_scene_equals_y_up_with_axes_swapped():
    """The method only knows the up axis by its index: the same takes with y and z swapped
    and up = "z" give the same edit with y and z swapped."""
    a, b, rel = pair()
    res_y = compose(make_scene([a, b], rel), takes=[a, b])
    sw = [0, 2, 1]

    def swap(t):
        return dataclasses.replace(t, source_root=t.source_root[:, sw],
                                   source_feet=t.source_feet[:, :, sw], up=2)

    a2, b2 = swap(a), swap(b)
    scene_z = dataclasses.replace(make_scene([a2, b2], rel[:, sw]), up=2)
    res_z = compose(scene_z, takes=[a2, b2])
    for py, pz in zip(res_y.performers, res_z.performers, strict=True):
        assert pz.edited_root == pytest.approx(py.edited_root[:, sw], abs=1e-9)
        assert pz.after.frame_times == pytest.approx(py.after.frame_times)
    assert res_z.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-6


def test_first_performers_error_stops_the_other_loads(monkeypatch):
    """A's error is raised as soon as A fails: B's load stops at its next progress step
    instead of reading its whole take first (and B's own error would not win)."""
    import importlib
    import threading

    from kinesync.errors import InputError

    comp = importlib.import_module("kinesync.compose")  # the module, not the function

    a, b, rel = pair()
    scene = make_scene([a, b], rel)
    b_ticks = []
    a_failed = threading.Event()

    def fake_load(spec, up, base_dir, run=None):
        if spec.name == "A":
            a_failed.set()
            raise InputError("frame 3 is broken", file=Path("A/frame_00003.obj"))
        a_failed.wait(5)
        for k in range(2000):  # a long take, one progress step per frame
            run.say(f"reading B: mesh frame {k}")
            b_ticks.append(k)
            threading.Event().wait(0.001)
        raise InputError("B's own error")

    monkeypatch.setattr("kinesync.take.read_source", fake_load)
    # the scene's files are stand-ins: skip the check that every named file exists
    monkeypatch.setattr("kinesync.scene.check_files", lambda scene: None)
    with pytest.raises(InputError, match="frame 3 is broken"):
        comp.compose(scene)
    assert len(b_ticks) < 200  # stopped within a few frames, not after 2000


def test_performers_of_one_take_file_read_it_once(tmp_path, monkeypatch):
    """Three performers, two of them playing one BVH (placed apart): the file is read once,
    both share its skeleton, and each is placed as its own scene key says."""
    import kinesync.take as take_module
    from kinesync import load_scene
    from kinesync.tools.scene_file import write_scene

    from .inputs import tiny_bvh, tiny_performers

    (tmp_path / "a.bvh").write_text(tiny_bvh(n=60))
    (tmp_path / "b.bvh").write_text(tiny_bvh(n=60, seed=1))
    a, b = tiny_performers()
    c = dataclasses.replace(a, name="C", place={"translate": [0.0, 0.0, 3.0]})
    path = write_scene(tmp_path / "scene.toml", [a, b, c],
                       [{"keyframe": k, "between": ["A", q], "offset": off}
                        for k in (2, 3) for q, off in (("B", [1.0, 0.0, 0.0]),
                                                       ("C", [0.0, 0.0, 1.5]))])
    reads = []
    real = take_module.read_source
    monkeypatch.setattr(take_module, "read_source",
                        lambda spec, *x, **k: reads.append(spec.name) or real(spec, *x, **k))
    res = compose(load_scene(path))
    assert sorted(reads) == ["A", "B"]
    pa, pc = res.performers[0], res.performers[2]
    assert pa.take.skeleton is pc.take.skeleton
    for k in (1, 2):
        off = pc.edited_root[pc.take.keyframes[k]] - pa.edited_root[pa.take.keyframes[k]]
        assert np.allclose(off[[0, 2]], [0.0, 1.5], atol=1e-9)
