"""The composed timeline: which source frame each performer shows at each output instant.

An :class:`Edit` says, for every source frame of one performer, when it plays (output
time, seconds) and the rigid transform that puts it in the world; how far its root moves
(ground plane, metres) is a view of that transform. Sampling edits at the
output rate gives the :class:`Timeline` that the writers, the metrics and the viewer use.
Meshes of different topology cannot be interpolated, so a mesh performer shows the nearest
source frame; skeletons and roots are interpolated at the fractional source frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geometry import yaw_matrices, yaw_matrix


@dataclass(frozen=True)
class Edit:
    """One performer's composition, per source frame i: when it plays and where it stands.

    ``frame_times`` (N,) output time of each source frame (increasing); ``yaw`` (N,)
    radians and ``shift`` (N, 3) metres, the rigid transform that puts source frame i in
    the world: a point ``x`` of the frame, in the input's axes and in metres, lands at
    ``R_up(yaw[i]) @ x + shift[i]`` (a turn about the up axis ``up`` through the input's
    origin, then a shift). The transform is the only edit stored; every writer (BVH, mesh
    frames, USD, viewer, CSV) applies it, none works a turn out again. ``source_root``
    (N, 3): each frame's root as read (input axes, metres, before any placement) and
    ``root`` (N, 3): the take's root as placed (``Take.root``), the two the
    :attr:`displacement` is derived from (references to the take's arrays, not copies)."""

    frame_times: np.ndarray
    yaw: np.ndarray
    shift: np.ndarray
    source_root: np.ndarray
    root: np.ndarray
    up: int = 1

    @cached_property
    def world_root(self) -> np.ndarray:
        """(N, 3) each frame's root in the world: ``R_up(yaw) @ source_root + shift``."""
        y = self.constant_yaw
        if y is not None:
            turned = self.source_root @ yaw_matrix(y, self.up).T
        else:
            turned = np.einsum("nij,nj->ni", yaw_matrices(self.yaw, self.up),
                               self.source_root)
        return turned + self.shift

    @cached_property
    def displacement(self) -> np.ndarray:
        """(N, 3) how far the transform moves the take's root (:attr:`root`) on the
        ground: :attr:`world_root` - :attr:`root`, vertical component 0 (the method's
        ground-plane edit): a view of the transform, computed once."""
        d = self.world_root - self.root
        d[:, self.up] = 0.0
        return d

    @property
    def duration(self) -> float:
        return float(self.frame_times[-1])

    @property
    def constant_yaw(self) -> float | None:
        """The yaw of every frame when the take turns rigidly (radians), else None."""
        y = self.yaw
        return float(y[0]) if len(y) and bool(np.all(y == y[0])) else None

    def yaw_at(self, source_frames: np.ndarray) -> np.ndarray:
        """The yaw at fractional source frames (linear between frames; NaN stays NaN)."""
        return interp_frames(self.yaw, np.asarray(source_frames, dtype=float))


def output_times(duration: float, fps: float) -> np.ndarray:
    """Output instants 0, 1/fps, ... up to ``duration`` (included when it falls on one)."""
    n = int(np.floor(duration * fps + 1e-9)) + 1
    return np.arange(n) / fps


def source_frames_at(frame_times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Fractional source frame shown at output times ``t``; NaN once the take has ended
    (and before it starts)."""
    s = np.interp(t, frame_times, np.arange(len(frame_times), dtype=float))
    eps = 1e-9
    s[(t > frame_times[-1] + eps) | (t < frame_times[0] - eps)] = np.nan
    return s


def interp_frames(values: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Linear interpolation of per-frame ``values`` (N, ...) at fractional frames s (M,);
    NaN in s gives NaN rows."""
    n = values.shape[0]
    ok = np.isfinite(s)
    sc = np.clip(np.where(ok, s, 0.0), 0, n - 1)
    i0 = np.floor(sc).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    f = (sc - i0).reshape((-1,) + (1,) * (values.ndim - 1))
    out = (1.0 - f) * values[i0] + f * values[i1]
    out[~ok] = np.nan
    return out


@dataclass(frozen=True)
class Timeline:
    """Output instants ``times`` (M,) and, per performer, the fractional source frame
    ``source_frames`` (P, M) (NaN after its take ended) and the root ``roots`` (P, M, 3)."""

    names: tuple[str, ...]
    fps: float
    times: np.ndarray
    source_frames: np.ndarray
    roots: np.ndarray


def sample_timeline(names: tuple[str, ...], roots: list[np.ndarray], edits: list[Edit],
                    fps: float) -> Timeline:
    """Sample every performer's edit at the output rate; ``roots`` are the placed roots
    (N, 3) to which each edit's displacement is added."""
    t = output_times(max(e.duration for e in edits), fps)
    s = np.stack([source_frames_at(e.frame_times, t) for e in edits])
    r = np.stack([interp_frames(root + e.displacement, si)
                  for root, e, si in zip(roots, edits, s, strict=True)])
    return Timeline(names=names, fps=fps, times=t, source_frames=s, roots=r)
