"""kinesync.io.kernel, its two ways to run a kernel: the ahead-of-time build
(``kinesync kernels --build``) where its digest and the argument types match, numba's JIT
otherwise, with the same results either way.

The comparisons need the build; they are skipped where it is not current, except under CI,
which builds it (``scripts/setup.sh``) and must run them."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import tomlkit
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.io import kernel
from kinesync.io.obj import obj_track_stats, translate_obj_bytes

ROOT = Path(__file__).resolve().parents[2]
BUILT = kernel.backend().startswith("aot")
needs_build = pytest.mark.skipif(not BUILT, reason=f"kernels: {kernel.backend()}")


def test_the_build_is_current_under_ci() -> None:
    """CI builds the kernels ahead of time (scripts/setup.sh): a build that failed or went
    stale would otherwise only show as slower commands. (A machine without a C compiler
    cannot build them; kinesync runs under the JIT there, and so does this suite.)"""
    if not os.environ.get("CI"):
        pytest.skip("not CI")
    if shutil.which(os.environ.get("CC", "cc")) is None:
        pytest.skip("no C compiler: the kernels cannot be built here")
    assert BUILT, kernel.backend()


# ---------------------------------------------------------------- argument checks

def _check(spec: list, value) -> bool:
    c = kernel._checker(spec)
    assert c is not None
    return c(value)


def test_an_array_must_match_dtype_dimensions_layout_and_writability() -> None:
    a = np.zeros((4, 3))
    assert _check(["array", "<f8", 2, "C", True], a)
    assert not _check(["array", "<f8", 1, "C", True], a)  # dimensions
    assert not _check(["array", "<i8", 2, "C", True], a)  # dtype
    assert not _check(["array", ">f8", 2, "C", True], a)  # byte order
    assert not _check(["array", "<f8", 2, "C", True], a[:, ::2])  # not contiguous
    assert _check(["array", "<f8", 2, "A", True], a[:, ::2])  # any layout
    assert not _check(["array", "<f8", 2, "C", True], np.asfortranarray(a[:, :2]))
    assert _check(["array", "<f8", 2, "F", True], np.asfortranarray(a[:, :2]))
    ro = np.frombuffer(b"abcdefgh", np.uint8)
    assert not _check(["array", "|u1", 1, "C", True], ro)  # the kernel writes: not read-only
    assert _check(["array", "|u1", 1, "C", False], ro)
    assert _check(["array", "|u1", 1, "C", False], ro.copy())  # read-only accepts writable
    assert not _check(["array", "<f8", 1, "C", False], np.zeros(3).view(np.matrix))
    assert not _check(["array", "<f8", 1, "C", False], [0.0, 1.0])


def test_scalars_are_told_apart_as_numba_types_them() -> None:
    assert _check(["int64"], 3) and _check(["int64"], np.int64(-3))
    assert not _check(["int64"], True) and not _check(["int64"], 2**63)
    assert not _check(["int64"], np.int32(3)) and not _check(["int64"], 3.0)
    assert _check(["float64"], 1.5) and _check(["float64"], np.float64(2))
    assert not _check(["float64"], 1) and not _check(["float64"], np.float32(1))
    assert _check(["bool"], False) and _check(["bool"], np.bool_(True))
    assert not _check(["bool"], 0)
    assert _check(["scalar", "<u8"], np.uint64(5)) and not _check(["scalar", "<u8"], 5)
    assert _check(["tuple", [["int64"], ["float64"]]], (1, 2.0))
    assert not _check(["tuple", [["int64"], ["float64"]]], (1, 2))
    assert not _check(["tuple", [["int64"], ["float64"]]], [1, 2.0])
    assert kernel._checker(["unicode"]) is None  # not exported: the JIT takes it


# ---------------------------------------------------------------- which way, and why

def _manifest(folder: Path, digest: str) -> None:
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps({"digest": digest, "exports": {
        "obj._track_kernel": [["nowhere", [["int64"]]]]}}))


def test_the_build_is_used_only_when_its_digest_matches(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(kernel, "AOT_DIR", tmp_path / "aot")
    monkeypatch.delenv(kernel.MODE_ENV, raising=False)
    exports, why = kernel._load_build()
    assert exports == {} and why.startswith("jit") and "not built" in why
    _manifest(tmp_path / "aot", "0" * 64)
    exports, why = kernel._load_build()
    assert exports == {} and "other sources" in why
    (tmp_path / "aot" / "manifest.json").write_text("{not json")
    assert "unreadable" in kernel._load_build()[1]
    (tmp_path / "aot" / "manifest.json").unlink()
    (tmp_path / "aot").rmdir()
    _manifest(tmp_path / "aot", kernel.source_digest())
    exports, why = kernel._load_build()
    assert why.startswith("aot") and list(exports) == ["obj._track_kernel"]


def test_the_mode_variable(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(kernel, "AOT_DIR", tmp_path / "aot")
    monkeypatch.setenv(kernel.MODE_ENV, "jit")
    _manifest(tmp_path / "aot", kernel.source_digest())
    assert kernel._load_build() == ({}, "jit (KINESYNC_KERNELS=jit)")
    monkeypatch.setenv(kernel.MODE_ENV, "fast")
    with pytest.raises(RuntimeError, match="use auto, jit or aot"):
        kernel._load_build()
    monkeypatch.setenv(kernel.MODE_ENV, "aot")
    assert kernel._load_build()[1].startswith("aot")
    (tmp_path / "aot" / "manifest.json").unlink()
    with pytest.raises(RuntimeError, match="not built"):
        kernel._load_build()


def test_the_digest_moves_with_the_cpu(monkeypatch) -> None:
    """A checkout shared with another machine (a cluster worker) must not run code built for
    this CPU's instructions; the sources' part: tests/io/test_kernel.py."""
    before = kernel.source_digest()
    monkeypatch.setattr(kernel, "_cpu", lambda: b"model name: another\nflags: sse2")
    assert kernel.source_digest() != before


def _add(a, b):
    return a + b


def test_an_export_that_does_not_load_falls_back_to_the_jit() -> None:
    """A build replaced under a running process (its modules carry the build's digest)."""
    k = kernel.Kernel(_add, inline=False)
    k._aot = [["missing_module_for_a_test", (kernel._checker(["int64"]),) * 2, None]]
    calls = kernel.jit_calls().get(k.name, 0)
    assert k(2, 3) == 5
    assert k._aot[0][2] is False and kernel.jit_calls()[k.name] == calls + 1
    assert k(4, 5) == 9  # and it is not tried again
    with pytest.raises(LookupError):
        k.aot(2, 3)


def test_the_builds_types_are_what_the_checks_accept() -> None:
    """What the build writes for numba's type of a value (tools.kernels._spec) is what the
    loader's check accepts for that value, and not for a value numba types otherwise."""
    from numba import typeof

    from kinesync.tools.kernels import _spec

    ro = np.frombuffer(b"0123456789abcdef", np.uint8)
    values = [np.zeros((3, 4)), np.zeros((3, 4))[:, ::2], np.asfortranarray(np.zeros((3, 2))),
              ro, ro.copy(), np.zeros(5, np.int64), np.zeros(2, bool),
              np.zeros(3, ">f8").astype("<f8"), 7, -2**63, 2.5, True, np.int32(4),
              np.uint64(9), np.float32(1.5), (1, 2.0), (np.zeros(2), 3)]
    specs = [_spec(typeof(v)) for v in values]
    assert all(sp is not None for sp in specs)
    for i, sp in enumerate(specs):
        check = kernel._checker(sp)  # type: ignore[arg-type]
        assert check is not None and check(values[i]), (values[i], sp)
        for other in values:
            if typeof(other) != typeof(values[i]) and check(other):
                # only a more general export takes another array: any layout ("A"), or
                # read-only (a writable array is read as well); dtype and dimensions equal
                o = _spec(typeof(other))
                assert sp[0] == o[0] == "array" and sp[1:3] == o[1:3], (other, sp)
                assert sp[3] in ("A", o[3]) and (not sp[4] or o[4]), (other, sp)
                assert sp[3] == "A" or not sp[4], (other, sp)
    assert _spec(typeof("text")) is None


def test_no_compiler_is_a_clear_error(monkeypatch) -> None:
    from kinesync.tools import kernels

    monkeypatch.setattr(kernels.shutil, "which", lambda name: None)
    with pytest.raises(kernels.BuildError, match="no C compiler"):
        kernels.build()


def test_a_killed_builds_folders_are_removed(tmp_path) -> None:
    from kinesync.tools.kernels import _remove_leftovers

    for name in ("aot.old-123", "aot.new-abc", "aot.new-now", "aot"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "m.so").write_bytes(b"x")
    old = os.stat(tmp_path / "aot.new-abc").st_mtime - 7200
    os.utime(tmp_path / "aot.new-abc", (old, old))
    _remove_leftovers(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["aot", "aot.new-now"]


def test_the_kernels_command_says_how_they_run(capsys) -> None:
    from kinesync.cli import main

    assert main(["kernels"]) == 0
    got = capsys.readouterr()
    out = " ".join((got.out + got.err).split())
    assert f"kernels: {kernel.backend()}" in out
    assert "build: " in out
    assert main(["kernels", "--check"]) == (0 if BUILT else 1)
    capsys.readouterr()
    assert main(["kernels", "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["backend"] == kernel.backend() and st["current"] == BUILT
    assert st["folder"] == str(kernel.AOT_DIR)
    if BUILT:
        assert st["kernels"] >= 20 and st["modules"] >= st["kernels"] and st["bytes"] > 0


def test_an_intrinsic_is_not_callable_from_python() -> None:
    with pytest.raises(TypeError, match="numba intrinsic"):
        kernel.borrow(np.zeros(3))


# ---------------------------------------------------------------- the same results

_coord = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
_token = st.one_of(
    _coord.map(repr), _coord.map(lambda c: f"{c:.6f}"), _coord.map(lambda c: f"{c:g}"),
    st.sampled_from(["-0", "+0", "1.", ".5", "-.5", "007.25", "1e-3", "1234567890123456789",
                     "0.1234567890123456789", "nan"]))


@st.composite
def obj_texts(draw: st.DrawFn) -> bytes:
    rows = draw(st.lists(st.tuples(_token, _token, _token), min_size=1, max_size=10))
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    lines = ["# kinesync", "mtllib a.mtl"]
    for i, r in enumerate(rows):
        lines.append("v " + " ".join(r) + (" 0.5 0.5 0.5" if i % 3 == 1 else ""))
        if draw(st.booleans()):
            lines.append("vn 0 " + r[0].lstrip("+-") + " 1")
    lines.append("f 1 1 1")
    return (eol.join(lines) + draw(st.sampled_from(["", eol]))).encode()


def _both(fn, *args):
    """``fn(*args)`` as run (the build where it matches), and under the JIT alone; an
    exception is a result too."""
    out = []
    for jit in (False, True):
        try:
            if jit:
                with kernel.jit_only():
                    r = fn(*args)
            else:
                r = fn(*args)
            out.append(("ok", r))
        except Exception as exc:  # noqa: BLE001 - compared, not swallowed
            out.append(("error", f"{type(exc).__name__}: {exc}"))
    return out


@needs_build
@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=obj_texts(), offset=st.tuples(_coord, _coord, _coord),
       yaw=st.sampled_from([0.0, 0.5, -2.0]))
def test_obj_rewrite_and_track_are_the_same_built_or_jit(tmp_path, data, offset, yaw) -> None:
    path = tmp_path / "f.obj"
    path.write_bytes(data)
    (kind_a, a), (kind_j, j) = _both(translate_obj_bytes, data, path, offset, yaw)
    assert kind_a == kind_j
    if kind_a == "ok":
        assert bytes(a) == bytes(j)
    else:
        assert a == j
    (ka, sa), (kj, sj) = _both(obj_track_stats, path, data)
    assert ka == kj
    if ka == "ok":
        assert sa.count == sj.count and sa.vertex_end == sj.vertex_end
        for f in ("mean", "min", "max"):
            np.testing.assert_array_equal(getattr(sa, f), getattr(sj, f))


_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e6, max_value=1e6).map(lambda x: round(x, 6)),
    st.sampled_from([0.0, -0.0, 5e-324, 2.0**-1022, 1e22, 1e23, 0.1, 123456.789]))


@needs_build
@settings(max_examples=150, deadline=None)
@given(values=st.lists(_value, min_size=1, max_size=12), digits=st.integers(1, 15))
def test_number_texts_are_the_same_built_or_jit(values, digits) -> None:
    """The number writers (shortest repr, %f, %g and the rows of %f: BVH, CSV, the turned
    OBJ) and the decimal parser, on any float64, built and under the JIT."""
    from kinesync.io import decimal_text, float_text

    x = np.array(values)
    for fn, args in ((float_text.shortest_texts, (x,)), (float_text.fixed_texts, (x, digits)),
                     (float_text.general_texts, (x, digits)),
                     (float_text.fixed_rows, (np.stack([x, -x]), digits))):
        (ka, a), (kj, j) = _both(fn, *args)
        assert ka == kj == "ok", (a, j)
        for u, v in zip(a if isinstance(a, tuple) else (a,), j if isinstance(j, tuple)
                        else (j,), strict=True):
            assert np.array_equal(u, v)
    text, start, length = float_text.shortest_texts(x)
    (_, a), (_, j) = _both(decimal_text.parse_floats, text, start, length)
    assert np.array_equal(a[0], j[0], equal_nan=True) and np.array_equal(a[1], j[1])
    assert np.array_equal(a[0], x, equal_nan=True)


def _files(folder: Path) -> dict[str, bytes]:
    """Every output file of the workload that is the same on each run (the mesh frames,
    skeletons and tables; not the run's provenance, times or report)."""
    keep = {".obj", ".ply", ".bvh", ".csv"}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.suffix in keep}


@needs_build
def test_the_workload_writes_the_same_bytes_built_or_jit(tmp_path) -> None:
    """The workload the build records its signatures from (OBJ, PLY of each encoding, BVH,
    number formatting, the demo's edit) writes the same bytes both ways, and the built run
    called every built kernel ahead of time."""
    from kinesync.tools.kernels import workload

    out = {}
    for jit in (False, True):
        d = tmp_path / ("jit" if jit else "aot")
        (d / "obj").mkdir(parents=True)
        (d / "rest").mkdir()
        before = kernel.jit_calls()
        if jit:
            with kernel.jit_only():
                workload(d / "obj", "obj")
                workload(d / "rest", "rest")
        else:
            workload(d / "obj", "obj")
            workload(d / "rest", "rest")
            after = kernel.jit_calls()
            built = {name for name, n in after.items() if n != before.get(name, 0)}
            # the general paths the workload provokes on purpose (a NaN vertex) may take
            # argument types of their own; every other call ran ahead of time
            assert built <= {"obj._vertex_end"}, built
        out[jit] = _files(d)
    assert len(out[False]) > 20 and out[False].keys() == out[True].keys()
    differ = [name for name in out[False] if out[False][name] != out[True][name]]
    assert not differ


#: two mesh-only performers; the relations turn B to fit (as bench/edit_mesh.py's scene)
_OBJ_SCENE = {
    "scene": {"up": "y", "output_fps": 25},
    "performers": [{"name": n, "mesh": f"{n}/f_%03d.obj", "fps": 25, "units": "m",
                    "keyframes": [0, 3, 6]} for n in "AB"],
    "relations": [{"keyframe": 2, "offset": [1.5, 0.0, 0.0]},
                  {"keyframe": 3, "offset": [1.2, 0.0, 0.3]}],
}


@needs_build
def test_an_edit_with_the_build_never_imports_numba(tmp_path) -> None:
    """The demo (BVH takes, a PLY 3D video, CSV and BVH writers) and a two-performer OBJ
    scene that B is turned to fit: each edit, in a fresh process, runs on the build alone
    and never loads numba."""
    rng = np.random.default_rng(3)
    for name, x0 in (("A", -2.0), ("B", 1.0)):
        d = tmp_path / "obj" / name
        d.mkdir(parents=True)
        for i in range(7):
            v = rng.normal(size=(40, 3)) * 0.2 + [x0 + 0.04 * i, 1.0, 0.01 * i * i]
            text = "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v)
            (d / f"f_{i:03d}.obj").write_text(
                "# kinesync\no body\n" + text + "vn 0 1 0\n" + "f 1 2 3\n" * 5)
    (tmp_path / "obj" / "scene.toml").write_text(tomlkit.dumps(_OBJ_SCENE))
    code = f"""
import sys
from pathlib import Path
from kinesync.cli import main
from kinesync.io import kernel
from kinesync.tools.demo import make_demo
root = Path({str(tmp_path)!r})
scene = make_demo(root / "demo")
assert main(["edit", str(scene), "--out", str(root / "r1"), "--no-report"]) == 0
assert main(["edit", str(root / "obj" / "scene.toml"), "--out", str(root / "r2"),
             "--no-report"]) == 0
assert (root / "r2").is_dir()
print(kernel.backend(), kernel.jit_calls(), "numba" in sys.modules)
sys.exit(1 if "numba" in sys.modules or kernel.jit_calls() else 0)
"""
    env = dict(os.environ, **{kernel.MODE_ENV: "aot"})  # the build, or an error
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=tempfile.gettempdir(), timeout=300, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
