"""The broad phase on the floor (beyond the paper; docs/method.md, "A crowd"): which pairs of
performers can come within a distance of each other, and when, without looking at any pair
that cannot.

Every performer is a disc on the floor per source frame: a centre that moves with its root
and the horizontal reach within which all its capsules lie (``clearance.Figure``). The
output clock is cut into windows of ``window_s`` seconds; in each window a performer's box is
the box of its discs over the frames that play in it (with the frame just before and just
after: any instant in the window lies between two of them, and a blend of two frames lies
in their box). Sweep and prune (Baraff 1992; Cohen et al., I-COLLIDE 1995) over the boxes
of all windows at once: sorted by window and by their low edge on the first ground axis,
each box meets only the boxes whose low edge lies before its high edge in the same window,
which one ``searchsorted`` finds; those pairs are kept where the boxes meet on the second
axis too. The cost grows with the boxes and the pairs that meet, not with the square of
the performers.

Conservative by construction: two performers whose bodies come within ``margin`` of each
other at some instant have boxes within ``margin`` in that instant's window (the box
holds every disc, the disc every capsule), so a pair left out never comes that near.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: The length of a window of the output clock (s): short enough that a walking performer's
#: box stays near its body (1.5 m/s moves 0.75 m), long enough that the boxes stay few.
WINDOW_S = 0.5


@dataclass(frozen=True)
class Near:
    """The pairs (i < j) of performers whose boxes came within the margin in some window:
    ``i``, ``j`` (K,) one row per pair and window, ``window`` (K,) that window's index
    (sorted by pair, then window), ``t0`` and ``window_s`` the windows' clock (window w is
    [t0 + w window_s, t0 + (w + 1) window_s])."""

    i: np.ndarray
    j: np.ndarray
    window: np.ndarray
    t0: float
    window_s: float

    def pairs(self) -> list[tuple[int, int]]:
        """The pairs that came near, each once, in order."""
        if not self.i.size:
            return []
        key = np.unique(np.stack([self.i, self.j], axis=1), axis=0)
        return [(int(a), int(b)) for a, b in key]

    def span(self, i: int, j: int) -> np.ndarray:
        """The windows in which the pair (i < j) came near (sorted)."""
        sel = (self.i == i) & (self.j == j)
        return self.window[sel]

    def instants(self, i: int, j: int, t: np.ndarray) -> np.ndarray:
        """(M,) which output instants ``t`` fall in a window where the pair came near (an
        instant on a window's edge belongs to both windows)."""
        w = self.span(i, j)
        out = np.zeros(len(t), dtype=bool)
        if not w.size:
            return out
        u = (np.asarray(t, dtype=float) - self.t0) / self.window_s
        lo = np.clip(np.floor(u).astype(np.int64), 0, None)
        hi = np.clip(np.ceil(u).astype(np.int64) - 1, 0, None)
        return np.isin(lo, w) | np.isin(hi, w)


def window_edges(frame_times: Sequence[np.ndarray], window_s: float = WINDOW_S
                 ) -> np.ndarray:
    """The edges (W + 1,) of the windows of ``window_s`` seconds that cover every
    performer's frames (their output times ``frame_times``), from the earliest."""
    t0 = min(float(ft[0]) for ft in frame_times)
    t1 = max(float(ft[-1]) for ft in frame_times)
    n_w = max(1, int(np.ceil((t1 - t0) / window_s + 1e-9)))
    return t0 + window_s * np.arange(n_w + 1)


def performer_boxes(frame_times: np.ndarray, centre: np.ndarray, reach: np.ndarray,
                    edges: np.ndarray) -> np.ndarray:
    """One performer's box (W, 4) in every window between ``edges`` (W + 1,): low and high
    on the first ground axis, low and high on the second, of its discs (``centre`` (N, 2)
    on the two ground axes, ``reach`` (N,)) over the source frames that play in the window
    (output times ``frame_times`` (N,), increasing), the frame before and the frame after
    included; NaN where it does not play."""
    ft = np.asarray(frame_times, dtype=float)
    n = len(ft)
    out = np.full((len(edges) - 1, 4), np.nan)
    r = np.where(np.isfinite(reach), reach, 0.0)
    # the frames of window w: from the last at or before its start to the first at or
    # after its end (the instants between them are blends of two of these)
    lo = np.clip(np.searchsorted(ft, edges[:-1], side="right") - 1, 0, n - 1)
    hi = np.clip(np.searchsorted(ft, edges[1:], side="left"), 0, n - 1)
    live = (edges[1:] >= ft[0]) & (edges[:-1] <= ft[-1])
    if not live.any():
        return out
    lo, hi = lo[live], hi[live]
    c = np.asarray(centre, dtype=float)
    ext = np.stack([c[:, 0] - r, -(c[:, 0] + r), c[:, 1] - r, -(c[:, 1] + r)], axis=1)
    ext = np.vstack([ext, np.full((1, 4), np.inf)])        # reduceat's end for the last
    idx = np.stack([lo, hi + 1], axis=1).ravel()
    low = np.minimum.reduceat(ext, idx, axis=0)[::2]       # [lo, hi] inclusive, per window
    out[live] = low * np.array([1.0, -1.0, 1.0, -1.0])
    return out


def window_boxes(frame_times: Sequence[np.ndarray], centres: Sequence[np.ndarray],
                 reach: Sequence[np.ndarray], window_s: float = WINDOW_S
                 ) -> tuple[np.ndarray, float]:
    """The box (W, P, 4) of every performer in every window (:func:`performer_boxes`)
    and the windows' start t0."""
    edges = window_edges(frame_times, window_s)
    boxes = np.stack([performer_boxes(ft, c, r, edges)
                      for ft, c, r in zip(frame_times, centres, reach, strict=True)], axis=1)
    return boxes, float(edges[0])


def sweep_and_prune(boxes: np.ndarray, margin: float = 0.0) -> tuple[np.ndarray, ...]:
    """The overlapping boxes of ``boxes`` (W, P, 4) within each window: (window, i, j) (K,)
    with i < j, where box i and box j are less than ``margin`` apart on both ground axes;
    rows of NaN are left out. Sort and sweep on the first axis (one ``searchsorted`` for
    every box), then the test on the second."""
    n_w, n_p = boxes.shape[:2]
    w, p = np.nonzero(np.isfinite(boxes[..., 0]))
    if w.size < 2:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    b = boxes[w, p]
    # one increasing key over all windows: the window, then the low edge within it
    lo_x = b[:, 0]
    base = float(np.min(lo_x))
    span = float(np.max(b[:, 1]) - base) + margin + 1.0
    key = w * span + (lo_x - base)
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    high = w[order] * span + (b[order, 1] - base) + margin
    # box k of the sorted order meets boxes k+1 .. end[k]-1 on the first axis
    end = np.searchsorted(key_s, high, side="right")
    count = np.maximum(end - np.arange(len(order)) - 1, 0)
    total = int(count.sum())
    if total == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    first = np.repeat(np.arange(len(order)), count)
    step = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    second = first + 1 + step
    ka, kb = order[first], order[second]
    ba, bb = b[ka], b[kb]
    meet = (bb[:, 2] <= ba[:, 3] + margin) & (ba[:, 2] <= bb[:, 3] + margin) \
        & (bb[:, 0] <= ba[:, 1] + margin) & (ba[:, 0] <= bb[:, 1] + margin)
    ka, kb = ka[meet], kb[meet]
    pa, pb = p[ka], p[kb]
    i, j = np.minimum(pa, pb), np.maximum(pa, pb)
    win = w[ka]
    order2 = np.lexsort((win, j, i))
    return win[order2].astype(np.int64), i[order2].astype(np.int64), j[order2].astype(np.int64)


def near(frame_times: Sequence[np.ndarray], centres: Sequence[np.ndarray],
         reach: Sequence[np.ndarray], margin: float = 0.0,
         window_s: float = WINDOW_S) -> Near:
    """The pairs of performers that may come within ``margin`` of each other, and the
    windows where they may (:func:`window_boxes`, :func:`sweep_and_prune`)."""
    boxes, t0 = window_boxes(frame_times, centres, reach, window_s)
    w, i, j = sweep_and_prune(boxes, margin)
    return Near(i=i, j=j, window=w, t0=t0, window_s=window_s)


def sample_gaps(frame_times: Sequence[np.ndarray], centres: Sequence[np.ndarray],
                reach: Sequence[np.ndarray], t: np.ndarray, i: np.ndarray, j: np.ndarray
                ) -> np.ndarray:
    """A lower bound (K,) of the clearance of each pair ``(i[k], j[k])`` over the output
    instants ``t`` where both play: the least, over those instants, of the distance of
    their discs on the floor (centre ``centres[p]`` (N, 2) and ``reach[p]`` (N,) per
    source frame, at output times ``frame_times[p]``), each disc blended between the two
    source frames around the instant as the capsules are. A blend of two frames' points
    lies within the blend of their discs (the distance to the blended centre is at most
    the blend of the distances), and the distance on the floor is at most the distance,
    so the bodies are never nearer than this. +inf where the two never play together;
    -inf where a disc is not finite at an instant both play (nothing is left out)."""
    from ..timeline import source_frames_at

    tt = np.asarray(t, dtype=float)
    n_p = len(frame_times)
    c_s = np.full((n_p, len(tt), 2), np.nan)
    r_s = np.full((n_p, len(tt)), np.nan)
    live = np.zeros((n_p, len(tt)), dtype=bool)
    need = np.unique(np.concatenate([np.asarray(i), np.asarray(j)]).astype(np.intp))
    for p in need.tolist():        # one pass per performer of a pair (whole arrays)
        ft = np.asarray(frame_times[p], dtype=float)
        s = source_frames_at(ft, tt)
        ok = np.isfinite(s)
        sc = np.clip(np.where(ok, s, 0.0), 0, len(ft) - 1)
        i0 = np.floor(sc).astype(np.intp)
        i1 = np.minimum(i0 + 1, len(ft) - 1)
        w = sc - i0
        c = np.asarray(centres[p], dtype=float)
        r = np.asarray(reach[p], dtype=float)
        c_s[p] = (1.0 - w)[:, None] * c[i0] + w[:, None] * c[i1]
        r_s[p] = (1.0 - w) * r[i0] + w * r[i1]
        live[p] = ok
    ii, jj = np.asarray(i, dtype=np.intp), np.asarray(j, dtype=np.intp)
    d = np.hypot(*(c_s[ii] - c_s[jj]).transpose(2, 0, 1)) - r_s[ii] - r_s[jj]   # (K, M)
    both = live[ii] & live[jj]
    d = np.where(np.isnan(d), -np.inf, d)
    return np.where(both, d, np.inf).min(axis=1, initial=np.inf)
