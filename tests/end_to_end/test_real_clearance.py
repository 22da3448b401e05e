"""Clearance on a real couple (CMU salsa 60_07 / 61_07, captured together) by the benchmark
protocol (bench/real_pairs.py): B made "separate" by kinesync.tools.benchmark, recomposed
with the default preset with and without ``[path] clearance``. With it, the torso overlap
beyond the together capture falls well below, while the relative error and the added foot
slide stay where they are and every keyframe relation still holds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kinesync import compose, load_scene
from kinesync.evaluate import reference_clearance
from kinesync.timeline import source_frames_at
from kinesync.tools.benchmark import simulate_separate

from ..inputs import DATA

pytestmark = pytest.mark.realdata
SALSA = DATA / "cmu" / "salsa_60_61"


def _truth(sc) -> np.ndarray:
    """Torso clearance per frame of the together capture."""
    return reference_clearance(sc)[1]


def _excess(res, truth: np.ndarray) -> np.ndarray:
    """Torso overlap beyond the capture's at the same instant (A's frame), per output frame."""
    d = np.array([np.nan if x is None else x
                  for x in res.clearance["after"]["pairs"]["A|B"]["torso_distance_m"]])
    a = np.rint(source_frames_at(res.performers[0].after.frame_times,
                                 np.arange(len(d)) / res.scene.output_fps))
    ok = np.isfinite(a) & np.isfinite(d)
    return np.maximum(0.0, -d[ok]) - np.maximum(0.0, -truth[a[ok].astype(int)])


def test_salsa_clearance_lowers_excess_overlap(tmp_path):
    if not SALSA.is_dir():
        pytest.skip("no CMU salsa data")
    scene = simulate_separate(SALSA / "60_07_scaled.bvh.gz", SALSA / "61_07_scaled.bvh.gz",
                              seed=1, difficulty="easy", units=1.3, out_dir=tmp_path)
    on_sc = load_scene(scene)
    assert on_sc.path_params.clearance
    off_sc = dataclasses.replace(on_sc, path_params=dataclasses.replace(
        on_sc.path_params, clearance=False))
    on, off = compose(on_sc), compose(off_sc)
    truth = _truth(on_sc)
    ex_on, ex_off = _excess(on, truth), _excess(off, truth)
    assert ex_off.max() > 0.05                       # today: torsos 5+ cm into each other
    assert ex_on.max() < 0.6 * ex_off.max()          # well below
    assert np.mean(ex_on > 0.02) <= np.mean(ex_off > 0.02)
    e_on = on.metrics["relative_error_cm"]["after_mean"]
    e_off = off.metrics["relative_error_cm"]["after_mean"]
    assert e_on < 1.05 * e_off
    slide_on = sum(v["added_slide_cm"] for v in on.metrics["foot_skate"].values())
    slide_off = sum(v["added_slide_cm"] for v in off.metrics["foot_skate"].values())
    assert slide_on < slide_off + 1.0                # cm, over the whole take
    assert on.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-7   # 1e-9 m
    assert on.clearance["apart"]["pulled_frames"]["A"] > 0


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
