"""Smooth rate ramps across keyframes (kinesync.method.timing)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method.timing import max_rate_jump, ramped_frame_times, source_frame_times


def _case(steps, rates, tail):
    k = np.concatenate([[0], np.cumsum(steps)]).astype(np.int64)
    x = np.asarray(rates, dtype=float)
    t = np.concatenate([[0.0], np.cumsum(np.diff(k) / x[:-1])])
    return k, x, t, int(k[-1] + tail + 1)


@st.composite
def cases(draw, ratio=4.0):
    n = draw(st.integers(2, 6))
    steps = draw(st.lists(st.integers(1, 150), min_size=n - 1, max_size=n - 1))
    lo = draw(st.floats(10.0, 60.0))
    rates = draw(st.lists(st.floats(lo, lo * ratio), min_size=n, max_size=n))
    tail = draw(st.integers(0, 150))
    ramp_s = draw(st.floats(0.0, 3.0))
    return (*_case(steps, rates, tail), ramp_s)


def _step_segment(k, n_frames):
    return np.clip(np.searchsorted(k, np.arange(n_frames - 1), side="right") - 1, 0,
                   len(k) - 1)


def test_zero_ramp_is_source_frame_times_exactly():
    k, x, t, n = _case([60, 120, 45], [30.0, 60.0, 24.0, 30.0], 80)
    np.testing.assert_array_equal(ramped_frame_times(k, x, t, n, 0.0),
                                  source_frame_times(k, x, t, n))


@settings(max_examples=300, deadline=None)
@given(cases())
def test_keyframes_exact_and_strictly_increasing(case):
    k, x, t, n, ramp_s = case
    ft = ramped_frame_times(k, x, t, n, ramp_s)
    assert ft.shape == (n,)
    assert ft[0] == 0.0
    assert np.max(np.abs(ft[k] - t)) <= 1e-12
    assert np.all(np.diff(ft) > 0.0)


def test_tail_keeps_source_rate():
    k, x, t, n = _case([60, 120], [30.0, 60.0, 30.0], 120)
    ft = ramped_frame_times(k, x, t, n, 0.3)
    r = 1.0 / np.diff(ft)
    # window after the last keyframe: 0.3 s * 30 fps = 9 frames; well beyond it:
    assert r[k[-1] + 20:] == pytest.approx(np.full(n - 1 - k[-1] - 20, 30.0), rel=1e-12)
    # the first segment has no ramp at frame 0, only the small per-segment correction
    assert r[:40] == pytest.approx(np.full(40, r[0]), rel=1e-12)
    assert r[0] == pytest.approx(30.0, rel=0.05)


@pytest.mark.parametrize("ramp_s", [0.1, 0.25, 0.5])
def test_rate_jump_much_smaller_with_ramp(ramp_s):
    k, x, t, n = _case([60, 120, 60], [30.0, 60.0, 30.0, 30.0], 90)  # 2x rate changes
    jump0 = max_rate_jump(source_frame_times(k, x, t, n))
    jump = max_rate_jump(ramped_frame_times(k, x, t, n, ramp_s))
    assert jump0 == pytest.approx(30.0)
    assert jump < 0.25 * jump0


@pytest.mark.parametrize("short", [1, 2])
def test_tiny_segment_gets_no_ramp(short):
    """A segment of 2 (or 3) frames, i.e. 1 (or 2) steps: a third of it is under a frame, so
    neither of its keyframes ramps; the rest still ramps and nothing fails."""
    k, x, t, n = _case([60, short, 60], [30.0, 60.0, 20.0, 30.0], 60)
    ft = ramped_frame_times(k, x, t, n, 0.25)
    base = source_frame_times(k, x, t, n)
    assert np.all(np.diff(ft) > 0.0)
    assert np.max(np.abs(ft[k] - t)) <= 1e-12
    # the tiny segment plays exactly as without ramp, at its own constant rate
    np.testing.assert_array_equal(ft[k[1]:k[2] + 1], base[k[1]:k[2] + 1])
    r = 1.0 / np.diff(ft)
    assert r[k[1]:k[2]] == pytest.approx(np.full(short, 60.0), rel=1e-12)


def test_single_keyframe_and_short_takes():
    k = np.array([0])
    x = np.array([30.0])
    t = np.array([0.0])
    for n in (1, 2, 5):
        np.testing.assert_array_equal(ramped_frame_times(k, x, t, n, 0.5),
                                      source_frame_times(k, x, t, n))


@settings(max_examples=300, deadline=None)
@given(cases(ratio=2.0))
def test_rates_within_neighbouring_rates(case):
    """Bound tested: every step's rate lies in [lo / (1 + c), hi * (1 + c)] with lo, hi the
    min / max of the rates of its segment and both neighbouring segments,
    rho = hi / lo <= 2 and c = (rho - 1) / 4: the blend itself stays in [lo, hi]; the
    per-segment correction exp(a_k g) that restores the segment's duration adds at most
    about 0.22 (rho - 1) (worst case: a short segment between two others, each window a
    third of it)."""
    k, x, t, n, ramp_s = case
    ft = ramped_frame_times(k, x, t, n, ramp_s)
    r = 1.0 / np.diff(ft)
    assert np.all(r > 0.0)
    seg = _step_segment(k, n)
    last = len(k) - 1
    nb = np.stack([x[np.maximum(seg - 1, 0)], x[seg], x[np.minimum(seg + 1, last)]])
    lo, hi = nb.min(axis=0), nb.max(axis=0)
    c = (hi / lo - 1.0) / 4.0
    assert np.all(r >= lo / (1.0 + c) * (1 - 1e-9))
    assert np.all(r <= hi * (1.0 + c) * (1 + 1e-9))


def test_ramp_is_smooth_and_midway_at_keyframe():
    """The rate passes the keyframe halfway (in step duration) between the two rates and no
    step changes the rate by more than a few percent of the jump."""
    k, x, t, n = _case([120, 240], [30.0, 60.0, 60.0], 10)
    ft = ramped_frame_times(k, x, t, n, 0.5)
    dt = np.diff(ft)
    kk = k[1]
    # the two steps around the keyframe straddle the halfway duration 0.5 (1/30 + 1/60)
    half = 0.5 * (1 / 30 + 1 / 60)
    assert min(dt[kk - 1], dt[kk]) <= half * 1.05
    assert max(dt[kk - 1], dt[kk]) >= half * 0.95
    assert max_rate_jump(ft) < 0.1 * 30.0


def test_max_rate_jump():
    assert max_rate_jump(np.arange(10) / 30.0) == pytest.approx(0.0, abs=1e-9)
    assert max_rate_jump(np.array([0.0, 0.1, 0.15])) == pytest.approx(10.0)
    assert max_rate_jump(np.array([0.0, 1.0])) == 0.0
