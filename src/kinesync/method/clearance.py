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

import dataclasses
import re
from collections.abc import Callable, Iterator, Sequence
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
    return _Bones.of(node_names, parents, params).bodies(positions, yaw, shift, up)


@dataclass(frozen=True)
class _Bones:
    """A skeleton's capsules as indices (:func:`bones`), worked out once: the joints they
    use and, per capsule, the index of its two ends among those joints."""

    used: np.ndarray
    ia: np.ndarray
    ib: np.ndarray
    radius: np.ndarray
    torso: np.ndarray
    parts: tuple[str, ...]

    pa: np.ndarray
    ch: np.ndarray

    @classmethod
    def of(cls, node_names: Sequence[str], parents: Sequence[int], params: ClearanceParams
           ) -> _Bones:
        """The capsules of a skeleton (worked out once per skeleton and radii)."""
        key = (tuple(node_names), tuple(int(p) for p in parents),
               tuple(sorted(params.radii.items())))
        got = _BONES.get(key)
        if got is None:
            pa, ch, rad, parts = bones(node_names, parents, params)
            used, inv = np.unique(np.concatenate([pa, ch]).astype(np.int64),
                                  return_inverse=True)
            torso = np.array([q == "torso" for q in parts], dtype=bool)
            got = cls(used, inv[: len(pa)], inv[len(pa):], rad, torso, parts, pa, ch)
            if len(_BONES) > 64:
                _BONES.clear()
            _BONES[key] = got
        return got

    def world(self, positions: np.ndarray, yaw: np.ndarray, shift: np.ndarray, up: int,
              chosen: bool = False) -> np.ndarray:
        """The bones' joints (N, J', 3) at ``R_up(yaw_i) x + shift_i`` (``chosen``: the
        positions are those joints already)."""
        from ..geometry import yaw_matrices

        pos = np.asarray(positions, dtype=float)
        if not chosen:
            pos = np.take(pos, self.used, axis=1)                   # only the bones' joints
        yaw = np.asarray(yaw, dtype=float)
        shift = np.asarray(shift, dtype=float)
        if len(yaw) and np.all(yaw == yaw[0]):      # a rigid turn: the two ground axes
            c, s_ = float(np.cos(yaw[0])), float(np.sin(yaw[0]))   # turn (yaw_matrices),
            a, b = (up + 1) % 3, (up + 2) % 3                      # without a BLAS call
            world = np.empty(pos.shape)                            # per frame, then the
            world[..., up] = pos[..., up] + shift[:, None, up]     # shift
            world[..., a] = (c * pos[..., a] - s_ * pos[..., b]) + shift[:, None, a]
            world[..., b] = (s_ * pos[..., a] + c * pos[..., b]) + shift[:, None, b]
            return world
        world = np.matmul(pos, yaw_matrices(yaw, up).transpose(0, 2, 1))
        world += shift[:, None, :]
        return world

    def bodies(self, positions: np.ndarray, yaw: np.ndarray, shift: np.ndarray, up: int
               ) -> Bodies:
        return self.of_joints(self.world(positions, yaw, shift, up))

    def of_joints(self, world: np.ndarray) -> Bodies:
        """The capsules whose ends are the joints ``world`` (N, J', 3)."""
        return Bodies(np.take(world, self.ia, axis=1), np.take(world, self.ib, axis=1),
                      self.radius, self.torso, self.parts)

    def reach(self, positions: np.ndarray, up: int) -> np.ndarray:
        """(N, 2) the horizontal distance from the root joint within which every capsule
        (column 0) and every torso capsule (column 1; -inf without one) lies, radius
        included: a turn about the up axis keeps it. One pass over the joints per ground
        axis."""
        pos = np.asarray(positions, dtype=float)
        g = ground_axes(up)
        out = np.full((len(pos), 2), -np.inf)
        cols = [(col, np.unique(np.concatenate([self.pa[sel], self.ch[sel]])),
                 float(self.radius[sel].max()))
                for col, sel in ((0, np.ones(len(self.pa), dtype=bool)), (1, self.torso))
                if sel.any()]
        for f0 in range(0, len(pos), _REACH_CHUNK):    # chunks that stay in the cache
            p = pos[f0: f0 + _REACH_CHUNK]
            x = p[:, :, g[0]] - p[:, :1, g[0]]
            z = p[:, :, g[1]] - p[:, :1, g[1]]
            r2 = x * x + z * z
            for col, used, r in cols:
                out[f0: f0 + _REACH_CHUNK, col] = np.sqrt(r2[:, used].max(axis=1)) + r
        return out


_BONES: dict[tuple[object, ...], _Bones] = {}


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
    per instant, a pair of capsules whose boxes lie farther apart than the closest pair
    found so far is not measured (:mod:`kinesync.method.capsules`)."""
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
    """The compiled measure (:func:`kinesync.method.capsules.pair_clearances`) of two sets
    of capsules given at the same instants."""
    return _pair_measure(Sampled.of(x), Sampled.of(y), parts)


@dataclass(frozen=True)
class Sampled:
    """One performer's capsules at M samples, as the measure's kernel takes them: its
    ``joints`` (F, J, 3) at some frames, each sample the blend ``(1 - w) row k0 + w row
    k1`` of two of them (``k0`` -1: absent), and per capsule the joints of its two ends
    (``ia``, ``ib``), its radius, whether it is torso and its part."""

    joints: np.ndarray
    k0: np.ndarray
    k1: np.ndarray
    w: np.ndarray
    ia: np.ndarray
    ib: np.ndarray
    radius: np.ndarray
    torso: np.ndarray
    parts: tuple[str, ...]

    @classmethod
    def of(cls, bodies: Bodies) -> Sampled:
        """Capsules given at every sample (their ends are the joints)."""
        m, b = bodies.a.shape[:2]
        rows = np.arange(m, dtype=np.intp)
        return cls(np.concatenate([bodies.a, bodies.b], axis=1), rows, rows, np.zeros(m),
                   np.arange(b, dtype=np.intp), np.arange(b, 2 * b, dtype=np.intp),
                   bodies.radius, bodies.torso, bodies.parts)


def _pair_measure(x: Sampled, y: Sampled, parts: bool
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    from .capsules import pair_clearances

    m = len(x.k0)
    nc = len(CLASSES)
    d_all = np.empty(m)
    d_torso = np.empty(m)
    by_part = np.zeros((m, nc, nc) if parts else (0, nc, nc))
    cx = np.array([CLASSES.index(PART_CLASS.get(q, "body")) for q in x.parts], dtype=np.intp)
    cy = np.array([CLASSES.index(PART_CLASS.get(q, "body")) for q in y.parts], dtype=np.intp)
    ix = [_kernel_array(v, np.intp) for v in (x.k0, x.k1, x.ia, x.ib)]
    iy = [_kernel_array(v, np.intp) for v in (y.k0, y.k1, y.ia, y.ib)]
    pair_clearances(_kernel_array(x.joints), ix[0], ix[1], _kernel_array(x.w), ix[2], ix[3],
                    _kernel_array(x.radius), _kernel_array(x.torso, np.bool_), cx,
                    _kernel_array(y.joints), iy[0], iy[1], _kernel_array(y.w), iy[2], iy[3],
                    _kernel_array(y.radius), _kernel_array(y.torso, np.bool_), cy,
                    bool(parts), d_all, d_torso, by_part)
    return d_all, d_torso, by_part if parts else None


def _kernel_array(a: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    """``a`` as the kernels take it: C-contiguous and writable (one set of compiled types;
    a copy only where it is not so already)."""
    return np.require(a, dtype=dtype, requirements=["C", "W"])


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


#: Two performers whose bodies never come this near (m) are not measured pair by pair: the
#: broad phase (:mod:`kinesync.method.broad`) shows they cannot, and the report names them
#: (``never_near``).
NEAR_M = 0.5


def figure_at_times(fig: Figure, frame_times: np.ndarray, t: np.ndarray) -> Bodies:
    """:func:`at_times` of a :class:`Figure`: the capsules at output times ``t`` (M,),
    built only at the source frames around them (the same numbers as :func:`at_times` of
    the figure's capsules at every frame)."""
    from ..timeline import source_frames_at

    s = source_frames_at(np.asarray(frame_times, dtype=float), np.asarray(t, dtype=float))
    n = len(frame_times)
    ok = np.isfinite(s)
    sc = np.clip(s[ok], 0, n - 1)
    i0 = np.floor(sc).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    b = fig.blend(i0, i1, sc - i0)
    if ok.all():
        return b
    shape = (len(s),) + b.a.shape[1:]
    a, e = np.full(shape, np.nan), np.full(shape, np.nan)
    a[ok], e[ok] = b.a, b.b
    return Bodies(a, e, b.radius, b.torso, b.parts)


def sampled_at_times(fig: Figure, frame_times: np.ndarray, t: np.ndarray) -> Sampled:
    """The figure's capsules at output times ``t`` (M,) as the measure's kernel takes them
    (:class:`Sampled`): its joints at the source frames around the instants and each
    instant's blend of two of them, blended in the kernel (the numbers of
    :func:`figure_at_times`)."""
    from ..timeline import source_frames_at

    s = source_frames_at(np.asarray(frame_times, dtype=float), np.asarray(t, dtype=float))
    n = len(frame_times)
    ok = np.isfinite(s)
    sc = np.clip(np.where(ok, s, 0.0), 0, n - 1)
    i0 = np.floor(sc).astype(np.intp)
    i1 = np.minimum(i0 + 1, n - 1)
    # the run of frames from the first to the last it needs (a few skipped frames cost
    # less than gathering the others)
    lo = int(i0[ok].min()) if ok.any() else 0
    hi = int(i1[ok].max()) + 1 if ok.any() else 0
    joints, ia, ib, b = fig.joints(np.arange(lo, hi, dtype=np.intp))
    k0 = np.where(ok, i0 - lo, -1).astype(np.intp)
    k1 = np.where(ok, i1 - lo, -1).astype(np.intp)
    return Sampled(joints, k0, k1, np.where(ok, sc - i0, 0.0), ia, ib, b.radius, b.torso,
                   b.parts)


def _part_depths(depth: np.ndarray) -> list[dict[str, float]]:
    """{"arm|torso": m} of the overlaps deeper than :data:`TOUCH` per row of ``depth``
    (R, C, C), rounded to 10 µm."""
    out: list[dict[str, float]] = [{} for _ in range(len(depth))]
    r, a, b = np.nonzero(depth > TOUCH)
    vals = np.round(depth[r, a, b], 5).tolist()
    for k, (ri, ai, bi) in enumerate(zip(r.tolist(), a.tolist(), b.tolist(), strict=True)):
        out[ri][f"{CLASSES[ai]}|{CLASSES[bi]}"] = vals[k]
    return out


def _listed(v: np.ndarray) -> list[float | None]:
    """A series rounded to 10 µm, None where it is not finite."""
    out: list[float | None] = np.round(np.where(np.isfinite(v), v, 0.0), 5).tolist()
    for k in np.flatnonzero(~np.isfinite(v)).tolist():
        out[k] = None
    return out


def _segment_rows(d: np.ndarray, dt: np.ndarray, depth_p: np.ndarray, seg_of: np.ndarray,
                  n_seg: int, step: int, n_out: int, near_m: float) -> list[dict[str, Any]]:
    """Per segment of the scene (the samples ``seg_of`` (M,), nondecreasing, says which
    each is in) where the pair comes nearer than ``near_m``, over the samples where both
    play: the closest approach and its output frame, the output frames deeper than
    :data:`TOUCH` (runs of the samples where both play), the deepest overlap of any part,
    of the torsos and per part class. One pass over the samples for all segments."""
    idx = np.flatnonzero(np.isfinite(d))
    sc = seg_of[idx]
    dc = d[idx]
    seg = np.arange(n_seg)
    lo = np.searchsorted(sc, seg, side="left")
    hi = np.searchsorted(sc, seg, side="right")
    full = np.flatnonzero(hi > lo)
    starts = lo[full]
    rows: list[dict[str, Any]] = []
    if not full.size:
        return rows
    lens = hi[full] - lo[full]
    mins = np.minimum.reduceat(dc, starts)
    at_min = np.flatnonzero(dc == np.repeat(mins, lens))
    first = at_min[np.searchsorted(at_min, starts)]     # each block's first minimum
    tc = dt[idx]
    tmin = np.minimum.reduceat(np.where(np.isfinite(tc), tc, np.inf), starts)
    parts = _part_depths(np.maximum.reduceat(depth_p[idx], starts, axis=0))
    # the runs of overlap, cut where a segment starts
    over = dc < -TOUCH
    cut = np.zeros(len(dc), dtype=bool)
    cut[starts] = True
    prev = np.zeros(len(dc), dtype=bool)
    prev[1:] = over[:-1] & ~cut[1:]
    nxt = np.zeros(len(dc), dtype=bool)
    nxt[:-1] = over[1:] & ~cut[1:]
    r0 = np.flatnonzero(over & ~prev)
    r1 = np.flatnonzero(over & ~nxt)
    spans: list[list[list[int]]] = [[] for _ in range(len(full))]
    blk = np.searchsorted(starts, r0, side="right") - 1
    for b_, a_, e_ in zip(blk.tolist(), idx[r0].tolist(), idx[r1].tolist(), strict=True):
        spans[b_].append([a_ * step, min(n_out - 1, e_ * step + step - 1)])
    mins_l = mins.tolist()
    min_frames = (idx[first] * step).tolist()
    tmin_l = tmin.tolist()
    for b_, k in enumerate(full.tolist()):
        m_ = mins_l[b_]
        if not m_ < near_m:
            continue
        rows.append({"index": k + 1, "min_distance_m": m_, "min_frame": min_frames[b_],
                   "overlap_frames": spans[b_], "max_depth_m": max(0.0, -m_),
                   "torso_max_depth_m": max(0.0, -tmin_l[b_]) if tmin_l[b_] < np.inf
                   else 0.0,
                   "parts_depth_m": parts[b_]})
    return rows


#: The threads that measure a crowd's pairs (the kernel releases the GIL), where the pairs
#: hold at least :data:`PAIR_THREADS_FROM` samples together (fewer: the calling thread
#: alone, handing them over would cost more than it gives).
PAIR_THREADS = 4
PAIR_THREADS_FROM = 40_000


class _Held:
    """Each performer's samples (:func:`sampled_at_times` at the instants ``t`` and at the
    keyframes ``kt``), made when a pair first needs them and dropped once its last pair is
    done (a crowd's samples are never all held at once); safe to ask from threads."""

    def __init__(self, figs: Sequence[Figure], frame_times: Sequence[np.ndarray],
                 t: np.ndarray, kt: np.ndarray, pairs: Sequence[tuple[int, int]]) -> None:
        import threading

        self.figs, self.frame_times, self.t, self.kt = figs, frame_times, t, kt
        self.uses: dict[int, int] = {}
        for i, j in pairs:
            self.uses[i] = self.uses.get(i, 0) + 1
            self.uses[j] = self.uses.get(j, 0) + 1
        self.held: dict[int, tuple[Sampled, Sampled]] = {}
        self.making: dict[int, threading.Event] = {}
        self.lock = threading.Lock()

    def __call__(self, p: int) -> tuple[Sampled, Sampled]:
        import threading

        with self.lock:     # the first thread to ask makes them, outside the lock
            got = self.held.get(p)
            if got is not None:
                return got
            wait = self.making.get(p)
            if wait is None:
                self.making[p] = threading.Event()
        if wait is not None:
            wait.wait()
            with self.lock:
                got = self.held.get(p)
            return got if got is not None else self(p)   # its maker failed: try again
        try:   # one set of joints for both (the keyframes span the take as well)
            both = sampled_at_times(self.figs[p], self.frame_times[p], np.r_[self.t, self.kt])
            m = len(self.t)
            at_t, at_k = (dataclasses.replace(both, k0=both.k0[part], k1=both.k1[part],
                                              w=both.w[part])
                          for part in (slice(0, m), slice(m, None)))
            got = (at_t, at_k)
            with self.lock:
                self.held[p] = got
            return got
        finally:
            with self.lock:
                self.making.pop(p).set()

    def done(self, i: int, j: int) -> None:
        with self.lock:
            for p in (i, j):
                self.uses[p] -= 1
                if not self.uses[p]:
                    self.held.pop(p, None)


def _pair_kernels(pairs: Sequence[tuple[int, int]], held: _Held
                  ) -> Iterator[tuple[tuple[int, int], tuple[np.ndarray, ...]]]:
    """Per pair, in order: the pair and its measure at the instants and at the keyframes
    (``d``, ``dt``, the part classes' ``dp``; the keyframes' ``dk`` and parts), the
    kernels of up to :data:`PAIR_THREADS` pairs running at once, a few pairs ahead of the
    caller (what the caller has not taken yet is all that is held)."""
    import os
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    from itertools import islice

    def one(ij: tuple[int, int]) -> tuple[np.ndarray, ...]:
        (at_i, key_i), (at_j, key_j) = held(ij[0]), held(ij[1])
        d, dt, dp = _pair_measure(at_i, at_j, True)
        dk_all, _, dk_parts = _pair_measure(key_i, key_j, True)
        assert dp is not None and dk_parts is not None
        return d, dt, dp, dk_all, dk_parts

    workers = min(PAIR_THREADS, os.cpu_count() or 1, len(pairs))
    if workers <= 1 or len(pairs) * len(held.t) < PAIR_THREADS_FROM:
        for ij in pairs:
            yield ij, one(ij)
        return
    todo = iter(pairs)
    with ThreadPoolExecutor(workers, thread_name_prefix="kinesync-pairs") as pool:
        ahead = deque((ij, pool.submit(one, ij)) for ij in islice(todo, 2 * workers))
        while ahead:
            ij, fut = ahead.popleft()
            got = fut.result()
            nxt = next(todo, None)
            if nxt is not None:
                ahead.append((nxt, pool.submit(one, nxt)))
            yield ij, got


def measure(names: Sequence[str], bodies: Sequence[Bodies | Figure],
            frame_times: Sequence[np.ndarray], keyframe_times: np.ndarray, fps: float,
            params: ClearanceParams, *, up: int = 1, near_m: float = NEAR_M,
            exhaustive: bool = False) -> dict[str, Any]:
    """The clearance report over the composed timeline at the output rate: per pair
    ``"A|B"``, the clearance of any capsules and of torsos per output frame (``distance_m``,
    ``torso_distance_m``, NaN -> None where one does not play) and per segment (between
    keyframe output times ``keyframe_times`` (n,); the last runs to the end) the closest
    approach, the output frames that overlap deeper than :data:`TOUCH` and the deepest
    overlap (any part, torso, and per part class of the two: ``parts_depth_m``, e.g.
    ``{"arm|torso": 0.12}``, the first performer's part first, those deeper than
    :data:`TOUCH`); and per keyframe (``keyframes``) the overlap at its instant, any part
    and per part class: what its relations put there. ``bodies`` are already displaced by
    the edit (a :class:`Figure` builds the capsules of the frames looked at only; ``up``
    names the up axis of the figures made of given Bodies).

    A crowd's report grows with the pairs that come near, not with the square of the
    performers: only the pairs that may come within ``near_m`` of each other somewhere are
    measured (the broad phase, :func:`kinesync.method.broad.near`, which never leaves out a
    pair that comes that near), the others are named in ``never_near``; a pair lists only
    the segments where it came within ``near_m`` (``n_segments``: how many the scene has)
    and the keyframes where it overlaps. ``exhaustive`` measures every pair (the same
    numbers on the pairs that come near). The pairs' kernels run on up to
    :data:`PAIR_THREADS` threads; the report is built in pair order, the same numbers."""
    from ..timeline import output_times
    from . import broad

    figs = [b if isinstance(b, Figure) else Figure.of(b, up) for b in bodies]
    t_out = output_times(max(float(ft[-1]) for ft in frame_times), fps)
    n_out = len(t_out)
    # every output frame up to MEASURE_SAMPLES of them; a longer timeline every k-th (the
    # lists below hold the samples, ``stride`` = step; frame ranges are in output frames)
    step = max(1, -(-n_out // MEASURE_SAMPLES))
    t = t_out[::step]
    kt = np.asarray(keyframe_times, dtype=float)
    seg_of = np.clip(np.searchsorted(kt, t + 1e-9, side="right") - 1, 0, len(kt) - 1)
    every = pair_names(names)
    near = float(near_m)
    if exhaustive:
        pairs = every
    else:
        g = list(ground_axes(up))
        centres = [f.centre[:, g] for f in figs]
        reach = [f.reach[:, 0] for f in figs]
        pairs = broad.near(frame_times, centres, reach, margin=near).pairs()
        if pairs:   # then the discs at the instants measured (a nanometre to spare)
            pi, pj = np.array(pairs, dtype=np.intp).T
            gap = broad.sample_gaps(frame_times, centres, reach, np.r_[t, kt], pi, pj)
            pairs = [p for p, gp in zip(pairs, gap.tolist(), strict=True)
                     if not gp >= near + 1e-9]
    held = _Held(figs, frame_times, t, kt, pairs)
    out_pairs: dict[str, Any] = {}
    for (i, j), (d, dt, dp, dk_all, dk_parts) in _pair_kernels(pairs, held):
        depth_p = np.maximum(0.0, -dp)                               # (M, C, C)
        key_parts = _part_depths(np.maximum(0.0, -dk_parts))
        dk = np.where(np.isfinite(dk_all), np.maximum(0.0, -dk_all), 0.0).tolist()
        keys = [{"index": k + 1, "max_depth_m": dk[k], "parts_depth_m": key_parts[k]}
                for k in np.flatnonzero(np.asarray(dk) > 0.0).tolist()]
        segs = _segment_rows(d, dt, depth_p, seg_of, len(kt), step, n_out, near)
        fin = d[np.isfinite(d)]
        fint = dt[np.isfinite(dt)]
        out_pairs[f"{names[i]}|{names[j]}"] = {
            "between": [names[i], names[j]],
            "min_distance_m": float(fin.min()) if fin.size else None,
            "max_depth_m": float(max(0.0, -fin.min())) if fin.size else 0.0,
            "torso_max_depth_m": float(max(0.0, -fint.min())) if fint.size else 0.0,
            "parts_depth_m": _part_depths(depth_p.max(axis=0)[None])[0] if len(depth_p)
            else {},
            "keyframes": keys,
            "segments": segs,
            "distance_m": _listed(d),
            "torso_distance_m": _listed(dt),
        }
        held.done(i, j)
    near_keys = set(out_pairs)
    return {"fps": float(fps), "stride": step, "frames": n_out,
            "touch_m": TOUCH, "warn_depth_m": params.warn_depth,
            "radii": {k: params.radius(k) for k in RADII},
            "near_m": near, "n_segments": len(kt), "pairs": out_pairs,
            "never_near": [f"{names[i]}|{names[j]}" for i, j in every
                           if f"{names[i]}|{names[j]}" not in near_keys]}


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
    #: blend(i0, i1, w, displacement): the capsules at (1 - w) frame i0 + w frame i1, each
    #: frame displaced first (None: built and blended here)
    blend_fn: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None],
                       Bodies] | None = None
    #: joints_fn(frames): the capsules' joints at those frames (F, J, 3), the joints at
    #: each capsule's two ends (B,) and the capsules' Bodies of no frame (radii, parts)
    joints_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, Bodies]
                        ] | None = None

    def joints(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Bodies]:
        """The joints (F, J, 3) of the capsules at source ``frames``, the joints at each
        capsule's two ends (B,), and the capsules at no frame (their radii, torso flags and
        parts); without joints of its own, a capsule's two ends are its joints."""
        if self.joints_fn is not None:
            return self.joints_fn(frames)
        b = self.build(np.asarray(frames, dtype=np.intp))
        k = len(b.radius)
        return (np.concatenate([b.a, b.b], axis=1), np.arange(k, dtype=np.intp),
                np.arange(k, 2 * k, dtype=np.intp), b)

    def blend(self, i0: np.ndarray, i1: np.ndarray, w: np.ndarray,
              displacement: np.ndarray | None = None) -> Bodies:
        """The capsules (M, B, 3) at the blends ``(1 - w) i0 + w i1`` of source frames,
        each frame moved by its ``displacement`` (N, 3) first (linear between frames, as
        :func:`at_times`)."""
        if self.blend_fn is not None:
            return self.blend_fn(i0, i1, w, displacement)
        need, inv = np.unique(np.concatenate([i0, i1]), return_inverse=True)
        b = self.build(need)
        if displacement is not None:
            b = b.moved(displacement[need])
        k0, k1 = inv[: len(i0)], inv[len(i0):]
        wf = w[:, None, None]
        return Bodies((1.0 - wf) * b.a[k0] + wf * b.a[k1], (1.0 - wf) * b.b[k0] + wf * b.b[k1],
                      b.radius, b.torso, b.parts)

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


def skeleton_reach(positions: np.ndarray, node_names: Sequence[str],
                   parents: Sequence[int], up: int, params: ClearanceParams) -> np.ndarray:
    """A skeleton's :attr:`Figure.reach` (N, 2) at every frame of ``positions``: the same
    however the take is turned or shifted, so performers of one take share it."""
    return _Bones.of(node_names, parents, params).reach(positions, up)


def skeleton_figure(positions: np.ndarray, node_names: Sequence[str], parents: Sequence[int],
                    yaw: np.ndarray, shift: np.ndarray, up: int, params: ClearanceParams,
                    reach: np.ndarray | None = None) -> Figure:
    """The :class:`Figure` of a skeleton (its capsules as :func:`skeleton_bodies` builds
    them, for the frames asked for): the centre is the root joint's place, the reach the
    farthest capsule joint from it on the ground plane plus the largest radius (a turn
    about the up axis keeps it: :func:`skeleton_reach`, given as ``reach`` where known).
    Its blends of two frames interpolate the bones' joints and then take the capsules'
    ends from them (the same numbers as blending the ends). The bones' joints are taken
    from ``positions`` for the frames asked for, never for the whole take at once (a
    120 000-frame take's would be 80 MB more to hold)."""
    capsules = _Bones.of(node_names, parents, params)
    pos = np.asarray(positions, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    shift = np.asarray(shift, dtype=float)
    if reach is None:
        reach = capsules.reach(pos, up)
    from ..geometry import yaw_matrices

    root = pos[:, 0]
    if len(yaw) and np.all(yaw == yaw[0]):
        centre = root @ yaw_matrices(yaw[:1], up)[0].T
    else:
        centre = np.einsum("nij,nj->ni", yaw_matrices(yaw, up), root)
    centre = centre + shift

    def build(frames: np.ndarray) -> Bodies:
        return capsules.of_joints(capsules.world(pos[frames], yaw[frames], shift[frames], up))

    def blend(i0: np.ndarray, i1: np.ndarray, w: np.ndarray,
              displacement: np.ndarray | None) -> Bodies:
        need, inv = np.unique(np.concatenate([i0, i1]), return_inverse=True)
        world = capsules.world(pos[need], yaw[need], shift[need], up)
        if displacement is not None:
            world += displacement[need][:, None, :]
        k0, k1 = inv[: len(i0)], inv[len(i0):]
        wf = w[:, None, None]
        return capsules.of_joints((1.0 - wf) * world[k0] + wf * world[k1])

    none = capsules.of_joints(np.zeros((0, len(capsules.used), 3)))

    def at_frames(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Bodies]:
        f = np.asarray(frames, dtype=np.intp)
        if len(f) and f[-1] - f[0] + 1 == len(f):     # a run of frames: views, no copies
            f = slice(int(f[0]), int(f[-1]) + 1)       # type: ignore[assignment]
        world = capsules.world(pos[f], yaw[f], shift[f], up)
        return world, capsules.ia, capsules.ib, none

    return Figure(centre, reach, build, blend, at_frames)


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
    closest pair (-1 where none); midpoint bounds pick the pairs measured exactly
    (compiled: :func:`kinesync.method.capsules.pulled_pairs`)."""
    from .capsules import pulled_pairs

    m = x.a.shape[0]
    best = np.full(m, np.inf)
    px = np.full((m, 3), np.nan)
    py = np.full((m, 3), np.nan)
    bx = np.full(m, -1, dtype=np.intp)
    by = np.full(m, -1, dtype=np.intp)
    if m == 0 or not (x.torso.any() or y.torso.any()):
        return best, px, py, bx, by
    lim = np.array(np.broadcast_to(np.asarray(below, dtype=float), (m,)))
    pulled_pairs(_kernel_array(x.a), _kernel_array(x.b), _kernel_array(x.radius),
                 _kernel_array(x.torso, np.bool_), _kernel_array(y.a), _kernel_array(y.b),
                 _kernel_array(y.radius), _kernel_array(y.torso, np.bool_), lim, best, px, py,
                 bx, by)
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
    from . import broad

    # the overlap the relations ask for at the knots of either performer, where both play
    # (as placed, before any pull: knots are fixed); worked out for a pair when it first
    # comes near, as the rest of its bookkeeping
    disp0 = [d.copy() for d in disp]
    allow: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    first_depth: dict[str, list[float]] = {}
    sides: dict[tuple[int, int], tuple[_Side, _Side]] = {}
    limit: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}

    def meet(i: int, j: int) -> None:
        kt = np.unique(np.concatenate([times[i][keys[i]], times[j][keys[j]]]))
        si = source_frames_at(times[i], kt)
        sj = source_frames_at(times[j], kt)
        both = np.isfinite(si) & np.isfinite(sj)
        depth = np.zeros(len(kt))
        if both.any():
            bi = _blend(figs[i], disp0[i], si[both])
            bj = _blend(figs[j], disp0[j], sj[both])
            d, *_ = pulled_clearance(bi, bj)
            depth[both] = np.where(np.isfinite(d) & (d < 0.0), -d, 0.0)
        allow[(i, j)] = (kt, depth)
        own = np.searchsorted(kt, times[i][keys[i]])
        first_depth[f"{names[i]}|{names[j]}"] = [float(x) for x in depth[own]]
        sides[(i, j)] = (_side(i, j, 1.0, times, figs), _side(j, i, -1.0, times, figs))
        limit[(i, j)] = tuple(-_allowance(depth, kt, times[s.me], contact) - TOLERANCE
                              for s in sides[(i, j)])

    # the broad phase (method/broad.py): a pair whose boxes on the floor never meet in a
    # window cannot reach into a torso (the pulled clearance is at least the discs' gap,
    # and the limit is below zero), so only the pairs that meet are looked at; a
    # performer's boxes are worked out again when its path changed
    edges = broad.window_edges(times)
    reach_all = [f.reach[:, 0] for f in figs]

    def boxes_of(p: int) -> np.ndarray:
        return broad.performer_boxes(times[p], figs[p].centre[:, g] + disp[p][:, g],
                                     reach_all[p], edges)

    boxes = np.stack([boxes_of(p) for p in range(n)], axis=1)
    left: dict[str, float] = {}
    left_parts: dict[str, dict[str, float]] = {}
    stuck = [np.zeros(len(ft), dtype=bool) for ft in times]
    # per side, a lower bound of the pulled clearance at every frame for the displacement
    # ``seen``: measured exactly where it was below the limit plus SLACK, the centres' gap
    # elsewhere, less how far the roots have moved since (a frame is measured again only
    # where that bound falls below the limit)
    low: dict[tuple[int, int, int], np.ndarray] = {}
    low_at: dict[tuple[int, int, int], int] = {}    # the round that last kept it up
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
        _, pi, pj = broad.sweep_and_prune(boxes)
        for i, j in sorted(set(zip(pi.tolist(), pj.tolist(), strict=True))):
            if (i, j) not in sides:
                meet(i, j)
            key = f"{names[i]}|{names[j]}"
            for side, below in zip(sides[(i, j)], limit[(i, j)], strict=True):
                me, other = side.me, side.other
                lk = (i, j, me)
                if low_at.get(lk) != it - 1:     # new, or the pair was apart last round
                    low[lk] = _gap(figs, disp, side, g)
                else:
                    low[lk] -= _moved(side, went)
                low_at[lk] = it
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
            boxes[:, p] = boxes_of(p)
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
    return fig.blend(i0, i1, s - i0, disp)
