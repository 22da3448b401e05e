"""Turning frames about the vertical axis (``yaw``/``up``) while translating them: OBJ, ASCII
and binary PLY, and the frame jobs that carry the turn."""

from __future__ import annotations

import math
import pickle
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io.meshseq import translate_frame
from kinesync.io.obj import read_obj_vertices, translate_obj
from kinesync.io.ply import read_ply_vertices, translate_ply
from kinesync.meshjobs import FrameJob, run_jobs
from kinesync.run import Run

YAW90 = math.pi / 2
NUM_LINE = re.compile(rb"^(\s*vn?[ \t]+)(\S+)([ \t]+)(\S+)([ \t]+)(\S+)(.*)$", re.S)


def turned(p: np.ndarray, yaw: float, up: int, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.asarray(p, np.float64) @ yaw_matrix(yaw, up).T + np.asarray(offset, np.float64)


def close(got: np.ndarray, want: np.ndarray, tol: float = 1e-9) -> None:
    scale = np.maximum(1.0, np.abs(want))
    assert np.all(np.abs(np.asarray(got) - want) <= tol * scale), np.max(np.abs(got - want))


def carried(got: np.ndarray, want: np.ndarray, digits: int) -> None:
    """Each value is ``want`` rounded to ``digits`` significant digits (what a turned
    number carries: its frame's digits): within half a unit of its last digit."""
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    unit = 10.0 ** (np.floor(np.log10(np.maximum(np.abs(want), 1e-300))) - digits + 1)
    err = np.abs(got - want)
    assert np.all(err <= 0.5 * unit * (1 + 1e-9) + 1e-15), np.max(err / unit)


# ---------------------------------------------------------------- OBJ


def make_obj(n: int = 40, seed: int = 0) -> tuple[bytes, np.ndarray, np.ndarray, list[bytes]]:
    """An OBJ with v + colour, vt, vn, quads, comments, groups, materials, CRLF and LF lines
    and no final newline. Returns (bytes, positions, normals, the colour texts)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=3.0, size=(n, 3)).round(6)
    v[0] = [-0.0, 0.0, 1e-5]
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = nrm.round(6)
    colours = [b"%.3f %.3f %.3f" % tuple(rng.random(3)) for _ in range(n)]
    lines = [b"# turned OBJ test\r", b"mtllib body.mtl", b"o body", b"g torso\r", b"s 1"]
    for i in range(n):
        eol = b"\r" if i % 3 == 0 else b""
        sep = b"\t" if i % 5 == 0 else b" "
        x, y, z = (repr(float(c)).encode() for c in v[i])
        lines.append(b"v" + sep + x + b" " + y + b"  " + z + b" " + colours[i] + eol)
    lines += [b"vt %.4f %.4f" % tuple(rng.random(2)) for _ in range(n)]
    lines += [b"# normals"]
    for i in range(n):
        a, b, c = (b"%.6g" % c for c in nrm[i])
        lines.append(b"vn " + a + b" " + b + b" " + c + (b"\r" if i % 2 else b""))
    lines += [b"usemtl skin", b"g legs"]
    for i in range(n - 3):
        idx = [i + 1, i + 2, i + 3, i + 4]
        lines.append(b"f " + b" ".join(b"%d/%d/%d" % (k, k, k) for k in idx) + b"\r")
    lines.append(b"# end, no final newline")
    return b"\n".join(lines), v, nrm, colours


def split_numbers(data: bytes, key: bytes) -> tuple[np.ndarray, list[tuple[bytes, ...]]]:
    """The three numbers of every ``key`` line and the other parts of those lines."""
    vals, rest = [], []
    for line in data.split(b"\n"):
        toks = line.split()
        if toks and toks[0] == key:
            m = NUM_LINE.match(line)
            assert m, line
            vals.append([float(m.group(g)) for g in (2, 4, 6)])
            rest.append((m.group(1), m.group(3), m.group(5), m.group(7)))
    return np.array(vals).reshape(-1, 3), rest


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (1.5, -0.25, 3.0), (0.1, 0.0, -7.3)])
@pytest.mark.parametrize("up", [1, 2])
def test_obj_turn(tmp_path: Path, offset, up: int) -> None:
    data, v, nrm, colours = make_obj()
    src = tmp_path / "a.obj"
    src.write_bytes(data)
    dst = tmp_path / "b.obj"
    translate_obj(src, dst, offset, yaw=YAW90, up=up)
    out = dst.read_bytes()
    a, b = data.split(b"\n"), out.split(b"\n")
    assert len(a) == len(b)
    for la, lb in zip(a, b, strict=True):
        key = la.split()[0] if la.split() else b""
        if key not in (b"v", b"vn"):
            assert la == lb  # vt, f, comments, groups, materials, CR
    pos, vrest = split_numbers(out, b"v")
    carried(pos, turned(v, YAW90, up, offset), 7)   # make_obj's v: 7 digits at most
    np.testing.assert_array_equal(read_obj_vertices(dst), pos)
    carried(split_numbers(out, b"vn")[0], turned(nrm, YAW90, up), 6)
    # separators, colour text and CR after x y z are the original bytes
    assert vrest == split_numbers(data, b"v")[1]
    assert split_numbers(out, b"vn")[1] == split_numbers(data, b"vn")[1]
    for line, col in zip((ln for ln in b if ln.split()[:1] == [b"v"]), colours, strict=True):
        assert line.rstrip(b"\r").endswith(b" " + col)
    # the up coordinate is not turned: without an offset on it, its text is kept
    if offset[up] == 0.0:
        g = 2 * up + 2
        for la, lb in zip(a, b, strict=True):
            if la.split()[:1] in ([b"v"], [b"vn"]):
                assert NUM_LINE.match(la).group(g) == NUM_LINE.match(lb).group(g)


def test_obj_turn_text_carries_the_input_digits(tmp_path: Path) -> None:
    """The turned numbers are the float64 result rounded to the frame's own significant
    digits (the most of its v numbers, of its vn numbers; at least 6): "%.{d}g" digits,
    always positional. The samba's frames (6 digits) turn into frames of their own size."""
    r = yaw_matrix(0.3, 1).tolist()  # the same float64 operations, in Python floats
    src = tmp_path / "a.obj"
    for v, vn, dv, dn in ((b"1 2 3", b"0 0 1", 6, 6),
                          (b"1.25 2 3.000000001", b"0 0 0.12345678", 10, 8)):
        src.write_bytes(b"v " + v + b"\nvn " + vn + b"\n")
        translate_obj(src, tmp_path / "b.obj", (0.5, 0.0, 0.0), yaw=0.3, up=1)
        out = (tmp_path / "b.obj").read_bytes().split(b"\n")
        p = [float(t) for t in v.split()]
        n = [float(t) for t in vn.split()]
        x = r[0][0] * p[0] + r[0][2] * p[2] + 0.5
        z = r[2][0] * p[0] + r[2][2] * p[2]
        nx = r[0][0] * n[0] + r[0][2] * n[2]
        nz = r[2][0] * n[0] + r[2][2] * n[2]
        assert out[0] == b"v %s %s %s" % (b"%.*g" % (dv, x), v.split()[1], b"%.*g" % (dv, z))
        assert out[1] == b"vn %s %s %s" % (b"%.*g" % (dn, nx), vn.split()[1],
                                          b"%.*g" % (dn, nz))
        assert out[2] == b""
    # repr where the digits do not apply: more than 15 of them
    src.write_bytes(b"v 0.12345678901234567 2 3\n")
    translate_obj(src, tmp_path / "b.obj", (0.0, 0.0, 0.0), yaw=0.3, up=1)
    x = r[0][0] * 0.12345678901234567 + r[0][2] * 3.0
    assert (tmp_path / "b.obj").read_bytes().split()[1] == repr(x).encode()


def test_turned_samba_frame_keeps_its_size(tmp_path: Path, data_dir: Path) -> None:
    """18. A turned samba frame (6 significant digits in) is as long as its input to 1 %
    (it was 33 % longer with float64's 17 digits), each number within half a unit of its
    6th digit of the exact turn."""
    import subprocess

    arch = data_dir / "mesh4d" / "vlasic_samba" / "samba_mesh_0000-0174.obj.tar.xz"
    if not arch.is_file():
        pytest.skip("the samba archive is not in ../shared/data")
    subprocess.run(["tar", "-xJf", str(arch), "-C", str(tmp_path), "--wildcards",
                    "*mesh_0003.obj"], check=True)
    src = next(tmp_path.rglob("mesh_0003.obj"))
    dst = tmp_path / "turned.obj"
    translate_obj(src, dst, (0.25, 0.0, -0.5), yaw=0.4, up=1)
    assert abs(dst.stat().st_size / src.stat().st_size - 1) < 0.01
    carried(read_obj_vertices(dst), turned(read_obj_vertices(src), 0.4, 1, (0.25, 0.0, -0.5)), 6)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (1.5, -0.25, 1e-3)])
def test_yaw_zero_is_todays_translate(tmp_path: Path, offset) -> None:
    data, *_ = make_obj()
    src = tmp_path / "a.obj"
    src.write_bytes(data)
    translate_obj(src, tmp_path / "ref.obj", offset)
    ref = (tmp_path / "ref.obj").read_bytes()
    for yaw, up in ((0.0, 1), (-0.0, 2), (0, 0)):
        translate_obj(src, tmp_path / "t.obj", offset, yaw=yaw, up=up)
        assert (tmp_path / "t.obj").read_bytes() == ref
        translate_frame(src, tmp_path / "f.obj", offset, yaw, up)
        assert (tmp_path / "f.obj").read_bytes() == ref
    for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):
        p = Ply(fmt, "float")
        ps = p.write(tmp_path / f"{fmt}.ply")
        translate_ply(ps, tmp_path / "ref.ply", offset)
        translate_ply(ps, tmp_path / "t.ply", offset, yaw=0.0, up=2)
        assert (tmp_path / "t.ply").read_bytes() == (tmp_path / "ref.ply").read_bytes()


def test_bad_turn_arguments(tmp_path: Path) -> None:
    src = tmp_path / "a.obj"
    src.write_bytes(b"v 1 2 3\n")
    for yaw, up in ((float("nan"), 1), (0.1, 3), (0.1, -1), (0.1, True), ("x", 1)):
        with pytest.raises(ValueError):
            translate_obj(src, tmp_path / "b.obj", (0, 0, 0), yaw=yaw, up=up)
    src.write_bytes(b"v 1 2 3\nvn 1 0\n")
    with pytest.raises(InputError, match="normal line"):
        translate_obj(src, tmp_path / "b.obj", (0, 0, 0), yaw=0.1)
    src.write_bytes(b"v 1 2 3\nvn 1 zero 0\n")
    with pytest.raises(InputError, match="line 2: normal component 'zero' is not a number"):
        translate_obj(src, tmp_path / "b.obj", (0, 0, 0), yaw=0.1, up=2)
    assert not (tmp_path / "b.obj").exists()


# ---------------------------------------------------------------- PLY

E = {"ascii": "<", "binary_little_endian": "<", "binary_big_endian": ">"}
T = {"float": "f4", "double": "f8", "uchar": "u1", "int": "i4"}


class Ply:
    """PLY with x y z, nx ny nz, colours and s t, an element before and after the vertices
    and a face list; the byte blocks are kept for the checks."""

    def __init__(self, fmt: str, coord: str = "double", n: int = 30, seed: int = 1) -> None:
        rng = np.random.default_rng(seed)
        e = E[fmt]
        self.fmt, self.n = fmt, n
        self.props = [("x", coord), ("y", coord), ("z", coord)]
        self.props += [("nx", "float"), ("red", "uchar"), ("ny", "float"), ("nz", "float")]
        self.props += [("green", "uchar"), ("blue", "uchar"), ("s", "float"), ("t", "float")]
        self.vdtype = np.dtype([(p, e + T[t]) for p, t in self.props])
        v = np.zeros(n, dtype=self.vdtype)
        for p, t in self.props:
            if t in ("float", "double"):
                v[p] = rng.normal(scale=2.0, size=n)
            else:
                v[p] = rng.integers(0, 255, size=n)
        self.vertices = v
        self.faces = [rng.integers(0, n, size=k) for k in rng.integers(3, 5, size=n)]
        head = ["ply", f"format {fmt} 1.0", "comment turned", "element material 2"]
        head += ["property uchar ambient", "property float power", f"element vertex {n}"]
        head += [f"property {t} {p}" for p, t in self.props]
        head += [f"element face {n}", "property list uchar int vertex_indices"]
        head += ["element edge 2", "property int v1", "property int v2", "end_header"]
        self.header = ("\n".join(head) + "\n").encode()
        if fmt == "ascii":
            self.before = b"10 0.5\n11 1.5\n"
            self.vert = b"".join(
                (" ".join(repr(x) if isinstance(x, float) else str(x) for x in r) + "\n").encode()
                for r in v.tolist()
            )
            self.face = b"".join(
                (f"{len(f)} " + " ".join(map(str, f.tolist())) + "\n").encode() for f in self.faces
            )
            self.after = b"0 1\n1 2\n"
        else:
            mat = np.array([(10, 0.5), (11, 1.5)], dtype=[("a", "u1"), ("p", e + "f4")])
            self.before = mat.tobytes()
            self.vert = v.tobytes()
            self.face = b"".join(bytes([len(f)]) + f.astype(e + "i4").tobytes() for f in self.faces)
            self.after = np.array([0, 1, 1, 2], dtype=e + "i4").tobytes()
        self.data = self.header + self.before + self.vert + self.face + self.after

    def column(self, names: str | tuple[str, ...]) -> np.ndarray:
        return np.stack([self.vertices[a].astype(np.float64) for a in names], axis=1)

    def write(self, path: Path) -> Path:
        path.write_bytes(self.data)
        return path


FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("coord", ["float", "double"])
@pytest.mark.parametrize("up", [1, 2])
def test_ply_turn(tmp_path: Path, fmt: str, coord: str, up: int) -> None:
    p = Ply(fmt, coord)
    src = p.write(tmp_path / "a.ply")
    dst = tmp_path / "b.ply"
    offset = (0.5, -1.25, 2.0)
    translate_ply(src, dst, offset, yaw=YAW90, up=up)
    out = dst.read_bytes()
    want_p = turned(p.column("xyz"), YAW90, up, offset)
    want_n = turned(p.column(("nx", "ny", "nz")), YAW90, up)
    hs, bs = len(p.header), len(p.before)
    assert out[:hs] == p.header and out[hs : hs + bs] == p.before
    turned_names = {"x", "y", "z", "nx", "ny", "nz"}
    if fmt == "ascii":
        a, b = p.vert.split(b"\n"), out[hs + bs :].split(b"\n")
        assert b[p.n :] == (p.face + p.after).split(b"\n")
        got = {name: [] for name in turned_names}
        for la, lb in zip(a[:-1], b[: p.n], strict=True):
            ta, tb = la.split(b" "), lb.split(b" ")
            assert len(ta) == len(tb)
            for (name, _), x, y in zip(p.props, ta, tb, strict=True):
                if name in turned_names:
                    got[name].append(float(y))
                else:
                    assert x == y, name
        pos = np.array([got[k] for k in "xyz"]).T
        nrm = np.array([got[k] for k in ("nx", "ny", "nz")]).T
        close(pos, want_p)
        close(nrm, want_n)
        np.testing.assert_array_equal(read_ply_vertices(dst), pos)
    else:
        vs = len(p.vert)
        assert len(out) == len(p.data)
        assert out[hs + bs + vs :] == p.face + p.after
        new = np.frombuffer(out[hs + bs : hs + bs + vs], dtype=p.vdtype)
        for name in p.vdtype.names:
            if name not in turned_names:
                assert new[name].tobytes() == p.vertices[name].tobytes(), name
        pos = np.stack([new[k].astype(np.float64) for k in "xyz"], axis=1)
        nrm = np.stack([new[k].astype(np.float64) for k in ("nx", "ny", "nz")], axis=1)
        tol = 1e-9 if coord == "double" else 1e-6  # rounded once to the coordinate dtype
        close(pos, want_p, tol)
        close(nrm, want_n, 1e-6)  # normals are float32
        np.testing.assert_array_equal(pos, want_p.astype(p.vdtype["x"]))
        np.testing.assert_array_equal(nrm, want_n.astype(p.vdtype["nx"]))


def ply_with_list_vertex(endian: str) -> tuple[bytes, np.ndarray, np.ndarray]:
    """Binary PLY whose vertex element has a list property (rows of varying size)."""
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[endian]
    head = (
        f"ply\nformat {fmt} 1.0\nelement vertex 3\nproperty list uchar int tags\n"
        "property double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float ny\nproperty float nz\nend_header\n"
    ).encode()
    p = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0], [0.0, 0.0, -4.0]])
    n = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    body = b""
    for i in range(3):
        body += bytes([i]) + np.arange(i, dtype=endian + "i4").tobytes()
        body += p[i].astype(endian + "f8").tobytes() + n[i].astype(endian + "f4").tobytes()
    return head + body, p, n


@pytest.mark.parametrize("endian", ["<", ">"])
def test_ply_turn_list_vertex(tmp_path: Path, endian: str) -> None:
    data, p, n = ply_with_list_vertex(endian)
    src = tmp_path / "a.ply"
    src.write_bytes(data)
    translate_ply(src, tmp_path / "b.ply", (1.0, 2.0, 3.0), yaw=0.7, up=2)
    close(read_ply_vertices(tmp_path / "b.ply"), turned(p, 0.7, 2, (1.0, 2.0, 3.0)))
    out = (tmp_path / "b.ply").read_bytes()
    assert len(out) == len(data)
    # the list bytes are untouched
    assert out[: data.index(b"end_header\n") + 12] == data[: data.index(b"end_header\n") + 12]


def test_ply_turn_errors(tmp_path: Path) -> None:
    p = Ply("binary_little_endian", "int")
    src = p.write(tmp_path / "a.ply")
    with pytest.raises(InputError, match="int32: it cannot be turned"):
        translate_ply(src, tmp_path / "b.ply", (0, 0, 0), yaw=0.5)
    head = (
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
        "property float z\nproperty float nx\nend_header\n1 2 3 1\n"
    )
    src.write_text(head)
    with pytest.raises(InputError, match="'nx' but not 'nz'"):
        translate_ply(src, tmp_path / "b.ply", (0, 0, 0), yaw=0.5, up=1)
    # about z the pair is (x, y): nx without ny is refused too; about x it is (y, z): fine
    with pytest.raises(InputError, match="'nx' but not 'ny'"):
        translate_ply(src, tmp_path / "b.ply", (0, 0, 0), yaw=0.5, up=2)
    translate_ply(src, tmp_path / "b.ply", (0, 0, 0), yaw=0.5, up=0)
    carried(read_ply_vertices(tmp_path / "b.ply"), turned([[1.0, 2.0, 3.0]], 0.5, 0), 6)
    # x (the up axis, no offset) and nx (not a turned component) keep their text
    assert (tmp_path / "b.ply").read_text().split("\n")[-2].split()[::3] == ["1", "1"]


# ---------------------------------------------------------------- round trip


def obj_of(points: np.ndarray) -> bytes:
    return b"".join(b"v %r %r %r\n" % tuple(r) for r in points.tolist()) + b"f 1 2 3\n"


coord = st.floats(-1e4, 1e4, allow_nan=False, allow_subnormal=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pts=st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=12),
    yaw=st.floats(-7.0, 7.0, allow_nan=False),
    offset=st.tuples(coord, coord, coord),
    up=st.integers(0, 2),
    fmt=st.sampled_from(["obj", "ply"]),
)
def test_turn_back_returns_the_original(pts, yaw, offset, up, fmt) -> None:
    p = np.array(pts, dtype=np.float64)
    back_offset = tuple(-(yaw_matrix(-yaw, up) @ np.array(offset)))
    with tempfile.TemporaryDirectory() as tmp:
        a, b, c = (Path(tmp) / f"{k}.{fmt}" for k in "abc")
        if fmt == "obj":
            a.write_bytes(obj_of(p))
            read = read_obj_vertices
        else:
            head = (
                "ply\nformat binary_big_endian 1.0\n"
                f"element vertex {len(p)}\nproperty double x\nproperty double y\n"
                "property double z\nend_header\n"
            ).encode()
            a.write_bytes(head + p.astype(">f8").tobytes())
            read = read_ply_vertices
        translate_frame(a, b, offset, yaw, up)
        close(read(b), turned(p, yaw, up, offset), 1e-9)
        translate_frame(b, c, back_offset, -yaw, up)
        got = read(c)
    scale = max(1.0, float(np.abs(p).max()), float(np.abs(offset).max()))
    assert np.all(np.abs(got - p) <= 1e-9 * scale)


# ---------------------------------------------------------------- frame jobs


def test_frame_job_with_turn(tmp_path: Path) -> None:
    job = FrameJob(tmp_path / "a.obj", tmp_path / "b.obj", (1.0, 2.0, 3.0), yaw=0.25, up=2)
    assert pickle.loads(pickle.dumps(job)) == job
    plain = FrameJob(job.src, job.dst, job.offset)
    assert (plain.yaw, plain.up) == (0.0, 1)
    data, v, nrm, _ = make_obj(n=12)
    srcs = []
    for k in range(4):
        s = tmp_path / "in" / f"f{k}.obj"
        s.parent.mkdir(exist_ok=True)
        s.write_bytes(data)
        srcs.append(s)
    p = Ply("binary_little_endian", "double")
    srcs.append(p.write(tmp_path / "in" / "f4.ply"))
    out = tmp_path / "out"
    out.mkdir()
    jobs = [
        FrameJob(s, out / s.name, (0.1 * k, 0.0, -1.0), yaw=0.3 * (k + 1), up=1 + (k % 2))
        for k, s in enumerate(srcs)
    ]
    for n_jobs in (1, 2):
        for f in out.iterdir():
            f.unlink()
        run_jobs(jobs, run=Run(jobs=n_jobs))
        for j in jobs:
            translate_frame(j.src, tmp_path / ("ref" + j.src.suffix), j.offset, j.yaw, j.up)
            assert j.dst.read_bytes() == (tmp_path / ("ref" + j.src.suffix)).read_bytes()
    carried(read_obj_vertices(jobs[2].dst), turned(v, 0.9, 1, (0.2, 0.0, -1.0)), 7)
    close(read_ply_vertices(jobs[4].dst), turned(p.column("xyz"), 1.5, 1, (0.4, 0.0, -1.0)))


def test_real_frames_turn(dancer_frames: list[Path], tmp_path: Path) -> None:
    src = dancer_frames[0]
    dst = tmp_path / "turned.obj"
    translate_frame(src, dst, (10.0, -2.5, 0.0), YAW90, 1)
    from kinesync.io.obj import frame_digits

    digits = frame_digits(np.frombuffer(src.read_bytes(), np.uint8))[0]
    carried(read_obj_vertices(dst), turned(read_obj_vertices(src), YAW90, 1, (10.0, -2.5, 0.0)),
            digits)
    assert dst.stat().st_size <= 1.05 * src.stat().st_size
    a, b = src.read_bytes().split(b"\n"), dst.read_bytes().split(b"\n")
    assert len(a) == len(b)
    assert all(x == y for x, y in zip(a, b, strict=True) if x.split()[:1] not in ([b"v"], [b"vn"]))


def _rich_obj(n: int, rng: np.random.Generator) -> bytes:
    """An OBJ with vertices, normals, texture coordinates, comments, CRLF and faces."""
    lines = ["# turned block by block", "mtllib m.mtl", "o body"]
    p = rng.normal(scale=0.5, size=(n, 3))
    for i, (x, y, z) in enumerate(p):
        lines.append(f"v {x:.6f} {y:.5f} {z:.4f}" + (" 0.1 0.2 0.3" if i % 3 == 0 else ""))
        lines.append(f"vn {x:.3f} {y:.3f} {z:.3f}")
        lines.append(f"vt {abs(x) % 1:.4f} {abs(y) % 1:.4f}")
    lines += [f"f {i} {i + 1} {i + 2}" for i in range(1, n - 1)]
    return ("\r\n".join(lines) + "\r\n").encode()


def test_turned_obj_in_blocks_equals_the_whole_frame(tmp_path: Path, monkeypatch) -> None:
    """A large turned frame is rewritten block by block (bounded memory): byte for byte what
    the whole-frame rewrite gives, for any block size, and a bad line in a late block is
    reported with the frame's own line number."""
    import kinesync.io.obj as obj

    rng = np.random.default_rng(5)
    src = tmp_path / "f.obj"
    src.write_bytes(_rich_obj(3000, rng))
    whole = tmp_path / "whole.obj"
    translate_obj(src, whole, (0.25, 0.0, -1.5), yaw=0.7, up=1)  # one block (small frame)
    for block in (1, 97, 4096, 50_000):
        monkeypatch.setattr(obj, "TURN_BLOCK_BYTES", block)
        out = tmp_path / f"b{block}.obj"
        translate_obj(src, out, (0.25, 0.0, -1.5), yaw=0.7, up=1)
        assert out.read_bytes() == whole.read_bytes(), block
    text = src.read_bytes().split(b"\r\n")
    bad_line = len(text) - 20
    text[bad_line - 1] = b"v nope 1.0 2.0"  # x takes part in the turn
    src.write_bytes(b"\r\n".join(text))
    monkeypatch.setattr(obj, "TURN_BLOCK_BYTES", 4096)
    with pytest.raises(InputError) as e:
        translate_obj(src, tmp_path / "bad.obj", (0.25, 0.0, -1.5), yaw=0.7, up=1)
    assert f"line {bad_line}" in str(e.value)
    assert not (tmp_path / "bad.obj").exists()
    assert not list(tmp_path.glob(".bad.obj*")) and not list(tmp_path.glob("*.tmp"))


def test_turned_ascii_ply_in_blocks_equals_one_block(tmp_path: Path, monkeypatch) -> None:
    """An ASCII PLY is rewritten block by block of vertex rows (bounded memory), turned or
    only moved: byte for byte what one block gives, for any block size, normals turned."""
    import kinesync.io.ply as ply

    rng = np.random.default_rng(8)
    n = 500
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    head = (f"ply\nformat ascii 1.0\ncomment kept\nelement vertex {n}\nproperty float x\n"
            "property float y\nproperty float z\nproperty float nx\nproperty float ny\n"
            "property float nz\nproperty uchar red\nelement face 2\n"
            "property list uchar int vertex_indices\nend_header\n")
    rows = "".join(f"{a:.5f} {b:.4f} {c:.6f} {d:.3f} {e:.3f} {f:.3f} {i % 256}\n"
                   for i, (a, b, c, d, e, f) in enumerate(np.hstack([p, nrm])))
    src = tmp_path / "f.ply"
    src.write_text(head + rows + "3 0 1 2\n3 2 3 4\n")
    for yaw in (1.1, 0.0):  # turned, and the plain exact-decimal translate
        monkeypatch.setattr(ply, "TURN_BLOCK_ROWS", 1 << 20)
        translate_ply(src, tmp_path / "one.ply", (0.5, 0.0, -0.25), yaw=yaw, up=1)
        for rows_per_block in (1, 7, 128, 499, 500):
            monkeypatch.setattr(ply, "TURN_BLOCK_ROWS", rows_per_block)
            out = tmp_path / f"b{rows_per_block}.ply"
            translate_ply(src, out, (0.5, 0.0, -0.25), yaw=yaw, up=1)
            assert out.read_bytes() == (tmp_path / "one.ply").read_bytes(), (yaw, rows_per_block)
    monkeypatch.setattr(ply, "TURN_BLOCK_ROWS", 7)
    translate_ply(src, tmp_path / "b7.ply", (0.5, 0.0, -0.25), yaw=1.1, up=1)
    got = read_ply_vertices(tmp_path / "b7.ply")
    want = p.round(6) @ yaw_matrix(1.1, 1).T + np.array([0.5, 0.0, -0.25])
    assert np.allclose(got, want, atol=1e-4)


# ---------------------------------------------------------------- the one-pass turn kernel

_num = st.one_of(
    st.floats(-50, 50).map(lambda c: f"{c:.6f}"), st.floats(-50, 50).map(repr),
    st.floats(-50, 50).map(lambda c: f"{c:g}"),
    st.sampled_from(["0", "-0", "+0.5", "1.", ".25", "1e-7", "-2.5E+01", "3.35236e-005", "nan",
                     "-inf", "1234567890123456789", "0.5", "2", "1e-30", "1e20", "0.000001"]))


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(st.sampled_from(["v", "vn", "vt", "f"]), _num, _num, _num),
                     min_size=1, max_size=15),
       yaw=st.sampled_from([0.3, -1.2, math.pi / 2, math.pi, 1e-9]),
       up=st.sampled_from([0, 1, 2]),
       offset=st.tuples(*[st.sampled_from([0.0, 0.25, -1.5, 1e-7, 0.1 + 0.2])] * 3),
       crlf=st.booleans())
def test_one_pass_turn_equals_the_span_table_turn(rows, yaw: float, up: int, offset,
                                                  crlf: bool) -> None:
    """The fused kernel (parse, turn, the frame's digits, exact up sum in one pass; the
    lines it leaves out filled in by the general path) writes byte for byte what the
    span-table turn writes: normals turned, everything else kept."""
    from kinesync.io import obj

    eol = "\r\n" if crlf else "\n"
    lines = [f"{k} {x} {y} {z}" + (" 0.5 0.25 1" if i % 3 == 0 else "")
             for i, (k, x, y, z) in enumerate(rows)]
    data = (eol.join(["# t", *lines]) + eol).encode()
    buf = np.frombuffer(data, np.uint8)
    o = tuple(float(c) for c in offset)
    digits = obj.frame_digits(buf)   # the frame's own significant digits, which both carry
    want = obj._turned_general(buf, Path("x.obj"), o, yaw_matrix(yaw, up), up,
                               digits).tobytes()
    got = obj._fast_turned(buf, Path("x.obj"), o, yaw_matrix(yaw, up), up, digits)
    assert got is not None
    assert got.tobytes() == want
    assert bytes(obj.translate_obj_bytes(data, Path("x.obj"), o, yaw, up)) == want


def test_one_pass_turn_errors_name_the_line(tmp_path: Path) -> None:
    from kinesync.io import obj

    for content, what, line in ((b"v 1 2 3\nvn x 0 1\n", "normal component 'x'", "line 2"),
                                (b"v 1 2 3\nv 1 2 3 4\nv 0 1 oops\n", "'oops'", "line 3"),
                                (b"v 1 2 3\nvn 0 1\n", "normal line", "line 2")):
        with pytest.raises(InputError) as e:
            obj.translate_obj_bytes(content, tmp_path / "a.obj", (0.0, 0.0, 0.0), 0.5, 1)
        assert what in str(e.value) and line in str(e.value) and "a.obj" in str(e.value)
