"""Keyframe placement (spec §2.3.3, eq. 4-7).

Positions here are ground-plane vectors (..., 2) or full 3-vectors whose vertical
component the caller has zeroed; nothing in this module knows which axis is up.
"""

from __future__ import annotations

import numpy as np


def translation_l(a2: np.ndarray, b2: np.ndarray, rel2: np.ndarray) -> np.ndarray:
    """eq. 4: the translation of performer A that gives keyframe 2 its intended relation,
    ``l = (B_2 - A_2) - L_2``."""
    return (np.asarray(b2) - np.asarray(a2)) - np.asarray(rel2)


def place_keyframes(a: np.ndarray, b: np.ndarray, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """eq. 5-7: placed keyframe roots of A and B.

    ``a``, ``b`` (n, d): keyframe roots, A *already translated by l* (eq. 4);
    ``rel`` (n, d): desired B̄_k - Ā_k, row 0 unused (keyframe 1 has no relation).
    Returns Ā, B̄ (n, d). Keyframes 1 and 2 stay where they are (eq. 5); then for
    k = 2..n-1 the closed form of eq. 7
    ``Ā_{k+1} = ½[(Ā_k + A_{k+1} - A_k) + (B̄_k + B_{k+1} - B_k - L_{k+1})]``,
    ``B̄_{k+1} = Ā_{k+1} + L_{k+1}``: both keep their keyframe-to-keyframe displacement
    as well as they can, sharing the correction equally. The recursion is a prefix sum of
    the per-step corrections, so it is computed without a Python loop.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    rel = np.asarray(rel, dtype=float)
    n = a.shape[0]
    abar = a.copy()
    if n <= 2:
        return abar, b.copy()
    # Ā_{k+1} - Ā_k = ½[(A_{k+1}-A_k) + (B̄_k - Ā_k) + (B_{k+1}-B_k) - L_{k+1}]
    # with B̄_k - Ā_k = L_k for k >= 2 (and = B_2 - A_2 = L_2 at k = 2 after eq. 4).
    da = np.diff(a, axis=0)[1:]          # A_{k+1} - A_k, k = 2..n-1
    db = np.diff(b, axis=0)[1:]
    lk = rel[1:-1]                        # L_k, k = 2..n-1
    lk1 = rel[2:]                         # L_{k+1}
    step = 0.5 * (da + db + lk - lk1)
    abar[2:] = a[1] + np.cumsum(step, axis=0)
    bbar = b.copy()
    bbar[2:] = abar[2:] + rel[2:]
    return abar, bbar


def placement_objective(
    a: np.ndarray, b: np.ndarray, abar: np.ndarray, bbar: np.ndarray
) -> float:
    """Sum over k >= 2 of eq. 7: how much the placed keyframes change each performer's
    keyframe-to-keyframe displacement."""
    da = np.diff(a, axis=0)[1:] - np.diff(abar, axis=0)[1:]
    db = np.diff(b, axis=0)[1:] - np.diff(bbar, axis=0)[1:]
    return float((da**2).sum() + (db**2).sum())


# --- any number of performers (beyond the paper) ------------------------------------------

def relative_layout(edges: list[tuple[int, int, np.ndarray]], n_performers: int,
                    anchor: int) -> tuple[np.ndarray, float]:
    """Positions X_p (P, d) of every performer relative to the ``anchor`` (X_anchor = 0)
    from the relations of one keyframe, ``edges`` = [(p, q, L)] meaning X_q - X_p = L.

    A spanning set of relations determines X exactly; more (a cycle) are met in least
    squares. Returns X and the largest relation residual |X_q - X_p - L|."""
    d = len(edges[0][2])
    free = [p for p in range(n_performers) if p != anchor]
    col = {p: i for i, p in enumerate(free)}
    a = np.zeros((len(edges), len(free)))
    b = np.zeros((len(edges), d))
    for r, (p, q, off) in enumerate(edges):
        if q in col:
            a[r, col[q]] += 1.0
        if p in col:
            a[r, col[p]] -= 1.0
        b[r] = off
    x_free, *_ = np.linalg.lstsq(a, b, rcond=None)
    x = np.zeros((n_performers, d))
    x[free] = x_free
    res = max((float(np.linalg.norm(x[q] - x[p] - off)) for p, q, off in edges), default=0.0)
    return x, res


def translations(key2: np.ndarray, layout2: np.ndarray, anchor: int) -> np.ndarray:
    """eq. 4 for P performers: the translation (P, d) of every performer but the anchor so
    keyframe 2 has its intended relations: l_p = (K_anchor,2 + X_p,2) - K_p,2. With two
    performers and the anchor B this is the paper's l = (B_2 - A_2) - L_2."""
    return key2[anchor] + layout2 - key2


def place_keyframes_n(keys: np.ndarray, layout: np.ndarray, anchor: int) -> np.ndarray:
    """eq. 5-7 for P performers: placed keyframe roots (P, n, d).

    ``keys`` (P, n, d) are the keyframe roots after :func:`translations`; ``layout``
    (n, P, d) the relative positions per keyframe (row 0, 1 unused for k = 1: keyframe 1
    and 2 stay). For k >= 2 every performer sits at T_k + X_p,k; the free translation T_k
    keeps each performer's keyframe-to-keyframe displacement in least squares, whose
    optimum is the mean T_{k+1} - T_k = mean_p[(K_p,k+1 - K_p,k) - (X_p,k+1 - X_p,k)]
    (each step's term is independent, so this greedy chain is the global optimum). With
    two performers it equals :func:`place_keyframes`."""
    keys = np.asarray(keys, dtype=float)
    n = keys.shape[1]
    out = keys.copy()
    if n <= 2:
        return out
    lay = np.transpose(np.asarray(layout, dtype=float), (1, 0, 2))   # (P, n, d)
    dk = np.diff(keys, axis=1)[:, 1:]                                 # (P, n-2, d)
    dx = np.diff(lay, axis=1)[:, 1:]
    step = (dk - dx).mean(axis=0)                                     # (n-2, d)
    t = keys[anchor, 1] + np.cumsum(step, axis=0)                     # T_3 .. T_n
    out[:, 2:] = t[None] + lay[:, 2:]
    return out


# --- events of any pair (beyond the paper) ------------------------------------------------

def place_events(roots: list[np.ndarray], events_of: list[np.ndarray],
                 layout: list[dict[int, np.ndarray] | None], anchor: int) -> list[np.ndarray]:
    """eq. 4-7 for events of any pair: the placed root (m_p, d) of every performer at each of
    its knots (its events in source order).

    ``roots`` (m_p, d) are each performer's roots at its knots (ground plane), ``events_of``
    (m_p,) the event of each knot, ``layout[e]`` the relative positions of the performers
    of event e from its relations (:func:`relative_layout`; None: a moment in time only).
    At an event with relations every performer in it sits at T_e + X_p,e: the relations
    hold exactly. Eq. 7 generalised: the free translations T_e (and the places of a
    performer at its time-only events) keep every performer's knot-to-knot displacement in
    least squares, ``Σ_p Σ_j |(C_p,j+1 − C_p,j) − (P_p,j+1 − P_p,j)|²``: a graph Laplacian,
    one sparse solve for all axes, O(events + knots). The ``anchor`` stays where it is at
    its first event with relations (eq. 5: the paper keeps B); a group of unknowns that
    nothing ties to it (performers linked only through time-only events) keeps its first
    performer's first knot in place. With shared keyframes (keyframe 1 a moment in time
    only) this is :func:`place_keyframes_n` exactly: its greedy chain is this optimum."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    dim = roots[0].shape[1]
    var_of_event: dict[int, int] = {}
    nvar = 0
    knot_var, knot_x = [], []
    for p, ev in enumerate(events_of):            # one step per knot, not per frame
        vs, xs = [], []
        for e in np.asarray(ev).tolist():
            lay = layout[e]
            if lay is None:
                vs.append(nvar)                     # a free place of its own
                xs.append(np.zeros(dim))
                nvar += 1
            else:
                if e not in var_of_event:
                    var_of_event[e] = nvar
                    nvar += 1
                vs.append(var_of_event[e])
                xs.append(np.asarray(lay[p], dtype=float))
        knot_var.append(np.array(vs, dtype=np.int64))
        knot_x.append(np.array(xs).reshape(len(vs), dim))
    # terms: v_{j+1} - v_j ≈ ΔC - ΔX
    ia, ib, rhs = [], [], []
    for p in range(len(roots)):
        c = np.asarray(roots[p], dtype=float)
        ia.append(knot_var[p][:-1])
        ib.append(knot_var[p][1:])
        rhs.append(np.diff(c, axis=0) - np.diff(knot_x[p], axis=0))
    a = np.concatenate(ia) if ia else np.zeros(0, np.int64)
    b = np.concatenate(ib) if ib else np.zeros(0, np.int64)
    r = np.concatenate(rhs).reshape(-1, dim) if rhs else np.zeros((0, dim))
    lap = sp.coo_matrix((np.concatenate([np.ones(len(a) * 2), -np.ones(len(a) * 2)]),
                         (np.concatenate([a, b, a, b]), np.concatenate([a, b, b, a]))),
                        shape=(nvar, nvar)).tocsr()
    g = np.zeros((nvar, dim))
    np.add.at(g, b, r)
    np.add.at(g, a, -r)
    # one fixed unknown per connected group: the anchor's first related knot, else the
    # first knot of the group's first performer (its place kept)
    from .events import groups as _groups

    comp_of = np.arange(nvar)
    for grp in _groups([{int(x): 0, int(y): 0} for x, y in zip(a, b, strict=True)]
                       + [{v: 0} for v in range(nvar)], nvar):
        comp_of[grp] = grp[0]
    fixed: dict[int, tuple[int, np.ndarray]] = {}
    order = [anchor] + [p for p in range(len(roots)) if p != anchor]
    for p in order:
        js = [j for j, e in enumerate(events_of[p]) if layout[int(e)] is not None]
        if p != anchor or not js:
            js = list(range(len(events_of[p])))
        for j in js[:1]:
            var = int(knot_var[p][j])
            gid = int(comp_of[var])
            if gid not in fixed:
                fixed[gid] = (var, np.asarray(roots[p][j], dtype=float) - knot_x[p][j])
    x = np.zeros((nvar, dim))
    fix_v = np.array([v for v, _ in fixed.values()], dtype=np.int64)
    for v, val in fixed.values():
        x[v] = val
    free = np.setdiff1d(np.arange(nvar), fix_v)
    if free.size:
        lap_ff = lap[free][:, free].tocsc()
        rhs_f = g[free] - lap[free][:, fix_v] @ x[fix_v]
        sol = spsolve(lap_ff, rhs_f)
        x[free] = np.asarray(sol).reshape(free.size, dim)
    return [x[knot_var[p]] + knot_x[p] for p in range(len(roots))]
