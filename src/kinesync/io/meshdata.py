"""Read a whole mesh frame (positions, triangles, colours, UVs) as numpy arrays.

Used by the viewer (and any consumer that needs faces, unlike the root track). Whole-buffer
work: OBJ lines are classified and parsed with numpy over the file's bytes, binary PLY
elements are read as structured arrays; polygons are fanned into triangles in one numpy
step. Only what numpy cannot do in one pass (ASCII PLY, PLY faces of mixed arity or with
extra face properties) goes through ``plyfile``.

Stand-in until the project's one mesh I/O stack (issue 12.1) offers full meshes; keep its
``read_mesh`` signature.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.errors import InputError

__all__ = ["MeshData", "fan_triangles", "read_mesh"]


@dataclass(frozen=True)
class MeshData:
    """One frame in file units: ``positions`` (V, 3) float64, ``faces`` (T, 3) int32
    (triangulated, 0-based), ``colours`` (V, 3) uint8 or None, ``uvs`` (V, 2) float32 or
    None (only when given per vertex)."""

    positions: np.ndarray
    faces: np.ndarray
    colours: np.ndarray | None = None
    uvs: np.ndarray | None = None


def fan_triangles(indices: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Polygons given as flat ``indices`` with ``counts`` vertices each -> (T, 3) int32 fans
    ``(p0, pk, pk+1)``; polygons of fewer than 3 vertices are dropped."""
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else counts
    ntri = np.maximum(counts - 2, 0)
    total = int(ntri.sum())
    if total == 0:
        return np.zeros((0, 3), dtype=np.int32)
    first = np.repeat(starts, ntri)
    # k = 1 .. n-2 within each polygon
    k = np.arange(total) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    idx = np.asarray(indices, dtype=np.int64)
    return np.stack([idx[first], idx[first + k], idx[first + k + 1]], axis=-1).astype(np.int32)


def _colours(c: np.ndarray, is_float: bool) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    if is_float and c.size and c.max() <= 1.0:
        c = c * 255.0
    return np.clip(np.rint(c), 0, 255).astype(np.uint8)


def _floats(text: bytes, what: str, path: Path) -> np.ndarray:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns (not raises) on a bad token
        try:
            return np.fromstring(text, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning) as e:
            raise InputError(f"unreadable {what}: not numbers", file=path) from e


def _read_obj(path: Path, data: bytes) -> MeshData:
    buf = np.frombuffer(data, dtype=np.uint8)
    if not len(buf):
        raise InputError("empty OBJ file", file=path)
    b = buf.copy()
    b[b == 13] = 10  # CR / CRLF line ends
    nl = np.flatnonzero(b == 10)
    starts = np.concatenate([[0], nl + 1])
    starts = starts[starts < len(b)]
    c0 = b[starts]
    c1 = b[np.minimum(starts + 1, len(b) - 1)]
    ws1 = (c1 == 32) | (c1 == 9)
    is_v = (c0 == ord("v")) & ws1
    is_vt = (c0 == ord("v")) & (c1 == ord("t"))
    is_f = (c0 == ord("f")) & ws1
    line_of = np.cumsum(b == 10)  # line number of each byte (a newline ends its line)
    line_of[nl] -= 1
    kind = np.zeros(len(starts) + 1, dtype=np.int8)
    kind[:len(starts)][is_v] = 1
    kind[:len(starts)][is_f] = 2
    kind[:len(starts)][is_vt] = 3
    lk = kind[np.minimum(line_of, len(starts))]
    lk[nl] = 0
    b[starts] = 32  # the keyword's first letter
    b[np.minimum(starts[is_vt] + 1, len(b) - 1)] = 32

    def block(k: int) -> np.ndarray:
        sel = lk == k
        sel[nl] = False
        out = np.where(sel, b, 32)
        return out

    nv = int(is_v.sum())
    if nv == 0:
        raise InputError("OBJ file has no vertices ('v' lines)", file=path)
    vals = _floats(block(1).tobytes(), "vertex ('v' line)", path)
    per = len(vals) // nv
    if per * nv != len(vals) or per < 3:
        raise InputError("OBJ 'v' lines have different numbers of values", file=path)
    vals = vals.reshape(nv, per)
    pos = vals[:, :3].copy()
    col = _colours(vals[:, 3:6], True) if per >= 6 else None
    uvs = None
    nvt = int(is_vt.sum())
    faces = np.zeros((0, 3), dtype=np.int32)
    if is_f.any():
        fb = block(2)
        ws = (fb == 32) | (fb == 9)
        slash = fb == ord("/")
        if slash.any():  # keep the vertex index of a/b/c tokens
            idx = np.arange(len(fb), dtype=np.int32)
            last_ws = np.maximum.accumulate(np.where(ws, idx, -1))
            last_sl = np.maximum.accumulate(np.where(slash, idx, -1))
            fb = np.where(last_sl > last_ws, 32, fb)
            ws = (fb == 32) | (fb == 9)
        tok_start = ~ws & np.concatenate([[True], ws[:-1]])
        counts = np.bincount(line_of[tok_start], minlength=len(starts))[is_f[:len(starts)]]
        ids = _floats(fb.tobytes(), "face ('f' line)", path)
        if len(ids) != int(counts.sum()) or not np.all(ids == np.rint(ids)):
            raise InputError("unreadable face ('f' line)", file=path)
        ids = ids.astype(np.int64)
        # negative indices count back from the vertices read before that face
        v_before = np.cumsum(is_v)[is_f] - is_v[is_f]
        rel = np.repeat(v_before, counts)
        ids = np.where(ids < 0, rel + ids, ids - 1)
        faces = fan_triangles(ids, counts)
    if nvt == nv and nvt:
        uv = _floats(block(3).tobytes(), "texture coordinate ('vt' line)", path)
        if len(uv) % nvt == 0 and len(uv) // nvt >= 2:
            uvs = uv.reshape(nvt, -1)[:, :2].astype(np.float32)
    return MeshData(pos, faces, col, uvs)


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _ply_fast(path: Path, data: bytes) -> MeshData | None:
    """Binary PLY whose elements before ``face`` are fixed-size and whose faces hold one list
    of equal length: structured numpy reads; None when the layout needs the general reader."""
    end = data.find(b"end_header")
    if end < 0:
        raise InputError("PLY header has no end_header", file=path)
    body = end + len(b"end_header")
    body += 2 if data[body:body + 2] == b"\r\n" else 1
    lines = data[:end].decode("latin-1").split("\n")
    fmt, elements = None, []
    for ln in lines:
        t = ln.split()
        if not t:
            continue
        if t[0] == "format":
            fmt = t[1] if len(t) > 1 else None
        elif t[0] == "element" and len(t) == 3:
            elements.append([t[1], int(t[2]), []])
        elif t[0] == "property" and elements:
            elements[-1][2].append(t[1:])
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        return None
    e = "<" if fmt == "binary_little_endian" else ">"
    off = body
    pos = col = uvs = None
    faces = np.zeros((0, 3), dtype=np.int32)
    for name, count, props in elements:
        if any(p[0] == "list" for p in props):
            if name != "face" or len(props) != 1 or count == 0:
                return None if count else MeshData(pos, faces, col, uvs)
            _, ct, it, _pname = props[0]
            ct, it = _PLY_TYPES[ct], _PLY_TYPES[it]
            k = int(np.frombuffer(data, dtype=e + ct, count=1, offset=off)[0])
            dt = np.dtype([("n", e + ct), ("i", e + it, (k,))])
            if off + dt.itemsize * count > len(data):
                return None
            rows = np.frombuffer(data, dtype=dt, count=count, offset=off)
            if not np.all(rows["n"] == k):
                return None
            counts = np.full(count, k)
            faces = fan_triangles(rows["i"].reshape(-1).astype(np.int64), counts)
            off += dt.itemsize * count
            continue
        dt = np.dtype([(p[1], e + _PLY_TYPES[p[0]]) for p in props])
        if off + dt.itemsize * count > len(data):
            raise InputError(f"PLY file is shorter than its header says (element {name})",
                             file=path)
        arr = np.frombuffer(data, dtype=dt, count=count, offset=off)
        off += dt.itemsize * count
        if name == "vertex":
            pos = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=-1)
            names = dt.names or ()
            for rgb in (("red", "green", "blue"), ("r", "g", "b")):
                if all(n in names for n in rgb):
                    col = _colours(np.stack([arr[n] for n in rgb], -1),
                                   arr[rgb[0]].dtype.kind == "f")
                    break
            for uv in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
                if all(n in names for n in uv):
                    uvs = np.stack([arr[n] for n in uv], -1).astype(np.float32)
                    break
    if pos is None:
        raise InputError("PLY file has no vertex element with x, y, z", file=path)
    return MeshData(pos, faces, col, uvs)


def _ply_general(path: Path) -> MeshData:
    from plyfile import PlyData

    ply = PlyData.read(str(path))
    vx = ply["vertex"]
    pos = np.stack([np.asarray(vx[a], dtype=np.float64) for a in "xyz"], axis=-1)
    names = vx.data.dtype.names or ()
    col = uvs = None
    for rgb in (("red", "green", "blue"), ("r", "g", "b")):
        if all(n in names for n in rgb):
            col = _colours(np.stack([vx[n] for n in rgb], -1), vx[rgb[0]].dtype.kind == "f")
            break
    for uv in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if all(n in names for n in uv):
            uvs = np.stack([vx[n] for n in uv], -1).astype(np.float32)
            break
    faces = np.zeros((0, 3), dtype=np.int32)
    if "face" in [el.name for el in ply.elements]:
        fe = ply["face"]
        prop = "vertex_indices" if "vertex_indices" in fe.data.dtype.names else "vertex_index"
        polys = fe[prop]
        counts = np.fromiter((len(q) for q in polys), dtype=np.int64, count=len(polys))
        flat = np.concatenate([np.asarray(q, dtype=np.int64) for q in polys]) if len(
            polys) else np.zeros(0, dtype=np.int64)
        faces = fan_triangles(flat, counts)
    return MeshData(pos, faces, col, uvs)


def read_mesh(path: str | Path) -> MeshData:
    """Read one OBJ or PLY frame (by suffix). Raises InputError naming the file for a file
    that is not such a mesh, FileNotFoundError when it is absent."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".ply"):
        raise InputError(f"not a mesh file (.obj or .ply): {path.name}", file=path)
    if not path.is_file():
        if path.exists():
            raise InputError("not a regular file", file=path)
        raise FileNotFoundError(str(path))
    data = path.read_bytes()
    try:
        if suffix == ".obj":
            m = _read_obj(path, data)
        else:
            m = _ply_fast(path, data) or _ply_general(path)
    except InputError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError, MemoryError) as e:
        raise InputError(f"unreadable {suffix[1:].upper()} mesh ({type(e).__name__})",
                         file=path) from e
    if len(m.faces) and (m.faces.min() < 0 or m.faces.max() >= len(m.positions)):
        raise InputError("a face refers to a vertex that does not exist", file=path)
    return m
