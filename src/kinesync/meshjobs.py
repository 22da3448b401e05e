"""The mesh frames fanned out: a mesh sequence's root-track read and its step-6 rewrite,
each frame one job of the one parallel map (:func:`kinesync.parallel.map_jobs`) under an
edit's :class:`~kinesync.run.Run`, with the memory bound of :mod:`kinesync.pool`.

One module for both (not :mod:`kinesync.meshout`, which is step 6 of a composed performer
and would make the take loads, :mod:`kinesync.take`, import the writer): the read and the
rewrite share the frames' memory bound, the map's settings and its failure words. What
one frame takes is in :mod:`kinesync.io.meshseq` and :mod:`kinesync.io.mesh` (codecs, no
fan-out).

- :func:`read_track`: every frame's vertex statistics (:func:`kinesync.io.meshseq.
  frame_stats`), in parallel, as a :class:`~kinesync.io.meshseq.MeshTrack`;
- :func:`write_frames`: step 6 ("Apply to the 3D video") for chosen frames of a
  :class:`~kinesync.io.meshseq.MeshSequence`: each moved rigidly by its transform
  (:class:`FrameJob`, :func:`run_jobs`), losslessly, streaming, each output written
  atomically; then the files the frames refer to beside them (:func:`copy_sidecars`).
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import parallel, pool
from .errors import InputError, KinesyncError, OutputError
from .io.files import Tail
from .io.mesh import mesh_format, translate_frame
from .io.meshseq import (
    MeshSequence,
    MeshTrack,
    frame_kind,
    frame_stats,
    obj_mtllibs,
    place_file,
    safe_rel,
    track_of,
)
from .io.mtl import mtl_textures
from .io.ply import read_ply_header
from .run import Run

__all__ = ["FrameJob", "copy_sidecars", "read_track", "run_jobs", "write_frames"]

Progress = Callable[[int], None]


# ---------------------------------------------------------------- root tracks


def read_track(paths: Sequence[Path], *, splat: bool | None = None, run: Run | None = None,
               progress: Progress | None = None) -> MeshTrack:
    """Read every frame's vertex positions (never faces) and return its centroid, bounding
    box and vertex count, and the :class:`~kinesync.io.meshseq.MeshSequence` (for OBJ
    frames: where the vertex text ends, the ``mtllib`` lines, the BLAKE3 of the frame's
    bytes), :func:`kinesync.io.meshseq.frame_stats` of each. Parallel over frames on
    ``run`` (None: ``Run()``): ``run.jobs`` threads (None: all cores, fewer when the frames
    are too big for the memory, :func:`kinesync.pool.frame_pool_size`; 1: no pool): the
    parse runs in numba kernels that release the GIL, so threads scale like processes
    without each worker paying for numba's start-up. Or on ``run.executor`` (a
    ``concurrent.futures.Executor``, or a Dask ``distributed.Client``: batches of frames as
    cluster tasks). ``progress(k)`` is called with the number of frames read so far.
    InputError naming the frame for a missing/unreadable file, a non-mesh, an empty mesh or
    a NaN/infinite vertex, or a frame of another kind than the first.

    A 3D Gaussian splat frame (``splat``: the scene's word, None: recognised by its
    properties) has the opacity-weighted centroid and the bounding box of its opaque
    splats (:func:`kinesync.io.splat.splat_stats`): nearly transparent floaters decide
    neither its lowest point nor the airborne test."""
    run = Run() if run is None else run
    paths = tuple(Path(p) for p in paths)
    if not paths:
        raise InputError("the mesh sequence is empty")

    def size(n: int | None) -> int:
        return pool.frame_pool_size(paths, requested=n, frame_kind=frame_kind)

    if run.executor is None:   # the frames fit this machine's memory, one at least
        pool.check_memory(paths, frame_kind=frame_kind)
    stats = frame_stats if splat is None else functools.partial(frame_stats, splat=splat)
    results = parallel.map_jobs(stats, paths, run, size=size, progress=progress,
                                what="frames")
    return track_of(paths, results, splat)


# ---------------------------------------------------------------- step 6: frame jobs
@dataclass(frozen=True)
class FrameJob:
    """Write ``src`` moved by ``offset`` (FILE units, added to every vertex position) to
    ``dst``: a pure, picklable unit of work (step 6, "Apply to the 3D video"). ``yaw``
    (radians) != 0 first turns the frame about axis ``up`` (0, 1, 2) through the file's
    origin: p' = geometry.yaw_matrix(yaw, up) @ p + offset (see
    :func:`~kinesync.io.mesh.translate_frame`)."""

    src: Path
    dst: Path
    offset: tuple[float, float, float]
    yaw: float = 0.0
    up: int = 1
    tail: Tail | None = None  # from the root-track read: the bytes it may copy unread
    splat: bool | None = None  # a 3D Gaussian splat frame (None: by its properties)


def _run_job(job: FrameJob) -> None:
    try:
        with np.errstate(all="ignore"):  # bad values are InputErrors, not numpy warnings
            translate_frame(job.src, job.dst, job.offset, job.yaw, job.up, tail=job.tail,
                            splat=job.splat)
    except KinesyncError:
        raise
    except Exception as exc:  # noqa: BLE001 - any other failure names the frame
        raise InputError(
            f"cannot translate the frame ({type(exc).__name__}: {exc})", file=job.src
        ) from exc


def _job_failed(job: FrameJob, exc: Exception) -> None:
    """A job that failed outside :func:`_run_job` (its worker, the executor): the error
    names the source frame."""
    if isinstance(exc, KinesyncError):
        raise exc
    raise InputError(f"translating the frame failed ({type(exc).__name__}: {exc})",
                     file=job.src) from exc


def _job_dst(job: FrameJob) -> Path:
    return Path(job.dst)


def run_jobs(jobs: Sequence[FrameJob], run: Run | None = None, *,
             progress: Progress | None = None) -> None:
    """Run :func:`~kinesync.io.mesh.translate_frame` for every job (step 6, "Apply to the 3D
    video") through :func:`kinesync.parallel.map_jobs` on ``run`` (None: ``Run()``):

    - default: ``run.jobs`` threads (None: ``os.cpu_count()``, fewer when the frames are too
      big for the memory, :func:`kinesync.pool.frame_pool_size`; the rewrite runs in numba
      kernels and file I/O that release the GIL, so threads use every core without each
      worker process paying numba's start-up); ``jobs=1``: in this process, no pool;
    - ``run.executor``: any ``concurrent.futures.Executor`` (not shut down here), or a Dask
      ``distributed.Client``: the jobs then run in batches as cluster tasks. Jobs are small
      and picklable; the source frames must be readable and the output folder writable from
      the workers;
    - streaming: at most ``2 x workers`` jobs are in flight, so memory stays a few frames;
    - every ``dst`` is written atomically; ``progress(k)`` gets the number of frames done;
    - the first failure cancels the jobs not yet started and is raised: InputError naming the
      source frame (OutputError when the output could not be written). Two jobs writing the
      same file, or a job writing over an input frame, is an OutputError before anything runs.
    """
    jobs = list(jobs)
    for j in jobs:
        if not isinstance(j, FrameJob):
            raise TypeError(f"run_jobs expects FrameJob items, got {type(j).__name__}")
    if not jobs:
        return
    dsts = [os.path.abspath(j.dst) for j in jobs]
    if len(set(dsts)) != len(dsts):
        dup = next(d for d in dsts if dsts.count(d) > 1)
        raise OutputError(f"{dup}: two frame jobs write the same output file")
    srcs = {os.path.abspath(j.src) for j in jobs}
    clash = next((d for d in dsts if d in srcs), None)
    if clash:
        raise OutputError(f"{clash}: a frame job would overwrite an input frame")
    run = Run() if run is None else run
    turned = any(j.yaw != 0.0 for j in jobs)

    def size(n: int | None) -> int:
        return pool.frame_pool_size([j.src for j in jobs], requested=n, turned=turned,
                                    frame_kind=frame_kind)

    if run.executor is None:
        pool.check_memory([j.src for j in jobs], turned=turned, frame_kind=frame_kind)
    parallel.map_jobs(_run_job, jobs, run, size=size, progress=progress,
                      on_error=_job_failed, what="frames", writes=_job_dst)


def write_frames(sequence: MeshSequence, frames: Sequence[int] | np.ndarray, dst_dir: Path,
                 offsets: Sequence[Sequence[float]] | np.ndarray,
                 yaws: Sequence[float] | np.ndarray | float = 0.0, *, up: int = 1,
                 run: Run | None = None, progress: Progress | None = None) -> list[Path]:
    """Step 6 ("Apply to the 3D video") for ``frames`` (indices) of ``sequence``: frame
    ``frames[k]`` turned by ``yaws[k]`` (radians, about axis ``up`` through the file's
    origin; one number: every frame) and moved by ``offsets[k]`` (FILE units), written into
    ``dst_dir`` under its source file name (:func:`run_jobs` on ``run``, ``progress``); what
    the root-track read learnt of each frame spares reading it again. Then the files the
    frames refer to are placed beside them (:func:`copy_sidecars`). Returns the frame files
    written, in ``frames`` order."""
    dst_dir = Path(dst_dir)
    idx = [int(f) for f in frames]
    offs = np.asarray(offsets, dtype=np.float64).reshape(len(idx), 3)
    turn = np.broadcast_to(np.asarray(yaws, dtype=np.float64), (len(idx),))
    job_list = [FrameJob(src=sequence.paths[f], dst=dst_dir / sequence.paths[f].name,
                         offset=(float(o[0]), float(o[1]), float(o[2])), yaw=float(y), up=up,
                         tail=sequence.tails[f], splat=sequence.splat)
                for f, o, y in zip(idx, offs, turn, strict=True)]
    run_jobs(job_list, run, progress=progress)
    copy_sidecars(sequence.frames(idx), dst_dir, run)
    return [j.dst for j in job_list]




# ---------------------------------------------------------------- sidecar files


def _obj_mtllibs_of(frame: tuple[Path, Tail | None]) -> list[str]:
    return obj_mtllibs(*frame)


def copy_sidecars(frames: MeshSequence | Iterable[Path], dst_dir: Path,
                  run: Run | None = None) -> list[Path]:
    """Copy (hard-link where possible) the files the frames refer to beside the output:
    OBJ ``mtllib`` .mtl files and the textures those reference (``map_Kd`` etc., options
    skipped, :mod:`kinesync.io.mtl`); PLY textures named in ``comment TextureFile x.png``.
    Relative paths are kept (the translated frames are assumed to be written directly into
    ``dst_dir``, as their sources sit in their folder). Absolute references are left alone
    (they still resolve); references with ``..`` or to missing files are skipped with a
    warning. ``frames``: the source frame files, or a :class:`MeshSequence` (an OBJ frame's
    ``mtllib`` lines as the root-track read found them: it is not scanned again while
    unchanged; the others are scanned in ``run``'s local threads). Returns the files placed
    in ``dst_dir``."""
    dst_dir = Path(dst_dir)
    placed: list[Path] = []
    seen: set[tuple[Path, Path]] = set()

    def take(src: Path, ref: str, dst_base: Path, owner: Path) -> Path | None:
        if not safe_rel(ref):
            if not Path(ref).is_absolute():
                warnings.warn(
                    f"{owner}: {ref!r} points outside its folder; not copied", stacklevel=3
                )
            return None
        ref_path = Path(ref.replace("\\", "/"))
        s = src / ref_path
        d = dst_base / ref_path
        real = Path(os.path.realpath(s))  # never raises on a symlink loop
        if (real, d) in seen:
            return d
        seen.add((real, d))
        if not s.is_file():
            warnings.warn(f"{owner}: referenced file {ref!r} not found; not copied", stacklevel=3)
            return None
        if place_file(s, d):
            placed.append(d)
        return d

    seq = frames if isinstance(frames, MeshSequence) else MeshSequence(tuple(frames))
    paths = list(seq.paths)
    objs = [(p, t) for p, t in zip(paths, seq.tails, strict=True) if mesh_format(p) == "obj"]
    # mtllib lines: as the root-track read found them, else a scan of the frame (threads)
    scanned = parallel.map_jobs(_obj_mtllibs_of, objs, None if run is None else run.local(),
                                what="sidecars")
    libs = dict(zip((p for p, _t in objs), scanned, strict=True))
    for p in paths:
        if p in libs:
            for ref in libs[p]:
                d = take(p.parent, ref, dst_dir, p)
                if d is None:
                    continue
                mtl_src = p.parent / Path(ref.replace("\\", "/"))
                for tex in mtl_textures(mtl_src):
                    take(mtl_src.parent, tex, d.parent, mtl_src)
        else:
            for ref in read_ply_header(p).texture_files:
                take(p.parent, ref, dst_dir, p)
    return placed
