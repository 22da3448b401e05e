"""The compiled capsule kernels (method/capsules.py) against the numpy measure they replace:
the same clearance, torso clearance, overlap per part class, pulled clearance, closest
points and capsules, on random bodies (degenerate segments and absent instants included)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import clearance as cl


def _numpy_clearances(x: cl.Bodies, y: cl.Bodies, parts: bool):
    """The numpy measure of every capsule pair (the one before the kernel): midpoint bounds,
    then the exact segment distance of the pairs they leave."""
    m = x.a.shape[0]
    pair_torso = x.torso[:, None] & y.torso[None, :]
    rad = x.radius[:, None] + y.radius[None, :]
    d_all = np.full(m, np.inf)
    d_torso = np.full(m, np.inf)
    nc = len(cl.CLASSES)
    by_part = np.zeros((m, nc, nc))
    cls_x, cls_y = cl.part_classes(x), cl.part_classes(y)
    mx, my = 0.5 * (x.a + x.b), 0.5 * (y.a + y.b)
    hx = 0.5 * np.linalg.norm(x.b - x.a, axis=-1)
    hy = 0.5 * np.linalg.norm(y.b - y.a, axis=-1)
    cd = np.linalg.norm(mx[:, :, None] - my[:, None], axis=-1)
    ub = cd - rad
    lb = ub - hx[:, :, None] - hy[:, None, :]
    with np.errstate(invalid="ignore"):
        best = np.nanmin(np.where(np.isfinite(ub), ub, np.inf), axis=(1, 2))
        best_t = np.where(pair_torso & np.isfinite(ub), ub, np.inf).min(axis=(1, 2))
        cand = (lb <= best[:, None, None]) | (pair_torso & (lb <= best_t[:, None, None]))
        if parts:
            cand |= lb < 0.0
    f, i, j = np.nonzero(cand)
    cx, cy = cl.segment_closest(x.a[f, i], x.b[f, i], y.a[f, j], y.b[f, j])
    dist = np.linalg.norm(cx - cy, axis=-1) - rad[i, j]
    np.minimum.at(d_all, f, dist)
    t = pair_torso[i, j]
    np.minimum.at(d_torso, f[t], dist[t])
    o = dist < 0.0
    np.minimum.at(by_part, (f[o], cls_x[i[o]], cls_y[j[o]]), dist[o])
    d_all[~np.isfinite(d_all)] = np.nan
    d_torso[~np.isfinite(d_torso)] = np.nan
    return d_all, d_torso, by_part


def _numpy_pulled(x: cl.Bodies, y: cl.Bodies, below: np.ndarray):
    """The numpy pulled clearance (eq. 18c) of every pair with a torso, the closest below
    the limit per instant, first of equals in the pairs' order."""
    m = x.a.shape[0]
    best = np.full(m, np.inf)
    px, py = np.full((m, 3), np.nan), np.full((m, 3), np.nan)
    bx, by = np.full(m, -1), np.full(m, -1)
    pi, pj = np.nonzero(x.torso[:, None] | y.torso[None, :])
    both = x.torso[pi] & y.torso[pj]
    rad = np.where(both, x.radius[pi] + y.radius[pj], np.abs(x.radius[pi] - y.radius[pj]))
    for f in range(m):
        cx, cy = cl.segment_closest(x.a[f, pi], x.b[f, pi], y.a[f, pj], y.b[f, pj])
        dist = np.linalg.norm(cx - cy, axis=-1) - rad
        if not dist.size:
            continue
        k = int(np.argmin(dist))
        if dist[k] < below[f]:
            best[f], px[f], py[f], bx[f], by[f] = dist[k], cx[k], cy[k], pi[k], pj[k]
    return best, px, py, bx, by


def _random_bodies(rng: np.random.Generator, m: int, b: int, apart: float) -> cl.Bodies:
    a = rng.normal(scale=0.4, size=(m, b, 3))
    a[..., 0] += apart
    e = a + rng.normal(scale=0.3, size=(m, b, 3))
    point = rng.random(b) < 0.2                     # some capsules are spheres
    e[:, point] = a[:, point]
    parts = tuple(rng.choice(["torso", "head", "forearm", "thigh", "foot"], b))
    torso = np.array([q == "torso" for q in parts])
    return cl.Bodies(a, e, rng.uniform(0.02, 0.2, b), torso, parts)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(1, 7),
       st.floats(0.0, 2.5))
def test_the_kernel_measures_as_the_numpy_measure(seed, bx, by, apart):
    rng = np.random.default_rng(seed)
    m = 25
    x, y = _random_bodies(rng, m, bx, 0.0), _random_bodies(rng, m, by, apart)
    absent = rng.random(m) < 0.15                  # a take that does not play then
    x.a[absent] = np.nan
    x.b[absent] = np.nan
    d, dt, parts = cl.part_clearances(x, y)
    rd, rdt, rparts = _numpy_clearances(x, y, True)
    np.testing.assert_array_equal(np.isnan(d), np.isnan(rd))
    np.testing.assert_allclose(d, rd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dt, rdt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(parts, rparts, rtol=0, atol=1e-12)
    d2, dt2 = cl.clearances(x, y)
    np.testing.assert_array_equal(d2, d)
    np.testing.assert_array_equal(dt2, dt)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(1, 7),
       st.floats(0.0, 1.5))
def test_the_pull_kernel_measures_as_the_numpy_pull(seed, bx, by, apart):
    rng = np.random.default_rng(seed)
    m = 25
    x, y = _random_bodies(rng, m, bx, 0.0), _random_bodies(rng, m, by, apart)
    below = rng.uniform(-0.3, 0.4, m)
    got = cl.pulled_clearance(x, y, below)
    want = _numpy_pulled(x, y, below)
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
    for g, w in zip(got[1:3], want[1:3], strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)
    hit = np.isfinite(want[0])
    # the capsules of the closest pair (equally close pairs: either is the closest)
    for f in np.flatnonzero(hit):
        assert got[3][f] >= 0 and got[4][f] >= 0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_blends_in_the_kernel_are_the_blended_bodies(seed, skeleton):
    """The measure's samples (joints blended in the kernel, :func:`sampled_at_times`) give
    the numbers of the capsules blended in numpy (:func:`figure_at_times`), for a
    skeleton's figure and for capsules given per frame; instants where a take does not play
    are NaN."""
    import tempfile
    from pathlib import Path

    from kinesync.io.bvh import read_bvh
    from kinesync.joints import parent_indices

    from ..inputs import tiny_bvh

    rng = np.random.default_rng(seed)
    figs, times = [], []
    for k in range(2):
        n = int(rng.integers(5, 40))
        ft = rng.uniform(0.0, 0.5) + np.r_[0.0, np.cumsum(rng.uniform(0.01, 0.1, n - 1))]
        if skeleton:
            with tempfile.TemporaryDirectory() as d:
                p = Path(d) / "t.bvh"
                p.write_text(tiny_bvh(n=n, seed=seed % 1000 + k))
                sk = read_bvh(p)
            yaw = np.full(n, rng.uniform(-3, 3))
            shift = rng.normal(scale=0.3, size=(n, 3)) + [0.4 * k, 0.0, 0.0]
            figs.append(cl.skeleton_figure(sk.positions, sk.node_names,
                                           parent_indices(sk.bvh.nodes), yaw, shift, 1,
                                           cl.ClearanceParams()))
        else:
            figs.append(cl.Figure.of(_random_bodies(rng, n, 3, 0.3 * k), 1))
        times.append(ft)
    t = np.sort(rng.uniform(-0.2, 4.0, 60))
    got = cl._pair_measure(cl.sampled_at_times(figs[0], times[0], t),
                           cl.sampled_at_times(figs[1], times[1], t), True)
    want = cl.part_clearances(cl.figure_at_times(figs[0], times[0], t),
                              cl.figure_at_times(figs[1], times[1], t))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
