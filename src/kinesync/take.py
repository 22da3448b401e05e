"""Take: one performer loaded, in metres, in the world (after its initial placement).

The only place where the core meets the file readers: a :class:`Take` carries the root
track, the feet and the keyframes as arrays, and a handle to its sources that only the
writers use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from .errors import InputError
from .geometry import yaw_matrix
from .joints import find_feet
from .limits import MAX_COORD_M
from .method.contacts import lowest_point
from .scene import PerformerSpec, Placement, Scene

if TYPE_CHECKING:
    from .io.bvh import BvhTake
    from .io.meshseq import MeshSequence
    from .run import Run


class Skeleton(Protocol):
    """What the core reads of a take's skeleton (:class:`kinesync.io.bvh.BvhTake`
    implements it; the BVH writer and the USD stage, at the edges, read the file's
    hierarchy from the io class itself): every node's world position per frame."""

    @property
    def path(self) -> Path: ...
    @property
    def fps(self) -> float: ...
    @property
    def node_names(self) -> tuple[str, ...]: ...
    @property
    def positions(self) -> np.ndarray: ...     # (N, J, 3) metres, the file's axes
    @property
    def n_frames(self) -> int: ...
    @property
    def root(self) -> np.ndarray: ...          # (N, 3)
    @property
    def parents(self) -> tuple[int, ...]: ...  # each node's parent (-1: the root)


class Frames(Protocol):
    """What the core reads of a take's per-frame files (a mesh or splat sequence:
    :class:`kinesync.io.meshseq.MeshSequence` implements it)."""

    @property
    def paths(self) -> tuple[Path, ...]: ...
    @property
    def splat(self) -> bool | None: ...
    def known_digests(self) -> dict[str, str]: ...


@dataclass(frozen=True)
class Rigid:
    """A turn of the whole take by ``yaw_rad`` about the up axis through the origin, then
    ``shift`` on the ground plane (metres): the orientation fit's rigid turn."""

    yaw_rad: float
    shift: tuple[float, float, float]


@dataclass(frozen=True)
class Varying:
    """A slowly varying turn (beyond the paper): one angle (radians) per source frame of
    ``frames``, interpolated between them; each root step turns by its frame's yaw (speeds
    kept) and each frame's body about its root (:func:`turned_varying`)."""

    keyframe_yaw: tuple[float, ...]
    frames: tuple[int, ...]


@dataclass(frozen=True)
class Take:
    """One performer, in source coordinates with its placement beside it.

    Stored as read (input axes, metres): ``source_root`` (N, 3), ``source_feet`` (N, F, 3)
    of a skeleton, ``source_bottom`` (N,) the lowest point of each mesh frame (None for a
    skeleton: its feet give it); ``place`` the scene's placement (paper Fig. 2) and
    ``turns`` the orientation fit's turns after it, in order (:class:`Rigid`,
    :class:`Varying`). The world views are derived from them, once: ``root``, ``feet``,
    ``bottom`` (the lowest point after the scene's placement: a turn about the up axis
    keeps every height), ``placement`` (the scene's placement and the rigid turns, what the
    writers apply to the skeleton) and ``yaw_track`` (the varying turns' yaw per frame).
    ``keyframes`` (m,) the source frames of its knots: its events in source order (the
    shared keyframes, or its [[events]]), ``event_of`` (m,) the scene event of each
    (:attr:`kinesync.scene.Scene.all_events`)."""

    name: str
    fps: float
    source_root: np.ndarray
    keyframes: np.ndarray
    place: Placement
    up: int
    source_feet: np.ndarray | None = None
    source_bottom: np.ndarray | None = None
    foot_names: tuple[str, ...] = ()
    skeleton: Skeleton | None = None      # when the performer has a BVH
    mesh: Frames | None = None            # the frame files (and what their read learnt)
    metres_per_unit: float = 1.0
    floor: float | None = None
    turns: tuple[Rigid | Varying, ...] = ()
    event_of: np.ndarray | None = None    # (m,) the event of each knot (set by compose)

    @cached_property
    def _world(self) -> tuple[np.ndarray, np.ndarray | None, Placement, np.ndarray | None]:
        """(root, feet, placement, yaw_track): the source under ``place``, then each turn."""
        root = place(self.source_root, self.place, self.up)
        feet = None if self.source_feet is None else place(self.source_feet, self.place,
                                                           self.up)
        placement, track = self.place, None
        for turn in self.turns:
            if isinstance(turn, Rigid):
                r = yaw_matrix(turn.yaw_rad, self.up)
                sh = np.array(turn.shift, dtype=float)
                sh[self.up] = 0.0
                t0 = np.asarray(placement.translate, dtype=float)
                placement = Placement(yaw_deg=placement.yaw_deg + math.degrees(turn.yaw_rad),
                                      translate=_vec3(r @ t0 + sh))
                root = root @ r.T + sh
                feet = None if feet is None else feet @ r.T + sh
            else:
                root, feet, yaw = _varying(root, feet, np.asarray(turn.frames),
                                           np.asarray(turn.keyframe_yaw), self.up)
                track = yaw if track is None else track + yaw
        return root, feet, placement, track

    @property
    def root(self) -> np.ndarray:
        """(N, 3) world root, metres: the source root placed and turned."""
        return self._world[0]

    @property
    def feet(self) -> np.ndarray | None:
        """(N, F, 3) world positions of the feet (a skeleton), or None."""
        return self._world[1]

    @property
    def placement(self) -> Placement:
        """The scene's placement and the rigid turns after it (yaw, then translation)."""
        return self._world[2]

    @property
    def yaw_track(self) -> np.ndarray | None:
        """(N,) the varying turns' added yaw per frame (radians), or None."""
        return self._world[3]

    @cached_property
    def bottom(self) -> np.ndarray:
        """(N,) the height of each frame's lowest point once placed (lowest foot, or the
        mesh's bounding-box bottom)."""
        if self.source_feet is not None:
            return lowest_point(place(self.source_feet, self.place, self.up), self.up)
        assert self.source_bottom is not None
        return self.source_bottom + self.place.translate[self.up]

    @property
    def n_frames(self) -> int:
        return int(self.source_root.shape[0])

    @property
    def mesh_paths(self) -> tuple[Path, ...]:
        """The per-frame mesh files (none without a mesh)."""
        return () if self.mesh is None else self.mesh.paths

    @property
    def kind(self) -> str:
        """"bvh" (a skeleton), "mesh" (a 3D video) or "mesh+bvh" (a 3D video with a fitted
        skeleton: the meshes are what is shown)."""
        if self.mesh_paths:
            return "mesh+bvh" if self.skeleton is not None else "mesh"
        return "bvh"

    @property
    def label(self) -> str:
        """What a person calls the performer's kind (report, viewer)."""
        video = "3D Gaussian splats" if self.splat else "3D video"
        return {"bvh": "skeleton", "mesh": video,
                "mesh+bvh": f"{video} with skeleton"}[self.kind]

    @property
    def splat(self) -> bool:
        """Are the mesh frames 3D Gaussian splats (the scene's ``splat``, else the first
        frame's PLY properties, :func:`kinesync.io.meshseq.is_splat_file`)?"""
        if self.mesh is None or not self.mesh.paths:
            return False
        if self.mesh.splat is not None:
            return self.mesh.splat
        from .io.meshseq import is_splat_file

        return is_splat_file(self.mesh.paths[0])


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as the plain float triple the frozen dataclasses hold."""
    return (float(v[0]), float(v[1]), float(v[2]))


def turned(take: Take, yaw_rad: float, shift: np.ndarray) -> Take:
    """The whole take turned rigidly by ``yaw_rad`` about the up axis through the origin,
    then shifted (metres; vertical component ignored): roots, feet and the placement that
    the writers apply to the skeleton (a rigid turn deforms nothing). The source stays as
    read; the turn is added to the take's ``turns``."""
    import dataclasses

    sh = np.array(shift, dtype=float)
    sh[take.up] = 0.0
    return dataclasses.replace(take, turns=(*take.turns, Rigid(float(yaw_rad), _vec3(sh))))


def turned_varying(take: Take, keyframe_yaw: np.ndarray,
                   frames: np.ndarray | None = None) -> Take:
    """The take under a slowly varying turn (beyond the paper): per-frame yaw interpolated
    from one angle per keyframe (``frames``: the source frames of the angles, else the
    take's keyframes); each root step is turned by its frame's yaw (speeds kept) and each
    frame's body turns about its root (feet with it). Added to the take's ``turns``."""
    import dataclasses

    at = take.keyframes if frames is None else frames
    turn = Varying(tuple(float(x) for x in np.asarray(keyframe_yaw)),
                   tuple(int(f) for f in np.asarray(at)))
    return dataclasses.replace(take, turns=(*take.turns, turn))


def _varying(root: np.ndarray, feet: np.ndarray | None, frames: np.ndarray,
             keyframe_yaw: np.ndarray, up: int
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(root, feet, yaw) of a :class:`Varying` turn of ``root`` and ``feet``."""
    from .method.orientation import turn_track, yaw_plane

    new_root, yaw = turn_track(root, frames, keyframe_yaw, up)
    new_feet = None
    if feet is not None:
        a, b = yaw_plane(up)
        rel = feet - root[:, None, :]
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        rot = rel.copy()
        rot[..., a] = c * rel[..., a] - s * rel[..., b]
        rot[..., b] = s * rel[..., a] + c * rel[..., b]
        new_feet = new_root[:, None, :] + rot
    return new_root, new_feet, yaw


def place(points: np.ndarray, placement: Placement, up: int) -> np.ndarray:
    """Initial placement (paper Fig. 2): yaw about the up axis through the origin, then
    translate. ``points`` (..., 3) in metres."""
    r = yaw_matrix(math.radians(placement.yaw_deg), up)
    pts = np.asarray(points, dtype=float)
    # one (M, 3) x (3, 3) product (a stack of (F, 3) products took 5x as long)
    return (pts.reshape(-1, 3) @ r.T).reshape(pts.shape) + np.asarray(placement.translate)


def _check_finite(a: np.ndarray, what: str, file: Path | str | None) -> None:
    flat = np.asarray(a).ravel()
    if flat.size:
        # the smallest and largest value (NaN propagates) in two passes without a
        # temporary: the masks below cost 0.1 s on a 120 000-frame take, so they only
        # find the frame of a value that fails
        lo, hi = float(flat.min()), float(flat.max())
        if math.isfinite(lo) and math.isfinite(hi) and max(-lo, hi) <= MAX_COORD_M:
            return
    bad = ~np.isfinite(a)
    if bad.any():
        frame = int(np.argwhere(bad)[0][0])
        raise InputError(f"{what} is not finite (NaN or infinite) at frame {frame}", file=file,
                         hint="repair or trim the take")
    far = np.abs(a) > MAX_COORD_M
    if far.any():
        frame = int(np.argwhere(far)[0][0])
        raise InputError(f"{what} is more than {MAX_COORD_M:g} m from the origin at frame "
                         f"{frame}", file=file, hint="check the units of the take")


def _check_trim(trim: int, n: int, src: Path | str | None, name: str) -> None:
    if trim == 0 and n < 2:   # no trim_first to blame: the take itself is too short
        raise InputError(f"the take has {n} frame{'' if n == 1 else 's'}; at least two are "
                         "needed", file=src, where=f"performer {name!r}",
                         hint="give a take of two frames or more")
    if trim > n - 2:
        raise InputError(f"trim_first = {trim} leaves {max(n - trim, 0)} of the take's {n} "
                         "frames; at least two are needed", file=src,
                         where=f"performer {name!r} trim_first",
                         hint="drop fewer leading frames")


def mesh_sequences(scene: Scene) -> list[list[Path]]:
    """The frame files of each mesh performer of ``scene``, in performer order."""
    from .io import meshseq

    base = scene.base_dir or Path(".")
    return [meshseq.resolve_sequence(s.mesh, base) for s in scene.performers
            if s.mesh is not None]


@dataclass(frozen=True)
class Source:
    """A take as read, before the scene places it: ``fps``, ``root`` (N, 3) and ``feet``
    (N, F, 3) in metres in the file's axes, ``bottom`` (N,) the lowest point of a mesh
    frame (None for a skeleton: its feet give it once placed), the skeleton and the frame
    files. What performers that play one take file share (:func:`source_key`)."""

    fps: float
    root: np.ndarray
    bottom: np.ndarray | None
    feet: np.ndarray | None
    foot_names: tuple[str, ...]
    skeleton: BvhTake | None
    mesh: MeshSequence | None


def source_key(spec: PerformerSpec, base_dir: Path | None = None) -> tuple[object, ...]:
    """What reading ``spec``'s take depends on (its files, units, trimmed frames, feet,
    root and frame rate): performers with one key read the files once."""
    base = Path(".") if base_dir is None else base_dir
    bvh = None if spec.bvh is None else Path(spec.bvh).resolve()
    return (bvh, spec.mesh, str(base.resolve()) if spec.mesh is not None else None,
            spec.metres_per_unit, spec.trim_first, spec.feet, spec.root, spec.splat, spec.fps)


def load_take(spec: PerformerSpec, up: int, base_dir: Path | None = None,
              run: Run | None = None) -> Take:
    """Load one performer of a scene: skeleton (root and feet from the BVH) and/or mesh
    sequence (root = vertex centroid or bounding-box centre, paper §3.1). ``run``'s
    status receives a line of text while a long mesh sequence is read, on its workers."""
    return placed_take(spec, read_source(spec, up, base_dir, run), up)


def read_source(spec: PerformerSpec, up: int, base_dir: Path | None = None,
                run: Run | None = None) -> Source:
    """Read a performer's take (:func:`load_take` without the placement): once for every
    performer of one :func:`source_key`; the mesh root track on ``run``
    (:func:`kinesync.meshjobs.read_track`, None: local threads)."""
    skeleton = None
    feet = None
    foot_names: tuple[str, ...] = ()
    mesh: MeshSequence | None = None
    fps = spec.fps
    root = None
    bottom = None

    trim = spec.trim_first
    full_frames = 0
    if spec.bvh is not None:
        from .io import bvh as bvh_io  # heavy (pybvh, scipy): only for a skeleton

        skeleton = bvh_io.read_bvh(spec.bvh, metres_per_unit=spec.metres_per_unit)
        full_frames = skeleton.n_frames
        _check_trim(trim, full_frames, spec.bvh, spec.name)
        skeleton = bvh_io.trimmed(skeleton, trim)
        foot_names = find_feet(skeleton, spec.feet)
        idx = [skeleton.node_names.index(n) for n in foot_names]
        feet = skeleton.positions[:, idx, :]
        root = skeleton.root
        if fps is not None and abs(fps - skeleton.fps) > 1e-6 * skeleton.fps:
            raise InputError(
                f"fps = {fps} disagrees with the BVH's frame time ({skeleton.fps:.6g} fps)",
                file=spec.bvh, hint="leave fps out for a skeleton performer")
        fps = skeleton.fps
        _check_finite(skeleton.positions, "a joint position", spec.bvh)

    if spec.mesh is not None:
        from .io import meshseq
        from .meshjobs import read_track

        base = base_dir if base_dir is not None else Path(".")
        mesh_paths: tuple[Path, ...] = tuple(meshseq.resolve_sequence(spec.mesh, base))
        meshseq.check_sequence(mesh_paths)   # every frame, before any output is written
        if skeleton is not None and len(mesh_paths) != full_frames:
            raise InputError(
                f"the mesh sequence has {len(mesh_paths)} frames but the BVH has "
                f"{full_frames}", file=spec.mesh,
                hint="frame i of the mesh goes with frame i of the skeleton")
        _check_trim(trim, len(mesh_paths), spec.mesh, spec.name)
        mesh_paths = mesh_paths[trim:]
        mesh = meshseq.MeshSequence(mesh_paths, splat=spec.splat)
        if skeleton is None or spec.root in ("centroid", "bbox_center"):
            n = len(mesh_paths)
            tick = None if run is None or run.status is None else (
                lambda k: run.say(f"reading {spec.name}: mesh frame {k}/{n}"))
            track = read_track(mesh_paths, splat=spec.splat, run=run, progress=tick)
            mesh = track.sequence
            m = spec.metres_per_unit
            if spec.root == "bbox_center":
                mesh_root = 0.5 * (track.bbox_min + track.bbox_max) * m
            else:
                mesh_root = track.centroid * m
            if skeleton is None:
                root = mesh_root
                bottom = track.bbox_min[:, up] * m
            elif spec.root != "skeleton":
                root = mesh_root

    assert root is not None and fps is not None
    return Source(fps=float(fps), root=root, bottom=bottom, feet=feet, foot_names=foot_names,
                  skeleton=skeleton, mesh=mesh)


def placed_take(spec: PerformerSpec, source: Source, up: int) -> Take:
    """The performer ``spec`` playing ``source`` (:func:`read_source`) as the scene places
    it (paper Fig. 2): its roots, feet and lowest points turned and shifted."""
    trim = spec.trim_first
    root = source.root
    feet = source.feet
    bottom = source.bottom
    n = root.shape[0]
    src = spec.bvh if spec.bvh is not None else spec.mesh
    if n < 2:
        raise InputError(f"the take has {n} frame(s); at least two are needed", file=src)
    last = spec.keyframes[-1] if spec.keyframes else 0
    if last > n - 1:
        raise InputError(
            f"keyframe {len(spec.keyframes)} is frame {last} but the take has only {n} frames "
            f"(0..{n - 1})" + (f" after trim_first = {trim}" if trim else ""), file=src,
            where=f"performer {spec.name!r} keyframes",
            hint="keyframes are 0-based source frame indices"
            + (", counted from the first frame kept" if trim else ""))

    take = Take(
        name=spec.name, fps=source.fps, source_root=root, source_bottom=bottom,
        keyframes=np.asarray(spec.keyframes, dtype=np.int64), place=spec.place, up=up,
        source_feet=feet, foot_names=source.foot_names, skeleton=source.skeleton,
        mesh=source.mesh, metres_per_unit=spec.metres_per_unit, floor=spec.floor,
    )
    _check_finite(take.root, "the root", src)
    _check_finite(take.bottom, "the lowest point", src)
    return take
