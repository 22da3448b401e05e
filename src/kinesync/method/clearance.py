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
an outer loop over the exact banded solve of eq. 8 that adds, where a body reaches into the
other's torso deeper than their keyframes make it (:func:`pulled_clearance`: two torsos, or
a limb wholly inside a torso), a quadratic pull of each root apart. The solve may not change
the displacement on a planted step (``method.path.solve_segment``'s ``tied``): the pull
moves a root only while no foot is planted, or a whole planted run with its neighbours, and
adds no foot slide; where a planted foot and a keyframe leave no room it is reported.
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
#: Overlap into a torso (m, eq. 18c) the path pull tolerates (``[clearance] contact``):
#: capsules stand in for soft bodies and clothing (two 13 cm torso capsules 4 cm deep are
#: chests pressed together; bench/real_pairs.py).
CONTACT = 0.04
#: Overlaps shallower than this (m) are contact, not overlap, in the reported frame ranges.
TOUCH = 1e-3


@dataclass(frozen=True)
class ClearanceParams:
    """``radii`` per body part (m, :data:`RADII` for those not given), ``warn_depth`` and
    the overlap into a torso ``contact`` that the path's pull tolerates (m, :data:`CONTACT`)."""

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
                    yaw: np.ndarray, shift: np.ndarray, up: int, params: ClearanceParams
                    ) -> Bodies:
    """Capsules on the bones of a skeleton whose joints ``positions`` (N, J, 3) land at
    ``R_up(yaw_i) x + shift_i`` (the Edit's transform, here without the path's
    displacement)."""
    from ..geometry import yaw_matrices

    pa, ch, rad, parts = bones(node_names, parents, params)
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


def clearance(x: Bodies, y: Bodies, torso_only: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clearance (M,) of two performers' capsules at the same M instants (m, negative:
    overlap depth), with the closest points on x and on y (M, 3) of the closest pair;
    NaN where either is absent. ``torso_only``: torso capsules against torso capsules."""
    ix = np.flatnonzero(x.torso) if torso_only else np.arange(len(x.radius))
    iy = np.flatnonzero(y.torso) if torso_only else np.arange(len(y.radius))
    m = x.a.shape[0]
    best = np.full(m, np.inf)
    px = np.full((m, 3), np.nan)
    py = np.full((m, 3), np.nan)
    if ix.size == 0 or iy.size == 0:
        return np.full(m, np.nan), px, py
    ya, yb, yr = y.a[:, iy], y.b[:, iy], y.radius[iy]
    at = np.arange(m)
    for k in ix:                               # one bone of x against every bone of y
        cx, cy = segment_closest(x.a[:, k, None], x.b[:, k, None], ya, yb)
        dist = np.linalg.norm(cx - cy, axis=-1) - yr - x.radius[k]           # (M, By)
        dist = np.where(np.isfinite(dist), dist, np.inf)
        j = np.argmin(dist, axis=1)
        dj = dist[at, j]
        better = dj < best
        best = np.where(better, dj, best)
        px[better] = cx[better, j[better]]
        py[better] = cy[better, j[better]]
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
#: How far (m) beyond its limit the pull measures a frame's clearance exactly: a frame is
#: measured again once the roots have moved this much closer there.
SLACK = 0.02


@dataclass(frozen=True)
class Figure:
    """One performer's capsules at any of its source frames, built when asked for (a long
    take's capsules at every frame would cost more than the whole edit): ``build(frames)``
    gives the :class:`Bodies` of those source frames as placed (no displacement);
    ``centre`` (N, 3) is a point of every frame that moves with the root and ``reach`` (N, 2)
    the horizontal distance from it within which every capsule, radius included, lies
    (column 0: all capsules, column 1: the torso's; -inf without one). What the path's
    pull uses to skip the frames where two bodies cannot touch."""

    centre: np.ndarray
    reach: np.ndarray
    build: Callable[[np.ndarray], Bodies]

    @classmethod
    def of(cls, bodies: Bodies, up: int) -> Figure:
        """The figure of capsules given at every frame (a 3D video's column, a test)."""
        g = ground_axes(up)
        ends = np.concatenate([bodies.a, bodies.b], axis=1)               # (N, 2B, 3)
        centre = ends.mean(axis=1)
        far = np.linalg.norm((ends - centre[:, None])[..., g], axis=-1) + np.tile(
            bodies.radius, 2)
        tor = np.tile(bodies.torso, 2)
        reach = np.stack([far.max(axis=1) if far.shape[1] else np.full(len(far), -np.inf),
                          far[:, tor].max(axis=1) if tor.any()
                          else np.full(len(far), -np.inf)], axis=1)

        def build(frames: np.ndarray) -> Bodies:
            return Bodies(bodies.a[frames], bodies.b[frames], bodies.radius, bodies.torso,
                          bodies.parts)

        return cls(centre, reach, build)


_REACH_CHUNK = 4096


def skeleton_figure(positions: np.ndarray, node_names: Sequence[str], parents: Sequence[int],
                    yaw: np.ndarray, shift: np.ndarray, up: int, params: ClearanceParams
                    ) -> Figure:
    """The :class:`Figure` of a skeleton (its capsules as :func:`skeleton_bodies` builds
    them, for the frames asked for): the centre is the root joint's place, the reach the
    farthest capsule joint from it on the ground plane plus the largest radius (a turn
    about the up axis keeps it). One pass over the joints per ground axis."""
    pa, ch, rad, parts = bones(node_names, parents, params)
    pos = np.asarray(positions, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    shift = np.asarray(shift, dtype=float)
    g = ground_axes(up)
    reach = np.full((len(pos), 2), -np.inf)
    torso = np.array([q == "torso" for q in parts], dtype=bool)
    cols = [(col, np.unique(np.concatenate([pa[sel], ch[sel]])), float(rad[sel].max()))
            for col, sel in ((0, np.ones(len(pa), dtype=bool)), (1, torso)) if sel.any()]
    for f0 in range(0, len(pos), _REACH_CHUNK):    # chunks that stay in the cache
        p = pos[f0: f0 + _REACH_CHUNK]
        x = p[:, :, g[0]] - p[:, :1, g[0]]
        z = p[:, :, g[1]] - p[:, :1, g[1]]
        r2 = x * x + z * z
        for col, used, r in cols:
            reach[f0: f0 + _REACH_CHUNK, col] = np.sqrt(r2[:, used].max(axis=1)) + r
    from ..geometry import yaw_matrices

    root = pos[:, 0]
    if len(yaw) and np.all(yaw == yaw[0]):
        centre = root @ yaw_matrices(yaw[:1], up)[0].T
    else:
        centre = np.einsum("nij,nj->ni", yaw_matrices(yaw, up), root)
    centre = centre + shift

    def build(frames: np.ndarray) -> Bodies:
        return skeleton_bodies(pos[frames], node_names, parents, yaw[frames], shift[frames],
                               up, params)

    return Figure(centre, reach, build)


def pulled_clearance(x: Bodies, y: Bodies, below: np.ndarray | float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The clearance that the path's pull keeps (eq. 18c), of the capsule pairs of x and y
    at the same M instants with a torso on either side: of two torsos, eq. 18a; of a limb
    (or head) and a torso, the segments' distance less the torso's radius plus the limb's,
    so that it is negative only where the limb's capsule lies wholly inside the torso's (a
    hand on a back, an arm around a waist press into the torso's capsule, which is rounder
    than a body; the together captures show limbs up to 18 cm into it). Limbs against
    limbs may touch and are not counted. Measured where it is below ``below`` (M,) (else
    +inf), with the closest points on x and on y (M, 3) and the capsules (M,) of the
    closest pair (-1 where none); midpoint bounds pick the pairs measured exactly, as in
    :func:`clearances`."""
    m = x.a.shape[0]
    best = np.full(m, np.inf)
    px = np.full((m, 3), np.nan)
    py = np.full((m, 3), np.nan)
    bx = np.full(m, -1, dtype=np.intp)
    by = np.full(m, -1, dtype=np.intp)
    pi, pj = np.nonzero(x.torso[:, None] | y.torso[None, :])     # the pairs that count
    if m == 0 or pi.size == 0:
        return best, px, py, bx, by
    lim = np.broadcast_to(np.asarray(below, dtype=float), (m,))
    # a limb against a torso counts from the limb's far side: it is in only when wholly in
    both = x.torso[pi] & y.torso[pj]
    rad = np.where(both, x.radius[pi] + y.radius[pj], np.abs(x.radius[pi] - y.radius[pj]))
    mx, my = 0.5 * (x.a + x.b), 0.5 * (y.a + y.b)
    hx = 0.5 * np.linalg.norm(x.b - x.a, axis=-1)
    hy = 0.5 * np.linalg.norm(y.b - y.a, axis=-1)
    step = max(1, _CHUNK // pi.size)
    for f0 in range(0, m, step):
        sl = slice(f0, min(m, f0 + step))
        # the midpoints' distance less both half-lengths bounds the segments' from below:
        # a pair is measured where that bound leaves it under the limit
        reach = lim[sl, None] + rad + hx[sl][:, pi] + hy[sl][:, pj]         # (f, P)
        dm = mx[sl][:, pi] - my[sl][:, pj]
        with np.errstate(invalid="ignore"):
            cand = (reach > 0.0) & ((dm * dm).sum(axis=-1) < reach * reach)
        fi, q = np.nonzero(cand)
        if fi.size == 0:
            continue
        f = fi + f0
        i, j = pi[q], pj[q]
        cx, cy = segment_closest(x.a[f, i], x.b[f, i], y.a[f, j], y.b[f, j])
        dist = np.linalg.norm(cx - cy, axis=-1) - rad[q]
        order = np.lexsort((dist, f))                 # per frame, the closest pair first
        first = np.ones(order.size, dtype=bool)
        first[1:] = f[order][1:] != f[order][:-1]
        k = order[first]
        keep = dist[k] < lim[f[k]]
        k = k[keep]
        best[f[k]], px[f[k]], py[f[k]] = dist[k], cx[k], cy[k]
        bx[f[k]], by[f[k]] = i[k], j[k]
    return best, px, py, bx, by


@dataclass(frozen=True)
class Apart:
    """What :func:`keep_apart` did: ``iterations`` run, the frames pulled per performer
    (count), per pair (``"A|B"``) the overlap into a torso left deeper than the tolerance
    beyond the keyframes' allowance (m) and the same by the parts of the two performers
    (``left_parts``: ``{"arm|torso": m}``), the overlap the relations ask for at each of the
    first performer's keyframes (m), and per performer the frames that overlap beyond the
    allowance where the pull may not move the root (``pinned``: a foot planted on a run of
    frames that reaches a keyframe, or outside the keyframes): there the feet win, and
    the overlap is reported instead of slid away."""

    iterations: int
    pulled: dict[str, int]
    left_m: dict[str, float]
    keyframe_depth_m: dict[str, list[float]] = field(default_factory=dict)
    left_parts: dict[str, dict[str, float]] = field(default_factory=dict)
    pinned: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The report's ``clearance.apart``."""
        return {"iterations": self.iterations, "pulled_frames": self.pulled,
                "left_m": self.left_m, "left_parts_m": self.left_parts,
                "pinned_frames": self.pinned, "keyframe_depth_m": self.keyframe_depth_m}


def _allowance(depth_at_keys: np.ndarray, key_times: np.ndarray, t: np.ndarray,
               contact: float = CONTACT) -> np.ndarray:
    """The overlap tolerated at output times ``t`` (eq. 18's a(τ)): the deeper of the
    overlaps that the relations ask for at the two keyframes around t (the last one's
    after it, the first one's before it), plus ``contact`` (:data:`CONTACT`)."""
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


def _pinned(n: int, keys: np.ndarray, group: np.ndarray | None) -> np.ndarray:
    """(n,) the frames the pull may not move: the keyframes, the frames before the first
    and after the last (the tail moves rigidly, eq. 8's tail), and every frame of a planted
    run (``group``, :func:`_groups`) that holds a keyframe (the planted foot stays where
    the keyframe puts it)."""
    k = np.asarray(keys, dtype=np.intp)
    out = np.zeros(n, dtype=bool)
    out[k] = True
    out[: int(k[0])] = True
    out[int(k[-1]):] = True
    if group is not None:
        out |= np.isin(group, group[k])
    return out


@dataclass
class _Side:
    """One performer seen from another (pair i, j; ``me`` one of them) at ``me``'s source
    frames: the frames where both play (``live``), the partner's bracketing source frames
    ``j0``, ``j1`` and the weight ``w`` of ``j1``, and the distance of the two centres
    below which a capsule of one may reach the other's torso (``reach``; a blend of two
    frames of the partner reaches no farther than the farther of them)."""

    me: int
    other: int
    sign: float
    live: np.ndarray
    j0: np.ndarray
    j1: np.ndarray
    w: np.ndarray
    reach: np.ndarray


def _side(me: int, other: int, sign: float, times: Sequence[np.ndarray],
          figs: Sequence[Figure]) -> _Side:
    from ..timeline import source_frames_at

    s = source_frames_at(np.asarray(times[other], dtype=float),
                         np.asarray(times[me], dtype=float))
    ok = np.isfinite(s)
    n_other = len(times[other])
    sc = np.clip(np.where(ok, s, 0.0), 0, n_other - 1)
    j0 = np.floor(sc).astype(np.intp)
    j1 = np.minimum(j0 + 1, n_other - 1)
    w = sc - j0
    # how far apart the centres must be for no capsule of one to reach the other's torso
    r_me, r_ot = figs[me].reach, np.maximum(figs[other].reach[j0], figs[other].reach[j1])
    reach = np.maximum(r_me[:, 0] + r_ot[:, 1], r_me[:, 1] + r_ot[:, 0])
    return _Side(me, other, sign, ok, j0, j1, w, reach)


def _gap(figs: Sequence[Figure], disp: Sequence[np.ndarray], side: _Side, g: list[int]
         ) -> np.ndarray:
    """A lower bound of the pulled clearance at ``me``'s frames (N,): the centres' ground
    distance less ``side.reach``."""
    me, ot = figs[side.me], figs[side.other]
    c_ot = ot.centre[:, g] + disp[side.other][:, g]
    at0 = c_ot[side.j0]
    c_ot = at0 + side.w[:, None] * (c_ot[side.j1] - at0)    # the partner's, at my instants
    diff = me.centre[:, g] + disp[side.me][:, g] - c_ot
    return np.sqrt((diff * diff).sum(axis=1)) - side.reach


def _moved(side: _Side, went: Sequence[np.ndarray]) -> np.ndarray:
    """How much closer the two bodies may have come at ``me``'s frames (N,) when the roots
    moved by ``went`` (ground-plane lengths per frame of each performer)."""
    ot = went[side.other]
    return went[side.me] + np.maximum(ot[side.j0], ot[side.j1])


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of v (M, 2) scaled to length 1; ``fallback`` (M, 2 or 2,) where a row is 0."""
    norm = np.linalg.norm(v, axis=1)
    ok = norm > 1e-9
    return np.where(ok[:, None], v / np.where(ok, norm, 1.0)[:, None],
                    np.broadcast_to(fallback, v.shape))


def _centres(figs: Sequence[Figure], disp: Sequence[np.ndarray], side: _Side, g: list[int],
             rows: np.ndarray) -> np.ndarray:
    """The ground-plane line from the partner's centre to ``me``'s at ``me``'s frames
    ``rows`` (M, 2)."""
    ot = figs[side.other].centre[:, g] + disp[side.other][:, g]
    j0, j1, w = side.j0[rows], side.j1[rows], side.w[rows]
    c_ot = ot[j0] + w[:, None] * (ot[j1] - ot[j0])
    return figs[side.me].centre[rows][:, g] + disp[side.me][rows][:, g] - c_ot


def keep_apart(names: Sequence[str], bodies: Sequence[Bodies | Figure],
               frame_times: Sequence[np.ndarray], keyframes: Sequence[np.ndarray],
               displacement: list[np.ndarray],
               solve: Callable[[int, np.ndarray, np.ndarray], np.ndarray], up: int,
               planted: Sequence[np.ndarray | None] | None = None,
               contact: float = CONTACT) -> tuple[list[np.ndarray], Apart]:
    """Non-penetration between keyframes (docs/method.md eq. 18-19): no body into the
    other's torso (limbs against limbs may touch).

    ``bodies`` per performer as placed (no displacement; a :class:`Figure` builds the
    capsules of the frames looked at only), ``frame_times`` its output time per source
    frame, ``keyframes`` its own keyframes (its knots: the path solve keeps them fixed; any
    count per performer), ``displacement`` the exact optimum of eq. 8 (N_i, 3), ``solve(i,
    weight (N_i,), target (N_i, 3))`` re-solves performer i with the pull ``Σ_j weight_j
    |D_j - target_j|²`` added to eq. 8, keyframes fixed, and ``planted`` (N_i - 1,) the
    steps with a foot planted, on which the solve must not change the displacement (a
    constraint of the solve: ``method.path.solve_segment``'s ``tied``).

    Each round measures, at every source frame of every performer, the clearance into a
    torso (:func:`pulled_clearance`) to every other performer at that output instant
    (frames whose centres are farther apart than the bodies reach are skipped); where it
    overlaps deeper than the keyframes' allowance (:func:`_allowance`, over the knots of
    both), each root gets a target half the excess (plus :data:`MARGIN`) apart along the
    ground-plane line between the closest points, the whole excess where the partner may
    not move. A push on a frame of a planted run moves the whole run (the largest push in
    it): the root moves while no foot is planted, and a planted foot stays where eq. 8
    puts it. Frames that may not move (:func:`_pinned`) are not pulled; their overlap is
    reported (``Apart.pinned``). A pulled frame keeps its pull (the set only grows), so the
    loop settles; it ends when no excess is left or after :data:`ITERATIONS`. Nothing
    changes where no body reaches into a torso. Deterministic: fixed order, fixed count,
    no randomness."""
    from ..timeline import source_frames_at

    g = ground_axes(up)
    n = len(bodies)
    figs = [b if isinstance(b, Figure) else Figure.of(b, up) for b in bodies]
    times = [np.asarray(ft, dtype=float) for ft in frame_times]
    keys = [np.asarray(k, dtype=np.intp) for k in keyframes]
    weight = [np.zeros(len(ft)) for ft in times]
    target = [np.zeros((len(ft), 3)) for ft in times]
    disp = [np.asarray(d, dtype=float).copy() for d in displacement]
    groups: list[np.ndarray | None] = []
    for p in range(n):
        steps = None if planted is None else planted[p]
        groups.append(None if steps is None else _groups(steps))
    pinned = [_pinned(len(times[p]), keys[p], groups[p]) for p in range(n)]
    pairs = pair_names(names)
    # the overlap the relations ask for at the knots of either performer, where both play
    # (as placed: knots are fixed)
    allow: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    first_depth: dict[str, list[float]] = {}
    for i, j in pairs:
        kt = np.unique(np.concatenate([times[i][keys[i]], times[j][keys[j]]]))
        si = source_frames_at(times[i], kt)
        sj = source_frames_at(times[j], kt)
        both = np.isfinite(si) & np.isfinite(sj)
        depth = np.zeros(len(kt))
        if both.any():
            bi = _blend(figs[i], disp[i], si[both])
            bj = _blend(figs[j], disp[j], sj[both])
            d, *_ = pulled_clearance(bi, bj)
            depth[both] = np.where(np.isfinite(d) & (d < 0.0), -d, 0.0)
        allow[(i, j)] = (kt, depth)
        own = np.searchsorted(kt, times[i][keys[i]])
        first_depth[f"{names[i]}|{names[j]}"] = [float(x) for x in depth[own]]
    sides = {(i, j): (_side(i, j, 1.0, times, figs), _side(j, i, -1.0, times, figs))
             for i, j in pairs}
    limit = {(i, j): tuple(-_allowance(allow[(i, j)][1], allow[(i, j)][0], times[s.me],
                                       contact) - TOLERANCE for s in sides[(i, j)])
             for i, j in pairs}
    left: dict[str, float] = {}
    left_parts: dict[str, dict[str, float]] = {}
    stuck = [np.zeros(len(ft), dtype=bool) for ft in times]
    # per side, a lower bound of the pulled clearance at every frame for the displacement
    # ``seen``: measured exactly where it was below the limit plus SLACK, the centres' gap
    # elsewhere, less how far the roots have moved since (a frame is measured again only
    # where that bound falls below the limit)
    low: dict[tuple[int, int, int], np.ndarray] = {}
    seen = [d.copy() for d in disp]
    nc = len(CLASSES)
    it = 0
    for it in range(1, ITERATIONS + 1):
        push = [np.zeros((len(ft), 3)) for ft in times]
        hit = [np.zeros(len(ft), dtype=bool) for ft in times]
        left, left_parts = {}, {}
        stuck = [np.zeros(len(ft), dtype=bool) for ft in times]
        went = [np.linalg.norm((d - s)[:, g], axis=1) for d, s in zip(disp, seen, strict=True)]
        seen = [d.copy() for d in disp]
        for i, j in pairs:
            key = f"{names[i]}|{names[j]}"
            for side, below in zip(sides[(i, j)], limit[(i, j)], strict=True):
                me, other = side.me, side.other
                lk = (i, j, me)
                if lk not in low:
                    low[lk] = _gap(figs, disp, side, g)
                else:
                    low[lk] -= _moved(side, went)
                rows = np.flatnonzero(side.live & (low[lk] < below))
                if rows.size == 0:
                    continue
                mine = figs[me].build(rows).moved(disp[me][rows])
                theirs = _blend(figs[other], disp[other], side.j0[rows] + side.w[rows])
                d, pm, po, bm, bo = pulled_clearance(mine, theirs, below[rows] + SLACK)
                low[lk][rows] = np.where(np.isfinite(d), d, below[rows] + SLACK)
                bad = d < below[rows]
                if not bad.any():
                    continue
                rows, d, pm, po, bm, bo = rows[bad], d[bad], pm[bad], po[bad], bm[bad], bo[bad]
                excess = below[rows] + TOLERANCE - d               # beyond the allowance
                left[key] = max(left.get(key, 0.0), float(excess.max()))
                worst = np.zeros((nc, nc))
                cm, co = part_classes(mine)[bm], part_classes(theirs)[bo]
                np.maximum.at(worst, (cm, co) if side.sign > 0 else (co, cm), excess)
                parts = left_parts.setdefault(key, {})
                for a, b in zip(*np.nonzero(worst), strict=True):
                    name = f"{CLASSES[a]}|{CLASSES[b]}"
                    parts[name] = max(parts.get(name, 0.0), float(worst[a, b]))
                # the partner's share: half, all of it where the partner may not move
                alone = pinned[other][side.j0[rows]] & pinned[other][side.j1[rows]]
                free = ~pinned[me][rows]
                stuck[me][rows[~free & alone]] = True       # neither may move: reported
                if not free.any():
                    continue
                rows, excess, alone = rows[free], excess[free], alone[free]
                pm, po = pm[free], po[free]
                share = np.where(alone, 1.0, 0.5)
                away = _unit((pm - po)[:, g],      # closest points one above the other:
                             _unit(_centres(figs, disp, side, g, rows),   # the centres'
                                   np.array([side.sign, 0.0])))          # else an axis
                step = np.zeros((rows.size, 3))
                step[:, g] = away * (share * excess + MARGIN)[:, None]
                push[me][rows] += step
                hit[me][rows] = True
        if not any(h.any() for h in hit) or it == ITERATIONS:
            break
        for p in range(n):
            if not hit[p].any():
                continue
            grp = groups[p]
            if grp is not None:
                push[p], hit[p] = _spread(push[p], hit[p], grp, keys[p])
                hit[p] &= ~pinned[p]
            weight[p][hit[p]] = PULL_WEIGHT
            target[p][hit[p]] = disp[p][hit[p]] + push[p][hit[p]]
            disp[p] = solve(p, weight[p], target[p])
    pulled = {names[p]: int((weight[p] > 0).sum()) for p in range(n)}
    return disp, Apart(iterations=it, pulled=pulled, left_m=left,
                       keyframe_depth_m=first_depth, left_parts=left_parts,
                       pinned={names[p]: int(stuck[p].sum()) for p in range(n)})


def _blend(fig: Figure, disp: np.ndarray, s: np.ndarray) -> Bodies:
    """A figure's capsules, displaced, at fractional source frames ``s`` (finite; linear
    between frames, as :func:`at_times`)."""
    n = len(fig.centre)
    i0 = np.clip(np.floor(s).astype(np.intp), 0, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = s - i0
    need, inv = np.unique(np.concatenate([i0, i1]), return_inverse=True)
    b = fig.build(need).moved(disp[need])
    k0, k1 = inv[: len(s)], inv[len(s):]
    wf = w[:, None, None]
    return Bodies((1.0 - wf) * b.a[k0] + wf * b.a[k1], (1.0 - wf) * b.b[k0] + wf * b.b[k1],
                  b.radius, b.torso, b.parts)
