"""Orientation fit: the 2-D Procrustes closed form."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from kinesync.geometry import yaw_matrix
from kinesync.method.orientation import fit_yaw_shift, yaw_plane


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-5, 5), st.floats(-5, 5), st.integers(0, 1000))
def test_recovers_a_known_turn(theta, sx, sy, seed):
    src = np.random.default_rng(seed).normal(size=(5, 2))
    c, s = math.cos(theta), math.sin(theta)
    dst = src @ np.array([[c, -s], [s, c]]).T + [sx, sy]
    th, sh = fit_yaw_shift(src, dst)
    assert math.remainder(th - theta, 2 * math.pi) == pytest.approx(0, abs=1e-9)
    assert sh == pytest.approx([sx, sy], abs=1e-9)


def test_least_squares_optimum_with_noise():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(6, 2))
    dst = rng.normal(size=(6, 2))
    th, sh = fit_yaw_shift(src, dst)

    def f(x):
        c, s = math.cos(x[0]), math.sin(x[0])
        return float(((src @ np.array([[c, -s], [s, c]]).T + x[1:] - dst) ** 2).sum())

    best = min((minimize(f, [a, 0, 0]) for a in np.linspace(-3, 3, 7)), key=lambda r: r.fun)
    assert f([th, *sh]) <= best.fun + 1e-9


def test_single_point_no_turn():
    th, sh = fit_yaw_shift(np.array([[1.0, 2.0]]), np.array([[3.0, 5.0]]))
    assert th == 0.0 and sh == pytest.approx([2.0, 3.0])


@pytest.mark.parametrize("up", [1, 2])
def test_plane_matches_yaw_matrix(up):
    a, b = yaw_plane(up)
    r = yaw_matrix(0.3, up)
    c, s = math.cos(0.3), math.sin(0.3)
    assert r[np.ix_([a, b], [a, b])] == pytest.approx(np.array([[c, -s], [s, c]]))


def test_varying_turn_recovers_a_slow_turn():
    """A path whose later segments were turned progressively (5°, 10°, 15° ...) is turned
    back segment by segment; the rate bound holds."""
    from kinesync.method.orientation import fit_varying_turn, turn_track

    n = 6
    true = np.radians([0.0, 0.0, 5.0, 10.0, 15.0, 20.0])
    rng = np.random.default_rng(2)
    dst = np.cumsum(rng.normal(size=(n, 2)) + [1.0, 0.0], axis=0)
    steps = np.diff(dst, axis=0)
    src = np.vstack([dst[:1], dst[0] + np.cumsum(
        [np.array([[math.cos(-t), -math.sin(-t)], [math.sin(-t), math.cos(-t)]]) @ d
         for t, d in zip(0.5 * (true[1:] + true[:-1]), steps, strict=True)], axis=0)])
    times = np.arange(n) * 2.0
    phi = fit_varying_turn(src, dst, times, max_rate=math.radians(90), smooth=1e-4,
                           prior=1e-6)
    mean_fit = 0.5 * (phi[1:] + phi[:-1])[1:]
    mean_true = 0.5 * (true[1:] + true[:-1])[1:]
    assert np.degrees(mean_fit) == pytest.approx(np.degrees(mean_true), abs=0.5)
    slow = fit_varying_turn(src, dst, times, max_rate=math.radians(1.0))
    assert np.all(np.abs(np.diff(slow)) <= math.radians(1.0) * 2.0 + 1e-12)
    # turn_track keeps step lengths, frame 0 and the vertical
    root = np.column_stack([np.linspace(0, 3, 31), np.full(31, 0.9), np.zeros(31)])
    out, yaw = turn_track(root, np.array([0, 10, 30]), np.radians([0.0, 10.0, 30.0]), up=1)
    assert np.linalg.norm(np.diff(out, axis=0), axis=1) == pytest.approx(
        np.linalg.norm(np.diff(root, axis=0), axis=1))
    assert out[0] == pytest.approx(root[0]) and out[:, 1] == pytest.approx(root[:, 1])
    assert yaw[20] == pytest.approx(math.radians(20.0))


# --- a bounded turn with a prior, and its uncertainty ----------------------------------

def _objective(src, dst, theta, prior):
    """sum_k |R src_k + s* - dst_k|² + 2 μ (1 - cos θ), the optimal shift s* for θ."""
    p, q = src - src.mean(axis=0), dst - dst.mean(axis=0)
    c, s = math.cos(theta), math.sin(theta)
    return float(((p @ np.array([[c, -s], [s, c]]).T - q) ** 2).sum()) \
        + 2.0 * prior * (1.0 - math.cos(theta))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 0.5), st.floats(1.0, 180.0))
def test_bounded_fit_is_the_constrained_optimum(seed, prior, bound_deg):
    from kinesync.method.orientation import fit_turn

    rng = np.random.default_rng(seed)
    src = rng.normal(size=(4, 2))
    dst = rng.normal(size=(4, 2))
    fit = fit_turn(src, dst, prior=prior, max_turn=math.radians(bound_deg))
    b = math.radians(bound_deg)
    assert abs(fit.theta) <= b + 1e-12
    grid = np.linspace(-b, b, 4001)
    best = min(_objective(src, dst, g, prior) for g in grid)
    assert _objective(src, dst, fit.theta, prior) <= best + 1e-9
    assert fit.bound_hit == (abs(fit.theta_free) > b)
    # the shift is the best one for the chosen turn
    c, s = math.cos(fit.theta), math.sin(fit.theta)
    r = np.array([[c, -s], [s, c]])
    assert fit.shift == pytest.approx(dst.mean(axis=0) - r @ src.mean(axis=0), abs=1e-12)


def test_no_prior_no_bound_is_procrustes():
    from kinesync.method.orientation import fit_turn

    rng = np.random.default_rng(2)
    src, dst = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    th, sh = fit_yaw_shift(src, dst)
    fit = fit_turn(src, dst)
    assert fit.theta == pytest.approx(th, abs=1e-12) and not fit.bound_hit
    assert fit.shift == pytest.approx(sh, abs=1e-12)


def test_prior_yields_to_consistent_or_spread_keyframes():
    """A 30° turn is kept exactly when the keyframes agree with a rigid motion (however
    close together), kept when they scatter by 5 cm but lie metres apart, and pulled toward
    the placed orientation when they scatter by 5 cm within a few centimetres."""
    from kinesync.method.orientation import PRIOR_TURN_RAD, fit_turn

    theta = math.radians(30.0)
    c, s = math.cos(theta), math.sin(theta)
    base = np.array([[0.0, 0.0], [1.0, 0.2], [2.0, -0.1], [2.5, 1.0]])
    noise = np.array([[0.05, -0.03], [-0.04, 0.05], [0.02, 0.04], [-0.03, -0.06]])
    for scale, eps, lo, hi in ((0.02, 0.0, 29.999, 30.001), (1.0, 1.0, 28.0, 32.0),
                               (0.02, 1.0, 0.0, 15.0)):
        src = base * scale
        dst = src @ np.array([[c, -s], [s, c]]).T + eps * noise
        got = math.degrees(fit_turn(src, dst, prior_turn=PRIOR_TURN_RAD).theta)
        assert lo <= got <= hi, (scale, eps, got)
    # without the prior the scattered close keyframes would ask for 129°
    assert math.degrees(fit_turn(base * 0.02, base * 0.02 @ np.array([[c, -s], [s, c]]).T
                                 + noise).theta) > 120


def test_uncertainty_zero_for_consistent_keyframes_and_grows_with_noise():
    from kinesync.method.orientation import fit_turn

    rng = np.random.default_rng(5)
    src = rng.normal(size=(6, 2))
    theta = 0.3
    c, s = math.cos(theta), math.sin(theta)
    dst = src @ np.array([[c, -s], [s, c]]).T + [1.0, 2.0]
    assert fit_turn(src, dst).sigma == pytest.approx(0.0, abs=1e-9)
    noisy = [fit_turn(src, dst + rng.normal(scale=e, size=dst.shape)).sigma
             for e in (0.01, 0.1)]
    assert 0 < noisy[0] < noisy[1]
    # a tighter cluster of keyframes determines the turn less well
    assert fit_turn(src * 0.1, dst * 0.1 + rng.normal(scale=0.01, size=dst.shape)).sigma > \
        noisy[0]
    # one keyframe: no turn can be fitted
    one = fit_turn(src[:1], dst[:1])
    assert one.theta == 0.0 and one.sigma == 0.0
