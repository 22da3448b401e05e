"""kinesync.io.kernel: every numba kernel of kinesync is cached under one stamp over all the
kernel modules, so a changed helper recompiles the kernels that inline it."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba.core.registry import CPUDispatcher

from kinesync.io import kernel

IO = Path(kernel.__file__).parent


def test_every_module_with_kernels_is_in_the_stamp() -> None:
    using = {p.name for p in IO.glob("*.py")
             if "from kinesync.io.kernel import" in p.read_text(encoding="utf-8")}
    assert using and using | {"kernel.py"} == set(kernel.KERNEL_MODULES)


def test_every_kernel_carries_the_stamp_of_all_modules() -> None:
    stamp = kernel.source_stamp()
    assert [s[0] for s in stamp] == list(kernel.KERNEL_MODULES)
    seen = 0
    for name in kernel.KERNEL_MODULES:
        mod = importlib.import_module(f"kinesync.io.{name.removesuffix('.py')}")
        for obj in vars(mod).values():
            if isinstance(obj, kernel.Kernel) and obj.py_func.__module__ == mod.__name__:
                jit = obj.jit
                assert isinstance(jit, CPUDispatcher)
                assert jit._cache._cache_file._source_stamp == stamp, obj.name
                seen += 1
    assert seen >= 20  # the OBJ, PLY, BVH and number kernels


@pytest.mark.parametrize("stamp", ["source_stamp", "source_digest"])
def test_the_stamp_moves_with_any_module(tmp_path, monkeypatch, stamp) -> None:
    """The JIT cache's stamp and the ahead-of-time build's digest both move with a change
    to any kernel module."""
    for name in kernel.KERNEL_MODULES:
        (tmp_path / name).write_text("# a module\n")
    monkeypatch.setattr(kernel, "_HERE", tmp_path)
    before = getattr(kernel, stamp)()
    (tmp_path / "float_text.py").write_text("# a module, changed\n")
    assert getattr(kernel, stamp)() != before


# ---------------------------------------------------------------- the kernel primitives

@numba.njit(cache=False)
def _fill_borrowed(a):
    b = kernel.borrow(a)
    for i in range(b.shape[0]):
        for j in range(b.shape[1]):
            b[i, j] = 10 * i + j
    return b.sum()


def test_borrow_is_a_view_of_the_same_memory_strides_included() -> None:
    whole = np.zeros((6, 8))
    view = whole[::2, 1::3]  # not contiguous: the strides must carry over
    total = _fill_borrowed(view)
    expect = np.add.outer(10 * np.arange(3), np.arange(3)).astype(float)
    assert np.array_equal(view, expect) and total == expect.sum()
    assert whole.sum() == expect.sum()  # nothing written outside the view


@numba.njit(cache=False)
def _words(buf):
    out = np.empty(buf.size - 7, np.uint64)
    for i in range(buf.size - 7):
        out[i] = kernel.load8(buf, i)
    return out


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=8, max_size=40))
def test_load8_reads_eight_bytes_at_any_offset(data: bytes) -> None:
    got = _words(np.frombuffer(data, np.uint8))
    want = [int.from_bytes(data[i:i + 8], sys.byteorder) for i in range(len(data) - 7)]
    assert got.tolist() == want


@numba.njit(cache=False)
def _ctz(x):
    return kernel.low_zero_bits(x)


@given(st.integers(1, 2**64 - 1))
def test_low_zero_bits_counts_trailing_zeros(x: int) -> None:
    assert _ctz(np.uint64(x)) == (x & -x).bit_length() - 1


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([b"\n", b"a", b"\xff", b"\x0a\x0b", b"\xf9", b" ", b"\x80"]),
                max_size=40), st.data())
def test_line_end_finds_the_first_newline_word_by_word(parts: list[bytes], data) -> None:
    from kinesync.io.obj import _line_end

    buf = b"".join(parts)
    start = data.draw(st.integers(0, len(buf)))
    want = buf.find(b"\n", start)
    got = _line_end(np.frombuffer(buf, np.uint8), start, len(buf))
    assert got == (len(buf) if want < 0 else want)


@numba.njit(cache=False)
def _copy_runs(out, buf, runs):
    w = 0
    for i in range(runs.shape[0]):
        w = kernel.copy_short(out, w, buf, runs[i, 0], runs[i, 1])
    return w


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=60), st.data())
def test_copy_short_copies_runs_back_to_back_near_both_ends(data: bytes, draw) -> None:
    runs = draw.draw(st.lists(st.tuples(st.integers(0, len(data)), st.integers(0, 20)),
                              max_size=8))
    runs = [(s, min(g, len(data) - s)) for s, g in runs]
    want = b"".join(data[s:s + g] for s, g in runs)
    # the output exactly as long as the runs (no room past the end) or with slack
    for room in (len(want), len(want) + draw.draw(st.integers(1, 9))):
        out = np.full(room, 0xEE, np.uint8)
        w = _copy_runs(out, np.frombuffer(data, np.uint8),
                       np.array(runs, np.int64).reshape(-1, 2))
        assert w == len(want) and out[:w].tobytes() == want


def test_cached_kernels_load_without_numba_registries(tmp_path) -> None:
    """A kernel loaded from numba's cache does not refresh numba's registries (that import
    took 0.17-0.27 s of every command's start): a fresh process that reads an OBJ frame
    has not imported numba's array implementations nor scipy.linalg, and gets the right
    numbers. Run twice: the first run may compile (a cache miss refreshes, as it must).
    Under the JIT: the build ahead of time loads no numba at all."""
    import subprocess

    frame = tmp_path / "f.obj"
    frame.write_text("v 1.5 2 3\nv -0.5 0 1\nf 1 2 1\n")
    code = ("import sys\n"
            "from kinesync.io.obj import obj_track_stats\n"
            f"s = obj_track_stats({str(frame)!r})\n"
            "print(s.count, s.mean.tolist(), 'numba.np.arraymath' in sys.modules,"
            " 'scipy.linalg' in sys.modules)\n")
    env = dict(os.environ, **{kernel.MODE_ENV: "jit"})  # numba's cache, not the build
    for _ in range(2):
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env=env)
    assert run.stdout.split(maxsplit=1)[1].strip() == "[0.5, 1.0, 2.0] False False"
    assert run.stdout.startswith("2 ")


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([b"f 1 2 3\n", b"f 10 20 30 40\n", b"ff\n", b"f", b"\n",
                                 b"f\x01\n", b"\x0bf\n", b"v 1 2 3\n", b" v 4 5 6\n",
                                 b"\tv 7 8 9\n", b"vn 0 0 1\n", b"mtllib m.mtl\n",
                                 b"g x\n", b"fv 1\n", b"f 1 2 3\r\n"]), max_size=40),
       st.data())
def test_past_face_lines_stops_at_the_first_line_not_starting_with_f(parts, data) -> None:
    """Against the plain rule: from line start p, every line that begins with "f" is
    stepped over, the first other line start (or the end) returned."""
    from kinesync.io.obj import _past_face_lines

    buf = b"".join(parts)
    starts = [0] + [i + 1 for i, c in enumerate(buf) if c == 10]
    p = data.draw(st.sampled_from(starts))
    want = p
    while want < len(buf) and buf[want] == ord("f"):
        nl = buf.find(b"\n", want)
        want = len(buf) if nl < 0 else nl + 1
    assert _past_face_lines(np.frombuffer(buf, np.uint8), p, len(buf)) == want


_LINES = st.lists(st.sampled_from([b"f 1 2 3\n", b"f 1/1 2/2 3/3 4/4\n", b"v 1 2 3\n",
                                   b"  v -4.5 5 6\n", b"vn 0 0 1\n", b"mtllib m.mtl\n",
                                   b" mtllib n.mtl\n", b"usemtl a\n", b"vt 0.5 0.5\n",
                                   b"\n", b"# f\n"]), min_size=1, max_size=60)
_LAST = st.sampled_from([b"", b"v 9 9 9", b"f 1 1 1", b"vn 1 0 0"])


@settings(max_examples=150, deadline=None)
@given(_LINES, _LAST)
def test_vertex_end_steps_over_face_lines(parts, last) -> None:
    """The general path's end of the last v/vn line (it steps over runs of face lines)
    equals the line-by-line reading."""
    from kinesync.io.obj import _vertex_end

    buf = b"".join(parts) + last
    end, pos = 0, 0
    for line in buf.splitlines(keepends=True):
        if line.split()[:1] in ([b"v"], [b"vn"]):
            end = pos + len(line)
        pos += len(line)
    assert _vertex_end(np.frombuffer(buf, np.uint8)) == end


@settings(max_examples=150, deadline=None)
@given(_LINES, _LAST)
def test_track_scan_over_face_lines_finds_every_later_vertex(parts, last) -> None:
    """Vertex, mtllib and indented lines between and after runs of face lines (the lines
    the scan steps over eight bytes a step): the track statistics equal those of the lines
    read one by one in Python."""
    from kinesync.io.obj import obj_track_stats

    buf = b"".join(parts) + last
    vs, end, libs = [], 0, []
    pos = 0
    for line in buf.split(b"\n"):
        words = line.split()
        stop = pos + len(line) + (1 if pos + len(line) < len(buf) else 0)
        if words[:1] == [b"v"]:
            vs.append([float(w) for w in words[1:4]])
        if words[:1] in ([b"v"], [b"vn"]):
            end = stop
        if words[:1] == [b"mtllib"]:
            libs.append(words[1].decode())
        pos = stop
    s = obj_track_stats(Path("t.obj"), buf)
    assert s.count == len(vs) and s.vertex_end == end
    assert s.mtllibs == (tuple(libs) if len(libs) <= 8 else None)  # more: not gathered
    if vs:
        np.testing.assert_array_equal(s.min, np.min(vs, axis=0))
        np.testing.assert_array_equal(s.max, np.max(vs, axis=0))


def test_a_kernel_compiled_after_a_lean_cache_load_works(tmp_path) -> None:
    """A cache miss after kernels were loaded without numba's registries (a new kernel, or
    a new signature) compiles through numba's own pipeline, which loads the registries
    then: a fresh process loads a cached kernel, then compiles one that allocates arrays,
    uses numpy functions and raises; both give the right answers, and so does the new
    kernel when a second process loads it from the cache in turn. (The track kernel is in
    the cache here: the suite's set-up compiles every kernel first.)"""
    import subprocess

    (tmp_path / "later.py").write_text(
        "import numpy as np\n"
        "from kinesync.io.kernel import kernel\n"
        "@kernel\n"
        "def later(n):\n"
        "    a = np.arange(n).astype(np.float64)\n"
        "    if n < 0:\n"
        "        raise ValueError('negative')\n"
        "    return np.sqrt(a).sum(), np.argmax(a)\n")
    frame = tmp_path / "f.obj"
    frame.write_text("v 1 2 3\nv 3 2 1\n")
    code = ("import sys\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "from kinesync.io.obj import obj_track_stats\n"
            f"s = obj_track_stats({str(frame)!r})\n"
            "lean = 'numba.np.arraymath' not in sys.modules\n"
            "from later import later\n"
            "total, at = later(5)\n"
            "try:\n"
            "    later(-1)\n"
            "except ValueError as e:\n"
            "    err = str(e)\n"
            "print(s.mean.tolist(), lean, round(total, 6), at, err)\n")
    want = ["[2.0,", "2.0,", "2.0]", "True", "6.146264", "4", "negative"]
    # first run: ``later`` compiles after the lean load; second run: it loads lean itself
    env = dict(os.environ, **{kernel.MODE_ENV: "jit"})  # numba's cache, not the build
    for _ in range(2):
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, cwd=tmp_path, env=env)
        assert run.stdout.split() == want
