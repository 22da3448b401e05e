"""Mesh sequences ("3D video"): one OBJ or PLY file per frame, topology free to change.
Per-file functions only; what fans the frames out is :mod:`kinesync.meshjobs`.

- :func:`resolve_sequence` turns a printf pattern (``capture/B/frame_%05d.obj``) or a glob
  (``capture/B/*.ply``) into the ordered frame files; :func:`check_sequence` checks each.
- :func:`frame_stats` reads one frame's vertex positions only and keeps its vertex
  centroid, bounding box and vertex count (the mesh performer's root track, spec, "Terms:
  Root": the centroid of all vertices, or the bounding-box centre); :func:`track_of` makes
  the :class:`MeshTrack` of a sequence from them, its :class:`MeshSequence` holding the frame
  files with what the read learnt of each (where an OBJ's vertex text ends, its ``mtllib``
  lines, size and mtime, the BLAKE3 of its bytes).
- step 6 ("Apply to the 3D video") of one frame is :func:`kinesync.io.mesh.translate_frame`
  (only vertex positions change, see :mod:`kinesync.io.obj` and :mod:`kinesync.io.ply`);
  :func:`obj_mtllibs`, :func:`safe_rel` and :func:`place_file` are what placing the files a
  frame refers to beside it takes.

Everything here is in FILE units; converting to metres is the caller's business.
"""

from __future__ import annotations

import filecmp
import glob
import os
import re
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.errors import InputError, OutputError
from kinesync.io.files import Tail, check_input
from kinesync.io.mesh import MESH_SUFFIXES, mesh_format, read_vertices, translate_frame
from kinesync.io.mtl import mtllib_refs
from kinesync.io.obj import obj_has_vertices
from kinesync.io.ply import check_ply, read_ply_header

__all__ = [
    "MeshSequence",
    "MeshTrack",
    "check_kinds",
    "check_output_dir",
    "check_sequence",
    "frame_kind",
    "frame_stats",
    "mesh_format",
    "obj_mtllibs",
    "place_file",
    "resolve_sequence",
    "safe_rel",
    "track_of",
    "translate_frame",
]

_PRINTF = re.compile(r"%(0?)(\d*)d")
_GLOB_CHARS = set("*?[")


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


def frame_kind(path: Path) -> str:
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


def frame_stats(path: Path, splat: bool | None = None) -> tuple[Stats, Kind]:
    """One frame's root-track statistics (vertex centroid, bounding box, vertex count,
    the OBJ's :class:`~kinesync.io.files.Tail` and BLAKE3, see :func:`_obj_stats`; a splat's
    of its opaque splats) and its :data:`Kind`. InputError naming the frame for a
    missing/unreadable file, a non-mesh, an empty mesh or a NaN/infinite vertex."""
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


def track_of(paths: Sequence[Path], stats: Sequence[tuple[Stats, Kind]],
             splat: bool | None = None) -> MeshTrack:
    """The :class:`MeshTrack` of frames ``paths`` from each one's :func:`frame_stats`
    (``splat``: the scene's word, kept in the sequence); InputError naming the first frame
    of another kind than the first (:func:`check_kinds`)."""
    paths = tuple(Path(p) for p in paths)
    check_kinds(paths, [k for _, k in stats])
    c, lo, hi, nv, tails, digests = zip(*(r for r, _ in stats), strict=True)
    return MeshTrack(
        sequence=MeshSequence(paths, tuple(tails), tuple(digests), splat),
        centroid=np.array(c, dtype=np.float64),
        bbox_min=np.array(lo, dtype=np.float64),
        bbox_max=np.array(hi, dtype=np.float64),
        n_vertices=np.array(nv, dtype=np.int64),
    )


# ---------------------------------------------------------------- sidecar files

def obj_mtllibs(path: Path, tail: Tail | None = None) -> list[str]:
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


def safe_rel(ref: str) -> bool:
    """Whether a frame's reference to a file is relative and stays in its folder (no
    ``..``): the only kind placed beside the output."""
    p = Path(ref.replace("\\", "/"))
    return not p.is_absolute() and ".." not in p.parts


def place_file(src: Path, dst: Path) -> bool:
    """Hard-link (or copy) ``src`` to ``dst``; False when dst already is that file
    (OutputError when a different file of that name is there)."""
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
