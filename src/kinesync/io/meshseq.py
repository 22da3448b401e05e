"""Mesh sequences ("3D video"): one OBJ or PLY file per frame, topology free to change.

- :func:`resolve_sequence` turns a printf pattern (``capture/B/frame_%05d.obj``) or a glob
  (``capture/B/*.ply``) into the ordered frame files.
- :func:`read_track` reads only vertex positions, in parallel, and keeps per frame the
  vertex centroid, bounding box and vertex count: the mesh performer's root track (spec,
  "Terms: Root": the centroid of all vertices, or the bounding-box centre); its
  :class:`MeshSequence` holds the frame files with what the read learnt of each (where an
  OBJ's vertex text ends, its ``mtllib`` lines, size and mtime, the BLAKE3 of its bytes).
- :func:`write_frames` applies step 6 ("Apply to the 3D video") to a :class:`MeshSequence`:
  frame i is moved rigidly by its transform (:class:`FrameJob`), losslessly (only vertex
  positions change, see :mod:`kinesync.io.obj` and :mod:`kinesync.io.ply`), in parallel,
  streaming, each output written atomically (:func:`run_jobs`), and the files the frames
  refer to are placed beside them (:func:`copy_sidecars`).

The fan-out is :func:`kinesync.parallel.map_jobs` (threads, an executor or a Dask cluster);
everything here is in FILE units; converting to metres is the caller's business.
"""

from __future__ import annotations

import filecmp
import glob
import os
import re
import shutil
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.errors import InputError, KinesyncError, OutputError
from kinesync.io.files import Tail, check_input
from kinesync.io.mesh import MESH_SUFFIXES, mesh_format, read_vertices, translate_frame
from kinesync.io.mtl import mtl_textures, mtllib_refs
from kinesync.io.obj import obj_has_vertices
from kinesync.io.ply import check_ply, read_ply_header

__all__ = [
    "FrameJob",
    "MeshSequence",
    "MeshTrack",
    "check_output_dir",
    "check_sequence",
    "copy_sidecars",
    "mesh_format",
    "read_track",
    "resolve_sequence",
    "run_jobs",
    "translate_frame",
    "write_frames",
]

_PRINTF = re.compile(r"%(0?)(\d*)d")
_GLOB_CHARS = set("*?[")
Progress = Callable[[int], None]


# ---------------------------------------------------------------- sequences


def _natural_key(text: str) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))


#: Most file-system entries a mesh glob looks at (``**`` over a huge tree): past it the
#: pattern is refused, naming it, instead of walking on.
MAX_GLOB_ENTRIES = 2_000_000


def _match_parts(parts: Sequence[str], pat: Sequence[str]) -> bool:
    """Whether the path components ``parts`` match the glob components ``pat`` (``**``:
    any number of components; a wildcard never matches a hidden name, as :mod:`glob`)."""
    import fnmatch

    if not pat:
        return not parts
    head, rest = pat[0], pat[1:]
    if head == "**":
        return any(_match_parts(parts[i:], rest) for i in range(len(parts) + 1)
                   if all(not q.startswith(".") for q in parts[:i]))
    if not parts:
        return False
    name = parts[0]
    if name.startswith(".") and not head.startswith("."):
        return False
    return fnmatch.fnmatchcase(name, head) and _match_parts(parts[1:], rest)


def _within(path: str, top: str) -> bool:
    return path == top or path.startswith(top.rstrip(os.sep) + os.sep)


def sequence_folder(pattern: str, base_dir: Path) -> Path:
    """The folder a mesh sequence's frames are found in: the part of a pattern before its
    first wildcard (``%``, ``*``, ``?``, ``[``: ``B/**/*.obj`` -> ``B``), a folder given as
    the sequence, or a single frame's folder; relative to ``base_dir``."""
    parts = Path(pattern).parts
    k = next((i for i, q in enumerate(parts) if any(c in q for c in "*?[%")), None)
    if k is not None:
        return base_dir / Path(*parts[:k]) if k else base_dir
    p = base_dir / pattern
    return p if p.is_dir() else p.parent


def bounded_glob(pat: str, base_dir: Path, limit: int = MAX_GLOB_ENTRIES) -> list[str]:
    """The names (relative to ``base_dir``, or absolute) that the glob ``pat`` matches, as
    ``glob.glob(recursive=True)`` gives them, but with ``**`` walking each folder once
    (a symbolic link to a folder already walked, a loop, is not entered again, nor one to a
    folder outside the folder ``**`` starts in) and looking at no more than ``limit``
    entries (InputError past it)."""
    parts = pat.split("/")
    if "**" not in parts:  # no recursion: the standard glob is bounded by the folders named
        return glob.glob(pat, root_dir=str(base_dir))
    k = parts.index("**")
    lead = "/".join(parts[:k])
    rest = parts[k:]
    if lead == "" and pat.startswith("/"):
        lead = "/"
    starts = (glob.glob(lead, root_dir=str(base_dir)) if _GLOB_CHARS & set(lead)
              else [lead])
    out: list[str] = []
    seen: set[tuple[int, int]] = set()
    looked = 0
    for start in starts:
        top = base_dir / start if start else base_dir
        inside = os.path.realpath(top)
        for folder, dirs, files in os.walk(top, followlinks=True):
            try:
                st = os.stat(folder)
            except OSError:
                dirs[:] = []
                continue
            if (st.st_dev, st.st_ino) in seen:  # reached again through a link
                dirs[:] = []
                continue
            seen.add((st.st_dev, st.st_ino))
            # a link to a folder outside the one '**' starts in (a link to /) is not
            # entered: the walk stays in the frames' own tree
            dirs[:] = [d for d in dirs if not os.path.islink(os.path.join(folder, d))
                       or _within(os.path.realpath(os.path.join(folder, d)), inside)]
            looked += len(dirs) + len(files)
            if looked > limit:
                raise InputError(f"the mesh pattern {pat!r} looks at more than {limit} files "
                                 "and folders", file=top,
                                 hint="name the frames' own folder, without '**'")
            rel = os.path.relpath(folder, top)
            sub = [] if rel == "." else rel.split(os.sep)
            for name in dirs + files:
                if _match_parts([*sub, name], rest):
                    out.append(os.path.join(start, *sub, name) if start else
                               os.path.join(*sub, name))
    return out


def resolve_sequence(pattern: str, base_dir: Path) -> list[Path]:
    """The frame files of a mesh sequence, in frame order.

    ``pattern`` (relative to ``base_dir``, or absolute) is either
    - a printf pattern such as ``capture/B/frame_%05d.obj``: the folder is scanned for names
      that the pattern prints exactly, sorted by number; a gap in the numbers is an error
      naming the missing frame; the first number may be anything (0, 1, 5, ...);
    - a glob such as ``capture/B/*.ply`` (``**`` allowed), sorted naturally (frame_2 before
      frame_10);
    - a folder: its .obj/.ply files, sorted naturally; or a single file.

    InputError when nothing matches (naming the pattern and folder), frames are missing,
    extensions are unknown, or OBJ and PLY are mixed.
    """
    base_dir = Path(base_dir)
    pat = str(pattern).strip()
    if not pat:
        raise InputError("empty mesh sequence pattern", hint='e.g. "capture/B/frame_%05d.obj"')
    if _PRINTF.search(pat):
        paths = _resolve_printf(pat, base_dir)
    elif _GLOB_CHARS & set(pat):
        hits = bounded_glob(pat, base_dir)
        # a non-file with a mesh name is kept, so check_sequence names it (not "missing")
        files = [base_dir / h for h in hits if (base_dir / h).is_file()
                 or (Path(h).suffix.lower() in MESH_SUFFIXES and not (base_dir / h).is_dir())]
        if not files:
            folder = (base_dir / pat).parent
            raise InputError(
                f"no mesh frames match {pat!r}",
                file=folder,
                hint="check the pattern and the folder; relative patterns start at the scene file",
            )
        paths = sorted(files, key=lambda p: _natural_key(str(p)))
    else:
        p = base_dir / pat
        if p.is_dir():
            paths = sorted(
                (e for e in p.iterdir() if e.suffix.lower() in MESH_SUFFIXES),
                key=lambda e: _natural_key(e.name),
            )
            if not paths:
                raise InputError(
                    "folder holds no .obj or .ply frames",
                    file=p,
                    hint='give a pattern such as "frame_%05d.obj" or "*.ply"',
                )
        elif p.is_file():
            paths = [p]
        else:
            raise InputError(
                f"mesh sequence {pat!r} not found",
                file=p,
                hint='give a pattern such as "frame_%05d.obj" or "*.ply"',
            )
    formats = {mesh_format(p) for p in paths}  # raises for an unknown extension
    if len(formats) > 1:
        n_obj = sum(p.suffix.lower() == ".obj" for p in paths)
        raise InputError(
            f"mixed mesh formats in one sequence ({n_obj} OBJ, {len(paths) - n_obj} PLY)",
            file=paths[0].parent,
            where=pat,
            hint="one sequence must be all .obj or all .ply",
        )
    return paths


def _resolve_printf(pat: str, base_dir: Path) -> list[Path]:
    if len(_PRINTF.findall(pat)) > 1:
        raise InputError(f"pattern {pat!r} has more than one %d", hint="use one frame number")
    folder_part, name = os.path.split(pat)
    if _PRINTF.search(folder_part):
        raise InputError(f"pattern {pat!r}: %d is allowed only in the file name")
    folder = base_dir / folder_part if folder_part else base_dir
    if not folder.is_dir():
        raise InputError(f"folder of the mesh sequence {pat!r} does not exist", file=folder)
    m = _PRINTF.search(name)
    assert m is not None
    prefix, suffix = name[: m.start()], name[m.end() :]
    rx = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(suffix) + r"\Z")
    frames: dict[int, Path] = {}
    for entry in os.scandir(folder):
        mm = rx.match(entry.name)
        if mm:  # a folder, FIFO or broken link too: check_sequence says what it is
            num = int(mm.group(1))
            if name % num == entry.name:  # exactly what the pattern prints
                frames[num] = folder / entry.name
    if not frames:
        raise InputError(
            f"no files match {name!r}",
            file=folder,
            hint="check the pattern (e.g. %05d for frame_00001) and the folder",
        )
    nums = sorted(frames)
    if nums[-1] - nums[0] + 1 != len(nums):
        have = set(nums)
        missing = next(k for k in range(nums[0], nums[-1] + 1) if k not in have)
        raise InputError(
            f"frame {missing} is missing ({name % missing!r}); the sequence has frames "
            f"{nums[0]}..{nums[-1]} with {nums[-1] - nums[0] + 1 - len(nums)} missing",
            file=folder,
            hint="a mesh sequence must have consecutive frame numbers",
        )
    return [frames[k] for k in nums]


def is_splat_file(path: Path | str) -> bool:
    """Is the file a PLY whose vertex element makes a 3D Gaussian splat frame (read from
    its header only; False for any other or unreadable file)?"""
    from kinesync.io.splat import is_splat

    if Path(path).suffix.lower() != ".ply":
        return False
    try:
        v = read_ply_header(Path(path)).element("vertex")
    except (InputError, OSError):
        return False
    return v is not None and is_splat([q.name for q in v.properties])


def check_sequence(paths: Sequence[Path]) -> None:
    """Cheap validation of every frame before any output is written: the file exists and is
    readable, it is a mesh of its extension (PLY: header with a vertex element with x, y, z
    and at least one vertex, binary size at least what the header implies; OBJ: text with at
    least one ``v`` line, normally found in the first 64 KiB). InputError naming the first
    bad frame."""
    if not paths:
        raise InputError("the mesh sequence is empty")
    for p in paths:
        p = Path(p)
        fmt = mesh_format(p)
        check_input(p, "mesh frame", "frame")  # a regular file within the size limit
        if not os.access(p, os.R_OK):
            raise InputError("frame file is not readable", file=p)
        if fmt == "ply":
            check_ply(p)
        elif not obj_has_vertices(p):
            if _cr_only(p):
                raise InputError("the OBJ's lines end in CR only (classic Mac line endings), "
                                 "which kinesync does not read as line breaks", file=p,
                                 hint="convert it to LF or CRLF line endings")
            raise InputError("empty mesh: the OBJ has no vertex ('v') lines", file=p)


def _cr_only(path: Path) -> bool:
    """Whether a text file's first 64 KiB have CR line breaks but no LF."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return False
    return b"\r" in head and b"\n" not in head


def check_output_dir(dst_dir: Path, src_paths: Iterable[Path]) -> None:
    """OutputError when ``dst_dir`` is the folder of an input frame or contains one (writing
    or clearing it would destroy the input)."""
    dst = Path(dst_dir).resolve()
    for p in src_paths:
        src = Path(p).resolve()
        if src.parent == dst or dst in src.parents:
            raise OutputError(
                f"output folder {dst_dir} is (or contains) the input folder of {p}; "
                "choose another output folder"
            )


# ---------------------------------------------------------------- root tracks


@dataclass(frozen=True, eq=False)
class MeshSequence:
    """A mesh performer's frame files and, per frame, what reading its root track learnt
    (None where nothing: a PLY frame, or the track not read), for the rewrite and the
    provenance record to reuse instead of reading the frame again:

    - ``tails[i]``: where frame i's bytes stop holding vertex positions, with the file's
      size and mtime (valid while they hold) and its ``mtllib`` lines
      (:class:`~kinesync.io.files.Tail`);
    - ``digests[i]``: the BLAKE3 (hex, :func:`kinesync.io.files.frame_digest`) of its bytes;
    - ``splat``: the frames are 3D Gaussian splats (the scene's ``splat`` key; None:
      recognised per frame from its PLY properties, :func:`kinesync.io.splat.is_splat`).
    """

    paths: tuple[Path, ...]
    tails: tuple[Tail | None, ...] = ()
    digests: tuple[str | None, ...] = ()
    splat: bool | None = None

    def __post_init__(self) -> None:
        n = len(self.paths)
        object.__setattr__(self, "paths", tuple(Path(p) for p in self.paths))
        for name in ("tails", "digests"):
            got = tuple(getattr(self, name))
            if not got:
                got = (None,) * n
            elif len(got) != n:
                raise ValueError(f"MeshSequence: {len(got)} {name} for {n} frames")
            object.__setattr__(self, name, got)

    def __len__(self) -> int:
        return len(self.paths)

    def frames(self, which: Iterable[int]) -> MeshSequence:
        """The sub-sequence of frames ``which`` (indices), with their records."""
        idx = [int(i) for i in which]
        return MeshSequence(tuple(self.paths[i] for i in idx),
                            tuple(self.tails[i] for i in idx),
                            tuple(self.digests[i] for i in idx), self.splat)

    def known_digests(self) -> dict[str, str]:
        """The digests known, by absolute path (:data:`kinesync.provenance.Known`)."""
        return {os.path.abspath(p): d for p, d in zip(self.paths, self.digests, strict=True)
                if d is not None}


@dataclass(frozen=True, eq=False)
class MeshTrack:
    """Per-frame vertex statistics of a sequence, FILE units (spec, "Terms: Root"), and the
    sequence with what the read learnt of each frame."""

    sequence: MeshSequence
    centroid: np.ndarray  # (N, 3) mean of all vertices
    bbox_min: np.ndarray  # (N, 3)
    bbox_max: np.ndarray  # (N, 3)
    n_vertices: np.ndarray  # (N,)

    def __len__(self) -> int:
        return len(self.sequence)

    @property
    def paths(self) -> tuple[Path, ...]:
        return self.sequence.paths

    @property
    def tails(self) -> tuple[Tail | None, ...]:
        return self.sequence.tails

    @property
    def digests(self) -> tuple[str | None, ...]:
        return self.sequence.digests

    @property
    def bbox_center(self) -> np.ndarray:
        """(N, 3) bounding-box centre per frame (the alternative root)."""
        return 0.5 * (self.bbox_min + self.bbox_max)


def _frame_kind(path: Path) -> str:
    """The frame's kind of :data:`kinesync.pool.MEM_PER_FRAME_BYTE` ("obj", "ply" binary,
    "ply_ascii")."""
    if mesh_format(path) != "ply":
        return "obj"
    try:
        return "ply" if read_ply_header(path).binary else "ply_ascii"
    except Exception:  # noqa: BLE001 - a bad header is reported by the reader itself
        return "ply_ascii"


Stats = tuple[np.ndarray, np.ndarray, np.ndarray, int, "Tail | None", "str | None"]
#: What kind of frame it is: "mesh" (a mesh or a plain point cloud), or a 3D Gaussian
#: splat with its SH degree ("splat 3"); every frame of a sequence is of one kind.
Kind = str


def _frame_stats(path: Path, splat: bool | None = None) -> tuple[Stats, Kind]:
    with np.errstate(all="ignore"):  # a NaN is reported as an InputError, not a warning
        return _stats(path, splat)


def _splat_degree(path: Path, splat: bool | None) -> int | None:
    """The SH degree of this PLY frame when it is a 3D Gaussian splat (``splat``: the
    scene's word; None: by its properties), else None. InputError when the scene says
    so and the frame is not."""
    if splat is False:
        return None
    from kinesync.io.splat import is_splat, sh_degree

    v = read_ply_header(path).element("vertex")
    names = [] if v is None else [p.name for p in v.properties]
    found = is_splat(names)
    if splat and not found:
        raise InputError(
            "the scene says this performer is a 3D Gaussian splat (splat = true), but the "
            "frame lacks the 3DGS vertex properties (x y z f_dc_0..2 opacity scale_0..2 "
            "rot_0..3, f_rest_* of degree 0-3)", file=path,
            hint="set splat = false, or check the frames")
    return (sh_degree(names) or 0) if found else None


def _stats(path: Path, splat: bool | None = None) -> tuple[Stats, Kind]:
    if mesh_format(path) == "obj":
        if splat:
            raise InputError("the scene says this performer is a 3D Gaussian splat "
                             "(splat = true), but its frames are OBJ meshes", file=path,
                             hint="splat frames are binary PLYs in the 3DGS layout")
        return _obj_stats(path), "mesh"
    degree = _splat_degree(path, splat)
    if degree is not None:
        from kinesync.io.ply import read_ply_columns
        from kinesync.io.splat import splat_stats

        cols = read_ply_columns(path, _SPLAT_CHECKED)
        _check_vertices(cols[:, :4], path)
        _check_splats(cols[:, 4:], path)
        ct = np.ascontiguousarray(cols[:, :4].T)   # (4, V): the statistics reduce along rows
        c, lo, hi = splat_stats(ct[:3].T, ct[3])
        return (c, lo, hi, int(cols.shape[0]), None, None), f"splat {degree}"
    return _vertex_stats(read_vertices(path), path) + (None, None), "mesh"


def _kind_words(kind: Kind) -> str:
    return ("a mesh (or a plain point cloud)" if kind == "mesh" else
            f"a 3D Gaussian splat of SH degree {kind.split()[1]}")


def check_kinds(paths: Sequence[Path], kinds: Sequence[Kind]) -> None:
    """InputError naming the first frame whose kind (a mesh, or a splat and its SH degree)
    differs from the first frame's: a sequence is one kind of frame, or it would be turned,
    drawn and exported as its first frame says."""
    for p, k in zip(paths, kinds, strict=True):
        if k != kinds[0]:
            raise InputError(
                f"this frame is {_kind_words(k)}, but the sequence's first frame "
                f"{paths[0].name} is {_kind_words(kinds[0])}", file=p,
                hint="every frame of a performer's sequence must be of one kind (and one SH "
                     "degree): convert or drop the odd frames")


#: The columns a splat frame's root-track read takes: position and opacity (the root), the
#: scales and the rotation (checked: a NaN, an infinity or a zero quaternion would go into
#: the edited frame and the USD stage as it is).
_SPLAT_CHECKED = ("x", "y", "z", "opacity", "scale_0", "scale_1", "scale_2",
                  "rot_0", "rot_1", "rot_2", "rot_3")


def _check_splats(sr: np.ndarray, path: Path) -> None:
    """InputError naming ``path`` and the splat for log scales ``sr[:, :3]`` that are not
    finite or a rotation ``sr[:, 3:7]`` that is not finite or has no direction (norm 0: no
    orientation to turn)."""
    if np.isfinite(sr.sum()):
        norm2 = np.einsum("ij,ij->i", sr[:, 3:7], sr[:, 3:7])
        if norm2.min(initial=1.0) > 1e-30:
            return
        bad = int(np.flatnonzero(norm2 <= 1e-30)[0])
        raise InputError(f"splat {bad} has a zero rotation quaternion (rot_0..3 all 0)",
                         file=path, hint="repair or drop this frame")
    bad = int(np.flatnonzero(~np.isfinite(sr).all(axis=1))[0])
    what = "scale" if not np.isfinite(sr[bad, :3]).all() else "rotation"
    raise InputError(f"splat {bad} has a {what} that is not finite (NaN or infinity)",
                     file=path, hint="repair or drop this frame")


def _check_vertices(v: np.ndarray, path: Path) -> None:
    """InputError naming ``path`` (and the vertex) for a frame of no vertices or one whose
    columns ``v`` (V, k) hold a NaN or an infinity."""
    if v.shape[0] == 0:
        raise InputError("empty mesh: the frame has no vertices", file=path)
    if not np.isfinite(v.sum()) and not np.isfinite(v).all():  # cheap test first
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise InputError(
            f"vertex {bad} is not finite (NaN or infinity)",
            file=path,
            hint="repair or drop this frame",
        )


def _vertex_stats(v: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    _check_vertices(v, path)
    vt = np.ascontiguousarray(v.T)  # (3, V): reductions along contiguous rows are fast
    return vt.mean(axis=1), vt.min(axis=1), vt.max(axis=1), int(v.shape[0])


def _obj_stats(path: Path) -> Stats:
    """An OBJ frame's statistics in one pass over its text (:func:`obj_track_stats`, no
    (V, 3) array), its :class:`~kinesync.io.files.Tail`: where its bytes stop holding
    vertex positions, for the rewrite to copy the rest unread (valid while the file keeps
    the size and modification time it had here, read from the same open file), and the
    BLAKE3 of those bytes (hashed here, while they are in memory: the provenance record
    then reads no frame a second time; the hash releases the GIL)."""
    from kinesync.io.files import frame_digest, read_bytes_stat
    from kinesync.io.obj import obj_track_stats

    data, st = read_bytes_stat(path)
    s = obj_track_stats(path, data)
    if s.count == 0:
        raise InputError("empty mesh: the frame has no vertices", file=path)
    if not s.finite:  # the slow path finds and names the vertex
        from kinesync.io.obj import read_obj_vertices

        _vertex_stats(read_obj_vertices(path), path)
    tail = None
    if st is not None and 0 < s.vertex_end <= st.st_size:
        tail = Tail(int(s.vertex_end), int(st.st_size), int(st.st_mtime_ns), s.mtllibs)
    return np.asarray(s.mean, np.float64), np.asarray(s.min, np.float64), \
        np.asarray(s.max, np.float64), int(s.count), tail, frame_digest(data)


def read_track(
    paths: Sequence[Path],
    *,
    splat: bool | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
    executor: object | None = None,
) -> MeshTrack:
    """Read every frame's vertex positions (never faces) and return its centroid, bounding
    box and vertex count, and the :class:`MeshSequence` (for OBJ frames: where the vertex
    text ends, the ``mtllib`` lines, the BLAKE3 of the frame's bytes). Parallel over frames
    (:func:`kinesync.parallel.map_jobs`) with ``jobs`` threads (default: all cores, fewer
    when the frames are too big for the memory, :func:`kinesync.pool.frame_pool_size`; 1: no
    pool): the parse runs in numba kernels that release the GIL, so threads scale like
    processes without each worker paying for numba's start-up. Or on ``executor`` (a
    ``concurrent.futures.Executor``, or a Dask ``distributed.Client``: batches of frames as
    cluster tasks). ``progress(k)`` is called with the number of frames read so far.
    InputError naming the frame for a missing/unreadable file, a non-mesh, an empty mesh or
    a NaN/infinite vertex.

    A 3D Gaussian splat frame (``splat``: the scene's word, None: recognised by its
    properties) has the opacity-weighted centroid and the bounding box of its opaque
    splats (:func:`kinesync.io.splat.splat_stats`): nearly transparent floaters decide
    neither its lowest point nor the airborne test."""
    import functools

    from kinesync import parallel, pool

    paths = tuple(Path(p) for p in paths)
    if not paths:
        raise InputError("the mesh sequence is empty")

    def size(n: int | None) -> int:
        return pool.frame_pool_size(paths, requested=n, frame_kind=_frame_kind)

    if executor is None:   # the frames fit this machine's memory, one at least
        pool.check_memory(paths, frame_kind=_frame_kind)
    stats = _frame_stats if splat is None else functools.partial(_frame_stats, splat=splat)
    results = parallel.map_jobs(stats, paths, jobs=jobs, executor=executor,
                                size=size, progress=progress, what="frames")
    check_kinds(paths, [k for _, k in results])
    c, lo, hi, nv, tails, digests = zip(*(r for r, _ in results), strict=True)
    return MeshTrack(
        sequence=MeshSequence(paths, tuple(tails), tuple(digests), splat),
        centroid=np.array(c, dtype=np.float64),
        bbox_min=np.array(lo, dtype=np.float64),
        bbox_max=np.array(hi, dtype=np.float64),
        n_vertices=np.array(nv, dtype=np.int64),
    )


# ---------------------------------------------------------------- step 6: frame jobs


@dataclass(frozen=True)
class FrameJob:
    """Write ``src`` moved by ``offset`` (FILE units, added to every vertex position) to
    ``dst``: a pure, picklable unit of work (step 6, "Apply to the 3D video"). ``yaw``
    (radians) != 0 first turns the frame about axis ``up`` (0, 1, 2) through the file's
    origin: p' = geometry.yaw_matrix(yaw, up) @ p + offset (see :func:`translate_frame`)."""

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


def run_jobs(
    jobs: Sequence[FrameJob],
    *,
    n_jobs: int | None = None,
    executor: object | None = None,
    progress: Progress | None = None,
) -> None:
    """Run :func:`translate_frame` for every job (step 6, "Apply to the 3D video") through
    :func:`kinesync.parallel.map_jobs`.

    - default: ``n_jobs`` threads (None: ``os.cpu_count()``, fewer when the frames are too
      big for the memory, :func:`kinesync.pool.frame_pool_size`; the rewrite runs in numba
      kernels and file I/O that release the GIL, so threads use every core without each
      worker process paying numba's start-up); ``n_jobs=1``: in this process, no pool;
    - ``executor``: any ``concurrent.futures.Executor`` (not shut down here), or a Dask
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
    from kinesync import parallel, pool

    turned = any(j.yaw != 0.0 for j in jobs)

    def size(n: int | None) -> int:
        return pool.frame_pool_size([j.src for j in jobs], requested=n, turned=turned,
                                    frame_kind=_frame_kind)

    if executor is None:
        pool.check_memory([j.src for j in jobs], turned=turned, frame_kind=_frame_kind)
    parallel.map_jobs(_run_job, jobs, jobs=n_jobs, executor=executor, size=size,
                      progress=progress, on_error=_job_failed, what="frames", writes=_job_dst)


def write_frames(
    sequence: MeshSequence,
    frames: Sequence[int] | np.ndarray,
    dst_dir: Path,
    offsets: Sequence[Sequence[float]] | np.ndarray,
    yaws: Sequence[float] | np.ndarray | float = 0.0,
    *,
    up: int = 1,
    jobs: int | None = None,
    executor: object | None = None,
    progress: Progress | None = None,
) -> list[Path]:
    """Step 6 ("Apply to the 3D video") for ``frames`` (indices) of ``sequence``: frame
    ``frames[k]`` turned by ``yaws[k]`` (radians, about axis ``up`` through the file's
    origin; one number: every frame) and moved by ``offsets[k]`` (FILE units), written into
    ``dst_dir`` under its source file name (:func:`run_jobs`: ``jobs``, ``executor``,
    ``progress``); what the root-track read learnt of each frame spares reading it again.
    Then the files the frames refer to are placed beside them (:func:`copy_sidecars`).
    Returns the frame files written, in ``frames`` order."""
    dst_dir = Path(dst_dir)
    idx = [int(f) for f in frames]
    offs = np.asarray(offsets, dtype=np.float64).reshape(len(idx), 3)
    turn = np.broadcast_to(np.asarray(yaws, dtype=np.float64), (len(idx),))
    job_list = [FrameJob(src=sequence.paths[f], dst=dst_dir / sequence.paths[f].name,
                         offset=(float(o[0]), float(o[1]), float(o[2])), yaw=float(y), up=up,
                         tail=sequence.tails[f], splat=sequence.splat)
                for f, o, y in zip(idx, offs, turn, strict=True)]
    run_jobs(job_list, n_jobs=jobs, executor=executor, progress=progress)
    copy_sidecars(sequence.frames(idx), dst_dir)
    return [j.dst for j in job_list]


# ---------------------------------------------------------------- sidecar files

def _obj_mtllibs(path: Path, tail: Tail | None = None) -> list[str]:
    """The .mtl files an OBJ frame names on its ``mtllib`` lines (from ``tail`` when the
    root-track read gathered them and the file is unchanged since, else by a scan)."""
    if tail is not None and tail.mtllibs is not None:
        try:
            fresh = tail.holds_for(os.stat(path))
        except OSError:
            fresh = False
        if fresh:
            return mtllib_refs(path.parent, tail.mtllibs)
    from kinesync.io.files import read_bytes
    from kinesync.io.obj import keyword_lines

    try:
        data = read_bytes(path)
    except InputError:
        return []
    if b"mtllib" not in data:
        return []
    texts = [data[a:b].decode("utf-8", errors="surrogateescape").strip()
             for a, b in keyword_lines(data, b"mtllib")]
    return mtllib_refs(path.parent, texts)


def _obj_mtllibs_of(frame: tuple[Path, Tail | None]) -> list[str]:
    return _obj_mtllibs(*frame)


def _safe_rel(ref: str) -> bool:
    p = Path(ref.replace("\\", "/"))
    return not p.is_absolute() and ".." not in p.parts


def _place(src: Path, dst: Path) -> bool:
    """Hard-link (or copy) ``src`` to ``dst``; False when dst already is that file."""
    if dst.exists():
        if os.path.samefile(src, dst) or filecmp.cmp(src, dst, shallow=False):
            return False
        raise OutputError(f"{dst}: a different file of that name is already there (from {src})")
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return True


def copy_sidecars(frames: MeshSequence | Iterable[Path], dst_dir: Path) -> list[Path]:
    """Copy (hard-link where possible) the files the frames refer to beside the output:
    OBJ ``mtllib`` .mtl files and the textures those reference (``map_Kd`` etc., options
    skipped, :mod:`kinesync.io.mtl`); PLY textures named in ``comment TextureFile x.png``.
    Relative paths are kept (the translated frames are assumed to be written directly into
    ``dst_dir``, as their sources sit in their folder). Absolute references are left alone
    (they still resolve); references with ``..`` or to missing files are skipped with a
    warning. ``frames``: the source frame files, or a :class:`MeshSequence` (an OBJ frame's
    ``mtllib`` lines as the root-track read found them: it is not scanned again while
    unchanged). Returns the files placed in ``dst_dir``."""
    dst_dir = Path(dst_dir)
    placed: list[Path] = []
    seen: set[tuple[Path, Path]] = set()

    def take(src: Path, ref: str, dst_base: Path, owner: Path) -> Path | None:
        if not _safe_rel(ref):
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
        if _place(s, d):
            placed.append(d)
        return d

    from kinesync import parallel

    seq = frames if isinstance(frames, MeshSequence) else MeshSequence(tuple(frames))
    paths = list(seq.paths)
    objs = [(p, t) for p, t in zip(paths, seq.tails, strict=True) if mesh_format(p) == "obj"]
    # mtllib lines: as the root-track read found them, else a scan of the frame (threads)
    libs = dict(zip((p for p, _t in objs), parallel.map_jobs(_obj_mtllibs_of, objs,
                                                            what="sidecars"), strict=True))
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
