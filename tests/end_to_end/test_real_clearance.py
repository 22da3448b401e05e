"""Clearance on real couples (CMU 18_01/19_01 and the seven salsa takes 60/61, captured
together) by the benchmark protocol (bench/real_pairs.py): B made "separate" by
kinesync.tools.benchmark, recomposed with the default preset with and without ``[path]
clearance``. With it the feet pay nothing (metrics' added foot slide is that of the edit
without it, pair by pair), the relative error stays within 3 %, bodies reach into torsos
beyond the together capture less often, and every keyframe relation still holds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kinesync import compose, load_scene
from kinesync.evaluate import reference_clearance
from kinesync.io.bvh import read_bvh
from kinesync.joints import parent_indices
from kinesync.method import clearance as cl
from kinesync.timeline import source_frames_at
from kinesync.tools.benchmark import simulate_separate

from ..inputs import DATA

pytestmark = pytest.mark.realdata
SALSA = DATA / "cmu" / "salsa_60_61"
PAIR = DATA / "cmu" / "interaction_18_19"


def _pairs() -> list[tuple[str, object, object, float, slice | None]]:
    """bench/real_pairs.py's pairs: 18/19 (T-pose frame dropped) and the seven salsa takes."""
    out: list[tuple[str, object, object, float, slice | None]] = [
        ("18_01", PAIR / "18_01.bvh", PAIR / "19_01.bvh", 0.0254 / 0.45, slice(1, None))]
    out += [(f"60_{k:02d}", SALSA / f"60_{k:02d}_scaled.bvh.gz",
             SALSA / f"61_{k:02d}_scaled.bvh.gz", 1.3, None) for k in range(1, 8)]
    return out


def _on_off(scene_file):
    on_sc = load_scene(scene_file)
    assert on_sc.path_params.clearance
    off_sc = dataclasses.replace(on_sc, path_params=dataclasses.replace(
        on_sc.path_params, clearance=False))
    return on_sc, compose(on_sc), compose(off_sc)


def _slide(res) -> float:
    return sum(v["added_slide_cm"] for v in res.metrics["foot_skate"].values())


def test_clearance_costs_the_feet_nothing_on_every_real_pair(tmp_path):
    """Every pair, easy and hard (seed 1, as the bench): clearance on adds at most 1.15x the
    foot slide of clearance off (here: the same slide, to float round-off), no pair more
    than 3 cm; the mean relative error within 3 % of clearance off; relations exact."""
    if not SALSA.is_dir() or not PAIR.is_dir():
        pytest.skip("no CMU data")
    rows = []
    for name, a, b, units, trim in _pairs():
        for diff in ("easy", "hard"):
            scene = simulate_separate(a, b, seed=1, difficulty=diff, units=units,
                                      out_dir=tmp_path / f"{name}-{diff}", a_frames=trim)
            _, on, off = _on_off(scene)
            rows.append((f"{name} {diff}", _slide(on), _slide(off),
                         on.metrics["relative_error_cm"]["after_mean"],
                         off.metrics["relative_error_cm"]["after_mean"]))
            assert on.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-7
    for row, s_on, s_off, _, _ in rows:
        assert s_on <= 1.15 * s_off + 1e-9, row
        assert s_on - s_off <= 3.0, row
    e_on = np.mean([r[3] for r in rows])
    e_off = np.mean([r[4] for r in rows])
    assert e_on <= 1.03 * e_off, (e_on, e_off)


def _into_torso_excess(res, scene) -> np.ndarray:
    """Per output frame, how much deeper a body reaches into the partner's torso than in the
    together capture at the same instant (A's frame is the capture's frame): the pulled
    clearance (a limb counts where wholly inside), eq. 18c."""
    from kinesync.compose import _bodies

    fps = res.scene.output_fps
    t = np.arange(int(max(p.after.frame_times[-1] for p in res.performers) * fps) + 1) / fps
    comp = [cl.at_times(_bodies(p.take, p.after.yaw, p.after.shift, p.after.displacement,
                                res.scene), p.after.frame_times, t) for p in res.performers]
    a = np.rint(source_frames_at(res.performers[0].after.frame_times, t))
    ok = np.isfinite(a) & np.isfinite(comp[0].a[:, 0, 0]) & np.isfinite(comp[1].a[:, 0, 0])
    ai = a[ok].astype(int)
    truth = []
    for spec in scene.performers[:2]:
        tk = read_bvh(scene.reference[spec.name], metres_per_unit=spec.metres_per_unit)
        truth.append(cl.skeleton_bodies(tk.positions[ai], tk.node_names,
                                        parent_indices(tk.bvh.nodes), np.zeros(len(ai)),
                                        np.zeros((len(ai), 3)), scene.up, scene.clearance))
    got = [cl.Bodies(c.a[ok], c.b[ok], c.radius, c.torso, c.parts) for c in comp]

    def depth(x: cl.Bodies, y: cl.Bodies) -> np.ndarray:
        d, *_ = cl.pulled_clearance(x, y, 0.0)
        return np.where(np.isfinite(d) & (d < 0), -d, 0.0)

    return depth(*got) - depth(*truth)


def test_salsa_clearance_keeps_arms_and_torsos_out_of_the_partner(tmp_path):
    """60_07 (torsos pressed) and 60_02 (the lead's arm through the follower's back): the
    instants with a body more than 2 cm deeper into the partner's torso than captured fall
    by a third and the deepest such excess by a quarter (limbs counted where wholly
    inside: a hand on a back is allowed), the error stays, frames are pulled, and what is
    left is reported by part."""
    if not SALSA.is_dir():
        pytest.skip("no CMU salsa data")
    for k in ("07", "02"):
        scene = simulate_separate(SALSA / f"60_{k}_scaled.bvh.gz",
                                  SALSA / f"61_{k}_scaled.bvh.gz", seed=1, difficulty="easy",
                                  units=1.3, out_dir=tmp_path / k)
        sc, on, off = _on_off(scene)
        ex_on, ex_off = _into_torso_excess(on, sc), _into_torso_excess(off, sc)
        assert np.mean(ex_off > 0.02) > 0.002 and ex_off.max() > 0.025   # without it
        assert np.mean(ex_on > 0.02) < 0.67 * np.mean(ex_off > 0.02)
        assert ex_on.max() < 0.75 * ex_off.max()
        e_on = on.metrics["relative_error_cm"]["after_mean"]
        e_off = off.metrics["relative_error_cm"]["after_mean"]
        assert e_on < 1.03 * e_off
        apart = on.clearance["apart"]
        assert apart["pulled_frames"]["A"] > 0 and apart["pulled_frames"]["B"] > 0
        assert set(apart["left_parts_m"]) <= {"A|B"}
    truth = reference_clearance(sc)[1]                              # 60_02: torsos apart
    d = np.array([np.nan if x is None else x
                  for x in on.clearance["after"]["pairs"]["A|B"]["torso_distance_m"]])
    assert np.nanmin(d) > truth.min() - 0.02


def test_reference_clearance_of_the_together_capture(tmp_path):
    """The capture's clearance per frame: the torsos, a subset of the capsules, are never
    closer than the bodies; the salsa partners touch (the bodies come within 5 cm)."""
    if not SALSA.is_dir():
        pytest.skip("no CMU salsa data")
    scene = simulate_separate(SALSA / "60_07_scaled.bvh.gz", SALSA / "61_07_scaled.bvh.gz",
                              seed=1, difficulty="easy", units=1.3, out_dir=tmp_path)
    body, torso = reference_clearance(load_scene(scene))
    assert body.shape == torso.shape and len(body) > 100
    assert (torso >= body - 1e-12).all()
    assert body.min() < 0.05 < torso.max()
