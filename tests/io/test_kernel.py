"""kinesync.io.kernel: numba kernels cached in one folder per version of all the kernel
modules (a changed helper recompiles the kernels that inline it), the primitives, and
``kinesync kernels``."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.io import kernel

IO = Path(kernel.__file__).parent
PACKAGE = IO.parent


# ---------------------------------------------------------------- the cache folder

def test_every_module_with_kernels_is_in_the_digest() -> None:
    using = {p.name for p in IO.glob("*.py")
             if "from kinesync.io.kernel import" in p.read_text(encoding="utf-8")}
    assert using and using | {"kernel.py"} == set(kernel.KERNEL_MODULES)


def test_the_digest_moves_with_any_module(tmp_path) -> None:
    for name in kernel.KERNEL_MODULES:
        (tmp_path / name).write_text("# a module\n")
    before = kernel.source_digest(tmp_path)
    (tmp_path / "float_text.py").write_text("# a module, changed\n")
    assert kernel.source_digest(tmp_path) != before
    assert kernel.cache_dir(before) != kernel.cache_dir(kernel.source_digest(tmp_path))


def test_numba_caches_every_kernel_in_the_folder_of_these_sources() -> None:
    from kinesync.io import bvh, decimal_text, float_text, obj, ply  # noqa: F401

    assert kernel.CACHE_DIR == kernel.cache_dir()
    assert os.environ["NUMBA_CACHE_DIR"] == str(kernel.CACHE_DIR)
    assert numba.config.CACHE_DIR == str(kernel.CACHE_DIR)
    found = kernel.kernels()
    assert len(found) >= 20  # the OBJ, PLY, BVH and number kernels
    for name, disp in found.items():
        assert disp.py_func.__name__ == name.split(".")[1], name
        assert disp.targetoptions["nogil"], name
        assert str(disp.stats.cache_path).startswith(str(kernel.CACHE_DIR)), name
    float_text.shortest_texts(np.array([0.1, 2.5]))  # loads or compiles it, in the folder
    disp = found["float_text._shortest_kernel"]
    assert disp.signatures and sum(disp.stats.cache_hits.values()) + sum(
        disp.stats.cache_misses.values()) >= 1


_HELPER = "\n\n@_inline\ndef _probe_helper():\n    return 1111\n"
_CALLER = ("\n\nfrom kinesync.io.float_text import _probe_helper  # noqa: E402\n\n\n"
           "@_jit\ndef _probe():\n    return _probe_helper()\n")
_PROBE = ("{first}"
          "from kinesync.io import kernel, ply\n"
          "import numba\n"
          "value = ply._probe()\n"
          "hit = sum(ply._probe.stats.cache_hits.values())\n"
          "print(value, 'loaded' if hit else 'compiled', kernel.CACHE_DIR,\n"
          "      numba.config.CACHE_DIR == str(kernel.CACHE_DIR),\n"
          "      str(ply._probe.stats.cache_path).startswith(str(kernel.CACHE_DIR)))\n")


def _copy_package(tmp_path: Path) -> Path:
    """The kinesync package copied without its caches, a helper appended to float_text
    and a kernel that inlines it to ply (a module that does not change below)."""
    src = tmp_path / "src"
    shutil.copytree(PACKAGE, src / "kinesync",
                    ignore=shutil.ignore_patterns("__pycache__"))
    ft = src / "kinesync" / "io" / "float_text.py"
    ft.write_text(ft.read_text(encoding="utf-8") + _HELPER, encoding="utf-8")
    ply = src / "kinesync" / "io" / "ply.py"
    ply.write_text(ply.read_text(encoding="utf-8") + _CALLER, encoding="utf-8")
    return src


def _probe(src: Path, numba_first: bool = False) -> list[str]:
    """Run ``ply._probe`` in a fresh process of the copy ``src``: its value, whether it
    loaded from the cache or compiled, the cache folder, and whether numba's
    configuration and the kernel's cache are that folder."""
    env = dict(os.environ, PYTHONPATH=str(src))
    env.pop("NUMBA_CACHE_DIR", None)
    code = _PROBE.format(first="import numba\n" if numba_first else "")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout.split()


def test_a_changed_helper_recompiles_the_kernels_that_inline_it(tmp_path) -> None:
    """numba checks only the file that defines a kernel: here ``ply._probe`` inlines a
    helper of float_text, which changes to a text of the same size while ply.py stays as
    it was. A fresh process must run the new helper, compiled into a new folder, and the
    next one load it from there."""
    src = _copy_package(tmp_path)
    first = _probe(src)
    assert first[:2] == ["1111", "compiled"] and first[3:] == ["True", "True"]
    assert _probe(src)[:3] == ["1111", "loaded", first[2]]
    ft = src / "kinesync" / "io" / "float_text.py"
    ft.write_text(ft.read_text(encoding="utf-8").replace("return 1111", "return 2222"),
                  encoding="utf-8")
    changed = _probe(src)
    assert changed[:2] == ["2222", "compiled"] and changed[2] != first[2]
    assert _probe(src)[:3] == ["2222", "loaded", changed[2]]


def test_the_folder_holds_where_numba_was_imported_first(tmp_path) -> None:
    """A program that imported numba before kinesync: numba read its configuration then,
    and kinesync's kernels still go to their own folder (numba.config.CACHE_DIR)."""
    src = _copy_package(tmp_path)
    first = _probe(src, numba_first=True)
    assert first[:2] == ["1111", "compiled"] and first[3:] == ["True", "True"]
    again = _probe(src)  # kinesync first: the same folder, loaded
    assert again[:3] == ["1111", "loaded", first[2]]


# ---------------------------------------------------------------- the kernel primitives

@numba.njit(cache=False)
def _fill_borrowed(a):
    b = kernel.borrow(a)
    for i in range(b.shape[0]):
        for j in range(b.shape[1]):
            b[i, j] = 10 * i + j
    return b.sum()


@pytest.mark.parametrize("contiguous", [True, False])
def test_borrow_is_a_view_of_the_same_memory(contiguous: bool) -> None:
    whole = np.zeros((6, 8))
    view = whole[:3, :3].copy() if contiguous else whole[::2, 1::3]
    total = _fill_borrowed(view)
    expect = np.add.outer(10 * np.arange(3), np.arange(3)).astype(float)
    assert np.array_equal(view, expect) and total == expect.sum()
    if not contiguous:  # another layout: the array itself, strides kept
        assert whole.sum() == expect.sum()
    assert kernel.borrow(view) is view  # in Python


@numba.njit(cache=False)
def _words(buf):
    out = np.empty(buf.size - 7, np.uint64)
    for i in range(buf.size - 7):
        out[i] = kernel.load8(buf, i)
    return out


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=8, max_size=40))
def test_load8_reads_eight_bytes_at_any_offset(data: bytes) -> None:
    buf = np.frombuffer(data, np.uint8)
    want = [int.from_bytes(data[i:i + 8], sys.byteorder) for i in range(len(data) - 7)]
    assert _words(buf).tolist() == want
    assert [kernel.load8(buf, i) for i in range(len(data) - 7)] == want


@numba.njit(cache=False)
def _put(buf, i, v):
    kernel.store8(buf, i, v)


@settings(deadline=None)
@given(st.integers(0, 2**64 - 1), st.integers(0, 8))
def test_store8_writes_eight_bytes_at_any_offset(v: int, i: int) -> None:
    want = np.zeros(16, np.uint8)
    want[i:i + 8] = np.frombuffer(v.to_bytes(8, sys.byteorder), np.uint8)
    got = np.zeros(16, np.uint8)
    _put(got, i, np.uint64(v))
    py = np.zeros(16, np.uint8)
    kernel.store8(py, i, v)
    assert got.tobytes() == want.tobytes() == py.tobytes()


@numba.njit(cache=False)
def _ctz(x):
    return kernel.low_zero_bits(x)


@settings(deadline=None)
@given(st.integers(1, 2**64 - 1))
def test_low_zero_bits_counts_trailing_zeros(x: int) -> None:
    assert _ctz(np.uint64(x)) == kernel.low_zero_bits(x) == (x & -x).bit_length() - 1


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


# ---------------------------------------------------------------- kinesync kernels

def test_the_workload_imports_only_the_codecs() -> None:
    """``kinesync kernels --build`` runs the codecs and the capsule kernels of the clearance
    measure, never the pipeline above them."""
    tree = ast.parse((PACKAGE / "tools" / "kernels.py").read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    ours = {n for n in names if n.split(".")[0] == "kinesync"}
    assert ours and all(n.startswith("kinesync.io") or n in ("kinesync.errors", "kinesync.method")
                        for n in ours)


def test_the_kernels_command_reports_the_cache(capsys) -> None:
    from kinesync.cli import main
    from kinesync.tools import kernels as cache

    assert main(["kernels"]) == 0
    got = capsys.readouterr()
    out = " ".join((got.out + got.err).split())
    # the backend's word (warm or cold) is the cache check's: never warm beside "not every
    # kernel is compiled"
    assert f"kernels: {' '.join(kernel.backend(warm=cache.warm()).split())}" in out
    assert "cache: " in out
    assert main(["kernels", "--check"]) == (0 if cache.warm() else 1)
    capsys.readouterr()
    assert main(["kernels", "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["backend"] == kernel.backend(warm=cache.warm()) and st["warm"] == cache.warm()
    assert st["folder"] == str(kernel.CACHE_DIR)
    if st["warm"]:
        assert len(st["kernels"]) >= 15 and all(st["kernels"].values())
        assert set(st["kernels"]) <= set(kernel.kernels())


def test_the_workload_calls_every_kernel_in_the_types_an_edit_does(tmp_path) -> None:
    """The signatures the demo's edit calls the kernels with (BVH, PLY 3D video, CSV) are
    among those the build compiles: with a built cache a command compiles nothing."""
    report = ("import json, sys\n"
              "from kinesync.io import kernel\n"
              "def sigs():\n"
              "    return {n: sorted(str(s) for s in d.signatures)\n"
              "            for n, d in kernel.kernels().items() if d.signatures}\n")
    demo = report + (
        "from kinesync.cli import main\n"
        f"assert main(['demo', '--out', {str(tmp_path / 'demo')!r}]) == 0\n"
        "print(json.dumps(sigs()))\n")
    work = report + (
        "from kinesync.tools.kernels import PARTS, workload\n"
        "for part in PARTS:\n"
        f"    workload({str(tmp_path)!r}, part)\n"
        "print(json.dumps(sigs()))\n")
    got = {}
    for name, code in (("demo", demo), ("workload", work)):
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             cwd=tmp_path)
        assert run.returncode == 0, run.stderr[-3000:]
        got[name] = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["demo"]
    for name, sigs in got["demo"].items():
        assert set(sigs) <= set(got["workload"].get(name, ())), name
