"""The exact clearance of two performers' capsules at many instants, compiled
(:func:`kinesync.io.kernel.kernel`; the measure of ``method/clearance.py``, docs/method.md
"A crowd").

Per instant the kernel keeps the smallest distance found so far (started from the closest
pair of the instant before: the bodies move little between instants) and visits every
capsule pair, measuring exactly (Ericson's closest points of two segments, as
:func:`kinesync.method.clearance.segment_closest`) only the pairs whose boxes (each
segment's box, the two radii) are not farther apart than that: the closest pair, the
closest torso pair and every pair that overlaps are always measured. A pair's box test is
a dozen instructions; most pairs of two bodies a metre apart end there. The numbers are
those of the numpy expression, operation for operation (no fused multiply-add).
"""

from __future__ import annotations

import math

import numpy as np

from ..io.kernel import inline_kernel, kernel

_EPS = 1e-12


@inline_kernel
def _closest(ax, ay, az, bx, by, bz, cx, cy, cz, ex, ey, ez):  # pragma: no cover
    """The parameters (s, t) of the closest points a + s (b - a) and c + t (e - c) of
    segments a-b and c-e (:func:`clearance.segment_closest`'s formula, scalar)."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    d2x, d2y, d2z = ex - cx, ey - cy, ez - cz
    rx, ry, rz = ax - cx, ay - cy, az - cz
    a = (d1x * d1x + d1y * d1y) + d1z * d1z
    e = (d2x * d2x + d2y * d2y) + d2z * d2z
    f = (d2x * rx + d2y * ry) + d2z * rz
    c = (d1x * rx + d1y * ry) + d1z * rz
    b = (d1x * d2x + d1y * d2y) + d1z * d2z
    a_ok = a > _EPS
    e_ok = e > _EPS
    sa = a if a_ok else 1.0
    se = e if e_ok else 1.0
    denom = a * e - b * b
    ae = a * e
    if denom > _EPS * (ae if ae > _EPS else _EPS):
        q = (b * f - c * e) / (denom if denom > 0 else 1.0)
        s = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    else:
        s = 0.0
    t = (b * s + f) / se
    if t < 0.0:
        q = -c / sa
        s = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    elif t > 1.0:
        q = (b - c) / sa
        s = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    if not a_ok:
        s = 0.0
    elif not e_ok:
        q = -c / sa
        s = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    if not e_ok:
        t = 0.0
    elif not a_ok:
        q = f / se
        t = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    return s, t


@inline_kernel
def _distance(xa, xb, ya, yb, f, i, j):  # pragma: no cover
    """The distance of capsule i's segment of x and capsule j's of y at instant f."""
    s, t = _closest(xa[f, i, 0], xa[f, i, 1], xa[f, i, 2], xb[f, i, 0], xb[f, i, 1],
                    xb[f, i, 2], ya[f, j, 0], ya[f, j, 1], ya[f, j, 2], yb[f, j, 0],
                    yb[f, j, 1], yb[f, j, 2])
    px = (xa[f, i, 0] + s * (xb[f, i, 0] - xa[f, i, 0])) \
        - (ya[f, j, 0] + t * (yb[f, j, 0] - ya[f, j, 0]))
    py = (xa[f, i, 1] + s * (xb[f, i, 1] - xa[f, i, 1])) \
        - (ya[f, j, 1] + t * (yb[f, j, 1] - ya[f, j, 1]))
    pz = (xa[f, i, 2] + s * (xb[f, i, 2] - xa[f, i, 2])) \
        - (ya[f, j, 2] + t * (yb[f, j, 2] - ya[f, j, 2]))
    return math.sqrt((px * px + py * py) + pz * pz), s, t


@kernel
def pair_clearances(xa, xb, xr, xt, xc, ya, yb, yr, yt, yc, parts,
                    d_all, d_torso, by_part):  # pragma: no cover
    """Fill ``d_all`` (M,), ``d_torso`` (M,) and, with ``parts``, ``by_part`` (M, C, C)
    (zeros on entry) with the clearance of capsules ``xa``-``xb`` (M, Bx, 3) of radii
    ``xr`` against ``ya``-``yb`` (M, By, 3): any pair, torso pairs (``xt``, ``yt``), and
    the deepest overlap per part class pair (``xc``, ``yc``); NaN at an instant where a
    coordinate of either is not finite, and for the torso where either has none."""
    m, nx, ny = xa.shape[0], xa.shape[1], ya.shape[1]
    lx = np.empty((nx, 3))
    hx = np.empty((nx, 3))
    ly = np.empty((ny, 3))
    hy = np.empty((ny, 3))
    pi, pj, ti, tj = -1, -1, -1, -1
    inf = np.inf
    for f in range(m):
        ok = True
        for i in range(nx):
            for k in range(3):
                u, v = xa[f, i, k], xb[f, i, k]
                if not (math.isfinite(u) and math.isfinite(v)):
                    ok = False
                lx[i, k] = u if u < v else v
                hx[i, k] = v if u < v else u
        for j in range(ny):
            for k in range(3):
                u, v = ya[f, j, k], yb[f, j, k]
                if not (math.isfinite(u) and math.isfinite(v)):
                    ok = False
                ly[j, k] = u if u < v else v
                hy[j, k] = v if u < v else u
        if not ok or nx == 0 or ny == 0:
            d_all[f] = np.nan
            d_torso[f] = np.nan
            continue
        best = inf
        best_t = inf
        if pi >= 0:                      # the closest pairs of the instant before
            best = _distance(xa, xb, ya, yb, f, pi, pj)[0] - (xr[pi] + yr[pj])
        if ti >= 0:
            best_t = _distance(xa, xb, ya, yb, f, ti, tj)[0] - (xr[ti] + yr[tj])
            if best_t < best:
                best = best_t
        for i in range(nx):
            for j in range(ny):
                rad = xr[i] + yr[j]
                g0 = ly[j, 0] - hx[i, 0]
                g1 = lx[i, 0] - hy[j, 0]
                e0 = g0 if g0 > g1 else g1
                g0 = ly[j, 1] - hx[i, 1]
                g1 = lx[i, 1] - hy[j, 1]
                e1 = g0 if g0 > g1 else g1
                g0 = ly[j, 2] - hx[i, 2]
                g1 = lx[i, 2] - hy[j, 2]
                e2 = g0 if g0 > g1 else g1
                e0 = e0 if e0 > 0.0 else 0.0
                e1 = e1 if e1 > 0.0 else 0.0
                e2 = e2 if e2 > 0.0 else 0.0
                # less a nanometre: a bound as tight as the distance stays below it
                gap = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - rad - 1e-9
                torso = xt[i] and yt[j]
                if gap > best and not (parts and gap < 0.0) and not (torso and gap <= best_t):
                    continue
                d = _distance(xa, xb, ya, yb, f, i, j)[0] - rad
                if d < best:
                    best = d
                    pi, pj = i, j
                if torso and d < best_t:
                    best_t = d
                    ti, tj = i, j
                if parts and d < 0.0:
                    if d < by_part[f, xc[i], yc[j]]:
                        by_part[f, xc[i], yc[j]] = d
        d_all[f] = best if best < inf else np.nan
        d_torso[f] = best_t if best_t < inf else np.nan


@kernel
def pulled_pairs(xa, xb, xr, xt, ya, yb, yr, yt, lim, best, px, py, bx, by
                 ):  # pragma: no cover
    """:func:`kinesync.method.clearance.pulled_clearance` compiled: per instant f, over
    the capsule pairs with a torso on either side (two torsos: both radii; a limb and a
    torso: the difference of the radii), the closest pair whose clearance is below
    ``lim[f]``: its clearance into ``best`` (M,), its closest points into ``px``, ``py``
    (M, 3) and its capsules into ``bx``, ``by`` (M,) (left as they are where none is
    below). A pair is measured where its midpoints' distance less both half-lengths leaves
    it under the limit; the first of equally close pairs (in the order of x's capsules,
    then y's) is kept."""
    m, nx, ny = xa.shape[0], xa.shape[1], ya.shape[1]
    mx = np.empty((nx, 3))
    my = np.empty((ny, 3))
    hx = np.empty(nx)
    hy = np.empty(ny)
    for f in range(m):
        for i in range(nx):
            q = 0.0
            for k in range(3):
                mx[i, k] = 0.5 * (xa[f, i, k] + xb[f, i, k])
                u = xb[f, i, k] - xa[f, i, k]
                q += u * u
            hx[i] = 0.5 * math.sqrt(q)
        for j in range(ny):
            q = 0.0
            for k in range(3):
                my[j, k] = 0.5 * (ya[f, j, k] + yb[f, j, k])
                u = yb[f, j, k] - ya[f, j, k]
                q += u * u
            hy[j] = 0.5 * math.sqrt(q)
        top = np.inf
        bi, bj = -1, -1
        bs, bt = 0.0, 0.0
        for i in range(nx):
            for j in range(ny):
                if not (xt[i] or yt[j]):
                    continue
                if xt[i] and yt[j]:
                    rad = xr[i] + yr[j]
                else:
                    rad = abs(xr[i] - yr[j])
                reach = lim[f] + rad + hx[i] + hy[j]
                u0 = mx[i, 0] - my[j, 0]
                u1 = mx[i, 1] - my[j, 1]
                u2 = mx[i, 2] - my[j, 2]
                if not (reach > 0.0 and (u0 * u0 + u1 * u1) + u2 * u2 < reach * reach):
                    continue
                d, s, t = _distance(xa, xb, ya, yb, f, i, j)
                d -= rad
                if d < top:
                    top = d
                    bi, bj, bs, bt = i, j, s, t
        if bi >= 0 and top < lim[f]:
            best[f] = top
            bx[f] = bi
            by[f] = bj
            for k in range(3):
                px[f, k] = xa[f, bi, k] + bs * (xb[f, bi, k] - xa[f, bi, k])
                py[f, k] = ya[f, bj, k] + bt * (yb[f, bj, k] - ya[f, bj, k])
