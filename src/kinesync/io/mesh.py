"""One mesh I/O stack: a reader and a writer per format behind a small registry.

======  =========================================  ==========================================
format  reader                                     writer / rewriter
======  =========================================  ==========================================
obj     :func:`kinesync.io.obj.read_obj_mesh`,      :func:`write_mesh` (``obj``),
        :func:`~kinesync.io.obj.read_obj_vertices`  :func:`kinesync.io.obj.translate_obj`
ply     :func:`kinesync.io.ply.read_ply_mesh`,      :func:`write_mesh` (``ply``,
        :func:`~kinesync.io.ply.read_ply_vertices`  ``ply_binary_big_endian``, ``ply_ascii``),
        (ASCII, binary little and big endian)      :func:`kinesync.io.ply.translate_ply`
======  =========================================  ==========================================

The pipeline (root track, step 6 rewrite), the viewer and the exporters all go through
:func:`read_mesh`, :func:`read_vertices`, :func:`translate_frame` and :func:`write_mesh`;
the format comes from the file extension (:func:`mesh_format`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from kinesync.errors import InputError, OutputError
from kinesync.io import decimal_text as dtext
from kinesync.io import obj as _obj
from kinesync.io import ply as _ply
from kinesync.io.files import Tail, atomic_write

__all__ = [
    "FORMATS",
    "MESH_SUFFIXES",
    "MeshData",
    "MeshFormat",
    "mesh_format",
    "read_mesh",
    "read_vertices",
    "translate_frame",
    "write_mesh",
]


class MeshData(NamedTuple):
    """One mesh frame as arrays (FILE units, the file's axes).

    ``positions`` (V, 3) float64; ``faces`` (F, 3) int32, 0-based, polygons fan-triangulated;
    ``colours`` (V, 3) float64 in [0, 1] or None; ``uvs`` (V, 2) float64 or None."""

    positions: np.ndarray
    faces: np.ndarray
    colours: np.ndarray | None = None
    uvs: np.ndarray | None = None


@dataclass(frozen=True)
class MeshFormat:
    """The functions of one format (see the module table)."""

    name: str
    suffix: str
    read_mesh: Callable[[Path], tuple]
    read_vertices: Callable[[Path], np.ndarray]
    translate: Callable[..., None]
    write: Callable[..., bytes | np.ndarray]  # MeshData (, PLY encoding) -> file bytes


MESH_SUFFIXES = {".obj": "obj", ".ply": "ply"}
#: compressed files a user may hand over as they come (a tool that unpacks each)
COMPRESSED = {".gz": "gunzip", ".xz": "unxz", ".bz2": "bunzip2", ".zst": "unzstd",
              ".zip": "unzip", ".7z": "7z x", ".tgz": "tar -xf"}


def mesh_format(path: Path) -> str:
    """``"obj"`` or ``"ply"`` from the file extension (any case); InputError otherwise."""
    fmt = MESH_SUFFIXES.get(Path(path).suffix.lower())
    if fmt is None and Path(path).suffix.lower() in COMPRESSED:
        tool = COMPRESSED[Path(path).suffix.lower()]
        sfx = [q.lower() for q in Path(path).suffixes]
        if sfx[-2:-1] == [".tar"] or sfx[-1:] == [".tgz"]:   # an archive of many files
            tool = f"tar -xf {Path(path).name}"
        raise InputError(
            f"the file is compressed ({Path(path).suffix!r}): kinesync reads .bvh takes and "
            ".obj/.ply mesh frames as they are", file=path,
            hint=f"unpack it first, e.g. with {tool}")
    if fmt is None:
        raise InputError(
            f"unknown mesh file type {Path(path).suffix or '(no extension)'!r}",
            file=path,
            hint="mesh frames must be .obj or .ply files",
        )
    return fmt


def read_mesh(path: str | Path) -> MeshData:
    """A whole mesh frame (positions, triangulated faces, colours, UVs), by extension.
    InputError naming the file for anything wrong with it."""
    p = Path(path)
    return MeshData(*FORMATS[mesh_format(p)].read_mesh(p))


def read_vertices(path: str | Path) -> np.ndarray:
    """Vertex positions (V, 3) float64 of one frame, by extension (faces never parsed)."""
    p = Path(path)
    return FORMATS[mesh_format(p)].read_vertices(p)


def translate_frame(
    src: Path, dst: Path, offset: Sequence[float], yaw: float = 0.0, up: int = 1, *,
    tail: Tail | None = None, splat: bool | None = None,
) -> None:
    """Translate one frame losslessly by ``offset`` (by extension: OBJ or PLY), writing
    ``dst`` atomically (temporary file in dst's folder, then ``os.replace``). ``dst`` must
    have the same format as ``src``.

    ``yaw`` (radians) != 0: turn the frame about axis ``up`` first, p' = R p + offset with
    R = ``geometry.yaw_matrix(yaw, up)``, normals (OBJ ``vn``, PLY nx/ny/nz) turned by R; the
    turned numbers are rounded once (text: shortest float64 repr; binary PLY: own dtype),
    everything else is kept byte for byte. ``yaw == 0``: the exact translate above.
    ``tail`` (OBJ): the bytes a root-track read found free of vertex positions, copied by
    the kernel unread (:func:`kinesync.io.obj.translate_obj`); other formats ignore it.
    ``splat`` (PLY): a 3D Gaussian splat frame's Gaussians turn too (None: recognised from
    the frame, :func:`kinesync.io.ply.translate_ply`)."""
    fmt = mesh_format(src)
    if MESH_SUFFIXES.get(Path(dst).suffix.lower()) != fmt:
        raise OutputError(f"{dst}: the output frame must keep the .{fmt} extension of {src}")
    if tail is not None and fmt == "obj":
        FORMATS[fmt].translate(src, dst, offset, yaw, up, tail=tail)
        return
    if fmt == "ply":
        FORMATS[fmt].translate(src, dst, offset, yaw, up, splat=splat)
        return
    FORMATS[fmt].translate(src, dst, offset, yaw, up)


# ---------------------------------------------------------------- writers


def _check_mesh(mesh: MeshData) -> MeshData:
    v = np.asarray(mesh.positions, np.float64)
    f = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"positions must be (V, 3), got {v.shape}")
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ValueError("faces refer to vertices that do not exist")
    c = None if mesh.colours is None else np.asarray(mesh.colours, np.float64)
    uv = None if mesh.uvs is None else np.asarray(mesh.uvs, np.float64)
    for name, a, k in (("colours", c, 3), ("uvs", uv, 2)):
        if a is not None and a.shape != (v.shape[0], k):
            raise ValueError(f"{name} must be ({v.shape[0]}, {k}), got {a.shape}")
    return MeshData(v, f, c, uv)


def _obj_bytes(mesh: MeshData) -> np.ndarray:
    m = _check_mesh(mesh)
    n = m.positions.shape[0]
    vals = m.positions if m.colours is None else np.hstack([m.positions, m.colours])
    parts = [np.frombuffer(b"# written by kinesync\n", np.uint8),
             dtext.join_rows(dtext.float_texts(vals), n, vals.shape[1], b"v ")]
    if m.uvs is not None:
        parts.append(dtext.join_rows(dtext.float_texts(m.uvs), n, 2, b"vt "))
        idx = np.repeat(m.faces + 1, 2, axis=1)
        parts.append(dtext.join_rows(dtext.int_texts(idx), len(idx), 6, b"f ", b"/ / /"))
    else:
        parts.append(dtext.join_rows(dtext.int_texts(m.faces + 1), len(m.faces), 3, b"f "))
    return np.concatenate(parts)


def _ply_header(m: MeshData, fmt: str) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", "comment written by kinesync",
             f"element vertex {m.positions.shape[0]}", "property double x",
             "property double y", "property double z"]
    if m.colours is not None:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    if m.uvs is not None:
        lines += ["property double s", "property double t"]
    lines += [f"element face {len(m.faces)}", "property list uchar int vertex_indices",
              "end_header"]
    return ("\n".join(lines) + "\n").encode("ascii")


def _ply_bytes(mesh: MeshData, fmt: str = "binary_little_endian") -> np.ndarray:
    m = _check_mesh(mesh)
    head = np.frombuffer(_ply_header(m, fmt), np.uint8)
    n = m.positions.shape[0]
    rgb = None if m.colours is None else np.clip(np.rint(m.colours * 255.0), 0, 255)
    if fmt == "ascii":
        cols = [m.positions] + ([rgb] if rgb is not None else []) + (
            [m.uvs] if m.uvs is not None else [])
        texts = []
        for a in cols:
            texts.append((dtext.int_texts(a) if a is rgb else dtext.float_texts(a),
                          a.shape[1]))
        k = sum(w for _, w in texts)
        # interleave the groups row by row
        blob = dtext.concat_texts([t for t, _ in texts])
        order = np.concatenate([
            base + np.arange(n)[:, None] * w + np.arange(w)
            for base, w in zip(np.cumsum([0] + [w * n for _, w in texts])[:-1],
                               [w for _, w in texts], strict=True)], axis=1).ravel()
        rows = dtext.join_rows((blob[0], blob[1][order], blob[2][order]), n, k)
        faces = dtext.join_rows(dtext.int_texts(m.faces), len(m.faces), 3, b"3 ")
        return np.concatenate([head, rows, faces])
    e = "<" if fmt == "binary_little_endian" else ">"
    fields = [("x", e + "f8"), ("y", e + "f8"), ("z", e + "f8")]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if m.uvs is not None:
        fields += [("s", e + "f8"), ("t", e + "f8")]
    vd = np.empty(n, dtype=fields)
    for k, axis in enumerate("xyz"):
        vd[axis] = m.positions[:, k]
    if rgb is not None:
        for k, channel in enumerate(("red", "green", "blue")):
            vd[channel] = rgb[:, k]
    if m.uvs is not None:
        vd["s"], vd["t"] = m.uvs[:, 0], m.uvs[:, 1]
    fd = np.empty(len(m.faces), dtype=[("n", "u1"), ("i", e + "i4", (3,))])
    fd["n"], fd["i"] = 3, m.faces
    return np.concatenate([head, vd.view(np.uint8).ravel(), fd.view(np.uint8).ravel()])


PLY_ENCODINGS = {"ply": "binary_little_endian", "ply_binary_little_endian":
                 "binary_little_endian", "ply_binary_big_endian": "binary_big_endian",
                 "ply_ascii": "ascii"}


def write_mesh(path: str | Path, mesh: MeshData, encoding: str | None = None) -> None:
    """Write ``mesh`` atomically, format by extension. OBJ: ``v x y z [r g b]``, ``vt``
    when there are UVs, ``f`` triangles (1-based); numbers as the shortest float64 repr (a
    reader gets exactly the arrays back). PLY: ``encoding`` ``ply`` (binary little endian,
    the default), ``ply_binary_big_endian`` or ``ply_ascii``; double x y z, uchar colours,
    double s t, triangle lists."""
    p = Path(path)
    fmt = mesh_format(p)
    if fmt == "obj":
        if encoding not in (None, "obj"):
            raise ValueError(f"an .obj file has no encoding {encoding!r}")
        data = _obj_bytes(mesh)
    else:
        enc = PLY_ENCODINGS.get(encoding or "ply")
        if enc is None:
            raise ValueError(f"unknown PLY encoding {encoding!r}; one of {list(PLY_ENCODINGS)}")
        data = _ply_bytes(mesh, enc)
    atomic_write(p, data)


FORMATS: dict[str, MeshFormat] = {
    "obj": MeshFormat("obj", ".obj", _obj.read_obj_mesh, _obj.read_obj_vertices,
                      _obj.translate_obj, _obj_bytes),
    "ply": MeshFormat("ply", ".ply", _ply.read_ply_mesh, _ply.read_ply_vertices,
                      _ply.translate_ply, _ply_bytes),
}
