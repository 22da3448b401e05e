"""One typed composition: what every output reads (the viewer's page, the USD stage, the
CLI's tables, batch and the studio).

A :class:`Composition` is built either from a :class:`~kinesync.result.Result` held in
memory (:meth:`Composition.of_result`: nothing is read from disk) or from a result folder
(:meth:`Composition.read`, through the one checked reader
:func:`kinesync.result_folder.read_result`: every safety check of the folder holds). Both
give the same type with the same fields; where the two really differ the difference is
data, not a second code path:

* a skeleton from memory is the source poses under each frame's rigid transform
  (positions blended between source frames, the channels slerped by
  :func:`kinesync.io.bvh.edited_rows`), from a folder the edited BVH as written;
* a 3D-video performer from memory shows its *source* frames under a per-frame rigid
  transform (:attr:`MeshFrames.transform`), from a folder the rewritten frames.

Heavy parts (a folder's BVHs, a skeleton's channels) are read or computed when first
asked for, once.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import contract, layout
from .method.timing import original_frame_times
from .result_folder import MeshTimeline, SoundFiles, read_result, read_root_csv
from .timeline import output_times, source_frames_at

if TYPE_CHECKING:
    from .io.bvh import BvhTake
    from .result import Result
    from .sound import SceneSound

__all__ = ["Composition", "MeshFrames", "Performance", "Rigid", "SkeletonView", "Skeletons",
           "Sound"]

MODES = ("after", "before")


@dataclass(frozen=True, eq=False)
class SkeletonView:
    """One view (``after`` or ``before``) of a performer's skeleton on the output clock, at
    the output frames where the take plays: ``positions`` (F, nodes, 3) metres in the
    input's axes (every node, end sites included), ``channels`` (F, C) the MOTION rows
    (degrees, file units) in the channel layout of ``rig``, the take whose hierarchy,
    joint names and units they use; ``posed`` the positions those rows give (the forward
    kinematics of ``channels``: ``positions`` itself for a folder's BVH; in memory
    ``positions`` blends the source poses between frames where the rows slerp). Each is
    made when first asked for."""

    _rig: Callable[[], BvhTake]
    _positions: Callable[[], np.ndarray]
    _channels: Callable[[], np.ndarray]
    _posed: Callable[[], np.ndarray] | None = None

    @cached_property
    def rig(self) -> BvhTake:
        return self._rig()

    @cached_property
    def positions(self) -> np.ndarray:
        return self._positions()

    @cached_property
    def channels(self) -> np.ndarray:
        return self._channels()

    @cached_property
    def posed(self) -> np.ndarray:
        if self._posed is None:
            return self.positions
        return self._posed()


@dataclass(frozen=True, eq=False)
class Skeletons:
    """A performer's skeleton: the composition (``after``) and the unedited takes
    (``before``)."""

    after: SkeletonView
    before: SkeletonView

    def view(self, mode: str) -> SkeletonView:
        return self.after if mode == "after" else self.before

    @property
    def node_names(self) -> tuple[str, ...]:
        return tuple(self.after.rig.node_names)

    @property
    def bones(self) -> list[list[int]]:
        """[parent, child] node indices of every bone."""
        from .joints import bones_of

        return bones_of(self.after.rig)


@dataclass(frozen=True)
class MeshFrames:
    """A 3D-video performer's frames: ``timeline`` which source frame each output frame
    shows and where each shown frame's file is (:class:`~kinesync.result_folder.MeshTimeline`).
    ``transform`` None: those files are the edited frames, placed (a result folder);
    else they are the source frames, each placed by ``transform[s] = (shift_m, yaw_deg)``
    (a turn about the up axis through the input's origin, then the shift: a composition in
    memory). ``checked``: the files are to be checked before they are shown (a folder's).
    ``sidecars``: where the materials and textures the shown frames refer to are (their
    paths relative to the frames kept): a result folder's performer folder, or None
    (beside the frames' files)."""

    timeline: MeshTimeline
    transform: dict[int, tuple[list[float], float]] | None = None
    checked: bool = True
    sidecars: Path | None = None


@dataclass(frozen=True)
class Rigid:
    """The rigid transform of every source frame (N,): ``yaw`` radians about the up axis
    and ``shift`` (N, 3) metres (:class:`kinesync.timeline.Edit`); NaN where not known (a
    result folder records it only for the mesh frames it shows)."""

    yaw: np.ndarray
    shift: np.ndarray


@dataclass(frozen=True)
class Sound:
    """The scene's sound: ``files`` the mixes written in a result folder (None in memory:
    rendered when asked, :func:`kinesync.sound.render`), ``scene`` the sounds as read (None
    from a folder)."""

    files: SoundFiles | None = None
    scene: SceneSound | None = None


@dataclass(frozen=True, eq=False)
class Performance:
    """One performer of a composition.

    ``frames[mode]`` the fractional source frame at each output frame (``after``: (M,) on
    :attr:`Composition.times`; ``before``: on :attr:`Composition.before_times`), NaN where
    the take does not play; ``roots[mode]`` the root (same length, 3) in metres, input
    axes, NaN where it does not play (None where the folder holds none); ``rigid[mode]``
    each source frame's transform; ``entry`` its report.json entry."""

    name: str
    kind: str
    index: int
    entry: contract.Performer
    source_fps: float
    source_frames: int
    metres_per_unit: float
    frames: dict[str, np.ndarray]
    rigid: dict[str, Rigid]
    skeleton: Skeletons | None
    mesh: MeshFrames | None
    audio: Path | None
    _roots: Callable[[], dict[str, np.ndarray | None]]

    @cached_property
    def roots(self) -> dict[str, np.ndarray | None]:
        return self._roots()


@dataclass(frozen=True, eq=False)
class Composition:
    """A composed scene as every output reads it: ``report`` report.json's summary (plain
    JSON values; from a folder the file as written, with its files and provenance),
    ``times`` (M,) the output instants, ``before_times`` those of the unedited takes, the
    performers, the sound. ``path``: the result folder (read, or the one the result was
    written to), else the scene file (a composition only in memory)."""

    path: Path
    report: contract.Summary
    up: str
    output_fps: float
    times: np.ndarray
    before_times: np.ndarray
    performers: tuple[Performance, ...]
    sound: Sound | None
    in_memory: bool

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.performers]

    @property
    def events(self) -> list[contract.Event]:
        return list(self.report["events"])

    @property
    def segments(self) -> list[contract.Segment]:
        return list(self.report["segments"])

    @property
    def relations(self) -> list[dict[str, Any]]:
        """Every relation, at its event (the event's ``index`` beside it)."""
        return [{**r, "event": k["index"]} for k in self.events for r in k["relations"]]

    @property
    def metrics(self) -> dict[str, Any]:
        return dict(self.report.get("metrics") or {})

    @property
    def warnings(self) -> list[contract.Warning]:
        return list(self.report["warnings"])

    @property
    def clearance(self) -> contract.Clearance | None:
        return self.report["clearance"]

    # ------------------------------------------------------------------ constructors
    @classmethod
    def of_result(cls, result: Result, folder: str | Path | None = None) -> Composition:
        """The composition of ``result``, in memory. ``folder``: the result folder
        :func:`kinesync.result_writer.write_result` wrote for it, which then names the
        sound files and the mesh frames' textures there (only their presence is looked
        at; nothing is read). Without it the composition has no sound files (the studio
        renders its mixes when asked)."""
        from .meshout import nearest_frames

        scene = result.scene
        up = "z" if scene.up == 2 else "y"
        tl = {"after": result.timeline("after"), "before": result.timeline("before")}
        root = Path(folder).resolve() if folder is not None else Path(scene.path).resolve()
        rep = result.summary
        perfs = []
        for i, p in enumerate(result.performers):
            t = p.take
            frames = {m: tl[m].source_frames[i] for m in MODES}
            roots = {m: tl[m].roots[i] for m in MODES}
            skel = None
            if t.skeleton is not None:
                skel = Skeletons(*(_memory_skeleton(t, getattr(p, m), frames[m], roots[m])
                                   for m in MODES))
            mesh = None
            if t.mesh_paths:
                paths = t.mesh_paths
                shown = nearest_frames(frames["after"])
                shown_before = nearest_frames(frames["before"])
                fr = np.unique(shown[shown >= 0])
                last = np.flatnonzero(shown_before >= 0)
                shift = dict(zip(fr.tolist(), p.after.shift[fr].tolist(), strict=True))
                yaw_of = dict(zip(fr.tolist(), np.degrees(p.after.yaw[fr]).tolist(),
                                  strict=True))
                mt = MeshTimeline(
                    dir=paths[0].parent, path=Path(scene.path),
                    format=paths[0].suffix[1:].lower(),
                    metres_per_unit=float(t.metres_per_unit),
                    yaw_deg=math.degrees(float(p.after.yaw[0])), after=shown,
                    file_of={int(s): paths[s] for s in fr}, displacement_of=shift,
                    before=shown_before[: int(last[-1]) + 1 if len(last) else 0],
                    sources=[str(q) for q in paths],
                    before_yaw_deg=math.degrees(p.before.constant_yaw or 0.0),
                    before_offset_m=[float(x) for x in p.before.shift[0]], splat=t.splat)
                mesh = MeshFrames(mt, {s: (shift[s], yaw_of[s]) for s in shift}, checked=False,
                                  sidecars=None if folder is None
                                  else root / layout.mesh_dir(t.name))
            audio = None
            if folder is not None and result.sound is not None \
                    and t.name in result.sound.performers \
                    and (root / layout.audio(t.name)).is_file():
                audio = root / layout.audio(t.name)
            entry = next(e for e in rep["performers"] if e["name"] == t.name)
            perfs.append(Performance(
                name=t.name, kind=t.kind, index=i, entry=entry, source_fps=float(t.fps),
                source_frames=int(t.n_frames), metres_per_unit=float(t.metres_per_unit),
                frames=frames,
                rigid={m: Rigid(getattr(p, m).yaw, getattr(p, m).shift) for m in MODES},
                skeleton=skel, mesh=mesh, audio=audio,
                _roots=functools.partial(dict, roots)))
        sound = None
        if result.sound is not None:
            files = None
            if folder is not None:
                from . import sound as snd

                music = root / snd.MUSIC_FILE
                if (root / snd.MIX_FILE).is_file():   # written (some sound plays)
                    # the level and rate are report.json's (``sound.mix``), not held here
                    files = SoundFiles(mix=root / snd.MIX_FILE, before=root / snd.BEFORE_FILE,
                                       music=music if music.is_file() else None,
                                       gain_db=math.nan, sample_rate=0)
            sound = Sound(files=files, scene=result.sound)
        return cls(path=root, report=rep, up=up, output_fps=float(scene.output_fps),
                   times=tl["after"].times, before_times=tl["before"].times,
                   performers=tuple(perfs), sound=sound, in_memory=True)

    @classmethod
    def read(cls, folder: str | Path) -> Composition:
        """The composition a result folder holds, read and checked by
        :func:`kinesync.result_folder.read_result` (InputError naming the file and field
        for anything missing, malformed or pointing outside). The BVHs are read when
        first asked for."""
        res = read_result(folder)
        rep = res.report
        fps = res.output_fps
        times = res.times
        before_n = [_before_frames(p.entry) for p in res.performers]
        dur = max([float((p.entry.get("duration_s") or {}).get("before", 0.0) or 0.0)
                   for p in res.performers], default=0.0)
        before_times = output_times(dur, fps) if res.performers else np.zeros(0)
        perfs = []
        for i, p in enumerate(res.performers):
            frames = {"after": res.source_frames[p.name],
                      "before": _before_source(before_n[i], before_times)}
            skel = None
            if p.bvh is not None and p.bvh_before is not None:
                skel = Skeletons(_folder_skeleton(p.bvh, p.metres_per_unit, p.name, "after"),
                                 _folder_skeleton(p.bvh_before, p.metres_per_unit, p.name,
                                                  "before"))
            mesh = None if p.mesh is None else MeshFrames(p.mesh)
            n_src = int(p.entry.get("frames", 0) or 0)
            perfs.append(Performance(
                name=p.name, kind=p.kind, index=i, entry=p.entry,
                source_fps=float(p.entry.get("source_fps", fps)), source_frames=n_src,
                metres_per_unit=p.metres_per_unit, frames=frames,
                rigid=_folder_rigid(p.mesh, n_src), skeleton=skel, mesh=mesh,
                audio=p.audio,
                _roots=functools.partial(_folder_roots, p.root_csv, skel, mesh,
                                         frames, len(times))))
        sound = None if res.sound is None else Sound(files=res.sound)
        return cls(path=res.path, report=rep, up=res.up, output_fps=fps, times=times,
                   before_times=before_times, performers=tuple(perfs), sound=sound,
                   in_memory=False)


# ---------------------------------------------------------------------------- in memory
def _memory_skeleton(t: Any, edit: Any, sf_all: np.ndarray, roots: np.ndarray
                     ) -> SkeletonView:
    """A take's skeleton under its edit, at the output frames where it plays."""
    ok = np.isfinite(sf_all)
    skel = t.skeleton

    def positions() -> np.ndarray:
        sf = sf_all[ok]
        n = t.n_frames
        i0 = np.clip(np.floor(sf).astype(np.int64), 0, n - 1)
        i1 = np.minimum(i0 + 1, n - 1)
        f = (sf - i0)[:, None, None]
        yaw = edit.constant_yaw
        if yaw is not None:   # a rigid turn: the blend of two frames turned once
            g = f[:, :, 0]
            pos = skel.positions
            out = _turned(pos[i0] * (1.0 - f) + pos[i1] * f, np.full(len(sf), yaw), t.up)
            out += (edit.shift[i0] * (1.0 - g) + edit.shift[i1] * g)[:, None, :]
            return out
        w = [_turned(skel.positions[idx], edit.yaw[idx], t.up) + edit.shift[idx][:, None, :]
             for idx in (i0, i1)]
        return (1.0 - f) * w[0] + f * w[1]

    def channels() -> np.ndarray:
        from .io.bvh import edited_rows

        src = sf_all[ok]
        yaw: float | np.ndarray | None = edit.constant_yaw
        if yaw is None:  # a slowly varying turn: one yaw per output frame
            yaw = edit.yaw_at(src)
        return edited_rows(skel, source_frames=src, root_m=roots[ok], yaw_rad=yaw, up=t.up)

    def posed() -> np.ndarray:
        from .io.bvh import rows_positions

        return rows_positions(skel, view.channels)

    view = SkeletonView(lambda: skel, positions, channels, posed)
    return view


def _turned(points: np.ndarray, yaw: np.ndarray, up: int) -> np.ndarray:
    """Points (M, J, 3) each frame turned by its yaw (M,) about the up axis
    (``R_up(yaw_m) x``, :func:`kinesync.geometry.yaw_matrices`), on the two ground axes."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    a, b = (up + 1) % 3, (up + 2) % 3
    out = np.array(points, dtype=float)
    out[..., a] = c * points[..., a] - s * points[..., b]
    out[..., b] = s * points[..., a] + c * points[..., b]
    return out


# ---------------------------------------------------------------------------- a folder
def _before_frames(entry: contract.Performer) -> tuple[int, float]:
    """(source frames, source fps) of a performer's report entry (both checked by the
    schema: a whole number of frames from 1, a frame rate)."""
    return int(entry["frames"]), float(entry["source_fps"])


def _before_source(n_fps: tuple[int, float], before_times: np.ndarray) -> np.ndarray:
    """The unedited take's source frame at each output instant (its original timing)."""
    n, sfps = n_fps
    if n <= 0:
        return np.full(len(before_times), np.nan)
    return source_frames_at(original_frame_times(n, sfps), before_times)


def _folder_skeleton(path: Path, mpu: float, name: str, mode: str) -> SkeletonView:
    """A written BVH, read (and checked) when first asked for."""
    from .result_folder import need_file

    @functools.cache
    def take() -> BvhTake:
        from .io.bvh import read_bvh

        what = "edited" if mode == "after" else "unedited"
        return read_bvh(need_file(path, f"the {what} skeleton of performer '{name}'"),
                        metres_per_unit=mpu)

    def channels() -> np.ndarray:
        from .io.bvh import channel_layout

        return channel_layout(take()).raw

    return SkeletonView(take, lambda: take().positions, channels)


def _folder_rigid(tl: MeshTimeline | None, n: int) -> dict[str, Rigid]:
    """What a folder records of each source frame's transform: a mesh performer's shown
    frames' shifts after (their yaw only as the first one's), its one before transform."""
    yaw, shift = np.full(n, np.nan), np.full((n, 3), np.nan)
    byaw, bshift = np.full(n, np.nan), np.full((n, 3), np.nan)
    if tl is not None:
        for s, d in tl.displacement_of.items():
            if 0 <= s < n:
                shift[s] = d[:3]
        byaw[:] = math.radians(tl.before_yaw_deg)
        bshift[:] = tl.before_offset_m
    return {"after": Rigid(yaw, shift), "before": Rigid(byaw, bshift)}


def _fill(rows: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(len(ok), 3): ``rows`` at the true entries of ``ok`` in order, NaN elsewhere."""
    out = np.full((len(ok), 3), np.nan)
    k = np.flatnonzero(ok)[: len(rows)]
    out[k] = rows[: len(k)]
    return out


def _folder_roots(root_csv: Path | None, skel: Skeletons | None, mesh: MeshFrames | None,
                  frames: dict[str, np.ndarray], n_out: int) -> dict[str, np.ndarray | None]:
    """A folder performer's roots: after from its root CSV (else its edited BVH), before
    from its unedited BVH, or for a 3D video the after root less each shown frame's
    recorded shift plus the one before offset."""
    csv = None if root_csv is None else read_root_csv(root_csv)
    out: dict[str, np.ndarray | None] = {"after": None, "before": None}
    if skel is not None:
        for m in MODES:
            out[m] = _fill(skel.view(m).positions[:, 0, :], np.isfinite(frames[m]))
    if csv is not None:
        out["after"] = csv
    if mesh is not None and out["before"] is None and csv is not None:
        tl = mesh.timeline
        file_of = tl.file_of
        n_src = max([len(tl.sources), *(s + 1 for s in file_of)], default=0)
        disp = np.zeros((n_src, 3))
        known = np.zeros(n_src, dtype=bool)
        if tl.displacement_of:
            ks = np.fromiter(tl.displacement_of, dtype=np.int64, count=len(tl.displacement_of))
            disp[ks] = np.asarray(list(tl.displacement_of.values()), dtype=np.float64)[:, :3]
            known[ks] = True
        if known.any() and not known.all():
            k = np.flatnonzero(known)
            disp = np.stack([np.interp(np.arange(n_src), k, disp[k, c]) for c in range(3)], -1)
        sf = frames["after"]
        n = min(len(sf), len(csv))
        sf, rc = sf[:n], csv[:n]
        ok = ~np.isnan(sf)
        if len(disp) and ok.any():
            k = np.arange(len(disp))
            dd = np.stack([np.interp(sf[ok], k, disp[:, c]) for c in range(3)], axis=-1)
            out["before"] = rc[ok] - dd + np.asarray(tl.before_offset_m)
    return out
