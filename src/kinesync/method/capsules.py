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


@inline_kernel
def _distance_at(pa, pb, qa, qb, i, j):  # pragma: no cover
    """The distance of segment i of ``pa``-``pb`` (B, 3) and segment j of ``qa``-``qb``."""
    s, t = _closest(pa[i, 0], pa[i, 1], pa[i, 2], pb[i, 0], pb[i, 1], pb[i, 2],
                    qa[j, 0], qa[j, 1], qa[j, 2], qb[j, 0], qb[j, 1], qb[j, 2])
    px = (pa[i, 0] + s * (pb[i, 0] - pa[i, 0])) - (qa[j, 0] + t * (qb[j, 0] - qa[j, 0]))
    py = (pa[i, 1] + s * (pb[i, 1] - pa[i, 1])) - (qa[j, 1] + t * (qb[j, 1] - qa[j, 1]))
    pz = (pa[i, 2] + s * (pb[i, 2] - pa[i, 2])) - (qa[j, 2] + t * (qb[j, 2] - qa[j, 2]))
    return math.sqrt((px * px + py * py) + pz * pz)


@inline_kernel
def _capsules_at(joints, k0, k1, w, f, ia, ib, pa, pb, lo, hi):  # pragma: no cover
    """Capsule ends ``pa``, ``pb`` (B, 3) and boxes ``lo``, ``hi`` at sample f: the joints
    of rows k0[f] and k1[f] blended by w[f] (``(1 - w) x0 + w x1``); False where the
    sample is absent (k0 < 0) or a coordinate is not finite."""
    r0, r1 = k0[f], k1[f]
    if r0 < 0:
        return False
    u = w[f]
    v = 1.0 - u
    ok = True
    for i in range(len(ia)):
        for k in range(3):
            a = v * joints[r0, ia[i], k] + u * joints[r1, ia[i], k]
            b = v * joints[r0, ib[i], k] + u * joints[r1, ib[i], k]
            if not (math.isfinite(a) and math.isfinite(b)):
                ok = False
            pa[i, k] = a
            pb[i, k] = b
            lo[i, k] = a if a < b else b
            hi[i, k] = b if a < b else a
    return ok


@inline_kernel
def _box_gap(lo, hi, i, blo, bhi):  # pragma: no cover
    """The distance of box i of ``lo``/``hi`` (B, 3) from the box ``blo``/``bhi`` (3,)."""
    q = 0.0
    for k in range(3):
        g0 = blo[k] - hi[i, k]
        g1 = lo[i, k] - bhi[k]
        e = g0 if g0 > g1 else g1
        if e > 0.0:
            q += e * e
    return math.sqrt(q)


@kernel
def pair_clearances(xj, xk0, xk1, xw, xia, xib, xr, xt, xc,
                    yj, yk0, yk1, yw, yia, yib, yr, yt, yc, parts,
                    d_all, d_torso, by_part):  # pragma: no cover
    """Fill ``d_all`` (M,), ``d_torso`` (M,) and, with ``parts``, ``by_part`` (M, C, C)
    (zeros on entry) with the clearance of two performers' capsules at M samples: any
    pair, torso pairs (``xt``, ``yt``), and the deepest overlap per part class pair
    (``xc``, ``yc``); NaN at a sample where either is absent or not finite, and for the
    torso where either has none. Each performer is given by its joints ``xj`` (F, J, 3)
    at some frames, the two rows ``xk0``, ``xk1`` (M,) and the weight ``xw`` (M,) of
    each sample's blend (row -1: absent), and the joints ``xia``, ``xib`` (B,) at the
    ends of each capsule of radius ``xr``.

    A capsule whose box lies farther from the other body's box than the closest pair so
    far is passed over whole; a pair, where its two boxes do."""
    m = len(xk0)
    nx, ny = len(xia), len(yia)
    pa, pb = np.empty((nx, 3)), np.empty((nx, 3))
    qa, qb = np.empty((ny, 3)), np.empty((ny, 3))
    lx, hx = np.empty((nx, 3)), np.empty((nx, 3))
    ly, hy = np.empty((ny, 3)), np.empty((ny, 3))
    bxl, bxh = np.empty(3), np.empty(3)
    byl, byh = np.empty(3), np.empty(3)
    gx, gy = np.empty(nx), np.empty(ny)
    has_t = xt.any() and yt.any()
    rx_max = xr.max() if nx else 0.0
    ry_max = yr.max() if ny else 0.0
    pi, pj, ti, tj = -1, -1, -1, -1
    inf = np.inf
    for f in range(m):
        ok_x = _capsules_at(xj, xk0, xk1, xw, f, xia, xib, pa, pb, lx, hx)
        ok_y = _capsules_at(yj, yk0, yk1, yw, f, yia, yib, qa, qb, ly, hy)
        if not (ok_x and ok_y) or nx == 0 or ny == 0:
            d_all[f] = np.nan
            d_torso[f] = np.nan
            continue
        for k in range(3):              # each body's box of its segments
            bxl[k], bxh[k], byl[k], byh[k] = inf, -inf, inf, -inf
            for i in range(nx):
                bxl[k] = min(bxl[k], lx[i, k])
                bxh[k] = max(bxh[k], hx[i, k])
            for j in range(ny):
                byl[k] = min(byl[k], ly[j, k])
                byh[k] = max(byh[k], hy[j, k])
        # a capsule's clearance to any of the other's is at least its segment's box's
        # distance from the other's box less its radius and the other's largest; less a
        # nanometre: a bound as tight as the distance stays below it
        for i in range(nx):
            gx[i] = _box_gap(lx, hx, i, byl, byh) - xr[i] - ry_max - 1e-9
        for j in range(ny):
            gy[j] = _box_gap(ly, hy, j, bxl, bxh) - yr[j] - rx_max - 1e-9
        best = inf
        best_t = inf
        if pi >= 0:                      # the closest pairs of the sample before
            best = _distance_at(pa, pb, qa, qb, pi, pj) - (xr[pi] + yr[pj])
        if ti >= 0:
            best_t = _distance_at(pa, pb, qa, qb, ti, tj) - (xr[ti] + yr[tj])
            if best_t < best:
                best = best_t
        for i in range(nx):
            ti_x = has_t and xt[i]
            if gx[i] > best and not (parts and gx[i] < 0.0) and not (ti_x and gx[i] <= best_t):
                continue
            for j in range(ny):
                torso = ti_x and yt[j]
                if gy[j] > best and not (parts and gy[j] < 0.0) \
                        and not (torso and gy[j] <= best_t):
                    continue
                rad = xr[i] + yr[j]
                q = 0.0
                for k in range(3):
                    g0 = ly[j, k] - hx[i, k]
                    g1 = lx[i, k] - hy[j, k]
                    e = g0 if g0 > g1 else g1
                    if e > 0.0:
                        q += e * e
                gap = math.sqrt(q) - rad - 1e-9
                if gap > best and not (parts and gap < 0.0) and not (torso and gap <= best_t):
                    continue
                d = _distance_at(pa, pb, qa, qb, i, j) - rad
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
