"""Table 1 for events of any pair (method/timing.compose_event_timing, solve_event_times)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.method import timing


def _shared(k, fps, air=None, **kw):
    n = k.shape[1]
    air = np.zeros((k.shape[0], n - 1), bool) if air is None else air
    return timing.compose_event_timing([(row, np.arange(n)) for row in k], fps, list(air),
                                       n, **kw)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(5, 80), min_size=2, max_size=5),
       st.lists(st.integers(5, 80), min_size=2, max_size=5),
       st.sampled_from(["paper", "geometric"]), st.booleans(), st.integers(0, 3))
def test_shared_keyframes_are_the_papers_table_1(da, db, policy, rounded, air_at):
    """Keyframes shared by every performer, as events, time exactly as Table 1 does."""
    n = min(len(da), len(db))
    k = np.stack([np.concatenate([[0], np.cumsum(da[:n])]),
                  np.concatenate([[0], np.cumsum(db[:n])])])
    fps = np.array([60.0, 25.0])
    air = np.zeros((2, n), bool)
    if air_at < n:
        air[1, air_at] = True
    old = timing.compose_timing(k, fps, air, policy, rounded)
    new = _shared(k, fps, air, policy=policy, round_rates=rounded)
    np.testing.assert_allclose(new.keyframe_times, old.keyframe_times, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(new.rates, old.rates, rtol=1e-12)
    np.testing.assert_allclose(new.durations, old.durations, rtol=1e-12)
    assert np.array_equal(new.airborne, old.airborne)
    assert np.all(new.residual_s == 0.0)


def test_hand_worked_disjoint_pairs():
    """A meets B (event 0), C meets D (event 1), then B meets C (event 2); every take at
    60 fps. B: 0 -> 2 spans 60 frames (1 s); C: 1 -> 2 spans 120 frames (2 s). No two
    performers share a segment, so each keeps its speed, and the events fall at
    T2 = T0 + 1 = T1 + 2; A and D meet only once and play at their own speed throughout."""
    knots = [(np.array([100]), np.array([0])),            # A
             (np.array([30, 90]), np.array([0, 2])),      # B
             (np.array([10, 130]), np.array([1, 2])),     # C
             (np.array([200]), np.array([1]))]            # D
    fps = np.full(4, 60.0)
    air = [np.zeros(0, bool), np.zeros(1, bool), np.zeros(1, bool), np.zeros(0, bool)]
    tm = timing.compose_event_timing(knots, fps, air, 3)
    t0, t1, t2 = tm.event_times
    assert t2 - t0 == pytest.approx(1.0) and t2 - t1 == pytest.approx(2.0)
    for pt in tm.performers:
        assert pt.speed == pytest.approx(np.ones(len(pt.knots)))
    # the clock starts with the earliest frame 0: D's, 200 frames before event 1
    starts = [pt.start_s for pt in tm.performers]
    assert min(starts) == pytest.approx(0.0)
    assert starts[3] == pytest.approx(0.0) and t1 == pytest.approx(200 / 60)
    assert starts[0] == pytest.approx(t0 - 100 / 60)


def test_a_cycle_of_events_is_a_weighted_compromise_reported_per_event():
    """A and B share events 0 and 2; B also meets C at event 1 between them. A asks 2 s
    from 0 to 2 (alone: its segment is its own), B asks 1 s + 1 s through event 1: they
    agree; change A's to 3 s and no times satisfy both, so the least squares (weights
    1/d²) splits the difference, and the residual says how far each event is off."""
    fps = np.full(3, 10.0)
    air = [np.zeros(1, bool), np.zeros(2, bool), np.zeros(0, bool)]
    ok = timing.compose_event_timing(
        [(np.array([0, 20]), np.array([0, 2])), (np.array([0, 10, 20]), np.array([0, 1, 2])),
         (np.array([5]), np.array([1]))], fps, air, 3)
    assert ok.residual_s == pytest.approx(np.zeros(3))
    bad = timing.compose_event_timing(
        [(np.array([0, 30]), np.array([0, 2])), (np.array([0, 10, 20]), np.array([0, 1, 2])),
         (np.array([5]), np.array([1]))], fps, air, 3)
    t = bad.event_times - bad.event_times[0]
    # minimise (t2 - 3)²/9 + (t1 - 1)² + (t2 - t1 - 1)²: t1 = 1 + r/2... solved exactly
    a = np.array([[1 / 9 + 1, -1.0], [-1.0, 2.0]])   # normal equations in (t2, t1)
    want = np.linalg.solve(a, np.array([3 / 9 + 1, 1 - 1]))
    assert t[2] == pytest.approx(want[0]) and t[1] == pytest.approx(want[1])
    assert bad.residual_s[2] == pytest.approx(max(abs(t[2] - 3), abs(t[2] - t[1] - 1)))
    assert bad.residual_s.max() > 0.1


def test_flights_are_locked_and_contradicting_flights_refused():
    fps = np.full(3, 10.0)
    air_a = [np.ones(1, bool), np.zeros(2, bool), np.zeros(0, bool)]
    knots = [(np.array([0, 30]), np.array([0, 2])), (np.array([0, 10, 20]), np.array([0, 1, 2])),
             (np.array([5]), np.array([1]))]
    tm = timing.compose_event_timing(knots, fps, air_a, 3)
    assert tm.event_times[2] - tm.event_times[0] == pytest.approx(3.0)   # A's flight: 3 s
    assert tm.performers[0].speed[0] == pytest.approx(1.0)
    both = [np.ones(1, bool), np.ones(2, bool), np.zeros(0, bool)]
    with pytest.raises(InputError, match="flights cannot all keep their speed"):
        timing.compose_event_timing(knots, fps, both, 3)


def test_speed_bound_is_checked_after_the_compromise():
    fps = np.full(3, 10.0)
    air = [np.zeros(1, bool), np.zeros(2, bool), np.zeros(0, bool)]
    knots = [(np.array([0, 60]), np.array([0, 2])), (np.array([0, 10, 20]), np.array([0, 1, 2])),
             (np.array([5]), np.array([1]))]
    with pytest.raises(InputError, match="beyond"):
        timing.compose_event_timing(knots, fps, air, 3, max_speed_change=0.25,
                                    names=("A", "B", "C"))


def test_frames_before_the_first_knot_play_at_the_source_rate():
    t = timing.frame_times(np.array([30, 60]), np.array([20.0, 10.0]), np.array([5.0, 6.5]),
                           80)
    assert t[30] == pytest.approx(5.0) and t[60] == pytest.approx(6.5)
    assert np.diff(t[:31]) == pytest.approx(np.full(30, 0.1))       # the head at 10 fps
    assert np.diff(t[30:61]) == pytest.approx(np.full(30, 0.05))    # 20 fps between knots
    ramped = timing.frame_times(np.array([30, 60]), np.array([20.0, 10.0]),
                                np.array([5.0, 6.5]), 80, ramp_s=0.2)
    assert ramped[30] == t[30] and ramped[60] == t[60] and ramped[0] == pytest.approx(t[0])
    assert np.all(np.diff(ramped) > 0)


def test_scene_segments():
    assert timing.scene_segments(np.array([0.0, 1.0, 1.0 + 1e-12, 3.0])).tolist() == [0, 1, 3]
    assert timing.scene_segments(np.array([2.0, 1.0])).tolist() == [0, 1, 2]
