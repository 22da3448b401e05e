"""What a relation asks of the roots (method/relations.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import relations as rl

vec2 = st.tuples(st.floats(-1, 1), st.floats(-1, 1)).map(lambda v: np.array([v[0], 0.0, v[1]]))


def test_contact_hand_worked():
    # A's hand 0.5 m in front of its root (+x), B's hand 0.4 m behind B's (-x): the roots
    # 0.9 m apart along x bring the hands together; a 10 cm gap adds 10 cm along that line
    a, b = np.array([0.5, 0.0, 0.0]), np.array([-0.4, 0.0, 0.0])
    assert rl.contact_offset(a, b, 0.0) == pytest.approx([0.9, 0.0, 0.0])
    assert rl.contact_offset(a, b, 0.1) == pytest.approx([1.0, 0.0, 0.0])
    # joints at the same offset: no line from them; the gap follows the placement's
    assert rl.contact_offset(a, a, 0.0) == pytest.approx([0.0, 0.0, 0.0])
    assert rl.contact_offset(a, a, 0.2, np.array([0.0, 0.0, 1.0])) == pytest.approx([0, 0, 0.2])
    assert rl.contact_offset(a, a, 0.2) is None


@settings(max_examples=200, deadline=None)
@given(vec2, vec2, vec2, st.floats(0.0, 0.5))
def test_contact_makes_the_joints_meet_gap_apart_along_the_roots(root_a, a, b, gap):
    """Whatever the joints' offsets: with root(B) = root(A) + L, the joints on the floor are
    exactly ``gap`` apart along the line from A's root to B's."""
    L = rl.contact_offset(a, b, gap)
    if L is None or np.linalg.norm(a - b) < 1e-4:
        return
    root_b = root_a + L
    dist, along = rl.joint_gap(root_a + a, root_b + b, root_a, root_b)
    assert dist == pytest.approx(gap, abs=1e-9)
    if gap > 0:
        assert along == pytest.approx(gap, abs=1e-9)


def test_distance():
    assert rl.distance_offset(1.2, np.array([0.6, 0.0, 0.8])) == pytest.approx([0.72, 0, 0.96])
    assert rl.unit(np.array([1e-9, 0.0, 0.0])) is None
