"""Segment path optimisation: eq. 8-14, exact banded solve vs the iterative reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import path


def dense_solution(c, c0bar, cmbar, w, gamma, hold=None):
    """Independent reference: eq. 8 (plus the contact-hold rows sqrt(h_i)(D_{i+1} - D_i)
    when ``hold`` is given) as a linear least-squares problem in the interior points, built
    row by row (no banded structure)."""
    m = c.shape[0] - 1
    rows = []
    for i in range(1, m):
        ra = np.zeros(m + 1)
        ra[[i - 1, i, i + 1]] = [1, -2, 1]
        rv = np.zeros(m + 1)
        rv[[i - 1, i + 1]] = [-0.5, 0.5]
        rows += [np.sqrt(gamma) * ra, np.sqrt((1 - gamma) * w[i - 1]) * rv]
    for i in range(m if hold is not None else 0):
        rh = np.zeros(m + 1)
        rh[[i, i + 1]] = [-1.0, 1.0]
        rows.append(np.sqrt(hold[i]) * rh)
    M = np.array(rows)
    d0, dm = c0bar - c[0], cmbar - c[m]
    out = c.copy()
    for ax in range(c.shape[1]):
        b = -(M[:, 0] * d0[ax] + M[:, m] * dm[ax])
        x, *_ = np.linalg.lstsq(M[:, 1:m], b, rcond=None)
        out[1:m, ax] = c[1:m, ax] + x
    out[0], out[m] = c0bar, cmbar
    return out


def test_eq12_speed_and_eq11_weight_by_hand():
    c = np.array([[0.0, 0.0], [0.01, 0.0], [0.03, 0.0]])  # steps 1 cm and 2 cm
    assert path.speeds(c, 60.0) == pytest.approx([0.015 * 60])
    p = path.PathParams(alpha=5.0, v_k=0.9)
    assert path.velocity_weights(c, 60.0, p) == pytest.approx([0.5])
    p2 = path.PathParams(alpha=5.0, v_k=0.0)
    assert path.velocity_weights(c, 60.0, p2) == pytest.approx([1 / (1 + np.exp(5 * 0.9))])


def test_m2_by_hand():
    # one interior point: only the acceleration term depends on it -> midpoint of the
    # displaced neighbours
    c = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    out = path.solve_segment(c, c[0] + [1.0, 0], c[2] + [3.0, 0], np.array([0.7]), 0.5)
    assert out[1] == pytest.approx([1.0 + 2.0, 1.0])


def test_m3_by_hand():
    # gamma = 1: acceleration only -> linear interpolation of D (eq. 14's minimiser)
    c = np.zeros((4, 1))
    out = path.solve_segment(c, np.array([0.0]), np.array([3.0]), np.ones(2), 1.0)
    assert out[:, 0] == pytest.approx([0, 1, 2, 3])
    assert path.initial_guess(c, np.array([0.0]), np.array([3.0]))[:, 0] == pytest.approx(
        [0, 1, 2, 3]
    )


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40), st.floats(0.05, 1.0), st.integers(0, 10_000))
def test_banded_equals_dense(m, gamma, seed):
    rng = np.random.default_rng(seed)
    c = np.cumsum(rng.normal(scale=0.02, size=(m + 1, 2)), axis=0)
    w = rng.uniform(0, 1, size=m - 1)
    c0, cm = c[0] + rng.normal(size=2), c[m] + rng.normal(size=2)
    exact = path.solve_segment(c, c0, cm, w, gamma)
    ref = dense_solution(c, c0, cm, w, gamma)
    assert exact == pytest.approx(ref, abs=1e-8)
    assert exact[0] == pytest.approx(c0, abs=1e-12) and exact[m] == pytest.approx(cm, abs=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.integers(3, 40), st.integers(0, 10_000))
def test_exact_objective_never_above_iterative(m, seed):
    rng = np.random.default_rng(seed)
    c = np.cumsum(rng.normal(scale=0.02, size=(m + 1, 2)), axis=0)
    params = path.PathParams()
    w = path.velocity_weights(c, 60.0, params)
    c0, cm = c[0] + rng.normal(size=2), c[m] + rng.normal(size=2)
    exact = path.solve_segment(c, c0, cm, w, params.gamma)
    it = path.solve_segment_iterative(c, c0, cm, w, params.gamma)
    fe = path.objective(c, exact, w, params.gamma)
    fi = path.objective(c, it, w, params.gamma)
    assert fe <= fi + 1e-12
    # and it is a minimum: any perturbation of an interior point raises f
    bump = exact.copy()
    bump[m // 2] += 1e-3
    assert path.objective(c, bump, w, params.gamma) > fe


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=12),
       st.floats(0.0, 1e4), st.floats(0.0, 10.0))
def test_velocity_weights_is_the_logistic_everywhere(xs, alpha, v_k):
    """eq. 11 against scipy's expit (the reference), speeds from standing still to absurd,
    steep α: no overflow warning, values in [0, 1], equal to 1e-15."""
    from scipy.special import expit

    c = np.stack([np.asarray(xs), np.zeros(len(xs))], axis=1)
    p = path.PathParams(alpha=alpha, v_k=v_k)
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # underflow is 0
        w = path.velocity_weights(c, 60.0, p)
    ref = expit(-alpha * (path.speeds(c, 60.0) - v_k))
    assert np.all((w >= 0.0) & (w <= 1.0))
    assert w == pytest.approx(ref, rel=1e-15, abs=1e-300)


def test_aligned_segment_unchanged_and_translation_moves_all():
    rng = np.random.default_rng(3)
    c = np.cumsum(rng.normal(scale=0.02, size=(31, 2)), axis=0)
    w = path.velocity_weights(c, 60.0, path.PathParams())
    assert path.solve_segment(c, c[0], c[-1], w, 0.5) == pytest.approx(c, abs=1e-12)
    s = np.array([2.0, -1.0])
    assert path.solve_segment(c, c[0] + s, c[-1] + s, w, 0.5) == pytest.approx(c + s)


def test_standing_still_stays_still():
    """A performer standing still (large velocity weight) keeps its displacement nearly
    constant; the acceleration term alone would interpolate linearly."""
    c = np.zeros((61, 2))
    w = path.velocity_weights(c, 60.0, path.PathParams())
    out = path.solve_segment(c, np.zeros(2), np.array([1.0, 0.0]), w, 0.5)
    assert np.all(np.diff(out[:, 0]) >= -1e-12)  # monotone, no overshoot
    assert path.objective(c, out, w, 0.5) <= path.objective(
        c, path.initial_guess(c, np.zeros(2), np.array([1.0, 0.0])), w, 0.5
    )


def test_tail_is_constant_displacement():
    c = np.arange(10.0).reshape(5, 2)
    out = path.tail_path(c, c[0] + [1.0, 2.0])
    assert out - c == pytest.approx(np.tile([1.0, 2.0], (5, 1)))


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 30), st.integers(0, 10_000))
def test_hold_term_banded_equals_dense(m, seed):
    rng = np.random.default_rng(seed)
    c = np.cumsum(rng.normal(scale=0.02, size=(m + 1, 2)), axis=0)
    w = rng.uniform(0, 1, size=m - 1)
    hold = np.where(rng.uniform(size=m) < 0.6, 50.0, 0.0)
    c0, cm = c[0] + rng.normal(size=2), c[m] + rng.normal(size=2)
    exact = path.solve_segment(c, c0, cm, w, 0.5, hold)
    assert exact == pytest.approx(dense_solution(c, c0, cm, w, 0.5, hold), abs=1e-8)
    assert path.objective(c, exact, w, 0.5, hold) <= path.objective(
        c, path.initial_guess(c, c0, cm), w, 0.5, hold) + 1e-12


def test_hold_moves_displacement_off_planted_steps():
    """Steps 10-19 are free (no foot planted): the displacement change goes there; with
    every step planted it is spread evenly (linear)."""
    m = 40
    c = np.zeros((m + 1, 1))
    w = np.full(m - 1, 0.5)
    planted = np.ones(m, dtype=bool)
    planted[10:20] = False
    hold = path.hold_weights(planted, 1000.0)
    d = path.solve_segment(c, np.zeros(1), np.ones(1), w, 0.5, hold)[:, 0]
    steps = np.diff(d)
    assert steps[10:20].sum() > 0.97
    assert np.abs(steps[planted]).sum() < 0.05
    even = path.solve_segment(c, np.zeros(1), np.ones(1), w, 0.5,
                              path.hold_weights(np.ones(m, bool), 1e6))[:, 0]
    assert np.diff(even) == pytest.approx(np.full(m, 1 / m), abs=1e-4)
    assert path.hold_weights(planted, 0.0) is None


def dense_tied(c, c0bar, cmbar, w, gamma, hold, weight, target, tied):
    """Independent reference of the tied pull: eq. 8 (with the hold rows) plus the pull rows
    sqrt(weight_i)(D_i - target_i) as a least-squares problem in one unknown per run of tied
    steps of the correction to the untied optimum (a run reaching an end is fixed at 0)."""
    m = c.shape[0] - 1
    base = dense_solution(c, c0bar, cmbar, w, gamma, hold)
    d0 = base - c
    group = np.concatenate([[0], np.cumsum(~tied)])
    ids = [g for g in np.unique(group) if g not in (group[0], group[-1])]
    P = np.zeros((m + 1, len(ids)))
    for k, g in enumerate(ids):
        P[group == g, k] = 1.0
    rows = []
    for i in range(1, m):
        ra = np.zeros(m + 1)
        ra[[i - 1, i, i + 1]] = [1, -2, 1]
        rv = np.zeros(m + 1)
        rv[[i - 1, i + 1]] = [-0.5, 0.5]
        rows += [np.sqrt(gamma) * ra, np.sqrt((1 - gamma) * w[i - 1]) * rv]
    for i in range(m):
        rh = np.zeros(m + 1)
        rh[[i, i + 1]] = [-1.0, 1.0]
        rows.append(np.sqrt(hold[i]) * rh)
    M = np.array(rows)
    out = base.copy()
    if not ids:
        return out
    for ax in range(c.shape[1]):
        # eq. 8's rows are zero-residual-gradient at the base: only the correction counts
        pw = np.sqrt(weight[1:m])
        A = np.vstack([M @ P, pw[:, None] * P[1:m]])
        rhs = np.concatenate([np.zeros(len(M)), pw * (target[1:m, ax] - d0[1:m, ax])])
        z = np.linalg.lstsq(A, rhs, rcond=None)[0]
        out[:, ax] += P @ z
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(0, 10_000))
def test_tied_pull_is_the_constrained_optimum(m, seed):
    """The clearance pull with tied (planted) steps: the banded solve equals an independent
    dense least-squares solve over one unknown per tied run, the displacement changes
    nowhere on a tied step (the planted foot stays where eq. 8 puts it), the ends hold, and
    no pulled frame means no change at all."""
    rng = np.random.default_rng(seed)
    c = np.cumsum(rng.normal(scale=0.02, size=(m + 1, 2)), axis=0)
    w = rng.uniform(0, 1, size=m - 1)
    hold = np.where(rng.uniform(size=m) < 0.5, 3.0, 0.0)
    tied = rng.uniform(size=m) < 0.5
    weight = np.where(rng.uniform(size=m + 1) < 0.3, 100.0, 0.0)
    target = rng.normal(scale=0.2, size=(m + 1, 2))
    c0, cm = c[0] + rng.normal(size=2), c[m] + rng.normal(size=2)
    base = path.solve_segment(c, c0, cm, w, 0.5, hold)
    out = path.solve_segment(c, c0, cm, w, 0.5, hold, (weight, target), tied)
    assert out == pytest.approx(dense_tied(c, c0, cm, w, 0.5, hold, weight, target, tied),
                                abs=1e-8)
    assert np.abs(np.diff(out - base, axis=0)[tied]).max(initial=0.0) < 1e-12
    assert np.abs(out[[0, -1]] - base[[0, -1]]).max() < 1e-12
    none = path.solve_segment(c, c0, cm, w, 0.5, hold, (np.zeros(m + 1), target), tied)
    assert np.array_equal(none, base)


def test_tied_pull_moves_a_planted_run_whole():
    """A pull on one frame of a planted run moves the whole run by one vector, its
    neighbours follow smoothly; a run that holds a keyframe does not move at all."""
    m = 30
    c = np.zeros((m + 1, 1))
    w = np.full(m - 1, 0.5)
    tied = np.zeros(m, dtype=bool)
    tied[10:15] = True             # frames 10..15 planted
    tied[:4] = True                # frames 0..4: planted at the first keyframe
    weight = np.zeros(m + 1)
    weight[[2, 12]] = 100.0
    target = np.zeros((m + 1, 1))
    target[[2, 12]] = 0.3
    d = path.solve_segment(c, np.zeros(1), np.zeros(1), w, 0.5, None, (weight, target),
                           tied)[:, 0]
    assert np.ptp(d[10:16]) < 1e-12 and 0.25 < d[12] <= 0.3
    assert np.abs(d[:5]).max() < 1e-12             # held by the keyframe's planted foot
    assert 0.0 < d[9] < d[10] and 0.0 < d[16] < d[15]
