"""PLY frames: fast vertex reading and a lossless translate (spec, step 6 "Apply to the 3D
video").

The header is parsed by hand (``ascii``, ``binary_little_endian``, ``binary_big_endian``;
any elements, scalar and list properties, ``comment`` and ``obj_info`` lines). A translated
frame differs from its source only in the x, y, z values of the ``vertex`` element:

- binary: the vertex block is viewed as a numpy structured array of the exact layout from
  the header (endianness included); x, y, z move in float64 and are rounded once to their
  own type (float or double); the header and every other byte (other vertex properties,
  faces, other elements before or after, trailing bytes) are copied unchanged. A vertex
  element with list properties (rare) is walked row by row; still only x, y, z change.
- ascii: only the x/y/z tokens of vertex lines are rewritten (exact decimal arithmetic, as
  for OBJ: :mod:`kinesync.io.obj`); all other text is kept byte for byte.

A zero offset component leaves that coordinate's bytes as they are (no ``-0.0`` -> ``0.0``).
Integer-typed coordinates can move only by whole numbers (InputError otherwise).

A **turn** (``yaw`` != 0 radians about axis ``up``): p' = yaw_matrix(yaw, up) @ p + offset,
and the normals ``nx``/``ny``/``nz`` (when the vertex element has them) n' = R n. The two
turned components are computed in float64 and written in their own dtype (binary: rounded
once to float/double; ASCII: the shortest repr of the float64 value, see
:func:`kinesync.io.decimal_text.float_texts`); the ``up`` component is handled exactly as by the
plain translate. Every other byte is kept. Turned properties must be float typed
(InputError otherwise). ``yaw == 0`` is the plain translate, byte for byte.

A turned 3D Gaussian splat frame (binary; recognised from its property names) also turns
each Gaussian's ``rot_0..3`` and SH ``f_rest_*`` (:mod:`kinesync.io.splat`), each rounded
once to its own dtype; ``f_dc``, ``opacity`` and ``scale`` keep their bytes.
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io import decimal_text as dtext
from kinesync.io import splat as _splat
from kinesync.io.files import FileRange as _FileRange
from kinesync.io.files import atomic_copy as _atomic_copy
from kinesync.io.files import atomic_write as _atomic_write
from kinesync.io.files import atomic_write_parts as _atomic_write_parts
from kinesync.io.files import open_input as _open_input
from kinesync.io.files import read_bytes as _read_bytes
from kinesync.io.files import scratch_buffer as _scratch_buffer
from kinesync.io.kernel import borrow, inline_kernel, kernel
from kinesync.io.rigid import Offset, splice_groups, turned_texts
from kinesync.io.rigid import check_offset as _check_offset
from kinesync.io.rigid import check_turn as _check_turn
from kinesync.io.rigid import turn_axes as _turn_axes
from kinesync.io.rigid import turn_pair as _turn_pair

__all__ = [
    "PlyElement",
    "PlyHeader",
    "PlyProperty",
    "check_ply",
    "read_ply_columns",
    "read_ply_header",
    "read_ply_mesh",
    "read_ply_vertices",
    "translate_ply",
]

_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 1 << 20
_TOKEN_RE = re.compile(rb"[^\x00-\x20]+")


@dataclass(frozen=True)
class PlyProperty:
    """One property: ``dtype`` is a numpy type code ("f4"); ``count_dtype`` is set for a
    list property (the type of its length prefix)."""

    name: str
    dtype: str
    count_dtype: str | None = None

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


@dataclass(frozen=True)
class PlyElement:
    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    @property
    def has_lists(self) -> bool:
        return any(p.is_list for p in self.properties)

    def row_dtype(self, endian: str, only: tuple[str, ...] | None = None) -> np.dtype:
        """Structured dtype of one row (no list properties), exact offsets and itemsize;
        with ``only``, just those fields (a strided view of the same bytes)."""
        names, formats, offsets, off = [], [], [], 0
        for p in self.properties:
            if only is None or p.name in only:
                names.append(p.name)
                formats.append(endian + p.dtype)
                offsets.append(off)
            off += np.dtype(p.dtype).itemsize
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})

    @property
    def min_row_bytes(self) -> int:
        """Bytes of one row with every list empty (a lower bound)."""
        return sum(np.dtype(p.count_dtype or p.dtype).itemsize for p in self.properties)


@dataclass(frozen=True)
class PlyHeader:
    format: str  # "ascii" | "binary_little_endian" | "binary_big_endian"
    version: str
    elements: tuple[PlyElement, ...]
    size: int  # bytes of the header, including the line end after "end_header"
    comments: tuple[str, ...] = ()
    obj_info: tuple[str, ...] = ()
    texture_files: tuple[str, ...] = field(default=())

    @property
    def endian(self) -> str:
        return _FORMATS[self.format]

    @property
    def binary(self) -> bool:
        return self.format != "ascii"

    def element(self, name: str) -> PlyElement | None:
        for e in self.elements:
            if e.name == name:
                return e
        return None

    @property
    def vertex_index(self) -> int:
        for i, e in enumerate(self.elements):
            if e.name == "vertex":
                return i
        return -1


def _parse_header(data: bytes, path: Path) -> PlyHeader:
    """Parse the header at the start of ``data`` (which must contain ``end_header``)."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r")):
        raise InputError("not a PLY file (it must start with a 'ply' line)", file=path)
    eol = b"\r\n" if data.startswith(b"ply\r\n") else (b"\r" if data[3:4] == b"\r" else b"\n")
    end = data.find(b"end_header" + eol)
    if end < 0:
        raise InputError("PLY header has no 'end_header' line", file=path)
    size = end + len(b"end_header") + len(eol)
    text = data[:end].decode("latin-1")
    lines = text.split(eol.decode())
    fmt = version = None
    elements: list[tuple[str, int, list[PlyProperty]]] = []
    comments: list[str] = []
    info: list[str] = []
    textures: list[str] = []
    for no, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line:
            continue
        word, _, rest = line.partition(" ")
        parts = line.split()
        where = f"header line {no}"
        if word == "comment":
            comments.append(rest)
            tp = rest.split(None, 1)
            if len(tp) == 2 and tp[0].lower() == "texturefile":
                textures.append(tp[1].strip())
        elif word == "obj_info":
            info.append(rest)
        elif word == "format":
            if len(parts) != 3 or parts[1] not in _FORMATS:
                raise InputError(f"unknown PLY format {rest!r}", file=path, where=where)
            fmt, version = parts[1], parts[2]
        elif word == "element":
            if len(parts) != 3 or not parts[2].isdigit():
                raise InputError(f"bad element line {line!r}", file=path, where=where)
            elements.append((parts[1], int(parts[2]), []))
        elif word == "property":
            if not elements:
                raise InputError("property before any element", file=path, where=where)
            if len(parts) == 5 and parts[1] == "list":
                if parts[2] not in _TYPES or parts[3] not in _TYPES:
                    raise InputError(f"unknown list type in {line!r}", file=path, where=where)
                if _TYPES[parts[2]][0] == "f":
                    raise InputError("list count must be an integer type", file=path, where=where)
                prop = PlyProperty(parts[4], _TYPES[parts[3]], _TYPES[parts[2]])
            elif len(parts) == 3 and parts[1] in _TYPES:
                prop = PlyProperty(parts[2], _TYPES[parts[1]])
            else:
                raise InputError(f"bad property line {line!r}", file=path, where=where)
            elements[-1][2].append(prop)
        else:
            raise InputError(f"unknown PLY header line {line!r}", file=path, where=where)
    if fmt is None or version is None:
        raise InputError("PLY header has no 'format' line", file=path)
    return PlyHeader(
        format=fmt,
        version=version,
        elements=tuple(PlyElement(n, c, tuple(p)) for n, c, p in elements),
        size=size,
        comments=tuple(comments),
        obj_info=tuple(info),
        texture_files=tuple(textures),
    )


def read_ply_header(path: Path) -> PlyHeader:
    """Read and parse only the header of a PLY file, checked against the file's size up to
    its vertex rows (:func:`fits_file`: no reader allocates for rows the file cannot hold;
    the later elements are checked by the readers that read them). InputError
    naming the file when it is missing, unreadable, not a PLY file or shorter than its
    header says."""
    path = Path(path)
    with _open_input(path) as fh:
        try:
            data = fh.read(4096)
            while b"end_header" not in data and len(data) < _MAX_HEADER:
                more = fh.read(len(data))
                if not more:
                    break
                data += more
            size = os.fstat(fh.fileno()).st_size
        except OSError as exc:
            raise InputError(f"cannot read the frame ({exc.strerror or exc})",
                             file=path) from exc
    h = _parse_header(data, path)
    return fits_file(h, size, path, through=h.vertex_index)


def fits_file(h: PlyHeader, size: int, path: Path, through: int | None = None) -> PlyHeader:
    """``h`` when a file of ``size`` bytes can hold the rows its header counts (binary: a
    row at least its fixed bytes, a list its count; ASCII: a token at least one byte) of
    every element, or of the elements up to index ``through`` (the vertex element: a
    reader of the vertices alone), else InputError ("truncated"): a header that claims
    10^9 vertices over a short body is refused before anything is allocated for them."""
    els = h.elements if through is None or through < 0 else h.elements[: through + 1]
    if h.binary:
        need = h.size + sum(e.count * e.min_row_bytes for e in els)
    else:
        need = h.size + sum(e.count * max(1, len(e.properties)) for e in els)
    if size < need:
        raise InputError(
            f"truncated {'binary' if h.binary else 'ASCII'} PLY: the header counts "
            + ", ".join(f"{e.count} {e.name}" for e in els)
            + f", which need at least {need} bytes; the file has {size}",
            file=path, hint="re-export or re-copy the frame")
    return h


def _vertex_element(h: PlyHeader, path: Path) -> PlyElement:
    v = h.element("vertex")
    if v is None:
        raise InputError("PLY file has no 'vertex' element", file=path)
    names = [p.name for p in v.properties]
    for axis in ("x", "y", "z"):
        if axis not in names:
            raise InputError(f"PLY vertex element has no '{axis}' property", file=path)
        p = v.properties[names.index(axis)]
        if p.is_list:
            raise InputError(f"PLY vertex property '{axis}' is a list", file=path)
    if len(set(names)) != len(names):
        raise InputError("PLY vertex element has duplicate property names", file=path)
    return v


# ---------------------------------------------------------------- binary layout


def _list_row_layout(
    data: bytes | bytearray, pos: int, el: PlyElement, endian: str
) -> tuple[int, list[int]]:
    """Size and list counts of the row at ``pos`` (bounds-checked by the caller)."""
    off = pos
    counts = []
    for p in el.properties:
        if p.is_list:
            cdt = np.dtype(endian + p.count_dtype)  # type: ignore[operator]
            c = int(np.frombuffer(data, dtype=cdt, count=1, offset=off)[0])
            if c < 0:
                raise ValueError("negative list length")
            counts.append(c)
            off += cdt.itemsize + c * np.dtype(p.dtype).itemsize
        else:
            off += np.dtype(p.dtype).itemsize
    return off - pos, counts


class _Truncated(Exception):
    pass


def _walk_element(
    data: bytes | bytearray, pos: int, el: PlyElement, endian: str, want: tuple[str, ...] = ()
) -> tuple[int, dict[str, np.ndarray]]:
    """End offset of element ``el`` starting at ``pos`` in binary ``data``, and the byte
    offsets of the scalar properties ``want`` in every row.

    Fixed-size rows: arithmetic. Rows with lists: vectorised when every row has the same
    list lengths as the first (checked), else a row-by-row walk. Raises _Truncated."""
    n, size = el.count, len(data)
    if not el.has_lists:
        dt = el.row_dtype(endian)
        end = pos + n * dt.itemsize
        if end > size:
            raise _Truncated
        assert dt.fields is not None  # a structured row dtype
        offs = {w: pos + np.arange(n, dtype=np.int64) * dt.itemsize + dt.fields[w][1] for w in want}
        return end, offs
    if n == 0:
        return pos, {w: np.zeros(0, np.int64) for w in want}
    if pos + el.min_row_bytes > size:
        raise _Truncated
    # uniform rows?
    try:
        row, counts = _list_row_layout(data, pos, el, endian)
    except ValueError as exc:
        raise _Truncated from exc
    fields: dict[tuple[str, int] | str, tuple[np.dtype, int]] = {}
    off, k = 0, 0
    for p in el.properties:
        if p.is_list:
            cdt = np.dtype(endian + p.count_dtype)  # type: ignore[operator]
            fields[("#", k)] = (cdt, off)
            off += cdt.itemsize + counts[k] * np.dtype(p.dtype).itemsize
            k += 1
        else:
            fields[p.name] = (np.dtype(endian + p.dtype), off)
            off += np.dtype(p.dtype).itemsize
    end = pos + n * row
    if end <= size:
        uniform = True
        for k, c in enumerate(counts):
            cdt, o = fields[("#", k)]
            view = np.ndarray((n,), dtype=cdt, buffer=data, offset=pos + o, strides=(row,))
            if not np.all(view == c):
                uniform = False
                break
        if uniform:
            base = pos + np.arange(n, dtype=np.int64) * row
            return end, {w: base + fields[w][1] for w in want}
    # row-by-row walk (rows of varying length): plain Python over struct/bytes indexing
    offs = {w: np.empty(n, dtype=np.int64) for w in want}
    steps: list[tuple[bool, struct.Struct | None, int, int, str]] = []
    for p in el.properties:
        if p.is_list:
            cdt = np.dtype(endian + p.count_dtype)  # type: ignore[operator]
            row_fmt = struct.Struct(("<" if endian != ">" else ">") + cdt.char)
            steps.append((True, row_fmt, cdt.itemsize, np.dtype(p.dtype).itemsize, p.name))
        else:
            steps.append((False, None, np.dtype(p.dtype).itemsize, 0, p.name))
    one_byte = [st[0] and st[2] == 1 and st[1] is not None and st[1].format[-1] == "B"
                for st in steps]
    p0 = pos
    try:
        for i in range(n):
            for (is_list, fmt, csize, item, name), u1 in zip(steps, one_byte, strict=True):
                if is_list:
                    c = data[p0] if u1 or fmt is None else fmt.unpack_from(data, p0)[0]
                    if c < 0:
                        raise _Truncated
                    p0 += csize + c * item
                else:
                    if name in offs:
                        offs[name][i] = p0
                    p0 += csize
    except (IndexError, struct.error) as exc:
        raise _Truncated from exc
    if p0 > size:
        raise _Truncated
    return p0, offs


def _binary_vertex_layout(
    data: bytes | bytearray,
    h: PlyHeader,
    path: Path,
    validate_rest: bool,
    want: tuple[str, ...] = ("x", "y", "z"),
) -> tuple[int, PlyElement, dict[str, np.ndarray] | None]:
    """Offset of the vertex block, the vertex element, and per-row x/y/z byte offsets when
    the vertex element has list properties (None: fixed rows, use a structured view)."""
    endian = h.endian
    v = _vertex_element(h, path)
    pos = h.size
    vi = h.vertex_index
    try:
        for el in h.elements[:vi]:
            pos, _ = _walk_element(data, pos, el, endian)
        if v.has_lists:
            start = pos
            pos, offs = _walk_element(data, pos, v, endian, want)
        else:
            start, offs = pos, None
            pos += v.count * v.row_dtype(endian).itemsize
            if pos > len(data):
                raise _Truncated
        if validate_rest:
            for el in h.elements[vi + 1 :]:
                pos, _ = _walk_element(data, pos, el, endian)
    except _Truncated as exc:
        raise InputError(
            "truncated binary PLY: the file is shorter than its header says",
            file=path,
            hint="re-export or re-copy the frame",
        ) from exc
    return start, v, offs


def _min_size(h: PlyHeader) -> int:
    """Lower bound of a binary PLY file's size from its header (lists counted empty)."""
    return h.size + sum(e.count * e.min_row_bytes for e in h.elements)


# ---------------------------------------------------------------- reading


def _ascii_vertex_lines(
    buf: np.ndarray, size: int, h: PlyHeader, v: PlyElement, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """Start/end of the vertex lines of an ASCII PLY body (one row per line)."""
    starts, ends = dtext.line_bounds(buf[:size])
    first = int(np.searchsorted(starts, h.size))
    skip = sum(e.count for e in h.elements[: h.vertex_index])
    lo, hi = first + skip, first + skip + v.count
    if hi > starts.size:
        raise InputError(
            f"truncated ASCII PLY: {v.count} vertex lines expected, "
            f"{max(starts.size - lo, 0)} found",
            file=path,
        )
    return starts[lo:hi], ends[lo:hi]


def _ascii_xyz_spans(
    buf: np.ndarray,
    size: int,
    h: PlyHeader,
    v: PlyElement,
    path: Path,
    want: tuple[str, ...] = ("x", "y", "z"),
) -> tuple[np.ndarray, np.ndarray]:
    vs, ve = _ascii_vertex_lines(buf, size, h, v, path)
    names = [p.name for p in v.properties]
    cols = [names.index(a) for a in want]
    if any(p.is_list for p in v.properties[: max(cols)]):
        # list properties before x/y/z: token positions differ per line (rare): per line
        data = buf[:size].tobytes()
        ts = np.zeros((vs.size, len(want)), np.int64)
        tl = np.zeros((vs.size, len(want)), np.int64)
        for i, (a, b) in enumerate(zip(vs.tolist(), ve.tolist(), strict=True)):
            toks = [(m.start(), m.end() - m.start()) for m in _TOKEN_RE.finditer(data, a, b)]
            col, spans = 0, {}
            try:
                for p in v.properties:
                    if p.is_list:
                        cnt = int(data[toks[col][0] : toks[col][0] + toks[col][1]])
                        col += 1 + cnt
                    else:
                        spans[p.name] = toks[col]
                        col += 1
            except (IndexError, ValueError) as exc:
                raise InputError("malformed vertex line", file=path, where=f"vertex {i}") from exc
            for k, axis in enumerate(want):
                ts[i, k], tl[i, k] = spans[axis]
        return ts, tl
    ts, tl = dtext.line_tokens(buf, vs, ve, cols)
    short = np.flatnonzero((tl == 0).any(axis=1))
    if short.size:
        raise InputError(
            "vertex line with too few values", file=path, where=f"vertex {int(short[0])}"
        )
    return ts, tl


def read_ply_vertices(path: Path) -> np.ndarray:
    """Vertex positions (V, 3) float64 of a PLY file. Binary: only the header and the bytes
    up to the end of the vertex block are read (faces never parsed); ASCII: the vertex lines.
    InputError naming the file for a missing/unreadable/non-PLY/truncated file."""
    return read_ply_columns(path, ("x", "y", "z"))


def read_ply_columns(path: Path, want: tuple[str, ...]) -> np.ndarray:
    """The scalar vertex properties ``want`` (V, len(want)) float64 of a PLY file, read as
    :func:`read_ply_vertices` reads positions. InputError naming the file and the property
    when the vertex element lacks one."""
    path = Path(path)
    h = read_ply_header(path)
    v = _vertex_element(h, path)
    props = {p.name: p for p in v.properties}
    for a in want:
        if a not in props or props[a].is_list:
            raise InputError(f"PLY vertex element has no scalar property '{a}'", file=path)
    n = len(want)
    if h.binary:
        pre_lists = any(e.has_lists for e in h.elements[: h.vertex_index]) or v.has_lists
        if pre_lists:
            data = _read_bytes(path)
        else:
            need = h.size + sum(
                e.count * e.row_dtype(h.endian).itemsize for e in h.elements[: h.vertex_index + 1]
            )
            try:
                with open(path, "rb") as fh:
                    data = fh.read(need)
            except OSError as exc:
                raise InputError(f"cannot read the frame ({exc})", file=path) from exc
        start, v, offs = _binary_vertex_layout(data, h, path, False, want)
        if offs is None:
            dt = v.row_dtype(h.endian, want)
            rows = np.frombuffer(data, dtype=dt, count=v.count, offset=start)
            out = np.empty((v.count, n))
            for k, a in enumerate(want):
                out[:, k] = rows[a]
            return out
        out = np.empty((v.count, n))
        names = [p.name for p in v.properties]
        for k, a in enumerate(want):
            dt = np.dtype(h.endian + v.properties[names.index(a)].dtype)
            arr = np.frombuffer(data, dtype=np.uint8)
            idx = offs[a][:, None] + np.arange(dt.itemsize)
            out[:, k] = arr[idx].copy().view(dt).ravel()
        return out
    data = _read_bytes(path)
    buf = np.frombuffer(data, np.uint8)
    ts, tl = _ascii_xyz_spans(buf, len(data), h, v, path, want)
    value, bad = dtext.parse_floats(buf, ts, tl)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = "coordinate" if want == ("x", "y", "z") else "value"
        raise InputError(f"vertex {what} is not a number", file=path, where=f"vertex {k // n}")
    return value.reshape(-1, n)


def check_ply(path: Path) -> PlyHeader:
    """Cheap validation of one PLY frame: the header parses, a vertex element with x, y, z
    and at least one vertex exists, and a binary file is at least as long as its header
    implies. Returns the header; InputError naming the file otherwise."""
    path = Path(path)
    h = read_ply_header(path)
    v = _vertex_element(h, path)
    if v.count == 0:
        raise InputError("empty mesh: the PLY vertex element has 0 vertices", file=path)
    if h.binary and os.path.getsize(path) < _min_size(h):
        raise InputError(
            "truncated binary PLY: the file is shorter than its header says",
            file=path,
            hint="re-export or re-copy the frame",
        )
    return h


# ---------------------------------------------------------------- translate


def _moved_column(values: np.ndarray, o: float, path: Path, axis: str) -> np.ndarray:
    """``values + o`` rounded once to the column's own dtype."""
    dt = values.dtype
    if dt.kind == "f":
        return (values.astype(np.float64) + o).astype(dt)
    if float(o).is_integer():
        res = values.astype(np.int64) + int(o)
        info = np.iinfo(dt)
        if res.min(initial=0) < info.min or res.max(initial=0) > info.max:
            raise InputError(
                f"vertex '{axis}' ({dt.name}) would overflow when moved by {o}", file=path
            )
        return res.astype(dt)
    raise InputError(
        f"vertex '{axis}' is stored as {dt.name}: it cannot move by the fractional offset {o}",
        file=path,
        hint="convert the sequence to float coordinates",
    )


_NORMALS = ("nx", "ny", "nz")


@dataclass(frozen=True)
class _Turn:
    """A turn ``r`` about axis ``up`` then a move by ``o``, of a vertex element's x/y/z and
    (``normals``) nx/ny/nz."""

    r: np.ndarray
    up: int
    o: tuple[float, float, float]
    normals: bool
    splat: tuple[str, ...] = ()  # a splat frame: its vertex property names (io/splat.py)

    @property
    def names(self) -> tuple[str, ...]:
        """The properties read (x, y, z, the two turned normal components, and a splat's
        rot_0..3 and f_rest_*)."""
        a, b = _turn_axes(self.up)
        return (("x", "y", "z") + ((_NORMALS[a], _NORMALS[b]) if self.normals else ())
                + (_splat.splat_names(self.splat) if self.splat else ()))

    def columns(self, get, path: Path) -> dict[str, np.ndarray]:
        """New columns (own dtypes) from ``get(name)`` (the old column, own dtype); a
        splat's rot and SH too (the path of any layout; :func:`_turn_float_rows` is the
        compiled one of all-float rows)."""
        a, b = _turn_axes(self.up)
        out: dict[str, np.ndarray] = {}
        sets = [("xyz"[a], "xyz"[b], self.o[a], self.o[b])]
        if self.normals:
            sets.append((_NORMALS[a], _NORMALS[b], 0.0, 0.0))
        for na, nb, oa, ob in sets:
            ca, cb = get(na), get(nb)
            ra, rb = _turn_pair(
                self.r, self.up, ca.astype(np.float64), cb.astype(np.float64), oa, ob
            )
            out[na], out[nb] = ra.astype(ca.dtype), rb.astype(cb.dtype)
        u = "xyz"[self.up]
        if self.o[self.up] != 0.0:
            out[u] = _moved_column(get(u), self.o[self.up], path, u)
        if self.splat:
            out.update(_splat.turn_splat_columns(get, self.splat, self.r))
        return out


def _turn_float_rows(rows: np.ndarray, turn: _Turn) -> bool:
    """Turn ``rows`` (a structured array of vertex rows) in place in compiled passes
    (:func:`_turn_rows`, a splat's SH :func:`_turn_sh_rows`) where every property has one
    native float type, as in 3D Gaussian
    splat and most point-cloud PLYs (a row is then a run of P floats), and a splat's
    ``rot_0..3`` and ``f_rest_*`` are runs of columns (the 3DGS layout). False, nothing
    changed, for any other layout (:meth:`_Turn.columns` then turns it)."""
    names = list(rows.dtype.names or ())
    fields: dict = dict(rows.dtype.fields or {})
    dts = {fields[n][0] for n in names}
    dt = next(iter(dts))
    if (len(dts) != 1 or dt.kind != "f" or not dt.isnative
            or rows.dtype.itemsize != dt.itemsize * len(names)
            or any(fields[n][1] != k * dt.itemsize for k, n in enumerate(names))
            or not rows.flags.c_contiguous or not rows.flags.writeable):
        return False
    q0, r0, per, sh, qr = -1, 0, 0, np.zeros((1, 8)), np.zeros(4)
    if turn.splat:
        degree = _splat.sh_degree(names) or 0
        per = (degree + 1) ** 2 - 1
        q = [names.index(n) for n in _splat.ROT]
        rest = [names.index(f"f_rest_{k}") for k in range(3 * per)]
        if q != list(range(q[0], q[0] + 4)) or (
                per and rest != list(range(rest[0], rest[0] + 3 * per))):
            return False
        q0, r0 = q[0], (rest[0] if per else 0)
        sh, qr = _splat.sh_turn_matrix(turn.r, degree), _splat.quat_of_matrix(turn.r)
    a, b = _turn_axes(turn.up)
    r = turn.r
    nrm = ([names.index(_NORMALS[a]), names.index(_NORMALS[b])] if turn.normals else [-1, -1])
    flat = rows.view(dt).reshape(len(rows), len(names))
    _turn_rows(flat, np.array([names.index("xyz"[a]), names.index("xyz"[b]),
                               names.index("xyz"[turn.up])], np.int64),
               np.array([r[a, a], r[a, b], r[b, a], r[b, b]], np.float64),
               np.array([turn.o[a], turn.o[b], turn.o[turn.up]], np.float64),
               np.array(nrm, np.int64), q0, qr)
    if per:
        _turn_sh_rows(flat, r0, per, sh)
    return True


def _plan_turn(
    v: PlyElement, o: tuple[float, float, float], yaw: float, up: int, path: Path,
    splat: bool | None = None, binary: bool = True,
) -> _Turn:
    """Check the vertex element can be turned about ``up``: the turned coordinates and
    normal components float typed; normals turned when both turned components exist; a 3D
    Gaussian splat frame (``splat`` None: recognised from its property names,
    :func:`kinesync.io.splat.is_splat`) also has float rot_0..3 and f_rest_* to turn."""
    props = {p.name: p for p in v.properties}
    names = tuple(props)
    is_splat = _splat.is_splat(names)
    if splat and not is_splat:
        raise InputError(
            "the scene says this performer is a 3D Gaussian splat (splat = true), but the "
            "frame's vertex element lacks the 3DGS properties (x y z f_dc_0..2 opacity "
            "scale_0..2 rot_0..3, f_rest_* of degree 0-3)",
            file=path, hint="set splat = false, or check the frames")
    splat_props = names if (is_splat and splat is not False) else ()
    if splat_props and not binary:
        raise InputError("an ASCII 3D Gaussian splat frame cannot be turned", file=path,
                         hint="convert the sequence to binary PLY (as the 3DGS code writes)")
    a, b = _turn_axes(up)
    pair = (_NORMALS[a], _NORMALS[b])
    have = [n in props for n in pair]
    if any(have) and not all(have):
        one = pair[have.index(True)]
        raise InputError(
            f"PLY vertex element has the normal component '{one}' but not "
            f"'{pair[have.index(False)]}': its normals cannot be turned",
            file=path,
        )
    normals = all(have)
    turned = (pair if normals else ()) + (_splat.splat_names(splat_props) if splat_props else ())
    for name in ("xyz"[a], "xyz"[b]) + turned:
        p = props[name]
        if p.is_list or p.dtype[0] != "f":
            kind = "a list" if p.is_list else f"stored as {np.dtype(p.dtype).name}"
            raise InputError(
                f"vertex '{name}' is {kind}: it cannot be turned (only float properties can)",
                file=path,
                hint="convert the sequence to float coordinates",
            )
    return _Turn(yaw_matrix(yaw, up), up, o, normals, splat_props)


#: Vertex rows per block of an ASCII rewrite (moved or turned; about 1 MiB of text).
TURN_BLOCK_ROWS = 1 << 15


def _turn_ply(src: Path, dst: Path, o: tuple[float, float, float], yaw: float, up: int,
              splat: bool | None = None) -> None:
    h = read_ply_header(src)
    v = _vertex_element(h, src)
    turn = _plan_turn(v, o, yaw, up, src, splat, h.binary)
    if h.binary and not any(e.has_lists for e in h.elements[: h.vertex_index + 1]):
        _translate_binary_fixed(src, dst, o, [], h, v, turn)
        return
    raw = _read_bytes(src)
    h = fits_file(_parse_header(raw[: min(len(raw), _MAX_HEADER)], src), len(raw), src)
    names = [p.name for p in v.properties]
    if h.binary:
        data = bytearray(raw)
        del raw
        start, v, offs = _binary_vertex_layout(data, h, src, True, turn.names)
        if offs is None:
            rows = np.frombuffer(data, dtype=v.row_dtype(h.endian), count=v.count, offset=start)
            if not _turn_float_rows(rows, turn):
                for name, col in turn.columns(lambda a: rows[a], src).items():
                    rows[name] = col
        else:
            arr = np.frombuffer(data, dtype=np.uint8)

            def where(a: str) -> tuple[np.dtype, np.ndarray]:
                dt = np.dtype(h.endian + v.properties[names.index(a)].dtype)
                return dt, offs[a][:, None] + np.arange(dt.itemsize)

            def get(a: str) -> np.ndarray:
                dt, idx = where(a)
                return arr[idx].copy().view(dt).ravel()

            for name, col in turn.columns(get, src).items():
                dt, idx = where(name)
                arr[idx] = col.astype(dt).view(np.uint8).reshape(-1, dt.itemsize)
        _atomic_write(dst, data)
        return
    buf = np.frombuffer(raw, np.uint8)
    ts, tl = _ascii_xyz_spans(buf, len(raw), h, v, src, turn.names)
    u = "xyz"[up]
    if v.properties[names.index(u)].dtype[0] != "f" and not float(o[up]).is_integer():
        raise InputError(
            f"vertex '{u}' is an integer property: it cannot move by the fractional offset {o[up]}",
            file=src,
        )

    def bad(isbad: np.ndarray, starts: np.ndarray, lens: np.ndarray) -> None:
        if isbad.any():
            i = int(np.flatnonzero(isbad)[0])
            line = int(np.searchsorted(row_starts, starts[i], side="right")) - 1
            raise InputError("vertex value is not a number", file=src, where=f"vertex {line}")

    row_starts = ts.min(axis=1) if ts.size else ts[:, 0]
    # the turned numbers carry the frame's own significant digits (positions', normals')
    from kinesync.io.float_text import span_digits
    from kinesync.io.rigid import carried_digits

    dig_v = carried_digits(span_digits(buf, np.ascontiguousarray(ts[:, :3]).ravel(),
                                       np.ascontiguousarray(tl[:, :3]).ravel()))
    dig_n = carried_digits(span_digits(buf, np.ascontiguousarray(ts[:, 3:5]).ravel(),
                                       np.ascontiguousarray(tl[:, 3:5]).ravel())
                           if turn.normals else 0)

    def block(r0: int, r1: int) -> np.ndarray:
        """Rows r0..r1-1 turned, as the bytes from row r0's first token to row r1's."""
        t, length = ts[r0:r1], tl[r0:r1]
        groups = turned_texts(buf, t[:, :3], length[:, :3], turn.r, up, o, bad, dig_v)
        if turn.normals:
            a, b = _turn_axes(up)
            ns = np.zeros((t.shape[0], 3), np.int64)
            nl = np.zeros((t.shape[0], 3), np.int64)
            ns[:, [a, b]], nl[:, [a, b]] = t[:, 3:5], length[:, 3:5]
            groups += turned_texts(buf, ns, nl, turn.r, up, (0.0, 0.0, 0.0), bad, dig_n)
        s0 = 0 if r0 == 0 else int(row_starts[r0])
        s1 = len(raw) if r1 >= ts.shape[0] else int(row_starts[r1])
        return splice_groups(buf, s1, groups, s0)

    # block by block, streamed to the file: the turn's temporaries scale with a block of
    # rows, not with the frame (as obj.TURN_BLOCK_BYTES)
    n_rows, per = int(ts.shape[0]), TURN_BLOCK_ROWS
    _atomic_write_parts(dst, (block(r0, r0 + per) for r0 in range(0, max(n_rows, 1), per)))


def _truncated(path: Path) -> InputError:
    return InputError(
        "truncated binary PLY: the file is shorter than its header says",
        file=path,
        hint="re-export or re-copy the frame",
    )


def _tail_fits(fd: int, pos: int, size: int, elements: Sequence[PlyElement], endian: str) -> bool:
    """Do the elements after the vertex block end exactly at the end of the file, assuming
    every row of a list element is like its first row (true for triangle meshes)? Reads only
    the first row's list counts of each element."""
    for el in elements:
        if not el.has_lists:
            pos += el.count * el.row_dtype(endian).itemsize
            continue
        if el.count == 0:
            continue
        row = 0
        for p in el.properties:
            if p.is_list:
                cdt = np.dtype(endian + p.count_dtype)  # type: ignore[operator]
                raw = os.pread(fd, cdt.itemsize, pos + row)
                if len(raw) < cdt.itemsize:
                    return False
                c = int(np.frombuffer(raw, dtype=cdt)[0])
                row += cdt.itemsize + max(c, 0) * np.dtype(p.dtype).itemsize
            else:
                row += np.dtype(p.dtype).itemsize
        pos += el.count * row
    return pos == size


def _translate_binary_fixed(
    src: Path,
    dst: Path,
    o: tuple[float, float, float],
    axes: list[tuple[int, str]],
    h: PlyHeader,
    v: PlyElement,
    turn: _Turn | None = None,
) -> None:
    """Binary PLY whose elements up to the vertex element have fixed-size rows (the usual
    case): read only header + vertex block, move x/y/z in place (or, with ``turn``, turn and
    move them and the normals), write it and let the kernel copy the rest (faces, later
    elements) unchanged."""
    vi = h.vertex_index
    vstart = h.size + sum(e.count * e.row_dtype(h.endian).itemsize for e in h.elements[:vi])
    rows_dt = v.row_dtype(h.endian)
    vend = vstart + v.count * rows_dt.itemsize
    try:
        with open(src, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size < vend:
                raise _truncated(src)
            if not _tail_fits(fh.fileno(), vend, size, h.elements[vi + 1 :], h.endian):
                # rows of varying length (mixed polygons), trailing bytes, or truncated:
                # walk the rest exactly
                fh.seek(vend)
                rest = fh.read()
                pos = 0
                try:
                    for el in h.elements[vi + 1 :]:
                        pos, _ = _walk_element(rest, pos, el, h.endian)
                except _Truncated as exc:
                    raise _truncated(src) from exc
                del rest
            fh.seek(0)
            data = _scratch_buffer(vend)   # readinto writes every byte of it
            if fh.readinto(data.data) != vend:
                raise _truncated(src)
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"cannot read the frame ({exc.strerror or exc})", file=src) from exc
    rows = np.frombuffer(data, dtype=rows_dt, count=v.count, offset=vstart)
    if turn is None:
        for k, a in axes:
            rows[a] = _moved_column(rows[a], o[k], src, a)
    elif not _turn_float_rows(rows, turn):
        for name, col in turn.columns(lambda a: rows[a], src).items():
            rows[name] = col
    _atomic_write(dst, data, _FileRange(src, vend, size - vend))


def translate_ply(src: Path, dst: Path, offset: Offset, yaw: float = 0.0, up: int = 1, *,
                  splat: bool | None = None) -> None:
    """Write ``src`` moved by ``offset`` (file units) to ``dst``, atomically (spec, step 6
    "Apply to the 3D video"): only vertex x, y, z change (see the module docstring). A zero
    offset copies the file unchanged. InputError naming ``src`` for bad input, OutputError
    when ``dst`` cannot be written.

    ``yaw`` (radians) != 0: first turn about axis ``up`` through the file's origin, p' =
    yaw_matrix(yaw, up) @ p + offset, normals nx/ny/nz turned too (module docstring);
    ``yaw == 0`` is the plain translate, byte for byte. A turned 3D Gaussian splat frame
    (``splat``: None recognises it from its property names, True requires it, False turns
    it as a plain point cloud) also turns each Gaussian's rot_0..3 and SH f_rest_*
    (:mod:`kinesync.io.splat`)."""
    yaw, up = _check_turn(yaw, up)
    if yaw != 0.0:
        _turn_ply(Path(src), Path(dst), _check_offset(offset), yaw, up, splat)
        return
    src, dst = Path(src), Path(dst)
    o = _check_offset(offset)
    if o == (0.0, 0.0, 0.0):
        check_ply(src)
        _atomic_copy(src, dst)
        return
    axes = [(k, a) for k, a in enumerate(("x", "y", "z")) if o[k] != 0.0]
    h = read_ply_header(src)
    v = _vertex_element(h, src)
    if h.binary and not any(e.has_lists for e in h.elements[: h.vertex_index + 1]):
        _translate_binary_fixed(src, dst, o, axes, h, v)
        return
    raw = _read_bytes(src)
    h = fits_file(_parse_header(raw[: min(len(raw), _MAX_HEADER)], src), len(raw), src)
    if h.binary:
        data = bytearray(raw)
        del raw
        start, v, offs = _binary_vertex_layout(data, h, src, validate_rest=True)
        names = [p.name for p in v.properties]
        if offs is None:
            rows = np.frombuffer(data, dtype=v.row_dtype(h.endian), count=v.count, offset=start)
            for k, a in axes:
                rows[a] = _moved_column(rows[a], o[k], src, a)
        else:
            arr = np.frombuffer(data, dtype=np.uint8)
            for k, a in axes:
                dt = np.dtype(h.endian + v.properties[names.index(a)].dtype)
                idx = offs[a][:, None] + np.arange(dt.itemsize)
                col = arr[idx].copy().view(dt).ravel()
                arr[idx] = _moved_column(col, o[k], src, a).view(np.uint8).reshape(-1, dt.itemsize)
        _atomic_write(dst, data)
        return
    buf = np.frombuffer(raw, np.uint8)
    ts, tl = _ascii_xyz_spans(buf, len(raw), h, v, src)
    if v.count == 0 or not axes:
        _atomic_write(dst, raw)
        return
    names = [p.name for p in v.properties]
    for k, a in axes:
        if v.properties[names.index(a)].dtype[0] != "f" and not float(o[k]).is_integer():
            raise InputError(
                f"vertex '{a}' is an integer property: it cannot move by the fractional "
                f"offset {o[k]}",
                file=src,
            )
    cols = [k for k, _ in axes]
    row_starts = ts.min(axis=1)
    moved = np.array([o[k] for k in cols])

    def block(r0: int, r1: int) -> np.ndarray:
        """Rows r0..r1-1 moved, as the bytes from row r0's first token to row r1's."""
        t_s = ts[r0:r1, cols].ravel()
        t_l = tl[r0:r1, cols].ravel()
        texts, isbad = dtext.moved_texts(buf, t_s, t_l, np.tile(moved, t_s.size // len(cols)))
        if isbad.any():
            i = int(np.flatnonzero(isbad)[0])
            raise InputError("vertex coordinate is not a number", file=src,
                             where=f"vertex {r0 + i // len(cols)}")
        s0 = 0 if r0 == 0 else int(row_starts[r0])
        s1 = len(raw) if r1 >= v.count else int(row_starts[r1])
        return dtext.splice(buf[s0:], s1 - s0, t_s - s0, t_l, texts)

    # block by block, streamed to the file: memory scales with a block, not the frame
    per = TURN_BLOCK_ROWS
    _atomic_write_parts(dst, (block(r0, r0 + per) for r0 in range(0, v.count, per)))


# ---------------------------------------------------------------- whole meshes

_jit = kernel  # numba, cached; recompiled when any kernel module changes (io/kernel.py)


@_jit
def _read_int(buf, p, size, signed, big):
    v = 0
    if big:
        for k in range(size):
            v = v * 256 + buf[p + k]
    else:
        for k in range(size - 1, -1, -1):
            v = v * 256 + buf[p + k]
    if signed and v >= 1 << (8 * size - 1):
        v -= 1 << (8 * size)
    return v


@_jit
def _binary_faces_run(buf, pos, row, nrows, is_list, csize, csigned, isize, isigned, target,
                      big, tri, m):
    """:func:`_binary_faces_kernel` from row ``row`` at byte ``pos`` with ``m`` triangles
    written: (row, pos, m, status); status 0 done, 1 truncated, 2 negative count, 3 the
    triangles are full at that row (``pos`` its start: the caller grows and runs on). No
    array is rebound in the loop: numba counts a reference per iteration for an array
    variable a loop may rebind (:func:`kinesync.io.obj._keyword_run`)."""
    buf, is_list, csize, csigned = borrow(buf), borrow(is_list), borrow(csize), borrow(csigned)
    isize, isigned, tri = borrow(isize), borrow(isigned), borrow(tri)
    cap = tri.shape[0]
    size = buf.size
    while row < nrows:
        start = pos
        for j in range(is_list.size):
            if not is_list[j]:
                pos += isize[j]
                continue
            if pos + csize[j] > size:
                return row, pos, m, 1
            c = _read_int(buf, pos, csize[j], csigned[j], big)
            pos += csize[j]
            if c < 0:
                return row, pos, m, 2
            if pos + c * isize[j] > size:
                return row, pos, m, 1
            if j == target and c >= 3:
                if m + c - 2 > cap:
                    return row, start, m, 3
                first = _read_int(buf, pos, isize[j], isigned[j], big)
                prev = _read_int(buf, pos + isize[j], isize[j], isigned[j], big)
                for k in range(2, c):
                    cur = _read_int(buf, pos + k * isize[j], isize[j], isigned[j], big)
                    tri[m, 0] = first
                    tri[m, 1] = prev
                    tri[m, 2] = cur
                    prev = cur
                    m += 1
            pos += c * isize[j]
        if pos > size:
            return row, pos, m, 1
        row += 1
    return row, pos, m, 0


@_jit
def _binary_faces_kernel(buf, pos, nrows, is_list, csize, csigned, isize, isigned, target,
                         big):
    """Fan triangles of list property ``target`` of a binary element of ``nrows`` rows at
    ``pos`` (properties described per column). Returns (triangles, end, status): status 0
    ok, 1 truncated, 2 negative count."""
    cap = 2 * nrows + 16
    tri = np.empty((cap, 3), np.int64)
    row = 0
    m = 0
    while True:
        row, pos, m, status = _binary_faces_run(buf, pos, row, nrows, is_list, csize, csigned,
                                                isize, isigned, target, big, tri, m)
        if status != 3:
            return (tri[:m] if status == 0 else tri[:0]), pos, status
        cap = 2 * cap  # more triangles than room: twice the room, on from that row
        t2 = np.empty((cap, 3), np.int64)
        t2[:m] = tri[:m]
        tri = t2


@_jit
def _ascii_faces_run(buf, starts, ends, is_list, target, i, tri, m):
    """:func:`_ascii_faces_kernel` from line ``i`` with ``m`` triangles written: (line, m,
    status, room needed); status 0 done, 1 line ``i`` is bad, 2 the triangles are full at
    line ``i`` (the caller grows to the room needed and runs on from that line)."""
    buf, starts, ends, is_list = borrow(buf), borrow(starts), borrow(ends), borrow(is_list)
    tri = borrow(tri)
    cap = tri.shape[0]
    while i < starts.size:
        p = starts[i]
        e = ends[i]
        for j in range(is_list.size):
            while p < e and buf[p] <= 32:
                p += 1
            q = p
            while q < e and buf[q] > 32:
                q += 1
            if p >= e:
                return i, m, 1, 0
            if not is_list[j]:
                p = q
                continue
            c = 0
            for r in range(p, q):
                d = buf[r] - 48
                if d < 0 or d > 9:
                    return i, m, 1, 0
                c = c * 10 + d
            p = q
            first = 0
            prev = 0
            if j == target and m + c > cap:
                return i, m, 2, m + c
            for k in range(c):
                while p < e and buf[p] <= 32:
                    p += 1
                q = p
                while q < e and buf[q] > 32:
                    q += 1
                if p >= e:
                    return i, m, 1, 0
                if j == target:
                    v = 0
                    neg = buf[p] == 45
                    r0 = p + 1 if neg else p
                    if r0 >= q:
                        return i, m, 1, 0
                    for r in range(r0, q):
                        d = buf[r] - 48
                        if d < 0 or d > 9:
                            return i, m, 1, 0
                        v = v * 10 + d
                    if neg:
                        v = -v
                    if k == 0:
                        first = v
                    elif k >= 2:
                        tri[m, 0] = first
                        tri[m, 1] = prev
                        tri[m, 2] = v
                        m += 1
                    prev = v
                p = q
        i += 1
    return i, m, 0, 0


@_jit
def _ascii_faces_kernel(buf, starts, ends, is_list, target):
    """Fan triangles of list property ``target`` of ASCII element lines. Returns
    (triangles, bad line or -1)."""
    cap = 2 * starts.size + 16
    tri = np.empty((cap, 3), np.int64)
    i = 0
    m = 0
    while True:
        i, m, status, need = _ascii_faces_run(buf, starts, ends, is_list, target, i, tri, m)
        if status == 0:
            return tri[:m], -1
        if status == 1:
            return tri[:0], i
        cap = 2 * need  # more triangles than room, on from that line
        t2 = np.empty((cap, 3), np.int64)
        t2[:m] = tri[:m]
        tri = t2


_COLOURS = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green",
                                                         "diffuse_blue"))
_UVS = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


@inline_kernel
def _turn_sh_block(row, base, dt, a, n):  # pragma: no cover - compiled
    """``c[a:a+n] = D c[a:a+n]`` for the SH block of one channel at ``row[base:]``: ``dt``
    (per, 8) holds the block's D transposed (row a+k: column k of D, zero padded to 8).
    Eight scalar sums, one per output, each taken in the order of k: the compiler turns
    them into one 8-wide vector multiply-add per coefficient; a loop over outputs would be
    a chain of dependent scalar products."""
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    for k in range(n):
        x = np.float64(row[base + a + k])
        d = dt[a + k]
        s0 += d[0] * x
        s1 += d[1] * x
        s2 += d[2] * x
        s3 += d[3] * x
        s4 += d[4] * x
        s5 += d[5] * x
        s6 += d[6] * x
        s7 += d[7] * x
    row[base + a] = s0
    row[base + a + 1] = s1
    row[base + a + 2] = s2
    if n > 3:
        row[base + a + 3] = s3
        row[base + a + 4] = s4
    if n > 5:
        row[base + a + 5] = s5
        row[base + a + 6] = s6


@_jit
def _turn_rows(flat, xyz, rm, off, nrm, q0, qr):  # pragma: no cover - compiled
    """Turn and move each row of a vertex element's (V, P) float matrix in place, in one
    pass (:func:`_turn_float_rows`): the components a, b of its position in columns
    ``xyz[0], xyz[1]`` become ``R p + o`` (``rm``: R[a,a], R[a,b], R[b,a], R[b,b]; ``off``:
    o[a], o[b], o[up]), the up component in ``xyz[2]`` moves by o[up]; the normal's a, b in
    columns ``nrm`` (-1: none) turn. A 3D Gaussian splat (``q0`` >= 0): its quaternion in
    columns ``q0..q0+3`` (w first) becomes ``qr ⊗ q`` (its SH: :func:`_turn_sh_rows`).
    float64 arithmetic in the order of the numpy path (:meth:`_Turn.columns`, bit for bit),
    each value rounded once to the row's type."""
    ia, ib, iu = xyz[0], xyz[1], xyz[2]
    raa, rab, rba, rbb = rm[0], rm[1], rm[2], rm[3]
    oa, ob, ou = off[0], off[1], off[2]
    na, nb = nrm[0], nrm[1]
    w0, x0, y0, z0 = qr[0], qr[1], qr[2], qr[3]
    for i in range(flat.shape[0]):
        row = flat[i]
        pa = np.float64(row[ia])
        pb = np.float64(row[ib])
        ta = raa * pa + rab * pb
        tb = rba * pa + rbb * pb
        if oa != 0.0:
            ta += oa
        if ob != 0.0:
            tb += ob
        row[ia] = ta
        row[ib] = tb
        if ou != 0.0:
            row[iu] = np.float64(row[iu]) + ou
        if na >= 0:
            pa = np.float64(row[na])
            pb = np.float64(row[nb])
            row[na] = raa * pa + rab * pb
            row[nb] = rba * pa + rbb * pb
        if q0 < 0:
            continue
        qw = np.float64(row[q0])
        qx = np.float64(row[q0 + 1])
        qy = np.float64(row[q0 + 2])
        qz = np.float64(row[q0 + 3])
        row[q0] = w0 * qw - x0 * qx - y0 * qy - z0 * qz
        row[q0 + 1] = w0 * qx + x0 * qw + y0 * qz - z0 * qy
        row[q0 + 2] = w0 * qy - x0 * qz + y0 * qw + z0 * qx
        row[q0 + 3] = w0 * qz + x0 * qy - y0 * qx + z0 * qw


@kernel(contract=True)
def _turn_sh_rows(flat, r0, per, dt):  # pragma: no cover - compiled
    """The SH coefficients of each row of a splat frame's (V, P) float matrix, in columns
    ``r0..r0+3*per-1`` (3 channels of ``per``: degree 1 in the first 3, degree 2 in the
    next 5, degree 3 in the last 7), become ``D_l c`` a degree (``dt``:
    :func:`kinesync.io.splat.sh_turn_matrix`), in float64 with fused multiply-adds (the
    sums of products are most of a splat turn's work), each value rounded once to the
    row's type."""
    for i in range(flat.shape[0]):
        row = flat[i]
        for c in range(3):
            base = r0 + c * per
            _turn_sh_block(row, base, dt, 0, 3)
            if per > 3:
                _turn_sh_block(row, base, dt, 3, 5)
            if per > 8:
                _turn_sh_block(row, base, dt, 8, 7)


def _face_target(el: PlyElement) -> int | None:
    for name in ("vertex_indices", "vertex_index"):
        for j, p in enumerate(el.properties):
            if p.name == name and p.is_list:
                return j
    return None


def _columns(el: PlyElement, get) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Positions, colours (0-1) and UVs of a vertex element from ``get(name)``."""
    names = {p.name: p for p in el.properties if not p.is_list}
    pos = np.stack([np.asarray(get(a), np.float64) for a in "xyz"], axis=1)
    colours = None
    for rgb in _COLOURS:
        if all(n in names for n in rgb):
            c = np.stack([np.asarray(get(n), np.float64) for n in rgb], axis=1)
            kind = np.dtype(names[rgb[0]].dtype)
            if kind.kind in "iu":
                c = c / (65535.0 if kind.itemsize == 2 else 255.0)
            elif c.max(initial=0.0) > 1.0:
                c = c / 255.0
            colours = c
            break
    uvs = None
    for st in _UVS:
        if all(n in names for n in st):
            uvs = np.stack([np.asarray(get(n), np.float64) for n in st], axis=1)
            break
    return pos, colours, uvs


def read_ply_mesh(
    path: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """A whole PLY frame (ASCII or binary, either endianness): positions (V, 3) float64,
    fan-triangulated faces (F, 3) int32 from the ``face`` element's ``vertex_indices`` (or
    ``vertex_index``) list, per-vertex colours (V, 3) float64 in [0, 1] (``red green blue``
    or ``r g b``; integer types scaled by 255) or None, per-vertex UVs (V, 2) (``s t``,
    ``u v``, ``texture_u texture_v``) or None. InputError naming the file otherwise."""
    path = Path(path)
    data = _read_bytes(path)
    h = fits_file(_parse_header(data[: min(len(data), _MAX_HEADER)], path), len(data), path)
    v = _vertex_element(h, path)
    want = tuple(p.name for p in v.properties if not p.is_list)
    buf = np.frombuffer(data, np.uint8)
    fe = h.element("face")
    tri = np.zeros((0, 3), np.int64)
    if h.binary:
        start, v, offs = _binary_vertex_layout(data, h, path, False, want)
        if offs is None:
            rows = np.frombuffer(data, dtype=v.row_dtype(h.endian), count=v.count, offset=start)
            pos, colours, uvs = _columns(v, lambda a: rows[a])
        else:
            names = [p.name for p in v.properties]

            def get(a: str) -> np.ndarray:
                dt = np.dtype(h.endian + v.properties[names.index(a)].dtype)
                idx = offs[a][:, None] + np.arange(dt.itemsize)
                return buf[idx].copy().view(dt).ravel()

            pos, colours, uvs = _columns(v, get)
        if fe is not None and _face_target(fe) is not None:
            p0 = h.size
            try:
                for el in h.elements:
                    if el is fe:
                        break
                    p0, _ = _walk_element(data, p0, el, h.endian)
            except _Truncated as exc:
                raise _truncated(path) from exc
            props = fe.properties
            tri, _, status = _binary_faces_kernel(
                buf, p0, fe.count,
                np.array([p.is_list for p in props], np.bool_),
                np.array([np.dtype(p.count_dtype or "u1").itemsize for p in props], np.int64),
                np.array([(p.count_dtype or "u1")[0] == "i" for p in props], np.bool_),
                np.array([np.dtype(p.dtype).itemsize for p in props], np.int64),
                np.array([p.dtype[0] == "i" for p in props], np.bool_),
                _face_target(fe), h.endian == ">")
            if status:
                raise _truncated(path)
    else:
        vs, ve = _ascii_vertex_lines(buf, len(data), h, v, path)
        if v.has_lists:
            cols_all = _ascii_xyz_spans(buf, len(data), h, v, path, want)
            ts, tl = cols_all
        else:
            ts, tl = dtext.line_tokens(buf, vs, ve, range(len(v.properties)))
        if (tl == 0).any():
            raise InputError("vertex line with too few values", file=path,
                             where=f"vertex {int(np.flatnonzero((tl == 0).any(axis=1))[0])}")
        value, bad = dtext.parse_floats(buf, ts, tl)
        if bad.any():
            k = int(np.flatnonzero(bad)[0]) // ts.shape[1]
            raise InputError("vertex value is not a number", file=path, where=f"vertex {k}")
        value = value.reshape(ts.shape)
        col = {n: value[:, k] for k, n in enumerate(want)}
        pos, colours, uvs = _columns(v, lambda a: col[a])
        if fe is not None and _face_target(fe) is not None:
            starts, ends = dtext.line_bounds(buf)
            first = int(np.searchsorted(starts, h.size))
            skip = 0
            for el in h.elements:
                if el is fe:
                    break
                skip += el.count
            lo = first + skip
            if lo + fe.count > starts.size:
                raise InputError(f"truncated ASCII PLY: {fe.count} face lines expected",
                                 file=path)
            tri, bad_line = _ascii_faces_kernel(
                buf, starts[lo : lo + fe.count], ends[lo : lo + fe.count],
                np.array([p.is_list for p in fe.properties], np.bool_), _face_target(fe))
            if bad_line >= 0:
                raise InputError("malformed face line", file=path, where=f"face {bad_line}")
    if tri.size and (tri.min() < 0 or tri.max() >= pos.shape[0]):
        raise InputError("a face refers to a vertex that does not exist", file=path)
    return pos, tri.astype(np.int32), colours, uvs
