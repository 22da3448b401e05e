"""End to end on the real two-person capture CMU 18_01 / 19_01 (captured together, so it
is its own ground truth): B turned, shifted and its segments time-scaled by known
amounts, as a simple stand-in for a separate capture."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from kinesync import compose, load_scene
from kinesync.geometry import yaw_matrix
from kinesync.io.bvh import read_bvh, write_bvh
from kinesync.tools.scene_file import Performer, relations_at, write_scene
from kinesync.units import UNITS

from ..inputs import CMU_PAIR, true_relations

pytestmark = pytest.mark.realdata
CMU = UNITS["cmu"]
KEY_A = [0, 80, 160, 230, 303]
SCALE = [1.2, 0.85, 1.1, 1.0]  # B's tempo per segment (source frames per frame)


class Pair(NamedTuple):
    scene: Path           # the scene file
    rel: np.ndarray       # root(B) - root(A) of the together capture at A's keyframes
    key_b: list[int]      # B's keyframes in its separate take
    write: Callable[..., Path]   # write(name, more=(), rels=None, **options)


@pytest.fixture(scope="module")
def pair_scene(tmp_path_factory, cmu_pair):
    ta, tb = cmu_pair
    out = tmp_path_factory.mktemp("pair")
    # B's separate take: segment k of the original plays with |KEY_A| intervals / SCALE
    key_b = [0]
    for k in range(len(SCALE)):
        key_b.append(key_b[-1] + int(round((KEY_A[k + 1] - KEY_A[k]) / SCALE[k])))
    new_frames = np.arange(key_b[-1] + 1)
    src = np.interp(new_frames, key_b, KEY_A)
    yaw = math.radians(12.0)
    shift = np.array([0.6, 0.0, -0.4])
    r = yaw_matrix(yaw, 1)
    root = np.stack(
        [np.interp(src, np.arange(tb.n_frames), tb.root[:, i]) for i in range(3)], axis=1
    )
    write_bvh(
        out / "B_sep.bvh",
        tb,
        source_frames=src,
        root_m=root @ r.T + shift,
        yaw_rad=yaw,
        up=1,
        fps=tb.fps,
    )
    a_path, b_path = CMU_PAIR / "18_01.bvh", CMU_PAIR / "19_01.bvh"
    performers = [Performer(name="A", bvh=a_path, units=CMU, keyframes=KEY_A),
                  Performer(name="B", bvh="B_sep.bvh", units=CMU, keyframes=key_b)]
    relations = true_relations(ta.root, tb.root, KEY_A)

    def write(name: str, more: Sequence[Performer] = (), rels: list | None = None,
              **options) -> Path:
        """The pair's scene file ``name`` beside B_sep.bvh, with ``more`` performers, the
        relations ``rels`` (else the true ones) and the builder's ``options``."""
        return write_scene(out / name, [*performers, *more],
                           relations if rels is None else rels, output_fps=120,
                           evaluation={"reference": {"A": a_path, "B": b_path}}, **options)

    return Pair(write("scene.toml"), tb.root[KEY_A] - ta.root[KEY_A], key_b, write)


def test_real_pair_restores_relations_and_lowers_error(pair_scene):
    scene_path, rel, key_b, _ = pair_scene
    res = compose(load_scene(scene_path))
    pa, pb = res.performers
    for k in range(1, len(KEY_A)):
        d = pb.edited_root[key_b[k]] - pa.edited_root[KEY_A[k]]
        assert d[[0, 2]] == pytest.approx(rel[k][[0, 2]], abs=1e-9)
    # the separate take's tempo is undone: B plays segment k at SCALE[k] x its rate
    # wherever B is the slower one (paper policy: the shorter duration wins)
    t = res.timing
    assert t.keyframe_times[0] == pytest.approx(t.keyframe_times[1])
    err = res.metrics["relative_error_cm"]
    assert err["after_mean"] < 0.5 * err["before_mean"]
    assert err["after_sum"] < err["before_sum"]


def test_real_pair_cli_writes_result(pair_scene, tmp_path):
    from kinesync.cli import main

    scene_path = pair_scene.scene
    out = tmp_path / "result"
    assert main(["edit", str(scene_path), "--out", str(out), "--no-report"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["segments"]) == len(KEY_A)
    assert (
        rep["metrics"]["relative_error_cm"]["after_mean"]
        < rep["metrics"]["relative_error_cm"]["before_mean"]
    )
    # the edited BVH reads back with the input's skeleton at the output rate
    b = read_bvh(out / "B.bvh", metres_per_unit=CMU)
    src = read_bvh(scene_path.parent / "B_sep.bvh", metres_per_unit=CMU)
    assert b.node_names == src.node_names and b.fps == pytest.approx(120.0)
    # root of the written file = the CSV's edited root
    csv = np.genfromtxt(out / "B_root.csv", delimiter=",", names=True)
    ok = np.isfinite(csv["source_frame"])
    assert b.root[:, 0] == pytest.approx(csv["x"][ok][: b.n_frames], abs=1e-5)


def test_real_pair_orientation_recovers_the_turn(pair_scene, tmp_path):
    """Beyond the paper: with [placement] orient = true the 12° turn of B is fitted from
    the keyframe relations and the relative error drops well below the paper's."""
    scene_path = pair_scene.scene
    oriented = pair_scene.write("scene_orient.toml", placement={"orient": True})
    paper = compose(load_scene(scene_path, preset="paper"))
    res = compose(load_scene(oriented))
    assert res.orientation["B"].yaw_deg == pytest.approx(-12.0, abs=0.05)
    e_or, e_paper = res.metrics["relative_error_cm"], paper.metrics["relative_error_cm"]
    assert e_or["before_sum"] == pytest.approx(e_paper["before_sum"])
    assert e_or["after_sum"] < 0.2 * e_paper["after_sum"]


def test_three_performers_from_real_data(pair_scene, tmp_path, data_dir):
    """A third performer (the salsa lead 60_01, another take and skeleton) joins the
    handshake pair: relations given as a chain A-B and A-C at every keyframe."""
    from kinesync.cli import main

    _, rel, key_b, write = pair_scene
    salsa = data_dir / "cmu" / "salsa_60_61" / "60_01_scaled.bvh.gz"
    c = Performer(name="C", bvh=salsa, units=1.3, keyframes=[0, 90, 200, 260, 400])
    a_b = relations_at([[v[0], 0.0, v[2]] for v in rel[1:]], between=["A", "B"])
    a_c = relations_at([[0.0, 0.0, 1.2 + 0.1 * k] for k in range(2, 6)], between=["A", "C"])
    three = write("scene_three.toml", [c], a_b + a_c)
    res = compose(load_scene(three))
    assert res.names == ("A", "B", "C")
    kt = res.timing.keyframe_times
    assert kt[0] == pytest.approx(kt[1]) and kt[0] == pytest.approx(kt[2])
    pa, pb, pc = res.performers
    for k in range(1, len(KEY_A)):
        ab = pb.edited_root[key_b[k]] - pa.edited_root[KEY_A[k]]
        ac = pc.edited_root[pc.take.keyframes[k]] - pa.edited_root[KEY_A[k]]
        assert ab[[0, 2]] == pytest.approx(rel[k][[0, 2]], abs=1e-9)
        assert ac[[0, 2]] == pytest.approx([0.0, 1.2 + 0.1 * (k + 1)], abs=1e-9)
    for p in res.performers:
        assert np.array_equal(p.edited_root[:, 1], p.take.root[:, 1])
    assert res.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-6
    out = tmp_path / "three"
    assert main(["edit", str(three), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["translations"]) == {"A", "B", "C"}
    assert len(rep["events"][1]["relations"]) == 2
    assert (out / "C.bvh").is_file()


def test_varying_turn_written_per_frame(pair_scene, tmp_path):
    """[placement] vary = true: one added yaw per keyframe, bounded angular speed, written
    into the edited BVH frame by frame; relations still hold exactly."""
    from kinesync.cli import main

    _, rel, key_b, write = pair_scene
    vary = write("scene_vary.toml",
                 placement={"orient": True, "vary": True, "max_turn_rate": 5.0})
    res = compose(load_scene(vary))
    o = res.orientation["B"]
    phi = np.radians(o.keyframe_yaw_deg)
    dt = np.diff(np.array(key_b)) / 120.0
    assert np.all(np.abs(np.diff(phi)) <= np.radians(5.0) * dt + 1e-9)
    pa, pb = res.performers
    for k in range(1, len(KEY_A)):
        d = pb.edited_root[key_b[k]] - pa.edited_root[KEY_A[k]]
        assert d[[0, 2]] == pytest.approx(rel[k][[0, 2]], abs=1e-9)
    out = tmp_path / "vary"
    assert main(["edit", str(vary), "--out", str(out), "--no-report"]) == 0
    b = read_bvh(out / "B.bvh", metres_per_unit=CMU)
    csv = np.genfromtxt(out / "B_root.csv", delimiter=",", names=True)
    ok = np.isfinite(csv["source_frame"])
    assert b.root[:, 0] == pytest.approx(csv["x"][ok][: b.n_frames], abs=1e-5)


def test_make_benchmark_cli_reproduces_a_row(data_dir, tmp_path):
    """`kinesync make-benchmark` writes a scene anyone can compose (a row of
    bench/real_pairs.py)."""
    from kinesync.cli import main

    d = data_dir / "cmu" / "interaction_18_19"
    out = tmp_path / "bm"
    assert main(["make-benchmark", str(d / "18_01.bvh"), str(d / "19_01.bvh"), "--seed", "1",
                 "--out", str(out), "--trim-first", "1"]) == 0
    assert (out / "benchmark.json").is_file()
    assert main(["edit", str(out / "scene.toml"), "--out", str(tmp_path / "r"),
                 "--preset", "paper", "--no-report"]) == 0
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    err = rep["metrics"]["relative_error_cm"]
    # the same numbers as bench/real_pairs.py's first row (seed 1, easy, paper preset)
    assert err["before_mean"] == pytest.approx(4.15, abs=0.01)
    assert err["after_mean"] == pytest.approx(1.93, abs=0.01)
