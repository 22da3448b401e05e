"""The broad phase on the floor (method/broad.py) and the crowd's clearance report: no pair
that comes near is ever left out, and on the pairs that came near the report is the
exhaustive one (docs/method.md, "A crowd")."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import broad
from kinesync.method import clearance as cl
from kinesync.timeline import interp_frames, source_frames_at

from .test_clearance import _capsule, _solver


def _layout(seed: int, n_perf: int, spread: float):
    """Random performers: own frame times (a start, a rate, a length), a random walk of
    centres on the floor and a reach per frame."""
    rng = np.random.default_rng(seed)
    times, centres, reach = [], [], []
    for _ in range(n_perf):
        n = int(rng.integers(2, 40))
        start = rng.uniform(0.0, 3.0)
        steps = rng.uniform(0.01, 0.3, n - 1)
        times.append(start + np.r_[0.0, np.cumsum(steps)])
        walk = rng.normal(scale=0.3, size=(n, 2)).cumsum(axis=0)
        centres.append(rng.uniform(-spread, spread, 2) + walk)
        reach.append(rng.uniform(0.05, 0.8, n))
    return times, centres, reach


def _gap_at(times, centres, reach, i, j, t):
    """The discs' gap of i and j at instants t (NaN where either does not play): a blend
    of two frames is a disc whose centre and reach are the blends of theirs (every point
    of a blend of two bodies is the blend of a point of each)."""
    out = []
    for p in (i, j):
        s = source_frames_at(times[p], t)
        out.append((interp_frames(centres[p], s), interp_frames(reach[p], s)))
    (ci, ri), (cj, rj) = out
    return np.linalg.norm(ci - cj, axis=1) - ri - rj


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 9), st.floats(0.5, 6.0),
       st.floats(0.0, 1.0), st.sampled_from([0.1, 0.5, 2.0]))
def test_the_broad_phase_never_misses_a_pair_that_comes_near(seed, n_perf, spread, margin,
                                                             window_s):
    """At any instant (every frame time of either and random instants between), two discs
    nearer than the margin belong to a pair the broad phase keeps, in a window it keeps."""
    times, centres, reach = _layout(seed, n_perf, spread)
    near = broad.near(times, centres, reach, margin, window_s)
    kept = set(near.pairs())
    rng = np.random.default_rng(seed + 1)
    for i in range(n_perf):
        for j in range(i + 1, n_perf):
            t = np.unique(np.r_[times[i], times[j], rng.uniform(0.0, 12.0, 200)])
            gap = _gap_at(times, centres, reach, i, j, t)
            close = np.nan_to_num(gap, nan=np.inf) < margin
            if close.any():
                assert (i, j) in kept
                assert near.instants(i, j, t)[close].all()


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 7), st.floats(0.5, 6.0))
def test_the_discs_at_the_instants_are_the_least_gap_of_each_pair(seed, n_perf, spread):
    """``sample_gaps`` is, per pair, the least over the instants where both play of the
    gap of their blended discs (the test's own blend of centres and reaches): +inf for a
    pair that never plays together, and never above the exhaustive clearance of random
    bodies around those centres."""
    times, centres, reach = _layout(seed, n_perf, spread)
    rng = np.random.default_rng(seed + 3)
    t = np.unique(np.r_[np.concatenate(times), rng.uniform(-1.0, 12.0, 150)])
    pairs = cl.pair_names([str(k) for k in range(n_perf)])
    pi, pj = np.array(pairs).T
    got = broad.sample_gaps(times, centres, reach, t, pi, pj)
    for k, (i, j) in enumerate(pairs):
        gap = _gap_at(times, centres, reach, i, j, t)
        want = np.nanmin(gap) if np.isfinite(gap).any() else np.inf
        assert got[k] == (np.inf if want == np.inf else np.float64(want)) or \
            abs(got[k] - want) < 1e-12
    # a body inside its discs: the capsule measure never comes under the bound
    bodies = [_bodies(rng, len(tt), c) for tt, c in zip(times, centres, strict=True)]
    figs = [cl.Figure.of(b, 1) for b in bodies]
    g = [0, 2]
    got = broad.sample_gaps(times, [f.centre[:, g] for f in figs],
                            [f.reach[:, 0] for f in figs], t, pi, pj)
    for k, (i, j) in enumerate(pairs):
        d, _ = cl.clearances(cl.figure_at_times(figs[i], times[i], t),
                             cl.figure_at_times(figs[j], times[j], t))
        fin = d[np.isfinite(d)]
        if fin.size:
            assert got[k] <= fin.min() + 1e-9
        else:
            assert got[k] == np.inf


def test_sweep_and_prune_is_the_box_test_of_every_pair():
    """The sweep gives exactly the pairs (and windows) whose boxes meet: the same as testing
    every pair of boxes in every window."""
    rng = np.random.default_rng(3)
    boxes = np.full((6, 30, 4), np.nan)
    lo = rng.uniform(-10, 10, size=(6, 30, 2))
    size = rng.uniform(0.1, 3.0, size=(6, 30, 2))
    boxes[..., 0], boxes[..., 1] = lo[..., 0], lo[..., 0] + size[..., 0]
    boxes[..., 2], boxes[..., 3] = lo[..., 1], lo[..., 1] + size[..., 1]
    boxes[rng.random((6, 30)) < 0.2] = np.nan          # some do not play in some windows
    for margin in (0.0, 0.7):
        w, i, j = broad.sweep_and_prune(boxes, margin)
        got = set(zip(w.tolist(), i.tolist(), j.tolist(), strict=True))
        want = set()
        for ww in range(6):
            for a in range(30):
                for b in range(a + 1, 30):
                    x, y = boxes[ww, a], boxes[ww, b]
                    if np.isnan(x).any() or np.isnan(y).any():
                        continue
                    if (x[0] <= y[1] + margin and y[0] <= x[1] + margin
                            and x[2] <= y[3] + margin and y[2] <= x[3] + margin):
                        want.add((ww, a, b))
        assert got == want and len(w) == len(got)


def _bodies(rng: np.random.Generator, n: int, centre: np.ndarray) -> cl.Bodies:
    """A random body of capsules around a moving centre (some counted as torso)."""
    b = int(rng.integers(1, 6))
    off = rng.uniform(-0.4, 0.4, size=(b, 3)) + np.array([0.0, 1.0, 0.0])
    c = np.zeros((n, 3))
    c[:, [0, 2]] = centre
    a = c[:, None] + off[None] + rng.normal(scale=0.05, size=(n, b, 3))
    e = a + rng.normal(scale=0.25, size=(b, 3))[None]
    torso = rng.random(b) < 0.5
    torso[0] = True
    return cl.Bodies(a, e, rng.uniform(0.03, 0.15, b), torso,
                     tuple("torso" if t else "forearm" for t in torso))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 7), st.floats(0.5, 4.0))
def test_a_crowd_s_report_is_the_exhaustive_report_on_the_pairs_that_came_near(
        seed, n_perf, spread):
    """Random bodies in a random layout: the report with the broad phase holds exactly the
    exhaustive report's numbers on every pair it measures, every pair the exhaustive
    measure finds within ``near_m`` (overlaps included) is among them, and the others are
    named in ``never_near``."""
    times, centres, _ = _layout(seed, n_perf, spread)
    rng = np.random.default_rng(seed + 2)
    bodies = [_bodies(rng, len(t), c) for t, c in zip(times, centres, strict=True)]
    names = [f"P{i}" for i in range(n_perf)]
    keys = np.array([0.0, 1.0, 2.5])
    params = cl.ClearanceParams()
    crowd = cl.measure(names, bodies, times, keys, 30.0, params)
    every = cl.measure(names, bodies, times, keys, 30.0, params, exhaustive=True)
    assert set(crowd["pairs"]) | set(crowd["never_near"]) == set(every["pairs"])
    assert not set(crowd["pairs"]) & set(crowd["never_near"])
    for key, pair in every["pairs"].items():
        if key in crowd["pairs"]:
            assert crowd["pairs"][key] == pair
        else:
            assert pair["min_distance_m"] is None or pair["min_distance_m"] >= cl.NEAR_M
    rest = {k: v for k, v in crowd.items() if k not in ("pairs", "never_near")}
    assert rest == {k: v for k, v in every.items() if k not in ("pairs", "never_near")}


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.floats(3.0, 20.0))
def test_performers_far_away_change_nothing_in_the_pull(seed, n_far, far):
    """Two performers that walk through each other are pulled apart the same with a crowd
    far away as alone, bit for bit (the broad phase leaves the crowd's pairs out), and the
    crowd is not touched."""
    rng = np.random.default_rng(seed)
    n, fps = 61, 30.0
    t = np.linspace(0.0, 1.0, n)[:, None]
    paths = [np.hstack([-1.0 + 2.0 * t, 0.05 + 0 * t]), np.hstack([1.0 - 2.0 * t, 0 * t])]
    for k in range(n_far):                 # a line of walkers, `far` metres away and more
        y0 = far + 2.0 * k
        paths.append(np.hstack([rng.uniform(-1, 1) + 0.5 * t, y0 + 0 * t]))
    roots = [np.stack([x[:, 0], np.full(n, 1.0), x[:, 1]], axis=1) for x in paths]
    keys = [np.array([0, n - 1])] * len(paths)
    times = [np.arange(n) / fps] * len(paths)
    zero = [np.zeros((n, 3)) for _ in paths]
    bodies = [_capsule(x) for x in paths]
    names = tuple(f"P{i}" for i in range(len(paths)))
    alone, ap2 = cl.keep_apart(names[:2], bodies[:2], times[:2], keys[:2], zero[:2],
                               _solver(roots[:2], keys[:2], fps), up=1)
    crowd, apn = cl.keep_apart(names, bodies, times, keys, zero,
                               _solver(roots, keys, fps), up=1)
    assert ap2.pulled["P0"] > 0
    for a, b in zip(alone, crowd[:2], strict=True):
        assert np.array_equal(a, b)
    assert all(not d.any() for d in crowd[2:])
    assert apn.left_m == ap2.left_m and apn.iterations == ap2.iterations
    assert set(apn.keyframe_depth_m) == {"P0|P1"}     # the pairs that came near


def test_the_pairs_measured_on_threads_are_the_report_of_one_thread(monkeypatch):
    """A crowd's pairs measured on threads give the report of the calling thread alone,
    key for key and number for number (the rows are built in pair order)."""
    times, centres, _ = _layout(11, 9, 1.0)
    rng = np.random.default_rng(12)
    bodies = [_bodies(rng, len(t), c) for t, c in zip(times, centres, strict=True)]
    names = [f"P{i}" for i in range(9)]
    keys = np.array([0.0, 1.0, 2.5])
    params = cl.ClearanceParams()
    monkeypatch.setattr(cl, "PAIR_THREADS_FROM", 10**12)
    alone = cl.measure(names, bodies, times, keys, 30.0, params)
    monkeypatch.setattr(cl, "PAIR_THREADS_FROM", 0)
    monkeypatch.setattr(cl, "PAIR_THREADS", 3)
    threads = cl.measure(names, bodies, times, keys, 30.0, params)
    assert len(alone["pairs"]) >= 4
    assert list(threads["pairs"]) == list(alone["pairs"]) and threads == alone
