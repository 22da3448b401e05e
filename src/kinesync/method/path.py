"""Segment root-path optimisation (spec §2.4, eq. 8-14).

For one performer and one inner segment with m intervals, C_0..C_m are the original
ground-plane roots and C̄_0, C̄_m the placed keyframes. eq. 8 asks for C̄_1..C̄_{m-1}
minimising

    f = sum_{i=1}^{m-1} [ γ f_a(i) + (1 - γ) w_i f_v(i) ]

with the acceleration term f_a (eq. 9), the velocity term f_v (eq. 10) and the weight
w_i = 1 / (1 + exp(α (v_i - v_k))) (eq. 11) of the original speed v_i (eq. 12).

In the displacement D_i = C̄_i - C_i, f is a convex quadratic with fixed ends, separable
per axis, whose Hessian is symmetric positive-definite and pentadiagonal: the unique
global optimum is one banded solve (``scipy.linalg.solveh_banded``), O(m). The paper's
iterative method (a generic optimiser started from eq. 14) is kept in
:func:`solve_segment_iterative` as a reference for tests and benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PathParams:
    """eq. 8 and 11 parameters in the per-second form of the spec: ``alpha`` in s/m,
    ``v_k`` in m/s (the paper's α = 3.0, v_k = 1.0 cm/frame at 60 fps)."""

    gamma: float = 0.5
    alpha: float = 5.0
    v_k: float = 0.6
    hold: float = 0.0     # beyond the paper: weight of the contact-hold term (0 = paper)
    clearance: bool = False   # beyond the paper: no body into a torso (method/clearance.py)


# Local stencils of the two terms over (D_{i-1}, D_i, D_{i+1}).
_ACC = np.array([1.0, -2.0, 1.0])     # eq. 9: second difference
_VEL = np.array([-0.5, 0.0, 0.5])     # eq. 10: central difference


def speeds(c: np.ndarray, fps: float) -> np.ndarray:
    """eq. 12 in m/s: v_i = (|C_{i-1} - C_i| + |C_i - C_{i+1}|) / 2 · fps for the
    interior points i = 1..m-1 of a path c (m+1, d)."""
    step = np.linalg.norm(np.diff(c, axis=0), axis=1)
    return 0.5 * (step[:-1] + step[1:]) * fps


def velocity_weights(c: np.ndarray, fps: float, params: PathParams) -> np.ndarray:
    """eq. 11: w_i = 1 / (1 + exp(α (v_i - v_k))), computed without overflow (the
    logistic of z = -α (v_i - v_k) as 1 / (1 + e^-|z|) or e^-|z| / (1 + e^-|z|); numpy
    alone, as scipy.special costs 50 ms to import)."""
    z = -params.alpha * (speeds(c, fps) - params.v_k)
    e = np.exp(-np.abs(z))
    return np.where(z >= 0.0, 1.0 / (1.0 + e), e / (1.0 + e))


def objective(c: np.ndarray, cbar: np.ndarray, w: np.ndarray, gamma: float,
              hold: np.ndarray | None = None) -> float:
    """eq. 8 literally, for an original path c and an edited path cbar (m+1, d), plus the
    contact-hold term sum_i h_i |D_{i+1} - D_i|² when ``hold`` (m,) is given."""
    acc = np.diff(c, 2, axis=0) - np.diff(cbar, 2, axis=0)                # eq. 9
    vel = 0.5 * ((c[2:] - c[:-2]) - (cbar[2:] - cbar[:-2]))                # eq. 10
    f = gamma * (acc**2).sum() + (1.0 - gamma) * (w[:, None] * vel**2).sum()
    if hold is not None:
        f += (np.asarray(hold)[:, None] * np.diff(cbar - c, axis=0) ** 2).sum()
    return float(f)


def hold_weights(planted: np.ndarray | None, weight: float) -> np.ndarray | None:
    """Contact-aware weights (beyond the paper) for the steps of a segment: ``weight`` on
    steps where a foot is planted, 0 elsewhere; uniform when every step is planted, so an
    unavoidable slide is spread evenly. None when off or without feet."""
    if planted is None or weight <= 0.0:
        return None
    return np.where(planted, weight, 0.0)


def _hessian_band(w: np.ndarray, gamma: float, hold: np.ndarray | None = None) -> np.ndarray:
    """Upper band (3, m+1) of the Hessian/2 of eq. 8 in D over all points D_0..D_m.

    Term i contributes the outer product of its stencil over (i-1, i, i+1); adding the
    six distinct entries as shifted slices keeps it free of per-frame Python loops. The
    contact-hold term h_i |D_{i+1} - D_i|² (stencil [-1, 1] over (i, i+1)) is tridiagonal,
    so the matrix stays pentadiagonal."""
    m1 = len(w)                                   # number of interior points = m - 1
    band = np.zeros((3, m1 + 2))
    if hold is not None:
        h = np.asarray(hold, dtype=float)         # (m,) one weight per step
        band[2, :-1] += h
        band[2, 1:] += h
        band[1, 1:] -= h
    coeff = [(gamma, _ACC, np.ones(m1)), (1.0 - gamma, _VEL, w)]
    for scale, s, wt in coeff:
        for a in range(3):
            for b in range(a, 3):
                val = scale * s[a] * s[b] * wt
                if not np.any(val):
                    continue
                # entry (i-1+a, i-1+b), i = 1..m-1 -> column j = i-1+b, row 2-(b-a)
                band[2 - (b - a), b : b + m1] += val
    return band


def solve_segment(c: np.ndarray, c0bar: np.ndarray, cmbar: np.ndarray, w: np.ndarray,
                  gamma: float, hold: np.ndarray | None = None,
                  pull: tuple[np.ndarray, np.ndarray] | None = None,
                  tied: np.ndarray | None = None) -> np.ndarray:
    """Exact optimum of eq. 8: the edited path C̄_0..C̄_m (m+1, d) for original c (m+1, d),
    placed ends c0bar, cmbar (d,), weights w (m-1,) and γ in (0, 1].

    One banded Cholesky solve for all axes at once (the Hessian is the same for every
    axis; the right-hand sides differ). ``hold`` (m,) adds the contact-hold term.
    ``pull = (weight (m+1,), target (m+1, d))`` adds the clearance pull (docs/method.md
    eq. 19) ``Σ_i weight_i |D_i - target_i|²`` on the interior points: diagonal, so the
    matrix stays pentadiagonal; the ends stay fixed. ``tied`` (m,) bool, with a pull:
    the steps on which the pull may not change the displacement (a planted foot), a
    constraint, not a weight: the result is the optimum without the pull plus the
    correction of :func:`tied_correction`, constant over every run of tied steps (and
    zero on a run that reaches an end)."""
    if pull is not None and tied is not None:
        base = solve_segment(c, c0bar, cmbar, w, gamma, hold)
        d = base - np.asarray(c, dtype=float)
        weight = np.asarray(pull[0], dtype=float)
        if not weight[1:-1].any():
            return base
        return base + tied_correction(_hessian_band(np.asarray(w, dtype=float), gamma, hold),
                                      weight, np.asarray(pull[1], dtype=float) - d, tied)
    c = np.asarray(c, dtype=float)
    m = c.shape[0] - 1
    d0 = np.asarray(c0bar, dtype=float) - c[0]
    dm = np.asarray(cmbar, dtype=float) - c[m]
    if m <= 1:
        return c + np.stack([d0, dm])[: m + 1]
    band = _hessian_band(np.asarray(w, dtype=float), gamma, hold)
    # interior block: columns 1..m-1 of the full band
    ab = band[:, 1:m].copy()
    # zero the entries that reach outside the interior block (upper band of row 0/1)
    ab[0, :2] = 0.0
    ab[1, :1] = 0.0
    # right-hand side: -H[interior, ends] @ [D_0, D_m]
    rhs = np.zeros((m - 1, c.shape[1]))
    # couplings of D_0 (index 0) to interior 1, 2: band[1, 1] = H[0,1], band[0, 2] = H[0,2]
    rhs[0] -= band[1, 1] * d0
    if m - 1 >= 2:
        rhs[1] -= band[0, 2] * d0
    # couplings of D_m (index m) to interior m-1, m-2: H[m-1,m] = band[1, m], H[m-2,m] = band[0, m]
    rhs[m - 2] -= band[1, m] * dm
    if m - 1 >= 2:
        rhs[m - 3] -= band[0, m] * dm
    if pull is not None:
        pw = np.asarray(pull[0], dtype=float)[1:m]
        ab[2] += pw
        rhs += pw[:, None] * np.asarray(pull[1], dtype=float)[1:m]
    from scipy.linalg import solveh_banded  # heavy import: only where the path is solved

    d = solveh_banded(ab, rhs, check_finite=False)
    return c + np.vstack([d0, d, dm])


def tied_correction(band: np.ndarray, weight: np.ndarray, target: np.ndarray,
                    tied: np.ndarray) -> np.ndarray:
    """The pull's correction δ (m+1, d) to an optimum D* of eq. 8 over D_0..D_m: the
    minimiser of ``δᵀ H δ + Σ_i weight_i |δ_i - target_i|²`` (H/2 of eq. 8, ``band`` its
    upper band (3, m+1) as :func:`_hessian_band` gives it) subject to δ_0 = δ_m = 0 and
    δ_{i+1} = δ_i on every ``tied`` step i (m,). D* + δ is then the optimum of eq. 8 plus
    the pull under those constraints: eq. 8's gradient vanishes at D* on the interior, so
    f(D* + δ) = f(D*) + δᵀ H δ. The tied frames of a run share one unknown; the runs are
    consecutive, so the reduced matrix PᵀHP stays pentadiagonal: one banded solve."""
    m = band.shape[1] - 1
    steps = np.asarray(tied, dtype=bool)
    start = np.ones(m + 1, dtype=bool)
    start[1:] = ~steps
    g = np.cumsum(start) - 1                       # group of every frame, nondecreasing
    lo, hi = int(g[0]), int(g[-1])                 # the groups of the ends: fixed
    n = hi - lo - 1                                # free groups
    out = np.zeros((m + 1, target.shape[1]))
    if n <= 0:
        return out
    gi = g - lo - 1                                # free index, -1 / n on the fixed groups
    free = (gi >= 0) & (gi < n)
    h = band.copy()
    h[2] += np.where(free, weight, 0.0)
    ab = np.zeros(3 * n)
    for o in range(3):                             # H[j-o, j] for j >= o
        j = np.arange(o, m + 1)
        r, col = gi[j - o], gi[j]
        ok = (r >= 0) & (r < n) & (col >= 0) & (col < n)
        val = h[2 - o, j][ok] * (1.0 if o == 0 else 2.0)
        r, col = r[ok], col[ok]
        same = r == col                            # both in one group: a diagonal entry
        ab += np.bincount(2 * n + col[same], weights=val[same], minlength=3 * n)
        off = ~same                                # col - r in 1..o: the upper band
        ab += np.bincount((2 - (col[off] - r[off])) * n + col[off], weights=0.5 * val[off],
                          minlength=3 * n)
    rhs = np.stack([np.bincount(gi[free], weights=(weight * target[:, a])[free], minlength=n)
                    for a in range(target.shape[1])], axis=1)
    from scipy.linalg import solveh_banded

    z = solveh_banded(ab.reshape(3, n), rhs, check_finite=False)
    out[free] = z[gi[free]]
    return out


def initial_guess(c: np.ndarray, c0bar: np.ndarray, cmbar: np.ndarray) -> np.ndarray:
    """eq. 14: C̄_i = C_i + ((m - i)/m)(C̄_0 - C_0) + (i/m)(C̄_m - C_m), the linear
    interpolation of the end displacements (the minimiser of the acceleration term alone)."""
    m = c.shape[0] - 1
    s = (np.arange(m + 1) / m)[:, None]
    return c + (1 - s) * (np.asarray(c0bar) - c[0]) + s * (np.asarray(cmbar) - c[m])


def solve_segment_iterative(c: np.ndarray, c0bar: np.ndarray, cmbar: np.ndarray,
                            w: np.ndarray, gamma: float, maxiter: int = 20000,
                            ) -> np.ndarray:
    """The paper's approach, kept as a reference: a generic optimiser (L-BFGS-B) on eq. 8
    from the initial guess of eq. 14, here with an analytic gradient."""
    c = np.asarray(c, dtype=float)
    m, dim = c.shape[0] - 1, c.shape[1]
    x0 = initial_guess(c, c0bar, cmbar)
    if m <= 1:
        return x0
    w = np.asarray(w, dtype=float)

    def unpack(x: np.ndarray) -> np.ndarray:
        full = x0.copy()
        full[1:m] = x.reshape(m - 1, dim)
        return full

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        cb = unpack(x)
        acc = np.diff(c, 2, axis=0) - np.diff(cb, 2, axis=0)
        vel = 0.5 * ((c[2:] - c[:-2]) - (cb[2:] - cb[:-2]))
        f = gamma * (acc**2).sum() + (1.0 - gamma) * (w[:, None] * vel**2).sum()
        g = np.zeros_like(cb)
        ga = -2.0 * gamma * acc                      # d f / d (second diff of cb)
        g[:-2] += ga
        g[1:-1] -= 2.0 * ga
        g[2:] += ga
        gv = -(1.0 - gamma) * w[:, None] * vel       # d f / d (cb[i+1] - cb[i-1])
        g[2:] += gv
        g[:-2] -= gv
        return float(f), g[1:m].ravel()

    from scipy.optimize import minimize  # the slow reference solver only: heavy import

    res = minimize(fun, x0[1:m].ravel(), jac=True, method="L-BFGS-B",
                   options={"maxiter": maxiter, "maxfun": maxiter * 2, "ftol": 1e-15,
                            "gtol": 1e-12})
    return unpack(res.x)


def tail_path(c: np.ndarray, c0bar: np.ndarray) -> np.ndarray:
    """The tail segment (last keyframe to the end) has one fixed end; its optimum is the
    constant displacement C̄_0 - C_0 (every term of eq. 8 is then zero)."""
    return np.asarray(c, dtype=float) + (np.asarray(c0bar, dtype=float) - c[0])
