"""PLY frames: lossless translate (spec, step 6 "Apply to the 3D video") and vertex reading."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import plyfile
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.io.ply import (
    check_ply,
    read_ply_header,
    read_ply_mesh,
    read_ply_vertices,
    translate_ply,
)

TYPES = {
    "float": "f4",
    "double": "f8",
    "uchar": "u1",
    "int": "i4",
    "short": "i2",
    "ushort": "u2",
    "char": "i1",
    "uint": "u4",
}
ENDIAN = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "<"}


class Ply:
    """A PLY file built by hand, with the byte layout the tests check against."""

    def __init__(
        self,
        fmt: str,
        coord: str = "float",
        n: int = 50,
        seed: int = 0,
        *,
        extra_before: bool = True,
        extra_after: bool = True,
        mixed_faces: bool = False,
        eol: str = "\n",
    ) -> None:
        rng = np.random.default_rng(seed)
        e = ENDIAN[fmt]
        self.fmt, self.n = fmt, n
        self.props = [
            ("x", coord),
            ("y", coord),
            ("z", coord),
            ("nx", "float"),
            ("ny", "float"),
            ("nz", "float"),
            ("red", "uchar"),
            ("green", "uchar"),
            ("blue", "uchar"),
            ("alpha", "uchar"),
            ("s", "float"),
            ("t", "float"),
            ("quality", "double"),
        ]
        self.vdtype = np.dtype([(p, e + TYPES[t]) for p, t in self.props])
        v = np.zeros(n, dtype=self.vdtype)
        for p, t in self.props:
            if t in ("float", "double"):
                v[p] = rng.normal(scale=2.0, size=n)
            else:
                v[p] = rng.integers(0, 255, size=n)
        v["x"][0] = -0.0  # a negative zero must survive on an unmoved axis
        self.vertices = v
        sizes = rng.integers(3, 6, size=2 * n) if mixed_faces else np.full(2 * n, 3)
        self.faces = [rng.integers(0, n, size=k) for k in sizes]
        head = [
            "ply",
            f"format {fmt} 1.0",
            "comment made by the kinesync tests",
            "comment TextureFile skin.png",
            "obj_info a test object",
        ]
        if extra_before:
            head += ["element material 2", "property uchar ambient_red", "property float power"]
        head += [f"element vertex {n}"] + [f"property {t} {p}" for p, t in self.props]
        head += [
            f"element face {len(self.faces)}",
            "property list uchar int vertex_indices",
            "property uchar flags",
        ]
        if extra_after:
            head += ["element edge 3", "property int vertex1", "property int vertex2"]
        head += ["end_header"]
        self.header = (eol.join(head) + eol).encode()
        if fmt == "ascii":
            before = (
                b"".join(b"%d %r\n" % (10 + i, 0.5 * i) for i in range(2)) if extra_before else b""
            )
            vlines = []
            for row in v.tolist():
                vlines.append(" ".join(repr(x) if isinstance(x, float) else str(x) for x in row))
            vert = ("\n".join(vlines) + "\n").encode()
            face = b"".join(
                (str(len(f)) + " " + " ".join(map(str, f.tolist())) + " 7\n").encode()
                for f in self.faces
            )
            after = b"0 1\n1 2\n2 0\n" if extra_after else b""
        else:
            mat = np.zeros(2, dtype=[("a", "u1"), ("p", e + "f4")])
            mat["a"], mat["p"] = [10, 11], [0.0, 0.5]
            before = mat.tobytes() if extra_before else b""
            vert = v.tobytes()
            face = b"".join(
                np.array([len(f)], np.uint8).tobytes() + f.astype(e + "i4").tobytes() + b"\x07"
                for f in self.faces
            )
            after = np.array([0, 1, 1, 2, 2, 0], dtype=e + "i4").tobytes() if extra_after else b""
        self.before, self.vert, self.face, self.after = before, vert, face, after
        self.data = self.header + before + vert + face + after

    @property
    def xyz(self) -> np.ndarray:
        return np.stack([self.vertices[a].astype(np.float64) for a in "xyz"], axis=1)

    def write(self, path: Path) -> Path:
        path.write_bytes(self.data)
        return path


def assert_binary_moved(p: Ply, out: bytes, offset) -> None:
    hs, bs, vs = len(p.header), len(p.before), len(p.vert)
    assert out[:hs] == p.header
    assert out[hs : hs + bs] == p.before
    assert out[hs + bs + vs :] == p.face + p.after
    new = np.frombuffer(out[hs + bs : hs + bs + vs], dtype=p.vdtype)
    old = p.vertices
    for name in p.vdtype.names:
        if name in "xyz":
            k = "xyz".index(name)
            if offset[k] == 0.0:
                assert new[name].tobytes() == old[name].tobytes()
            else:
                want = (old[name].astype(np.float64) + offset[k]).astype(old[name].dtype)
                np.testing.assert_array_equal(new[name], want)
        else:
            assert new[name].tobytes() == old[name].tobytes(), name


def assert_ascii_moved(p: Ply, out: bytes, offset) -> None:
    hs = len(p.header)
    assert out[:hs] == p.header
    a = p.data[hs:].split(b"\n")
    b = out[hs:].split(b"\n")
    assert len(a) == len(b)
    nb = 2 if p.before else 0
    for i, (la, lb) in enumerate(zip(a, b, strict=True)):
        if not (nb <= i < nb + p.n):
            assert la == lb
            continue
        ta, tb = la.split(b" "), lb.split(b" ")
        assert len(ta) == len(tb)
        for k, (x, y) in enumerate(zip(ta, tb, strict=True)):
            if k < 3 and offset[k] != 0.0:
                tol = 1e-12 * max(1.0, abs(float(x)), abs(offset[k]))
                assert abs(float(y) - (float(x) + offset[k])) <= tol
            else:
                assert x == y


FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("coord", ["float", "double"])
def test_translate_keeps_everything_but_positions(tmp_path: Path, fmt: str, coord: str) -> None:
    p = Ply(fmt, coord)
    src = p.write(tmp_path / "a.ply")
    offset = (0.0, 0.125, -2.5)
    dst = tmp_path / "b.ply"
    translate_ply(src, dst, offset)
    out = dst.read_bytes()
    if fmt == "ascii":
        assert_ascii_moved(p, out, offset)
        np.testing.assert_allclose(read_ply_vertices(dst), p.xyz + offset, rtol=0, atol=1e-12)
    else:
        assert_binary_moved(p, out, offset)
        assert len(out) == len(p.data)
    # plyfile agrees on every other field
    a, b = plyfile.PlyData.read(str(src)), plyfile.PlyData.read(str(dst))
    for name in ("nx", "red", "alpha", "s", "t", "quality"):
        np.testing.assert_array_equal(a["vertex"][name], b["vertex"][name])
    for fa, fb in zip(a["face"]["vertex_indices"], b["face"]["vertex_indices"], strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert list(b["edge"]["vertex1"]) == [0, 1, 2]
    assert b.comments == a.comments and b.obj_info == a.obj_info


@pytest.mark.parametrize("fmt", FORMATS)
def test_zero_offset_identical_bytes(tmp_path: Path, fmt: str) -> None:
    p = Ply(fmt, "double")
    src = p.write(tmp_path / "a.ply")
    translate_ply(src, tmp_path / "b.ply", (0.0, 0.0, 0.0))
    assert (tmp_path / "b.ply").read_bytes() == p.data


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("coord", ["float", "double"])
def test_read_vertices_matches_plyfile(tmp_path: Path, fmt: str, coord: str) -> None:
    p = Ply(fmt, coord, n=200, seed=5)
    src = p.write(tmp_path / "a.ply")
    ref = plyfile.PlyData.read(str(src))["vertex"]
    want = np.stack([np.asarray(ref[a], dtype=np.float64) for a in "xyz"], axis=1)
    got = read_ply_vertices(src)
    if fmt == "ascii" and coord == "float":
        np.testing.assert_allclose(got, want, rtol=1e-7)  # plyfile parses to float32
    else:
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, p.xyz)


def test_header_parsing(tmp_path: Path) -> None:
    p = Ply("binary_little_endian", eol="\n")
    h = read_ply_header(p.write(tmp_path / "a.ply"))
    assert h.format == "binary_little_endian" and h.version == "1.0"
    assert [e.name for e in h.elements] == ["material", "vertex", "face", "edge"]
    assert h.texture_files == ("skin.png",)
    assert h.obj_info == ("a test object",)
    assert h.size == len(p.header)
    face = h.element("face")
    assert face is not None and face.properties[0].is_list


def test_crlf_header_ascii(tmp_path: Path) -> None:
    p = Ply("ascii", eol="\r\n")
    src = p.write(tmp_path / "a.ply")
    translate_ply(src, tmp_path / "b.ply", (1.0, 1.0, 1.0))
    assert_ascii_moved(p, (tmp_path / "b.ply").read_bytes(), (1.0, 1.0, 1.0))


def test_mixed_face_lists_and_no_extra_elements(tmp_path: Path) -> None:
    for fmt in FORMATS:
        p = Ply(fmt, mixed_faces=True, extra_before=False, extra_after=False)
        src = p.write(tmp_path / f"{fmt}.ply")
        dst = tmp_path / f"{fmt}_out.ply"
        translate_ply(src, dst, (1.5, -1.0, 0.25))
        if fmt == "ascii":
            assert_ascii_moved(p, dst.read_bytes(), (1.5, -1.0, 0.25))
        else:
            assert_binary_moved(p, dst.read_bytes(), (1.5, -1.0, 0.25))


def _list_vertex_ply(e: str) -> tuple[bytes, np.ndarray]:
    """Binary PLY whose vertex element has a list property between x and y (rare)."""
    rng = np.random.default_rng(1)
    n = 20
    xyz = rng.normal(size=(n, 3))
    head = (
        f"ply\nformat {'binary_little_endian' if e == '<' else 'binary_big_endian'} 1.0\n"
        "element group 1\nproperty list uchar int members\n"
        f"element vertex {n}\nproperty double x\nproperty list uchar float weights\n"
        "property double y\nproperty double z\nproperty uchar flag\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    body = np.array([2], np.uint8).tobytes() + np.array([4, 5], e + "i4").tobytes()
    for i in range(n):
        k = i % 3
        body += np.array([xyz[i, 0]], e + "f8").tobytes() + bytes([k])
        body += rng.normal(size=k).astype(e + "f4").tobytes()
        body += np.array(xyz[i, 1:], e + "f8").tobytes() + bytes([i])
    body += bytes([3]) + np.array([0, 1, 2], e + "i4").tobytes()
    return head + body, xyz


@pytest.mark.parametrize("e", ["<", ">"])
def test_vertex_element_with_list_property(tmp_path: Path, e: str) -> None:
    data, xyz = _list_vertex_ply(e)
    src = tmp_path / "a.ply"
    src.write_bytes(data)
    np.testing.assert_array_equal(read_ply_vertices(src), xyz)
    translate_ply(src, tmp_path / "b.ply", (1.0, 0.0, -0.5))
    out = (tmp_path / "b.ply").read_bytes()
    assert len(out) == len(data)
    np.testing.assert_array_equal(read_ply_vertices(tmp_path / "b.ply"), xyz + [1.0, 0.0, -0.5])
    a, b = plyfile.PlyData.read(str(src)), plyfile.PlyData.read(str(tmp_path / "b.ply"))
    for wa, wb in zip(a["vertex"]["weights"], b["vertex"]["weights"], strict=True):
        np.testing.assert_array_equal(wa, wb)
    np.testing.assert_array_equal(a["vertex"]["flag"], b["vertex"]["flag"])
    # only the bytes of x and z differ
    diff = np.flatnonzero(np.frombuffer(data, np.uint8) != np.frombuffer(out, np.uint8))
    assert diff.size > 0 and diff.min() > data.index(b"end_header")


def _ascii_head(kind: str, n: int = 2) -> bytes:
    """The header of an ASCII PLY of ``n`` vertices with x, y, z of type ``kind``."""
    props = b"".join(b"property %s %s\n" % (kind.encode(), a) for a in (b"x", b"y", b"z"))
    return b"ply\nformat ascii 1.0\nelement vertex %d\n%send_header\n" % (n, props)


def test_integer_coordinates(tmp_path: Path) -> None:
    head = _ascii_head("int")
    src = tmp_path / "i.ply"
    src.write_bytes(head + b"1 2 3\n-4 5 6\n")
    with pytest.raises(InputError, match="integer"):
        translate_ply(src, tmp_path / "o.ply", (0.5, 0, 0))
    translate_ply(src, tmp_path / "o.ply", (2.0, 0, -1.0))
    assert (tmp_path / "o.ply").read_bytes() == head + b"3 2 2\n-2 5 5\n"
    bhead = head.replace(b"ascii", b"binary_little_endian").replace(b"int", b"short")
    src.write_bytes(bhead + np.array([1, 2, 3, -4, 5, 6], "<i2").tobytes())
    with pytest.raises(InputError, match="fractional"):
        translate_ply(src, tmp_path / "o.ply", (0.5, 0, 0))
    translate_ply(src, tmp_path / "o.ply", (2.0, 0, 0))
    np.testing.assert_array_equal(read_ply_vertices(tmp_path / "o.ply"), [[3, 2, 3], [-2, 5, 6]])
    with pytest.raises(InputError, match="overflow"):
        translate_ply(src, tmp_path / "o.ply", (40000.0, 0, 0))


@pytest.mark.parametrize("cut", ["vertex", "face"])
def test_truncated_binary(tmp_path: Path, cut: str) -> None:
    p = Ply("binary_little_endian")
    end = (
        len(p.header) + len(p.before) + (len(p.vert) // 2 if cut == "vertex" else len(p.vert) + 30)
    )
    src = tmp_path / "t.ply"
    src.write_bytes(p.data[:end])
    with pytest.raises(InputError, match="truncated") as info:
        translate_ply(src, tmp_path / "o.ply", (1, 0, 0))
    assert info.value.file == str(src)
    assert not (tmp_path / "o.ply").exists()
    if cut == "vertex":
        with pytest.raises(InputError, match="truncated"):
            check_ply(src)
        with pytest.raises(InputError, match="truncated"):
            read_ply_vertices(src)
    else:
        np.testing.assert_array_equal(read_ply_vertices(src), p.xyz)  # vertices are intact


def test_truncated_ascii(tmp_path: Path) -> None:
    p = Ply("ascii", extra_after=False)
    cut = p.data.index(b"\n", len(p.header) + 200)
    src = tmp_path / "t.ply"
    src.write_bytes(p.data[:cut])
    with pytest.raises(InputError, match="truncated"):
        read_ply_vertices(src)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"PLY\nformat ascii 1.0\nend_header\n", "not a PLY"),
        (b"\x00\x01\x02\x03" * 20, "not a PLY"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header"),
        (b"ply\nformat utf8 1.0\nend_header\n", "unknown PLY format"),
        (
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
            b"end_header\n3 0 1 2\n",
            "no 'vertex'",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
            b"end_header\n1 2\n",
            "no 'z'",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n",
            "empty mesh",
        ),
        (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any element"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float16 x\nend_header\n",
            "bad property",
        ),
        (b"ply\nelement vertex 1\nproperty float x\nend_header\n", "no 'format'"),
        (b"ply\nformat ascii 1.0\nbogus line\nend_header\n", "unknown PLY header line"),
    ],
)
def test_bad_headers(tmp_path: Path, data: bytes, message: str) -> None:
    src = tmp_path / "bad.ply"
    src.write_bytes(data)
    with pytest.raises(InputError, match=message) as info:
        check_ply(src)
    assert info.value.file == str(src)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        read_ply_vertices(tmp_path / "nope.ply")
    with pytest.raises(InputError, match="not found"):
        translate_ply(tmp_path / "nope.ply", tmp_path / "o.ply", (1, 0, 0))
    with pytest.raises(InputError, match="not found"):
        translate_ply(tmp_path / "nope.ply", tmp_path / "o.ply", (0, 0, 0))


def test_ascii_non_number(tmp_path: Path) -> None:
    head = _ascii_head("float")
    src = tmp_path / "a.ply"
    src.write_bytes(head + b"1 2 3\n1 two 3\n")
    with pytest.raises(InputError, match="not a number"):
        read_ply_vertices(src)
    with pytest.raises(InputError, match="not a number"):
        translate_ply(src, tmp_path / "o.ply", (1, 1, 1))
    src.write_bytes(head + b"1 2 3\n1 2\n")
    with pytest.raises(InputError, match="too few"):
        read_ply_vertices(src)


@pytest.mark.realdata
def test_real_geometry_as_binary_ply(dancer_frames: list[Path], tmp_path: Path) -> None:
    """A real frame (dancer) written as binary PLY with plyfile, then moved."""
    data = dancer_frames[0].read_bytes().split(b"\n")
    v = np.array([[float(t) for t in ln.split()[1:4]] for ln in data if ln.startswith(b"v ")])
    f = np.array([[int(t) - 1 for t in ln.split()[1:4]] for ln in data if ln.startswith(b"f ")])
    vert = np.empty(len(v), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    vert["x"], vert["y"], vert["z"] = v.T
    face = np.empty(len(f), dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = f
    src = tmp_path / "dancer.ply"
    plyfile.PlyData(
        [plyfile.PlyElement.describe(vert, "vertex"), plyfile.PlyElement.describe(face, "face")]
    ).write(str(src))
    offset = (0.3, 0.0, -0.7)
    translate_ply(src, tmp_path / "moved.ply", offset)
    a, b = src.read_bytes(), (tmp_path / "moved.ply").read_bytes()
    h = read_ply_header(src).size
    vend = h + 12 * len(v)
    assert a[:h] == b[:h] and a[vend:] == b[vend:]
    want = (v.astype(np.float32).astype(np.float64) + offset).astype(np.float32)
    np.testing.assert_array_equal(read_ply_vertices(tmp_path / "moved.ply"), want)


# ---------------------------------------------------------------- property

_off = st.one_of(st.just(0.0), st.floats(-100, 100, allow_nan=False, allow_infinity=False))


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    fmt=st.sampled_from(FORMATS),
    coord=st.sampled_from(["float", "double"]),
    n=st.integers(1, 30),
    seed=st.integers(0, 2**16),
    mixed=st.booleans(),
    offset=st.tuples(_off, _off, _off),
)
def test_translate_and_back(tmp_path: Path, fmt, coord, n, seed, mixed, offset) -> None:
    p = Ply(fmt, coord, n=n, seed=seed, mixed_faces=mixed)
    src = p.write(tmp_path / "a.ply")
    translate_ply(src, tmp_path / "b.ply", offset)
    out = (tmp_path / "b.ply").read_bytes()
    if fmt == "ascii":
        assert_ascii_moved(p, out, offset)
    else:
        assert_binary_moved(p, out, offset)
    translate_ply(tmp_path / "b.ply", tmp_path / "c.ply", tuple(-o for o in offset))
    back = read_ply_vertices(tmp_path / "c.ply")
    eps = np.finfo(np.float32 if coord == "float" and fmt != "ascii" else np.float64).eps
    scale = np.abs(p.xyz) + np.abs(np.array(offset)) + 1e-30
    assert np.all(np.abs(back - p.xyz) <= 2 * eps * scale)
    if offset == (0.0, 0.0, 0.0):
        assert out == p.data
    assert os.path.getsize(tmp_path / "c.ply") == len(p.data) or fmt == "ascii"


# ---------------------------------------------------------------- whole meshes


def fan(faces: list[np.ndarray]) -> np.ndarray:
    return np.array(
        [(f[0], f[k], f[k + 1]) for f in faces for k in range(1, len(f) - 1)], dtype=np.int64
    ).reshape(-1, 3)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("mixed", [False, True])
def test_read_ply_mesh(tmp_path: Path, fmt: str, mixed: bool) -> None:
    """Positions, fan triangles, uchar colours scaled to 0-1 and s/t UVs of every encoding,
    with elements before and after the vertex block and an extra face property."""
    p = Ply(fmt, "double", n=40, seed=3, mixed_faces=mixed)
    src = p.write(tmp_path / "m.ply")
    pos, tri, col, uv = read_ply_mesh(src)
    np.testing.assert_array_equal(pos, p.xyz)
    np.testing.assert_array_equal(tri, fan(p.faces))
    assert tri.dtype == np.int32
    rgb = np.stack([p.vertices[c].astype(np.float64) for c in ("red", "green", "blue")], 1)
    np.testing.assert_array_equal(col, rgb / 255.0)
    st_ = np.stack([p.vertices[c].astype(np.float64) for c in ("s", "t")], 1)
    np.testing.assert_array_equal(uv, st_)


def test_read_ply_mesh_matches_plyfile_and_errors(tmp_path: Path) -> None:
    p = Ply("binary_big_endian", "float", n=30, seed=5, mixed_faces=True)
    src = p.write(tmp_path / "m.ply")
    ref = plyfile.PlyData.read(str(src))
    pos, tri, _, _ = read_ply_mesh(src)
    np.testing.assert_array_equal(
        pos, np.stack([np.asarray(ref["vertex"][a], np.float64) for a in "xyz"], 1)
    )
    np.testing.assert_array_equal(tri, fan(list(ref["face"]["vertex_indices"])))
    bad = tmp_path / "bad.ply"
    bad.write_bytes(p.data[: len(p.header) + len(p.before) + len(p.vert) + 5])
    with pytest.raises(InputError, match="truncated") as info:
        read_ply_mesh(bad)
    assert info.value.file == str(bad)
    head = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    head += b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
    head += b"end_header\n0 0 0\n1 0 0\n0 1 0\n"
    bad.write_bytes(head + b"3 0 1 5\n")
    with pytest.raises(InputError, match="does not exist"):
        read_ply_mesh(bad)
    bad.write_bytes(head + b"3 0 x 2\n")
    with pytest.raises(InputError, match="face 0"):
        read_ply_mesh(bad)
