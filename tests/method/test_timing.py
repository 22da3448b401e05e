"""Keyframe timing: Table 1, eq. 1-3."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.method import timing


def test_eq1_durations_from_intervals():
    k = np.array([[0, 120, 240], [0, 50, 75]])
    t = timing.source_durations(k, np.array([60.0, 25.0]))
    assert t == pytest.approx(np.array([[2.0, 2.0], [2.0, 1.0]]))


def test_eq2_paper_is_shorter_duration():
    assert timing.paper_duration(np.array([2.0, 3.0])) == 2.0
    assert timing.paper_duration(np.array([3.0, 2.0])) == 2.0
    assert timing.paper_duration(np.array([1.5, 1.5])) == 1.5


@given(st.lists(st.floats(0.05, 20.0), min_size=2, max_size=6))
def test_eq2_minimiser_is_global(ts):
    """The policy value minimises sum |t_P - t| / t_P (eq. 2, any number of performers):
    the objective is piecewise linear with breakpoints at the t_P, so checking them all
    is exhaustive."""
    t = np.array(ts)
    best = timing.paper_duration(t)

    def f(x):
        return float(np.sum(np.abs(t - x) / t))

    assert f(best) <= min(f(x) for x in t) + 1e-9


def test_geometric_policy():
    assert timing.geometric_duration(np.array([2.0, 8.0])) == pytest.approx(4.0)


def test_table1_airborne_locks():
    t = np.array([[2.0, 2.0, 2.0, 2.0], [3.0, 3.0, 3.0, 3.0]])
    air = np.array([[False, True, False, True], [False, False, True, True]])
    d = timing.common_durations(t, air, "paper")
    # neither: eq. 2 (shorter); A only: t_A; B only: t_B; both: eq. 2
    assert d == pytest.approx([2.0, 2.0, 3.0, 2.0])


def test_two_locked_performers_disagree_among_three():
    t = np.array([[2.0], [3.0], [1.0]])
    air = np.array([[True], [True], [False]])
    with pytest.raises(InputError, match="A, B"):
        timing.common_durations(t, air, "paper", names=("A", "B", "C"))


def test_rates_and_tail_keep_source_rate():
    k = np.array([[0, 120, 300], [0, 100, 160]])
    fps = np.array([60.0, 50.0])
    air = np.zeros((2, 2), dtype=bool)
    tm = timing.compose_timing(k, fps, air)
    # segment 1: t_A = 2, t_B = 2 -> 2; segment 2: t_A = 3, t_B = 1.2 -> 1.2
    assert tm.durations == pytest.approx([2.0, 1.2])
    assert tm.rates[0] == pytest.approx([60.0, 180 / 1.2, 60.0])
    assert tm.rates[1] == pytest.approx([50.0, 50.0, 50.0])
    assert tm.keyframe_times[0] == pytest.approx([0.0, 2.0, 3.2])
    assert tm.keyframe_times[1] == pytest.approx(tm.keyframe_times[0])
    assert tm.speed[0] == pytest.approx([1.0, 2.5, 1.0])


def test_round_rates_paper_table2():
    k = np.array([[0, 100], [0, 77]])
    fps = np.array([60.0, 25.0])
    tm = timing.compose_timing(k, fps, np.zeros((2, 1), bool), round_rates=True)
    # t_A = 1.667, t_B = 3.08 -> 1.667; rate B = 77 / 1.667 = 46.2 -> 46
    assert tm.rates[1, 0] == 46.0
    assert tm.rates[0, 0] == 60.0


def test_unknown_policy():
    with pytest.raises(InputError, match="policy"):
        timing.common_durations(np.ones((2, 1)), np.zeros((2, 1), bool), "fastest")


def test_speed_bound_moves_duration_into_common_interval():
    t = np.array([[2.0], [3.0]])
    d = timing.common_durations(t, np.zeros((2, 1), bool), "paper")      # 2.0: B at 1.5x
    b = timing.bound_speed(d, t, 0.25)
    # speeds t_P / t_k within [0.75, 1.25]: t_k in [3/1.25, 2/0.75] = [2.4, 2.667]
    assert b == pytest.approx([2.4])
    assert np.all(np.abs(t[:, 0] / b[0] - 1) <= 0.25 + 1e-12)
    assert timing.bound_speed(d, t, None) is d


@given(st.lists(st.floats(0.5, 5.0), min_size=2, max_size=4), st.floats(0.05, 0.9))
def test_speed_bound_property(ts, bnd):
    t = np.array(ts)[:, None]
    d = timing.common_durations(t, np.zeros(t.shape, bool), "paper")
    try:
        out = timing.bound_speed(d, t, bnd)
    except InputError:
        lo, hi = (t / (1 + bnd)).max(), (t / (1 - bnd)).min()
        assert lo > hi
        return
    assert np.all(np.abs(t[:, 0] / out[0] - 1) <= bnd * (1 + 1e-9))


def test_speed_bound_infeasible_and_locked():
    with pytest.raises(InputError, match="segment 1: no common duration"):
        timing.bound_speed(np.array([1.0]), np.array([[1.0], [3.0]]), 0.2, names=("A", "B"))
    k = np.array([[0, 144], [0, 90]])
    air = np.array([[True], [False]])   # A locked at 2.4 s; B (1.5 s) would play at 0.63x
    with pytest.raises(InputError, match="airborne performer keeps"):
        timing.compose_timing(k, np.array([60.0, 60.0]), air, max_speed_change=0.3)


def test_source_frame_times_by_hand():
    k = np.array([0, 4, 6])
    rates = np.array([2.0, 1.0, 4.0])  # inner, inner, tail
    kt = np.array([0.0, 2.0, 4.0])
    t = timing.source_frame_times(k, rates, kt, 9)
    assert t == pytest.approx([0, 0.5, 1, 1.5, 2, 3, 4, 4.25, 4.5])
