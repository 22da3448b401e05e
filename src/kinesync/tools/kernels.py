"""kinesync's file kernels built ahead of time (``kinesync kernels --build``), and how they
run in this process (``kinesync kernels``). The loader is ``kinesync.io.kernel``.

The build:

1. runs :func:`workload` under numba's JIT: tiny inputs through the public mesh, BVH and
   text APIs, the calls the pipeline makes. Each kernel records the argument types it is
   called with from Python;
2. compiles each kernel in each recorded signature with ``numba.pycc`` into an extension
   of its own, for this machine's CPU (``target_cpu = "host"``, as the JIT compiles), with
   the JIT kernels' options (:func:`_patch_flags`: the GIL released, numpy's error model,
   no bounds checks). One module per kernel, as the JIT links them: in one shared module
   LLVM inlined less of the helpers that several kernels call, and the OBJ translate ran
   3x slower there;
3. writes ``manifest.json`` (the modules, their argument types, the digest of the sources
   and the CPU: :func:`kinesync.io.kernel.source_digest`), swaps the new folder in for
   :data:`kinesync.io.kernel.AOT_DIR`, and checks in a fresh process that it loads.

A process compares the digest before it uses the build, and falls back to the JIT where it
differs, so an edited kernel never runs stale code. ``scripts/setup.sh`` runs the build when
it is not current: 20-30 s on two cores with numba's cache warm, 45-60 s on a fresh clone,
where the workload compiles under the JIT first (which fills numba's cache for the tests).
Without a C compiler or setuptools the build fails with a message and the JIT remains.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.io import kernel

__all__ = ["BuildError", "build", "current", "status", "workload"]

#: a tiny OBJ with what the fast paths meet: mtllib, groups, normals, UVs, faces
_OBJ = (
    "# warm\nmtllib none.mtl\no body\n"
    "v 0.125 1.5 -2.25\nv 1.0 2.0 3.0\nv -0.5 0.25 1e-3\nv 2 3 4\n"
    "vn 0 1 0\nvn 0.6 0.8 0\nvt 0.5 0.5\n"
    "usemtl skin\nf 1/1/1 2/1/2 3/1/1\nf 1 3 4 2\n"
)
PARTS = ("obj", "rest")


class BuildError(kernel.KernelsError):
    """The build cannot be made here (no C compiler, no setuptools) or did not load."""


def _workload_obj(tmp: Path) -> None:
    """OBJ: the root track (fast and general paths), translate and turn with and without the
    track's tail, the whole-mesh and vertex reads."""
    from kinesync.errors import InputError
    from kinesync.io import meshseq
    from kinesync.io.mesh import read_mesh, read_vertices, translate_frame

    frames = []
    for i, text in enumerate((_OBJ, _OBJ.replace("\n", "\r\n"),
                              _OBJ.replace("1e-3", "0.001").replace("vn", "# vn"))):
        p = tmp / f"f_{i}.obj"
        p.write_bytes(text.encode())
        frames.append(p)
    track = meshseq.read_track(frames, jobs=1)
    bad = tmp / "nan.obj"  # the track's general path, which names the bad vertex
    bad.write_bytes(b"v 0 0 0\nv nan 1 2\nf 1 2 2\n")
    try:
        meshseq.read_track([bad], jobs=1)
    except InputError:
        pass
    for i, p in enumerate(frames):
        read_mesh(p)
        read_vertices(p)
        for yaw in (0.0, 0.3):
            for off in ((0.1, 0.0, 0.25), (0.1, -0.02, 0.25)):
                translate_frame(p, tmp / f"out_{i}_{yaw}_{off[1]}.obj", off, yaw, 1,
                                tail=track.tails[i])
                translate_frame(p, tmp / f"whole_{i}_{yaw}_{off[1]}.obj", off, yaw, 2)


def _workload_rest(tmp: Path) -> None:
    """PLY of each encoding, number formatting, and the demo's edit (BVH read, FK, BVH and
    CSV writers, a PLY 3D video)."""
    from kinesync import edit
    from kinesync.io import float_text, meshseq
    from kinesync.io.mesh import MeshData, read_mesh, translate_frame, write_mesh
    from kinesync.tools.demo import make_demo

    v = np.array([[0.125, 1.5, -2.25], [1.0, 2.0, 3.0], [-0.5, 0.25, 0.001]])
    mesh = MeshData(v, np.array([[0, 1, 2]], np.int32), np.full((3, 3), 0.5), None)
    for enc in ("ply_ascii", "ply_binary_little_endian", "ply_binary_big_endian"):
        p = tmp / f"m_{enc}.ply"
        write_mesh(p, mesh, enc)
        meshseq.read_track([p], jobs=1)
        read_mesh(p)
        for yaw in (0.0, 0.3):
            translate_frame(p, tmp / f"o_{enc}_{yaw}.ply", (0.1, -0.02, 0.25), yaw, 1)
    x = np.array([0.1, -2.5, 1e-7, 3.0e20, 123456.789])
    float_text.shortest_texts(x)
    float_text.fixed_texts(x, 6)
    float_text.general_texts(x, 9)
    float_text.fixed_rows(np.stack([x, x]), 6)
    scene = make_demo(tmp / "demo")
    edit(scene, tmp / "result", report=False)


def workload(tmp: Path, part: str) -> None:
    """Push tiny inputs through the calls the pipeline makes (``part``: ``obj`` or
    ``rest``), writing into the folder ``tmp``: what the build records its signatures
    from, and what ``scripts/warm_kernels.py`` compiles into numba's cache."""
    {"obj": _workload_obj, "rest": _workload_rest}[part](Path(tmp))


def _spec(t: Any) -> list | None:
    """The manifest's form of a numba argument type (``kernel._checker`` reads it), or
    None for a type the build does not export (the JIT takes such calls)."""
    from numba.core import types
    from numba.np.numpy_support import as_dtype

    if isinstance(t, types.Array):
        if not t.aligned or t.layout not in ("C", "F", "A"):
            return None
        return ["array", as_dtype(t.dtype).str, t.ndim, t.layout, bool(t.mutable)]
    if t == types.int64:
        return ["int64"]
    if t == types.float64:
        return ["float64"]
    if t == types.boolean:
        return ["bool"]
    if isinstance(t, (types.Integer, types.Float)):
        return ["scalar", as_dtype(t).str]
    if isinstance(t, types.BaseTuple):
        items = [_spec(x) for x in t.types]  # type: ignore[attr-defined]  # Tuple, UniTuple
        return None if any(i is None for i in items) else ["tuple", items]
    return None


def _quiet_part(part: str) -> None:
    """One part of the workload under the JIT in a temporary folder, its output dropped (in
    a worker process it fills numba's cache; in the build's own, it records)."""
    with (tempfile.TemporaryDirectory(prefix="kinesync_aot_") as d, kernel.jit_only(),
          contextlib.redirect_stdout(io.StringIO())):
        workload(Path(d), part)


def _record(jobs: int) -> dict:
    """Run the workload under the JIT; every kernel's Python-call signatures. With more
    than one job the two parts first compile into numba's cache in parallel processes, so
    the recording run only loads them."""
    if jobs > 1:
        pool = multiprocessing.get_context("spawn").Pool(len(PARTS))
        try:
            pool.map(_quiet_part, PARTS)
        finally:
            _close(pool)
    kernel._RECORD = {}
    try:
        for part in PARTS:
            _quiet_part(part)
        return kernel._RECORD
    finally:
        kernel._RECORD = None


def _patch_flags() -> None:
    """Compile pycc's exports with the options of kinesync's JIT kernels (``nogil``,
    ``error_model="numpy"``, ``boundscheck=False``): pycc builds one ``Flags()`` and takes
    no options, so its module's ``Flags`` is replaced by a subclass with these defaults."""
    import numba.pycc.compiler as pycc_compiler
    from numba.core.compiler import Flags

    class KernelFlags(Flags):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            # numba's typed options (Option descriptors) take plain values
            self.release_gil = True  # type: ignore[assignment]
            self.error_model = "numpy"  # type: ignore[assignment]
            self.boundscheck = False  # type: ignore[assignment]

    pycc_compiler.Flags = KernelFlags  # type: ignore[misc]


#: the name numba's C runtime is compiled under, once per build (:func:`_runtime_objects`)
RUNTIME = "kinesync_kernel_runtime"


def _runtime_objects(folder: Path) -> list[str]:
    """numba's C runtime for pycc extensions (``modulemixin.c`` with its helper library and
    NRT), compiled once for every module of the build. pycc compiles it again for each
    module (2-3 s of gcc each) under the module's name, which only its init function
    carries; each module links its own copy, so nothing is shared at run time."""
    from numba.pycc import CC

    return list(CC(RUNTIME)._compile_mixins(str(folder)))


def _compile_one(job: tuple[str, str, Any, str, list[str]]) -> str:
    """Compile one kernel in one signature into the extension ``module`` (its function:
    ``run``) in ``folder``; in a forked worker, which has the parent's compiled kernels."""
    name, module, sig, folder, runtime = job
    from numba.pycc import CC

    _patch_flags()
    cc = CC(module)
    cc.target_cpu = "host"  # the CPU the JIT compiles for: the build stays on this machine
    cc.output_dir = folder
    cc._init_function = f"pycc_init_{RUNTIME}"  # the runtime compiled once (above)
    cc._compile_mixins = lambda build_dir: list(runtime)  # type: ignore[method-assign]
    cc.export("run", sig)(kernel.kernels()[name].py_func)
    cc.compile()
    return module


def _close(pool: Any) -> None:
    """End a worker pool: its workers exit on their own once the work is done (a pool's
    ``terminate`` sends them SIGTERM, which a worker forked from ``kinesync`` reports as
    an interruption); on an error they are terminated."""
    if sys.exc_info()[0] is None:
        pool.close()
    else:
        pool.terminate()
    pool.join()


def _can_build() -> None:
    if shutil.which(os.environ.get("CC", "cc")) is None:
        raise BuildError("no C compiler (cc): kinesync's kernels run under numba's JIT; "
                         "install gcc to build them")
    if importlib.util.find_spec("setuptools") is None:
        raise BuildError("setuptools is not installed (numba.pycc drives the compiler with "
                         "it): kinesync's kernels run under numba's JIT; pip install "
                         "setuptools to build them")


def build(jobs: int | None = None, say: Callable[[str], None] = print) -> dict:
    """Build the kernels ahead of time into :data:`kinesync.io.kernel.AOT_DIR` (replacing
    any build there) with ``jobs`` processes (default: every core); ``say`` gets a line per
    step. Returns the manifest. Raises :class:`BuildError` where it cannot be made here."""
    _can_build()
    jobs = max(1, jobs or os.cpu_count() or 1)
    digest = kernel.source_digest()
    t0 = time.perf_counter()
    recorded = _record(jobs)
    t1 = time.perf_counter()
    import numba

    kernels = kernel.kernels()
    exports: dict[str, list] = {}
    work = []
    skipped = []
    parent = kernel.AOT_DIR.parent
    _remove_leftovers(parent)
    staging = Path(tempfile.mkdtemp(prefix="aot.new-", dir=parent))
    try:
        (staging / "runtime").mkdir()
        runtime = _runtime_objects(staging / "runtime")
        for name in sorted(recorded):
            for i, argtypes in enumerate(sorted(recorded[name], key=str)):
                specs = [_spec(t) for t in argtypes]
                if any(s is None for s in specs):
                    skipped.append(f"{name}{argtypes}")
                    continue
                # the digest in the name: a process that read another build's manifest
                # cannot import this build's modules (it falls back to the JIT)
                module = f"{name.replace('.', '__')}__{i}_{digest[:12]}"
                sig = kernels[name].jit.overloads[argtypes].signature
                work.append((name, module, sig, str(staging), runtime))
                exports.setdefault(name, []).append([module, specs])
        work.sort(key=lambda w: -len(str(w[2])))  # the big kernels first
        if jobs > 1 and threading.active_count() == 1:  # fork only a single thread
            pool = multiprocessing.get_context("fork").Pool(min(jobs, len(work)))
            try:
                for done, module in enumerate(pool.imap_unordered(_compile_one, work), 1):
                    say(f"  [{done}/{len(work)}] {module}")
            finally:
                _close(pool)
        else:
            for done, job in enumerate(work, 1):
                say(f"  [{done}/{len(work)}] {_compile_one(job)}")
        if kernel.source_digest() != digest:
            raise BuildError("the kernel sources changed during the build; build again")
        shutil.rmtree(staging / "runtime")
        manifest = {"digest": digest, "numba": str(numba.__version__),
                    "built": time.strftime("%Y-%m-%d %H:%M:%S"), "exports": exports}
        (staging / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n",
                                               encoding="utf-8")
        # swap the folders: a process that reads the manifest between the two renames
        # finds none and uses the JIT
        old = parent / f"aot.old-{os.getpid()}"
        if kernel.AOT_DIR.exists():
            os.replace(kernel.AOT_DIR, old)
        os.replace(staging, kernel.AOT_DIR)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for s in skipped:
        say(f"  left to the JIT (argument types the build does not export): {s}")
    _verify()
    n = sum(len(v) for v in exports.values())
    say(f"kinesync kernels built ahead of time: {len(exports)} kernels, {n} signatures, "
        f"in {time.perf_counter() - t0:.0f} s (workload {t1 - t0:.0f} s, {jobs} "
        f"process{'es' if jobs > 1 else ''})")
    return manifest


def _remove_leftovers(parent: Path, age_s: float = 3600.0) -> None:
    """Folders a killed build left beside the build: the old build it was replacing
    (``aot.old-*``), and staging folders (``aot.new-*``) not touched for ``age_s`` (a build
    running now keeps writing into its own)."""
    now = time.time()
    for d in parent.glob("aot.old-*"):
        shutil.rmtree(d, ignore_errors=True)
    for d in parent.glob("aot.new-*"):
        try:
            if now - d.stat().st_mtime > age_s:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def _verify() -> None:
    """Load the build in a fresh process as kinesync would (``KINESYNC_KERNELS=aot``): the
    manifest must match the sources, every module it names must import, and numba must
    stay unloaded."""
    code = ("import importlib, sys; from kinesync.io import kernel, obj, ply, bvh\n"
            "for k in kernel.kernels().values():\n"
            "    for module, _, _ in k._aot:\n"
            "        importlib.import_module('kinesync.io.aot.' + module).run\n"
            "print(kernel.backend()); sys.exit('numba' in sys.modules)")
    env = dict(os.environ, **{kernel.MODE_ENV: "aot"})
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"the build does not load: {(r.stdout + r.stderr).strip()}")


def _manifest() -> dict | None:
    try:
        return dict(json.loads((kernel.AOT_DIR / "manifest.json").read_text("utf-8")))
    except (OSError, ValueError):
        return None


def current() -> bool:
    """Whether the installed build was made from these sources on this CPU."""
    meta = _manifest()
    return meta is not None and meta.get("digest") == kernel.source_digest()


def status() -> dict:
    """How this process runs the kernels, and what is built: ``backend`` (the line of
    :func:`kinesync.io.kernel.backend`), ``current``, ``folder``, and of the build found
    there ``built``, ``numba``, ``kernels``, ``modules`` and ``bytes``."""
    meta = _manifest()
    out: dict[str, Any] = {"backend": kernel.backend(), "current": current(),
                           "folder": str(kernel.AOT_DIR)}
    if meta is not None:
        files = list(kernel.AOT_DIR.glob("*.so")) + list(kernel.AOT_DIR.glob("*.pyd"))
        out.update(built=meta.get("built"), numba=meta.get("numba"),
                   kernels=len(meta.get("exports", {})),
                   modules=sum(len(v) for v in meta.get("exports", {}).values()),
                   bytes=sum(f.stat().st_size for f in files))
    return out
