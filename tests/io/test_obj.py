"""OBJ frames: lossless translate (spec, step 6 "Apply to the 3D video") and vertex reading."""

from __future__ import annotations

import re
import tempfile
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError, OutputError
from kinesync.io.obj import obj_has_vertices, read_obj_vertices, translate_obj

V_LINE = re.compile(rb"^([ \t]*v[ \t]+)(\S+)([ \t]+)(\S+)([ \t]+)(\S+)(.*)$", re.S)


def is_vertex_line(line: bytes) -> bool:
    toks = line.split()
    return bool(toks) and toks[0] == b"v"


def reference_vertices(data: bytes) -> np.ndarray:
    """Independent reader: the first three numbers of every line whose first token is v."""
    rows = [
        [float(t) for t in line.split()[1:4]] for line in data.split(b"\n") if is_vertex_line(line)
    ]
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def assert_moved(src: bytes, dst: bytes, offset: tuple[float, float, float]) -> None:
    """dst differs from src only in x y z of vertex lines, each by exactly the offset; a
    coordinate with a zero offset keeps its text."""
    a, b = src.split(b"\n"), dst.split(b"\n")
    assert len(a) == len(b), "line count changed"
    for la, lb in zip(a, b, strict=True):
        if not is_vertex_line(la):
            assert la == lb
            continue
        ma, mb = V_LINE.match(la), V_LINE.match(lb)
        assert ma and mb, (la, lb)
        for g in (1, 3, 5, 7):  # keyword, separators, the rest (colours, w, CR)
            assert ma.group(g) == mb.group(g), (la, lb)
        for k, g in enumerate((2, 4, 6)):
            old, new = ma.group(g), mb.group(g)
            if offset[k] == 0.0:
                assert old == new
            else:
                want = float(old) + offset[k]
                tol = 1e-12 * max(1.0, abs(float(old)), abs(offset[k]))
                assert abs(float(new) - want) <= tol, (old, new, offset[k])


FEATURES = (
    b"# feature-rich OBJ\r\n"
    b"mtllib mats/body.mtl\n"
    b"o body\n"
    b"g torso arm\r\n"
    b"s 1\n"
    b"v 1.0 2.0 3.0\n"
    b"v -0.5 +0.25 .75 0.1 0.2 0.3\r\n"
    b"v\t1e-3\t-2.5E+02   7   \n"
    b"  v 0.000001 -0.000001 123456.789 1.0\n"
    b"v 3.35236e-005 -8.48982e-005 0\n"
    b"vt 0.5 0.5\n"
    b"vt 0.25 0.75 0\n"
    b"vn 0 0 1\n"
    b"vp 0.1 0.2\n"
    b"usemtl skin\n"
    b"f 1 2 3\n"
    b"f 1/1/1 2/2/1 3/1/1 4/2/1\n"
    b"f -1 -2 -3 -4 -5\n"
    b"f 1//1 2//1 3//1\n"
    b"l 1 2\n"
    b"# v 9 9 9 a commented vertex\n"
    b"vx 1 2 3\n"
    b"\n"
    b"\r\n"
    b"v 4 5 6  # trailing comment\n"
    b"v 7 8 9"
)


def test_feature_rich_obj_only_positions_change(tmp_path: Path) -> None:
    src, dst = tmp_path / "a.obj", tmp_path / "b.obj"
    src.write_bytes(FEATURES)
    offset = (0.25, 0.0, -1.5)
    translate_obj(src, dst, offset)
    out = dst.read_bytes()
    assert_moved(FEATURES, out, offset)
    assert not out.endswith(b"\n")  # no final newline added
    assert out.count(b"\r\n") == FEATURES.count(b"\r\n")
    np.testing.assert_array_equal(
        read_obj_vertices(dst), reference_vertices(FEATURES) + np.array(offset)
    )
    assert read_obj_vertices(src).shape == (7, 3)


def test_zero_offset_gives_identical_bytes(tmp_path: Path) -> None:
    src, dst = tmp_path / "a.obj", tmp_path / "b.obj"
    src.write_bytes(FEATURES)
    translate_obj(src, dst, (0.0, -0.0, 0.0))
    assert dst.read_bytes() == FEATURES


def test_zero_component_keeps_text_byte_for_byte(tmp_path: Path) -> None:
    src, dst = tmp_path / "a.obj", tmp_path / "b.obj"
    src.write_bytes(b"v -0.0 1.50 2\nv 1e-5 -0 3.000\n")
    translate_obj(src, dst, (0.0, 0.0, 1.0))
    assert dst.read_bytes() == b"v -0.0 1.50 3\nv 1e-5 -0 4\n"


def test_new_numbers_are_exact_decimal_sums(tmp_path: Path) -> None:
    """0.1 + 0.2 is written as 0.3 (the exact decimal sum of the text and repr(offset)), and
    moving back by -offset gives the source values exactly."""
    src, mid, back = tmp_path / "a.obj", tmp_path / "b.obj", tmp_path / "c.obj"
    src.write_bytes(b"v 0.1 -0.1 8.48982e-005\nv -1.25 0 100\n")
    translate_obj(src, mid, (0.2, 0.2, 0.5))
    assert mid.read_bytes() == b"v 0.3 0.1 0.5000848982\nv -1.05 0.2 100.5\n"
    translate_obj(mid, back, (-0.2, -0.2, -0.5))
    np.testing.assert_array_equal(read_obj_vertices(back), read_obj_vertices(src))
    offset = (0.1 + 0.2, -1 / 3, 1e-7)  # long reprs: still exact decimals
    translate_obj(src, mid, offset)
    with localcontext() as ctx:
        ctx.prec = 100
        for old, new in zip(
            src.read_bytes().split()[1:4], mid.read_bytes().split()[1:4], strict=True
        ):
            k = src.read_bytes().split()[1:4].index(old)
            assert Decimal(new.decode()) == Decimal(old.decode()) + Decimal(repr(offset[k]))


def test_large_and_odd_numbers_fall_back_exactly(tmp_path: Path) -> None:
    """Tokens outside the fixed-point range (many digits, inf/nan) still move exactly in
    float64."""
    src, dst = tmp_path / "a.obj", tmp_path / "b.obj"
    src.write_bytes(b"v 1.2345678901234567890123 123456789012345678901 nan\nv 1e300 -inf 0.5\n")
    offset = (0.5, 1.0, 2.0)
    translate_obj(src, dst, offset)
    got = read_obj_vertices(dst)
    ref = reference_vertices(src.read_bytes()) + np.array(offset)
    np.testing.assert_array_equal(got[:, :2], ref[:, :2])
    assert np.isnan(got[0, 2]) and got[1, 2] == 2.5


def test_read_vertices_matches_float_parse(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    vals = rng.normal(scale=10.0 ** rng.integers(-6, 6, size=(500, 3)), size=(500, 3))
    fmts = ["%g", "%.6f", "%r", "%.3e", "%.17g"]
    lines = []
    for i, row in enumerate(vals.tolist()):
        f = fmts[i % len(fmts)]
        lines.append("v " + " ".join((repr(x) if f == "%r" else f % x) for x in row))
    text = ("\n".join(lines) + "\nf 1 2 3\n").encode()
    path = tmp_path / "r.obj"
    path.write_bytes(text)
    np.testing.assert_array_equal(read_obj_vertices(path), reference_vertices(text))


@pytest.mark.realdata
@pytest.mark.parametrize("frames", ["dancer_frames", "thomas_frames", "samba_frames"])
def test_real_frames(frames: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    paths = request.getfixturevalue(frames)
    assert len(paths) == 2
    offset = (0.123456789, 0.0, -0.5)
    for src in paths:
        data = src.read_bytes()
        ref = reference_vertices(data)
        m = re.search(rb"number of vertices: (\d+)", data)
        if m:
            assert ref.shape[0] == int(m.group(1))
        np.testing.assert_array_equal(read_obj_vertices(src), ref)
        dst = tmp_path / ("moved_" + src.name)
        translate_obj(src, dst, offset)
        assert_moved(data, dst.read_bytes(), offset)
        np.testing.assert_allclose(read_obj_vertices(dst), ref + np.array(offset), atol=1e-12)
        same = tmp_path / ("same_" + src.name)
        translate_obj(src, same, (0.0, 0.0, 0.0))
        assert same.read_bytes() == data


def test_no_temporary_files_left(tmp_path: Path) -> None:
    src = tmp_path / "a.obj"
    src.write_bytes(FEATURES)
    out = tmp_path / "out"
    out.mkdir()
    translate_obj(src, out / "a.obj", (1.0, 2.0, 3.0))
    translate_obj(src, out / "a.obj", (1.0, 2.0, 3.0))  # overwrite in place
    assert [p.name for p in out.iterdir()] == ["a.obj"]


@pytest.mark.parametrize(
    ("content", "message", "line"),
    [
        (b"v 1 2 3\nv 1 2\n", "fewer than three", "line 2"),
        (b"# c\nv 1 2 3\nv 1 x 3\n", "not a number", "line 3"),
        (b"v 1 2 3\nv 1..2 0 0\n", "not a number", "line 2"),
        (b"v\n", "fewer than three", "line 1"),
    ],
)
def test_malformed_vertex_lines(tmp_path: Path, content: bytes, message: str, line: str) -> None:
    src = tmp_path / "bad.obj"
    src.write_bytes(content)
    # (a translate checks the coordinates it moves; read_track/read_obj_vertices check all)
    for call in (
        lambda: read_obj_vertices(src),
        lambda: translate_obj(src, tmp_path / "o.obj", (1, 1, 1)),
    ):
        with pytest.raises(InputError, match=message) as info:
            call()
        assert info.value.file == str(src)
        assert info.value.where == line
    assert not (tmp_path / "o.obj").exists()


def test_bad_files(tmp_path: Path) -> None:
    missing = tmp_path / "missing.obj"
    with pytest.raises(InputError, match="not found") as info:
        read_obj_vertices(missing)
    assert info.value.file == str(missing)
    with pytest.raises(InputError, match="not found"):
        translate_obj(missing, tmp_path / "o.obj", (1, 0, 0))
    with pytest.raises(InputError, match="not found"):
        translate_obj(missing, tmp_path / "o.obj", (0, 0, 0))
    binary = tmp_path / "bin.obj"
    binary.write_bytes(b"\x00\x01\x02v 1 2 3\n" * 10)
    with pytest.raises(InputError, match="binary"):
        read_obj_vertices(binary)
    with pytest.raises(InputError, match="binary"):
        obj_has_vertices(binary)
    folder = tmp_path / "dir.obj"
    folder.mkdir()
    with pytest.raises(InputError, match="folder"):
        read_obj_vertices(folder)
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"# nothing\nvt 0 0\n")
    assert read_obj_vertices(empty).shape == (0, 3)
    assert not obj_has_vertices(empty)
    translate_obj(empty, tmp_path / "e.obj", (1, 0, 0))
    assert (tmp_path / "e.obj").read_bytes() == empty.read_bytes()


def test_unwritable_output_is_output_error(tmp_path: Path) -> None:
    src = tmp_path / "a.obj"
    src.write_bytes(FEATURES)
    with pytest.raises(OutputError):
        translate_obj(src, tmp_path / "no" / "such" / "dir" / "a.obj", (1, 0, 0))
    with pytest.raises(OutputError):
        translate_obj(src, tmp_path / "no" / "such" / "dir" / "a.obj", (0, 0, 0))


def test_offset_must_be_three_finite_numbers(tmp_path: Path) -> None:
    src = tmp_path / "a.obj"
    src.write_bytes(FEATURES)
    for bad in [(1, 2), (1, 2, float("nan")), ("a", 0, 0)]:
        with pytest.raises(ValueError):
            translate_obj(src, tmp_path / "b.obj", bad)


def test_long_lines_and_many_tokens(tmp_path: Path) -> None:
    """Lines far longer than any scan window, and huge separators, are handled."""
    pad = b" " * 1000
    text = b"v" + pad + b"1.5" + pad + b"-2" + pad + b"3" + pad + b"0.1 " * 200 + b"\nf 1 1 1\n"
    src, dst = tmp_path / "a.obj", tmp_path / "b.obj"
    src.write_bytes(text)
    translate_obj(src, dst, (1.0, 1.0, 1.0))
    assert_moved(text, dst.read_bytes(), (1.0, 1.0, 1.0))
    np.testing.assert_array_equal(read_obj_vertices(dst), [[2.5, -1.0, 4.0]])


# ---------------------------------------------------------------- property


_coord = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
_offset = st.one_of(
    st.just(0.0),
    st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False),
)


@st.composite
def obj_meshes(draw: st.DrawFn) -> bytes:
    n = draw(st.integers(min_value=1, max_value=12))
    verts = draw(st.lists(st.tuples(_coord, _coord, _coord), min_size=n, max_size=n))
    lines = [b"# generated", b"o thing"]
    for x, y, z in verts:
        fmt = draw(st.sampled_from(["%g", "%.6f", "%r", "%.4e"]))
        nums = [(repr(c) if fmt == "%r" else fmt % c) for c in (x, y, z)]
        sep = draw(st.sampled_from([" ", "\t", "  "]))
        extra = draw(st.sampled_from(["", " 0.5 0.25 1", " 1.0", "  "]))
        eol = draw(st.sampled_from(["", "\r"]))
        lines.append(("v" + sep + sep.join(nums) + extra + eol).encode())
        if draw(st.booleans()):
            lines.append(b"vt 0.5 0.25")
    faces = draw(st.lists(st.lists(st.integers(1, n), min_size=3, max_size=5), max_size=6))
    lines += [b"f " + b" ".join(b"%d" % i for i in f) for f in faces]
    end = draw(st.sampled_from([b"", b"\n", b"\r\n"]))
    return b"\n".join(lines) + end


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=obj_meshes(), offset=st.tuples(_offset, _offset, _offset))
def test_translate_and_back_restores_positions(tmp_path: Path, data: bytes, offset) -> None:
    src, mid, back = tmp_path / "a.obj", tmp_path / "b.obj", tmp_path / "c.obj"
    src.write_bytes(data)
    translate_obj(src, mid, offset)
    assert_moved(data, mid.read_bytes(), offset)
    translate_obj(mid, back, tuple(-o for o in offset))
    original = reference_vertices(data)
    restored = read_obj_vertices(back)
    np.testing.assert_allclose(restored, original, rtol=1e-15, atol=1e-12)
    if offset == (0.0, 0.0, 0.0):
        assert mid.read_bytes() == data


def _general_translate(data: bytes, offset) -> bytes:
    """The general (span table + digit path) translate, the reference of the one-pass
    kernel."""
    from kinesync.io import decimal_text as dtext
    from kinesync.io import obj

    buf = np.frombuffer(data, np.uint8)
    ts, tl = obj._keyword_spans(buf, Path("x.obj"))
    axes = [a for a in range(3) if offset[a] != 0.0]
    if not axes or ts.shape[0] == 0:
        return data
    t_s = np.ascontiguousarray(ts[:, axes]).ravel()
    t_l = np.ascontiguousarray(tl[:, axes]).ravel()
    offs = np.tile(np.array([offset[a] for a in axes]), ts.shape[0])
    texts, bad = dtext.moved_texts(buf, t_s, t_l, offs)
    assert not bad.any()
    return dtext.splice(buf, buf.size, t_s, t_l, texts).tobytes()


_token = st.one_of(
    _coord.map(repr), _coord.map(lambda c: f"{c:.6f}"), _coord.map(lambda c: f"{c:g}"),
    st.sampled_from(["-0", "+0", "-0.000", "1.", ".5", "-.5", "+7", "007.25", "1e-3",
                     "123456789012345678", "1234567890123456789", "0.1234567890123456789"]))


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(rows=st.lists(st.tuples(_token, _token, _token), min_size=1, max_size=12),
       offset=st.tuples(_offset, _offset, _offset), crlf=st.booleans())
def test_one_pass_translate_equals_the_general_path(rows, offset, crlf: bool) -> None:
    """The one-pass kernel (int64 sums where they fit) writes byte for byte what the span
    table and digit-array path write, and its vertex read equals float() of the text."""
    from kinesync.io.obj import translate_obj_bytes

    eol = "\r\n" if crlf else "\n"
    data = (eol.join("v " + " ".join(r) + (" 0.5" if i % 2 else "") for i, r in
                     enumerate(rows)) + eol + "f 1 1 1" + eol).encode()
    got = translate_obj_bytes(data, Path("x.obj"), offset)
    assert bytes(got) == _general_translate(data, offset)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "a.obj"
        p.write_bytes(data)
        v = read_obj_vertices(p)
    np.testing.assert_array_equal(v, reference_vertices(data))
    assert np.array_equal(np.signbit(v), np.signbit(reference_vertices(data)))


# ---------------------------------------------------------------- track statistics


def _exact_mean(v: np.ndarray) -> np.ndarray:
    import math

    return np.array([math.fsum(v[:, k]) / len(v) for k in range(3)])


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(rows=st.lists(st.tuples(_token, _token, _token), min_size=1, max_size=30),
       tail=st.sampled_from([b"", b"\n", b"vn 0 0 1\n", b"vn 0 0 1", b"f 1 1 1\n# end\n"]))
def test_track_stats_equal_the_vertex_array(tmp_path: Path, rows, tail: bytes) -> None:
    """One pass without the (V, 3) array: count, min, max exactly those of
    read_obj_vertices, the mean the exact mean (compensated sum), ``vertex_end`` after the
    last v/vn line."""
    from kinesync.io.obj import obj_track_stats

    head = b"# t\nvt 0.5 0.5\n"
    body = "\n".join("v " + " ".join(r) for r in rows).encode() + b"\n"
    data = head + body + tail
    p = tmp_path / "t.obj"
    p.write_bytes(data)
    s = obj_track_stats(p)
    v = read_obj_vertices(p)
    assert s.count == len(v) and s.finite
    np.testing.assert_array_equal(s.min, v.min(axis=0))
    np.testing.assert_array_equal(s.max, v.max(axis=0))
    scale = max(1.0, float(np.abs(v).max()))
    np.testing.assert_allclose(s.mean, _exact_mean(v), rtol=1e-15, atol=1e-15 * scale)
    np.testing.assert_allclose(s.mean, v.mean(axis=0), rtol=1e-12, atol=1e-12 * scale)
    end = len(head + body) + (len(tail) if tail.startswith(b"vn") else 0)
    assert s.vertex_end == end
    again = obj_track_stats(tmp_path / "not-read.obj", data)  # the bytes given: not read
    assert again.count == s.count and np.array_equal(again.mean, s.mean)


def test_track_stats_fallback_and_errors(tmp_path: Path) -> None:
    """Tokens outside the kernel (nan, inf, long mantissas) go through the general reader:
    the same statistics, ``finite`` False for nan/inf; bad lines name file and line."""
    from kinesync.io.obj import obj_track_stats

    p = tmp_path / "a.obj"
    head = b"v 1 2 3\nv 1.2345678901234567890123 -4 5\nf 1 2 1\nvn 0 1 0\n"
    p.write_bytes(head + b"f 2 1 1\n")
    s = obj_track_stats(p)
    v = read_obj_vertices(p)
    assert s.count == 2 and s.finite and s.vertex_end == len(head)
    np.testing.assert_allclose(s.mean, v.mean(axis=0), rtol=1e-15)
    np.testing.assert_array_equal(s.min, v.min(axis=0))
    p.write_bytes(b"v 1 2 3\nv nan 0 inf\n")
    s = obj_track_stats(p)
    assert s.count == 2 and not s.finite and s.vertex_end == p.stat().st_size
    p.write_bytes(b"o empty\nf 1 2 3\n")
    s = obj_track_stats(p)
    assert s.count == 0 and s.vertex_end == 0 and np.isnan(s.mean).all()
    for content, line in ((b"v 1 2 3\nv 1 2\n", "line 2"), (b"v 1 2 3\n\nv 1 x 3\n", "line 3")):
        p.write_bytes(content)
        with pytest.raises(InputError) as e:
            obj_track_stats(p)
        assert "a.obj" in str(e.value) and line in str(e.value)
    with pytest.raises(InputError):
        obj_track_stats(tmp_path / "missing.obj")
