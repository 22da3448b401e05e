"""Clearance between performers (beyond the paper; docs/method.md, "Clearance").

Bodies are capsules: a segment and a radius. A skeleton has one capsule per bone (from a
joint to its child), its radius set by the body part that :func:`part_of` reads from the
joint names (torso 13 cm, head 10 cm, upper arms and thighs 6 cm, forearms and shins 5 cm,
hands and feet 4 cm; overridable with ``[clearance] radii``). A 3D video without a skeleton
is one upright capsule on its root (``radii.mesh``, 25 cm: the cylinder a standing person
with arms at the sides fits in), counted as torso. The clearance of two capsules is the
distance of their segments minus both radii; of two performers at an instant, the smallest
over their capsule pairs; its negative part is the depth of the overlap.

:func:`keep_apart` is the path solve's non-penetration term (eq. 18-19 in docs/method.md):
an outer loop over the exact banded solve of eq. 8 that adds, where two torsos would
overlap deeper than their keyframes make them, a quadratic pull of each root apart.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..geometry import ground_axes

#: The body parts and their default capsule radii (metres).
RADII: dict[str, float] = {"torso": 0.13, "head": 0.10, "upper_arm": 0.06, "forearm": 0.05,
                           "hand": 0.04, "thigh": 0.06, "shin": 0.05, "foot": 0.04,
                           "mesh": 0.25}
#: Overlap depth (m) from which the report warns (``[clearance] warn_depth``).
WARN_DEPTH = 0.05
#: Torso overlap (m) the path pull tolerates (``[clearance] contact``): capsules stand in
#: for soft bodies and clothing (two 13 cm torso capsules 4 cm deep are chests pressed
#: together; bench/real_pairs.py).
CONTACT = 0.04
#: Overlaps shallower than this (m) are contact, not overlap, in the reported frame ranges.
TOUCH = 1e-3


@dataclass(frozen=True)
class ClearanceParams:
    """``radii`` per body part (m, :data:`RADII` for those not given), ``warn_depth`` and
    the torso overlap ``contact`` that the path's pull tolerates (m, :data:`CONTACT`)."""

    radii: dict[str, float] = field(default_factory=lambda: dict(RADII))
    warn_depth: float = WARN_DEPTH
    contact: float = CONTACT

    def radius(self, part: str) -> float:
        return float(self.radii.get(part, RADII[part]))


_FINGER = re.compile(r"finger|thumb|index|mid|ring|pinky", re.I)
_HAND = re.compile(r"hand|wrist", re.I)
_FOREARM = re.compile(r"forearm|lowerarm|elbow", re.I)
_HEAD = re.compile(r"head|neck|eye|skull|jaw", re.I)
_FOOT = re.compile(r"foot|ankle|toe", re.I)
_UPLEG = re.compile(r"upleg|upperleg|thigh|buttock", re.I)
_LEG = re.compile(r"leg|shin|knee|calf", re.I)
_CLAVICLE = re.compile(r"collar|clavicle|shoulder", re.I)
_ARM = re.compile(r"arm|shldr|shoulder", re.I)


def part_of(parent: str, child: str) -> str | None:
    """The body part of the bone from joint ``parent`` to ``child`` (an end site is named
    ``"EndSite" + parent``), or None for a finger bone beyond the hand (left out: the hand's
    own capsule covers it) and an eye's (inside the head's). Torso: hips, spine, chest,
    pelvis and the bones to the hips, collars and neck."""
    if _FINGER.search(parent) or re.search(r"eye", parent, re.I):
        return None
    if _HAND.search(parent) or _FINGER.search(child):
        return "hand"
    if _HAND.search(child):
        return "forearm"
    if _FOREARM.search(child):
        return "upper_arm"
    if _HEAD.search(parent):
        return "head"
    if _FOOT.search(parent):
        return "foot"
    if _FOOT.search(child):
        return "shin"
    if _UPLEG.search(child):
        return "torso"
    if _LEG.search(child):
        return "thigh"
    if _ARM.search(child) and _CLAVICLE.search(parent):
        return "upper_arm"     # the clavicle: limb-sized, outside the torso's capsules
    return "torso"


@dataclass(frozen=True)
class Bodies:
    """One performer's capsules per source frame, as placed before the path edit:
    ``a``, ``b`` (N, B, 3) segment ends (m), ``radius`` (B,), ``torso`` (B,) which count as
    torso, ``parts`` (B,) part names. A frame moves with the root's displacement."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    torso: np.ndarray
    parts: tuple[str, ...]

    def moved(self, displacement: np.ndarray) -> Bodies:
        d = np.asarray(displacement, dtype=float)[:, None, :]
        return Bodies(self.a + d, self.b + d, self.radius, self.torso, self.parts)


def bones(node_names: Sequence[str], parents: Sequence[int], params: ClearanceParams
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """The capsules of a skeleton: parent index, child index (B,), radius (B,) and part of
    each bone (:func:`part_of`); zero-length bones are kept (a sphere); a hand is one
    capsule, to its first finger other than the thumb."""
    pa, ch, parts = [], [], []
    hands: set[int] = set()
    for j, p in enumerate(parents):
        if p < 0:
            continue
        part = part_of(node_names[p], node_names[j])
        if part is None or (part == "hand" and p in hands):
            continue                      # one capsule per hand: the first finger's
        if part == "hand" and _HAND.search(node_names[p]) and "thumb" in node_names[j].lower():
            continue                      # not the thumb's (short, sideways)
        if part == "hand":
            hands.add(p)
        pa.append(p)
        ch.append(j)
        parts.append(part)
    rad = np.array([params.radius(q) for q in parts], dtype=float)
    return np.array(pa, dtype=np.intp), np.array(ch, dtype=np.intp), rad, tuple(parts)


def skeleton_bodies(positions: np.ndarray, node_names: Sequence[str], parents: Sequence[int],
                    yaw: np.ndarray, shift: np.ndarray, up: int, params: ClearanceParams,
                    torso_only: bool = False) -> Bodies:
    """Capsules on the bones of a skeleton whose joints ``positions`` (N, J, 3) land at
    ``R_up(yaw_i) x + shift_i`` (the Edit's transform, here without the path's
    displacement); ``torso_only``: the torso's capsules alone."""
    from ..geometry import yaw_matrices

    pa, ch, rad, parts = bones(node_names, parents, params)
    if torso_only:
        keep = [i for i, q in enumerate(parts) if q == "torso"]
        pa, ch, rad = np.asarray(pa)[keep], np.asarray(ch)[keep], np.asarray(rad)[keep]
        parts = tuple(parts[i] for i in keep)
    used, inv = np.unique(np.concatenate([pa, ch]).astype(np.int64), return_inverse=True)
    pos = np.asarray(positions, dtype=float)[:, used]          # only the bones' joints
    yaw = np.asarray(yaw, dtype=float)
    if len(yaw) and np.all(yaw == yaw[0]):                     # a rigid turn: one product
        world = pos @ yaw_matrices(yaw[:1], up)[0].T
    else:
        world = np.matmul(pos, yaw_matrices(yaw, up).transpose(0, 2, 1))
    world += np.asarray(shift, dtype=float)[:, None, :]
    torso = np.array([q == "torso" for q in parts], dtype=bool)
    ia, ib = inv[: len(pa)], inv[len(pa):]
    return Bodies(world[:, ia], world[:, ib], rad, torso, parts)


def column_bodies(root: np.ndarray, bottom: np.ndarray, up: int, params: ClearanceParams,
                  ) -> Bodies:
    """A 3D video without a skeleton: one upright capsule on the root's ground position
    from its lowest point to as far above the root (``radii.mesh``), counted as torso."""
    r = params.radius("mesh")
    a = np.asarray(root, dtype=float).copy()
    b = a.copy()
    lo = np.asarray(bottom, dtype=float)
    top = np.maximum(2.0 * a[:, up] - lo - r, lo + r)
    a[:, up] = np.minimum(lo + r, top)
    b[:, up] = top
    return Bodies(a[:, None], b[:, None], np.array([r]), np.array([True]), ("mesh",))


def at_times(bodies: Bodies, frame_times: np.ndarray, t: np.ndarray) -> Bodies:
    """The capsules at output times ``t`` (M,) of a performer whose source frames play at
    ``frame_times`` (linear between frames; NaN where the take does not play)."""
    from ..timeline import interp_frames, source_frames_at

    s = source_frames_at(np.asarray(frame_times, dtype=float), np.asarray(t, dtype=float))
    return Bodies(interp_frames(bodies.a, s), interp_frames(bodies.b, s), bodies.radius,
                  bodies.torso, bodies.parts)


def segment_closest(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of segments p1-q1 and p2-q2 (..., 3), broadcast (Ericson, Real-Time
    Collision Detection, 5.1.9), degenerate segments included."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1)
    e = (d2 * d2).sum(-1)
    f = (d2 * r).sum(-1)
    c = (d1 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    eps = 1e-12
    a_ok, e_ok = a > eps, e > eps
    sa = np.where(a_ok, a, 1.0)
    se = np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e)
                                                                / np.where(denom > 0, denom, 1.0),
                                                                0.0, 1.0), 0.0)
    t = (b * s + f) / se
    s = np.where(t < 0.0, np.clip(-c / sa, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / sa, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # one segment a point
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / sa, 0.0, 1.0), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / se, 0.0, 1.0), t))
    return p1 + s[..., None] * d1, p2 + t[..., None] * d2


def clearance(x: Bodies, y: Bodies, torso_only: bool = False, *, bounded: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clearance (M,) of two performers' capsules at the same M instants (m, negative:
    overlap depth), with the closest points on x and on y (M, 3) of the closest pair;
    NaN where either is absent. ``torso_only``: torso capsules against torso capsules.
    ``bounded``: at the instants where the two sets' bounding boxes (grown by the largest
    radius) are apart, the boxes' gap instead, a lower bound of the clearance, with no
    closest points (what the path's pull needs: no overlap can be there)."""
    ix = np.flatnonzero(x.torso) if torso_only else np.arange(len(x.radius))
    iy = np.flatnonzero(y.torso) if torso_only else np.arange(len(y.radius))
    m = x.a.shape[0]
    best = np.full(m, np.inf)
    px = np.full((m, 3), np.nan)
    py = np.full((m, 3), np.nan)
    if ix.size == 0 or iy.size == 0:
        return np.full(m, np.nan), px, py
    rows = np.arange(m)
    if bounded:
        def box(b: Bodies, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            r = float(b.radius[i].max())
            ends = np.concatenate([b.a[:, i], b.b[:, i]], axis=1)          # (M, 2B, 3)
            return ends.min(axis=1) - r, ends.max(axis=1) + r

        (lx, hx), (ly, hy) = box(x, ix), box(y, iy)
        with np.errstate(invalid="ignore"):
            gap = np.linalg.norm(np.maximum(0.0, np.maximum(ly - hx, lx - hy)), axis=1)
            far = gap > 0.0                                      # NaN (absent): not far
        best[far] = gap[far]
        rows = np.flatnonzero(~far)
    if rows.size:
        xa, xb = x.a[rows], x.b[rows]
        ya, yb, yr = y.a[rows][:, iy], y.b[rows][:, iy], y.radius[iy]
        sub = np.full(rows.size, np.inf)
        spx = np.full((rows.size, 3), np.nan)
        spy = np.full((rows.size, 3), np.nan)
        at = np.arange(rows.size)
        for k in ix:                           # one bone of x against every bone of y
            cx, cy = segment_closest(xa[:, k, None], xb[:, k, None], ya, yb)
            dist = np.linalg.norm(cx - cy, axis=-1) - yr - x.radius[k]       # (m, By)
            dist = np.where(np.isfinite(dist), dist, np.inf)
            j = np.argmin(dist, axis=1)
            dj = dist[at, j]
            better = dj < sub
            sub = np.where(better, dj, sub)
            spx[better] = cx[better, j[better]]
            spy[better] = cy[better, j[better]]
        best[rows], px[rows], py[rows] = sub, spx, spy
    best[~np.isfinite(best)] = np.nan
    return best, px, py


#: The most instants :func:`measure` evaluates per view: a longer timeline is measured at
#: every k-th output frame (about 0.1 ms an instant for two skeletons; a 2 000-second take
#: at 60 fps would otherwise cost the report minutes).
MEASURE_SAMPLES = 4000

#: Capsule pairs × frames handled at once by :func:`clearances` (bounds its memory).
_CHUNK = 1 << 17


#: The part classes an overlap is reported by (a 3D video's column is its whole body).
PART_CLASS: dict[str, str] = {"torso": "torso", "head": "head", "upper_arm": "arm",
                              "forearm": "arm", "hand": "arm", "thigh": "leg", "shin": "leg",
                              "foot": "leg", "mesh": "body"}
CLASSES: tuple[str, ...] = ("torso", "head", "arm", "leg", "body")


def part_classes(bodies: Bodies) -> np.ndarray:
    """The index in :data:`CLASSES` of every capsule's part class (B,)."""
    return np.array([CLASSES.index(PART_CLASS.get(q, "body")) for q in bodies.parts],
                    dtype=np.intp)


def clearances(x: Bodies, y: Bodies) -> tuple[np.ndarray, np.ndarray]:
    """Clearance (M,) of any capsules and of torso capsules of two performers at the same M
    instants; NaN where either is absent (or has no torso). Exact, with the work bounded:
    per frame and capsule pair, the midpoint distance gives an upper bound of the segment
    distance and, less both half-lengths, a lower bound; only the pairs whose lower bound
    is within the frame's smallest upper bound are measured exactly."""
    d, dt, _ = _clearances(x, y, False)
    return d, dt


def part_clearances(x: Bodies, y: Bodies) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`clearances` and the overlap per part class of x and of y (M, C, C)
    (:data:`CLASSES`: the smallest negative clearance of the capsule pairs of those
    classes, 0 where they do not overlap; every pair that may overlap is measured
    exactly)."""
    d, dt, parts = _clearances(x, y, True)
    assert parts is not None
    return d, dt, parts


def _clearances(x: Bodies, y: Bodies, parts: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    m = x.a.shape[0]
    nx, ny = len(x.radius), len(y.radius)
    pair_torso = x.torso[:, None] & y.torso[None, :]
    rad = x.radius[:, None] + y.radius[None, :]
    d_all = np.full(m, np.inf)
    d_torso = np.full(m, np.inf)
    nc = len(CLASSES)
    by_part = np.zeros((m, nc, nc)) if parts else None
    cls_x, cls_y = part_classes(x), part_classes(y)
    if nx and ny:
        mx, my = 0.5 * (x.a + x.b), 0.5 * (y.a + y.b)
        hx = 0.5 * np.linalg.norm(x.b - x.a, axis=-1)
        hy = 0.5 * np.linalg.norm(y.b - y.a, axis=-1)
        step = max(1, _CHUNK // (nx * ny))
        for f0 in range(0, m, step):
            sl = slice(f0, min(m, f0 + step))
            cd = np.linalg.norm(mx[sl, :, None] - my[sl, None], axis=-1)     # (f, Bx, By)
            ub = cd - rad
            lb = ub - hx[sl, :, None] - hy[sl, None, :]
            with np.errstate(invalid="ignore"):
                best = np.nanmin(np.where(np.isfinite(ub), ub, np.inf), axis=(1, 2))
                ubt = np.where(pair_torso & np.isfinite(ub), ub, np.inf)
                best_t = ubt.min(axis=(1, 2))
                cand = (lb <= best[:, None, None]) | (pair_torso
                                                      & (lb <= best_t[:, None, None]))
                if parts:
                    cand |= lb < 0.0
            fi, i, j = np.nonzero(cand)
            if fi.size == 0:
                continue
            f = fi + f0
            cx, cy = segment_closest(x.a[f, i], x.b[f, i], y.a[f, j], y.b[f, j])
            dist = np.linalg.norm(cx - cy, axis=-1) - rad[i, j]
            np.minimum.at(d_all, f, dist)
            t = pair_torso[i, j]
            np.minimum.at(d_torso, f[t], dist[t])
            if by_part is not None:
                o = dist < 0.0
                np.minimum.at(by_part, (f[o], cls_x[i[o]], cls_y[j[o]]), dist[o])
    d_all[~np.isfinite(d_all)] = np.nan
    d_torso[~np.isfinite(d_torso)] = np.nan
    return d_all, d_torso, by_part


# ------------------------------------------------------------------------------------------
# the measure, per pair and segment


def runs(flags: np.ndarray) -> list[list[int]]:
    """[[first, last], ...] of the runs of True in ``flags``."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    d = np.diff(f.astype(np.int8))
    return [[int(a), int(b) - 1] for a, b in zip(np.flatnonzero(d == 1),
                                                 np.flatnonzero(d == -1), strict=True)]


def output_runs(flags: np.ndarray, stride: int = 1, n_frames: int | None = None
                ) -> list[list[int]]:
    """:func:`runs` of per-sample ``flags`` of :func:`measure`'s lists (one sample every
    ``stride`` output frames) as ranges of output frames (``n_frames`` of them)."""
    k = max(1, int(stride))
    last = (len(flags) * k if n_frames is None else int(n_frames)) - 1
    return [[a * k, min(last, b * k + k - 1)] for a, b in runs(flags)]


def pair_names(names: Sequence[str]) -> list[tuple[int, int]]:
    return [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))]


def measure(names: Sequence[str], bodies: Sequence[Bodies], frame_times: Sequence[np.ndarray],
            keyframe_times: np.ndarray, fps: float, params: ClearanceParams,
            ) -> dict[str, Any]:
    """The clearance report over the composed timeline at the output rate: per pair
    ``"A|B"``, the clearance of any capsules and of torsos per output frame (``distance_m``,
    ``torso_distance_m``, NaN -> None where one does not play) and per segment (between
    keyframe output times ``keyframe_times`` (n,); the last runs to the end) the closest
    approach, the output frames that overlap deeper than :data:`TOUCH` and the deepest
    overlap (any part, torso, and per part class of the two: ``parts_depth_m``, e.g.
    ``{"arm|torso": 0.12}``, the first performer's part first, those deeper than
    :data:`TOUCH`); and per keyframe (``keyframes``) the overlap at its instant, any part
    and per part class: what its relations put there. ``bodies`` are already displaced by
    the edit."""
    from ..timeline import output_times

    t_out = output_times(max(float(ft[-1]) for ft in frame_times), fps)
    n_out = len(t_out)
    # every output frame up to MEASURE_SAMPLES of them; a longer timeline every k-th (the
    # lists below hold the samples, ``stride`` = step; frame ranges are in output frames)
    step = max(1, -(-n_out // MEASURE_SAMPLES))
    t = t_out[::step]

    def out_span(a: int, b: int) -> list[int]:
        return [a * step, min(n_out - 1, b * step + step - 1)]

    at = [at_times(b, ft, t) for b, ft in zip(bodies, frame_times, strict=True)]
    kt = np.asarray(keyframe_times, dtype=float)
    seg_of = np.clip(np.searchsorted(kt, t + 1e-9, side="right") - 1, 0, len(kt) - 1)
    at_keys = [at_times(b, ft, kt) for b, ft in zip(bodies, frame_times, strict=True)]

    def by_part(depth: np.ndarray) -> dict[str, float]:
        """{"arm|torso": m} of the deepest overlap per part class pair (C, C)."""
        return {f"{CLASSES[a]}|{CLASSES[b]}": round(float(depth[a, b]), 5)
                for a, b in zip(*np.nonzero(depth > TOUCH), strict=True)}

    pairs: dict[str, Any] = {}
    for i, j in pair_names(names):
        d, dt, dp = part_clearances(at[i], at[j])
        depth_p = np.maximum(0.0, -dp)                               # (M, C, C)
        dk_all, _, dk_parts = part_clearances(at_keys[i], at_keys[j])
        keys = [{"index": k + 1,
                 "max_depth_m": float(max(0.0, -dk_all[k])) if np.isfinite(dk_all[k])
                 else 0.0,
                 "parts_depth_m": by_part(np.maximum(0.0, -dk_parts[k]))}
                for k in range(len(kt))]
        segs: list[dict[str, Any]] = []
        for k in range(len(kt)):
            sel = np.flatnonzero((seg_of == k) & np.isfinite(d))
            if sel.size == 0:
                segs.append({"index": k + 1, "min_distance_m": None, "overlap_frames": [],
                             "max_depth_m": 0.0, "torso_max_depth_m": 0.0,
                             "parts_depth_m": {}})
                continue
            dk, tk = d[sel], dt[sel]
            over = dk < -TOUCH
            spans = [out_span(int(sel[a]), int(sel[b])) for a, b in runs(over)]
            ok_t = tk[np.isfinite(tk)]
            segs.append({"index": k + 1, "min_distance_m": float(dk.min()),
                         "min_frame": int(sel[np.argmin(dk)]) * step,
                         "overlap_frames": spans,
                         "max_depth_m": float(max(0.0, -dk.min())),
                         "torso_max_depth_m": float(max(0.0, -ok_t.min())) if ok_t.size
                         else 0.0,
                         "parts_depth_m": by_part(depth_p[sel].max(axis=0))})

        def listed(v: np.ndarray) -> list[float | None]:
            return [None if not np.isfinite(x) else round(float(x), 5) for x in v]

        fin = d[np.isfinite(d)]
        fint = dt[np.isfinite(dt)]
        pairs[f"{names[i]}|{names[j]}"] = {
            "between": [names[i], names[j]],
            "min_distance_m": float(fin.min()) if fin.size else None,
            "max_depth_m": float(max(0.0, -fin.min())) if fin.size else 0.0,
            "torso_max_depth_m": float(max(0.0, -fint.min())) if fint.size else 0.0,
            "parts_depth_m": by_part(depth_p.max(axis=0)) if len(depth_p) else {},
            "keyframes": keys,
            "segments": segs,
            "distance_m": listed(d),
            "torso_distance_m": listed(dt),
        }
    return {"fps": float(fps), "stride": step, "frames": n_out,
            "touch_m": TOUCH, "warn_depth_m": params.warn_depth,
            "radii": {k: params.radius(k) for k in RADII}, "pairs": pairs}


# ------------------------------------------------------------------------------------------
# the path solve's non-penetration term


#: Weight of the pull (eq. 19) relative to eq. 8's acceleration term, the margin (m) it
#: pushes beyond contact, the iterations of the outer loop and the depth (m) it tolerates.
PULL_WEIGHT = 100.0
MARGIN = 0.005
ITERATIONS = 30
TOLERANCE = 1e-3


@dataclass(frozen=True)
class Apart:
    """What :func:`keep_apart` did: ``iterations`` run, the frames pulled per performer
    (count), the torso overlap left deeper than the tolerance beyond the keyframes'
    allowance (m) and the torso overlap the relations ask for at each keyframe (m), per
    pair (``"A|B"``)."""

    iterations: int
    pulled: dict[str, int]
    left_m: dict[str, float]
    keyframe_depth_m: dict[str, list[float]] = field(default_factory=dict)




def _allowance(depth_at_keys: np.ndarray, key_times: np.ndarray, t: np.ndarray,
               contact: float = CONTACT) -> np.ndarray:
    """The torso overlap tolerated at output times ``t`` (eq. 18's a(τ)): the deeper of the
    overlaps that the relations ask for at the two keyframes of the segment (the last
    keyframe's after it), plus ``contact`` (:data:`CONTACT`)."""
    k = np.clip(np.searchsorted(key_times, t, side="right") - 1, 0, len(key_times) - 1)
    k1 = np.minimum(k + 1, len(key_times) - 1)
    return np.maximum(depth_at_keys[k], depth_at_keys[k1]) + contact


def _groups(planted: np.ndarray) -> np.ndarray:
    """Group id per frame (N,): the frames of one run of planted steps share an id (steps
    a..b planted: frames a..b+1), every other frame is its own group."""
    steps = np.asarray(planted, dtype=bool)
    n = len(steps) + 1
    start = np.ones(n, dtype=bool)       # frame i starts a group unless step i-1 is planted
    start[1:] = ~steps
    return np.cumsum(start) - 1


def _spread(push: np.ndarray, hit: np.ndarray, group: np.ndarray, keys: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of a group with a pushed frame gets the group's largest push (keyframes
    excepted: they stay fixed)."""
    size = np.linalg.norm(push, axis=1)
    size[~hit] = -1.0
    order = np.lexsort((-size, group))          # per group, the largest push first
    first = np.ones(len(order), dtype=bool)
    first[1:] = group[order][1:] != group[order][:-1]
    best = np.full(int(group.max()) + 1, -1, dtype=np.intp)
    best[group[order][first]] = order[first]
    lead = best[group]
    on = hit[lead].copy()
    on[np.asarray(keys)] = False
    out = np.where(on[:, None], push[lead], 0.0)
    return out, on


def keep_apart(names: Sequence[str], bodies: Sequence[Bodies],
               frame_times: Sequence[np.ndarray], keyframes: Sequence[np.ndarray],
               displacement: list[np.ndarray],
               solve: Callable[[int, np.ndarray, np.ndarray], np.ndarray], up: int,
               planted: Sequence[np.ndarray | None] | None = None,
               contact: float = CONTACT) -> tuple[list[np.ndarray], Apart]:
    """Non-penetration of torsos between keyframes (docs/method.md eq. 18-19).

    ``bodies`` as placed (no displacement), ``displacement`` the exact optimum of eq. 8 per
    performer (N_i, 3), ``solve(i, weight (N_i,), target (N_i, 3))`` re-solves performer i
    with the pull ``Σ_j weight_j |D_j - target_j|²`` added to eq. 8 (keyframes stay fixed).
    Each round measures, at every source frame of every performer, the torso clearance to
    every other performer at that output instant; where the overlap is deeper than the
    keyframes' allowance (:func:`_allowance`), both roots get a target half the excess
    (plus :data:`MARGIN`) apart along the ground-plane line between the closest points.
    ``planted`` (N_i - 1,) per performer marks the steps with a foot planted: a push on a
    frame of a planted run moves the whole run alike (the largest push in it), so the root
    moves while no foot is planted and the edit adds no foot slide (eq. 19's group rule).
    A pulled frame keeps its pull (the set only grows), so the loop settles; it ends when
    no excess is left or after :data:`ITERATIONS`. Nothing changes where no torsos overlap.
    Deterministic: fixed order, fixed count, no randomness."""
    g = ground_axes(up)
    n = len(bodies)
    weight = [np.zeros(len(ft)) for ft in frame_times]
    target = [np.zeros((len(ft), 3)) for ft in frame_times]
    disp = [np.asarray(d, dtype=float).copy() for d in displacement]
    keyt = [np.asarray(ft, dtype=float)[np.asarray(k)] for ft, k in zip(frame_times, keyframes,
                                                                       strict=True)]
    # the overlap each relation asks for at the keyframes (as placed: keyframes are fixed)
    allow: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i, j in pair_names(names):
        kt = keyt[i]
        bi = at_times(bodies[i].moved(disp[i]), frame_times[i], kt)
        bj = at_times(bodies[j].moved(disp[j]), frame_times[j], kt)
        dk, _, _ = clearance(bi, bj, torso_only=True, bounded=True)
        allow[(i, j)] = (kt, np.maximum(0.0, -np.nan_to_num(dk, nan=0.0)))
    groups: list[np.ndarray | None] = []
    for p in range(n):
        steps = None if planted is None else planted[p]
        groups.append(None if steps is None else _groups(steps))
    left: dict[str, float] = {}
    it = 0
    for it in range(1, ITERATIONS + 1):
        moved = [b.moved(d) for b, d in zip(bodies, disp, strict=True)]
        push = [np.zeros((len(ft), 3)) for ft in frame_times]
        hit = [np.zeros(len(ft), dtype=bool) for ft in frame_times]
        left = {}
        for i, j in pair_names(names):
            worst = 0.0
            for me, other, sign in ((i, j, 1.0), (j, i, -1.0)):
                t = frame_times[me]
                other_at = at_times(moved[other], frame_times[other], t)
                d, pm, po = clearance(moved[me], other_at, torso_only=True, bounded=True)
                kt, depth = allow[(i, j)]
                excess = -d - _allowance(depth, kt, t, contact)
                excess = np.where(np.isfinite(excess), excess, -np.inf)
                bad = excess > TOLERANCE
                bad[np.asarray(keyframes[me])] = False
                bad[int(keyframes[me][-1]):] = False    # the tail moves rigidly (eq. 8 tail)
                if not bad.any():
                    continue
                worst = max(worst, float(excess[bad].max()))
                away = (pm - po)[bad][:, g]
                norm = np.linalg.norm(away, axis=1)
                # coincident closest points: apart along the roots' line, else a fixed axis
                fallback = np.zeros_like(away)
                fallback[:, 0] = sign
                away = np.where(norm[:, None] > 1e-9, away / np.where(norm > 1e-9, norm, 1.0)
                                [:, None], fallback)
                step = np.zeros((int(bad.sum()), 3))
                step[:, g] = away * (0.5 * excess[bad] + MARGIN)[:, None]
                push[me][bad] += step
                hit[me][bad] = True
            if worst > 0.0:
                left[f"{names[i]}|{names[j]}"] = worst
        if not any(h.any() for h in hit):
            left = {}
            break
        if it == ITERATIONS:
            break
        for p in range(n):
            if not hit[p].any():
                continue
            grp = groups[p]
            if grp is not None:
                push[p], hit[p] = _spread(push[p], hit[p], grp, keyframes[p])
            weight[p][hit[p]] = PULL_WEIGHT
            target[p][hit[p]] = disp[p][hit[p]] + push[p][hit[p]]
            disp[p] = solve(p, weight[p], target[p])
    pulled = {names[p]: int((weight[p] > 0).sum()) for p in range(n)}
    keys = {f"{names[i]}|{names[j]}": [float(x) for x in allow[(i, j)][1]]
            for i, j in pair_names(names)}
    return disp, Apart(iterations=it, pulled=pulled, left_m=left, keyframe_depth_m=keys)
