"""Events of any pair: the graph arithmetic (method/events.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import events as ev


def test_knots_are_each_performers_events_in_source_order():
    # A meets B (event 0), C meets D (event 1), B meets C (event 2), A meets D (event 3)
    at = [{0: 100, 1: 50}, {2: 10, 3: 40}, {1: 200, 2: 90}, {0: 30, 3: 300}]
    k = ev.performer_knots(at, 4)
    assert k[0].frames.tolist() == [30, 100] and k[0].events.tolist() == [3, 0]
    assert k[1].frames.tolist() == [50, 200] and k[1].events.tolist() == [0, 2]
    assert k[2].events.tolist() == [1, 2]
    assert k[3].events.tolist() == [1, 3] and k[3].frames.tolist() == [40, 300]


def test_a_performer_at_one_frame_in_two_events_is_refused():
    with pytest.raises(ev.EventError) as e:
        ev.performer_knots([{0: 5, 1: 7}, {0: 5, 2: 9}], 3)
    assert e.value.events == (0, 1) and e.value.performers == (0,)


def test_event_order_is_topological_and_a_cycle_names_both_takes():
    at = [{0: 10, 1: 10}, {0: 20, 2: 5}, {1: 30, 2: 50}]
    k = ev.performer_knots(at, 3)
    order = ev.event_order(k, 3).tolist()
    assert order.index(0) < order.index(1) and order.index(0) < order.index(2)
    # A plays event 0 before event 1, B plays event 1 before event 0
    bad = [{0: 10, 1: 50}, {0: 20, 1: 5}]
    with pytest.raises(ev.EventError) as e:
        ev.event_order(ev.performer_knots(bad, 2), 2)
    assert set(e.value.events) == {0, 1} and set(e.value.performers) == {0, 1}


def test_groups_of_performers_that_meet():
    assert ev.groups([{0: 1, 1: 1}, {2: 1, 3: 1}], 4) == [[0, 1], [2, 3]]
    assert ev.groups([{0: 1, 1: 1}, {2: 1, 3: 1}, {1: 5, 2: 5}], 4) == [[0, 1, 2, 3]]
    assert ev.groups([{0: 1, 1: 1}], 3) == [[0, 1], [2]]
    assert ev.pair_components(3, [(0, 1)]) == [[0, 1], [2]]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=1, max_size=12),
       st.randoms(use_true_random=False))
def test_consistent_events_always_have_an_order(pairs, rnd):
    """Events whose frames follow one clock per performer (each event at one instant, each
    performer's frame increasing with it) are never called a cycle; the order found puts
    every performer's knots in source order."""
    at = []
    for e, (p, q) in enumerate(pairs):
        if p == q:
            q = (p + 1) % 6
        at.append({p: 10 * e + rnd.randint(0, 3), q: 10 * e + rnd.randint(0, 3)})
    k = ev.performer_knots(at, 6)
    order = ev.event_order(k, len(at)).tolist()
    pos = {e: i for i, e in enumerate(order)}
    for kn in k:
        assert all(pos[a] < pos[b] for a, b in zip(kn.events[:-1], kn.events[1:], strict=True))
    assert sorted(order) == list(range(len(at)))
    for kn in k:
        assert np.all(np.diff(kn.frames) > 0)
