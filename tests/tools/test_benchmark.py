"""Benchmark protocol: the time warp (unit) and the 18/19 pair end to end (real data)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kinesync
from kinesync.metrics import relation_residual
from kinesync.tools.benchmark import MAX_TEMPO, interaction_keyframes, make_warp, simulate_separate


@pytest.mark.parametrize("seed", range(20))
def test_time_warp_monotone_tempo_within_20_percent(seed):
    w = make_warp(np.random.default_rng(seed), 18.0)
    assert np.all(np.diff(w.t) > 0)  # strictly monotone
    assert np.all(np.abs(w.tempo - 1.0) <= MAX_TEMPO + 1e-12)
    assert w.t[-1] >= 18.0  # covers the whole take
    tau = np.linspace(0, 10, 101)
    np.testing.assert_allclose(w.inverse(w(tau)), tau, atol=1e-9)
    slope = np.diff(w.t) / np.diff(w.tau)
    assert slope.min() >= 1 - MAX_TEMPO - 1e-9 and slope.max() <= 1 + MAX_TEMPO + 1e-9


def test_interaction_keyframes_spacing_and_fill():
    fps = 100.0
    t = np.arange(500) / fps
    dist = 1.0 - 0.9 * np.exp(-(((t - 2.5) / 0.3) ** 2))  # one approach, close at 2.5 s
    k, info = interaction_keyframes(dist, fps)
    assert k[0] == 0 and len(k) >= 4
    assert np.all(np.diff(k) >= 0.3 * fps)
    assert "closest_approach" in info["reasons"]
    assert abs(k[info["reasons"].index("closest_approach")] - 250) <= 2


@pytest.mark.realdata
def test_pair_18_19_composes_back(data_dir, tmp_path):
    d = data_dir / "cmu" / "interaction_18_19"
    scene = simulate_separate(
        d / "18_01.bvh",
        d / "19_01.bvh",
        seed=3,
        difficulty="hard",
        units=0.0254 / 0.45,
        out_dir=tmp_path,
        a_frames=slice(1, None),
    )
    rec = json.loads((tmp_path / "benchmark.json").read_text())
    assert rec["seed"] == 3 and abs(rec["place"]["yaw_deg"]) <= 20
    assert rec["frames"]["together"] == 303
    assert len(rec["keyframes"]["A"]) >= 4  # frame 0 + at least 3
    for f in ("A.bvh", "B.bvh", "A_together.bvh", "B_together.bvh", "scene.toml"):
        assert (tmp_path / f).is_file()
    result = kinesync.compose(kinesync.load_scene(scene))
    e = result.metrics["relative_error_cm"]
    assert e["after_mean"] < e["before_mean"]
    kr = relation_residual(result)
    assert kr["after"]["max_position_cm"] / 100.0 < 1e-6
    # the relations are the truth at the together keyframes: B's warped keyframe frames
    # show (nearly) the together frames
    src = np.array(rec["keyframes"]["B_source_frame"])
    assert np.all(np.abs(src - np.array(rec["keyframes"]["together"])) <= 1.0)
