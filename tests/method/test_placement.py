"""Keyframe placement: eq. 4-7."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kinesync.method import placement


def test_eq4_translation_by_hand():
    a2, b2, rel = np.array([1.0, 2.0]), np.array([4.0, 2.0]), np.array([1.0, 0.0])
    assert placement.translation_l(a2, b2, rel) == pytest.approx([2.0, 0.0])
    # A + l then has the intended relation at keyframe 2
    assert b2 - (a2 + placement.translation_l(a2, b2, rel)) == pytest.approx(rel)


def test_eq7_closed_form_by_hand():
    # A walks +1 in x per keyframe, B stands still; desired relation stays (1, 0)
    a = np.array([[0.0, 0], [0, 0], [1, 0]])
    b = np.array([[5.0, 0], [1, 0], [1, 0]])
    rel = np.array([[0.0, 0], [1, 0], [1, 0]])
    abar, bbar = placement.place_keyframes(a, b, rel)
    # both share the correction: A moves 0.5 instead of 1, B moves 0.5 instead of 0
    assert abar[2] == pytest.approx([0.5, 0.0])
    assert bbar[2] == pytest.approx([1.5, 0.0])
    assert abar[:2] == pytest.approx(a[:2]) and bbar[:2] == pytest.approx(b[:2])


def test_aligned_keyframes_unchanged():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 2))
    b = rng.normal(size=(6, 2))
    rel = b - a
    abar, bbar = placement.place_keyframes(a, b, rel)
    assert abar == pytest.approx(a, abs=1e-12) and bbar == pytest.approx(b, abs=1e-12)


pts = arrays(np.float64, (5, 2), elements=st.floats(-10, 10))


@settings(max_examples=60, deadline=None)
@given(pts, pts, pts)
def test_relations_hold_and_closed_form_is_global_optimum(a, b, rel):
    """Constraints hold exactly and the greedy closed form equals the least-squares
    optimum of the summed eq. 7 over all free keyframes."""
    l = placement.translation_l(a[1], b[1], rel[1])
    a = a + l
    abar, bbar = placement.place_keyframes(a, b, rel)
    assert bbar[1:] - abar[1:] == pytest.approx(rel[1:], abs=1e-9)
    n = a.shape[0]

    def resid(x):
        ab = np.vstack([a[:2], x.reshape(n - 2, 2)])
        bb = np.vstack([b[:1], ab[1:] + rel[1:]])
        return np.concatenate(
            [
                (np.diff(a, axis=0)[1:] - np.diff(ab, axis=0)[1:]).ravel(),
                (np.diff(b, axis=0)[1:] - np.diff(bb, axis=0)[1:]).ravel(),
            ]
        )

    # the residual is affine in x: solve the linear least-squares problem exactly
    x0 = np.zeros(2 * (n - 2))
    r0 = resid(x0)
    jac = np.stack([resid(e) - r0 for e in np.eye(len(x0))], axis=1)
    x, *_ = np.linalg.lstsq(jac, -r0, rcond=None)
    assert abar[2:].ravel() == pytest.approx(x, abs=1e-8)
    assert placement.placement_objective(a, b, abar, bbar) <= float((resid(x) ** 2).sum()) + 1e-9


def test_translation_invariance():
    rng = np.random.default_rng(1)
    a, b, rel = rng.normal(size=(3, 5, 2))
    s = np.array([3.0, -7.0])
    abar, bbar = placement.place_keyframes(a, b, rel)
    abar2, bbar2 = placement.place_keyframes(a + s, b + s, rel)
    assert abar2 == pytest.approx(abar + s) and bbar2 == pytest.approx(bbar + s)


@settings(max_examples=60, deadline=None)
@given(pts, pts, pts)
def test_n_performer_placement_equals_paper_for_two(a, b, rel):
    """The generalised placement (anchor B, as the paper keeps B) equals eq. 4-7."""
    n = a.shape[0]
    layout = np.zeros((n, 2, 2))
    for k in range(1, n):
        x, res = placement.relative_layout([(0, 1, rel[k])], 2, anchor=1)
        layout[k] = x
        assert res < 1e-9
    l_n = placement.translations(np.stack([a[1], b[1]]), layout[1], anchor=1)
    l = placement.translation_l(a[1], b[1], rel[1])
    assert l_n[0] == pytest.approx(l, abs=1e-9) and l_n[1] == pytest.approx(0.0, abs=1e-9)
    keys = np.stack([a + l_n[0], b])
    placed = placement.place_keyframes_n(keys, layout, anchor=1)
    abar, bbar = placement.place_keyframes(a + l, b, rel)
    assert placed[0] == pytest.approx(abar, abs=1e-9)
    assert placed[1] == pytest.approx(bbar, abs=1e-9)


def test_three_performers_relations_hold_and_layout_by_hand():
    # A->B = (1, 0), B->C = (0, 2): C sits at (1, 2) from A
    x, res = placement.relative_layout([(0, 1, np.array([1.0, 0])),
                                        (1, 2, np.array([0.0, 2]))], 3, anchor=1)
    assert x == pytest.approx(np.array([[-1.0, 0], [0, 0], [0, 2]]))
    assert res == pytest.approx(0.0)
    rng = np.random.default_rng(5)
    keys = rng.normal(size=(3, 5, 2))
    layout = np.stack([x] * 5)
    l = placement.translations(keys[:, 1], layout[1], anchor=1)
    placed = placement.place_keyframes_n(keys + l[:, None], layout, anchor=1)
    for k in range(1, 5):
        assert placed[1, k] - placed[0, k] == pytest.approx([1.0, 0])
        assert placed[2, k] - placed[1, k] == pytest.approx([0.0, 2])
    # an inconsistent cycle is met in least squares and reported
    _, res = placement.relative_layout([(0, 1, np.array([1.0, 0])), (1, 2, np.array([1.0, 0])),
                                        (0, 2, np.array([1.0, 0]))], 3, anchor=0)
    assert res > 0.3


# --- events of any pair --------------------------------------------------------------------

def test_place_events_with_shared_keyframes_is_place_keyframes_n():
    """The sparse least squares over events equals eq. 5-7's chain for shared keyframes
    (keyframe 1 a moment in time only, the anchor kept at keyframe 2)."""
    rng = np.random.default_rng(3)
    P, n = 4, 6
    keys = rng.normal(size=(P, n, 2))
    layout = rng.normal(size=(n, P, 2))
    layout[:, 1] = 0.0
    shifts = placement.translations(keys[:, 1], layout[1], 1)
    old = placement.place_keyframes_n(keys + shifts[:, None], layout, 1)
    lay = [None] + [{p: layout[k, p] for p in range(P)} for k in range(1, n)]
    new = placement.place_events([keys[p] for p in range(P)], [np.arange(n)] * P, lay, 1)
    for p in range(P):
        np.testing.assert_allclose(new[p], old[p], atol=1e-12)


def test_place_events_disjoint_pairs_hold_their_relations_and_keep_displacements():
    """A meets B (event 0), C meets D (event 1), B meets C (event 2): every relation holds
    exactly; with this tree of meetings every take keeps its knot-to-knot displacement
    (the least squares can zero every term), so all move rigidly."""
    rng = np.random.default_rng(4)
    roots = [rng.normal(size=(1, 2)), rng.normal(size=(2, 2)), rng.normal(size=(2, 2)),
             rng.normal(size=(1, 2))]
    ev = [np.array([0]), np.array([0, 2]), np.array([1, 2]), np.array([1])]
    L = {0: np.array([0.8, 0.1]), 1: np.array([-0.5, 0.6]), 2: np.array([1.1, -0.2])}
    lay = [{0: np.zeros(2), 1: L[0]}, {2: np.zeros(2), 3: L[1]}, {1: np.zeros(2), 2: L[2]}]
    out = placement.place_events(roots, ev, lay, 1)
    assert out[1][0] - out[0][0] == pytest.approx(L[0])
    assert out[3][0] - out[2][0] == pytest.approx(L[1])
    assert out[2][1] - out[1][1] == pytest.approx(L[2])
    for p in (1, 2):
        assert out[p][1] - out[p][0] == pytest.approx(roots[p][1] - roots[p][0])
    assert out[1][0] == pytest.approx(roots[1][0])    # the anchor stays (eq. 5)
