"""Build kinesync's kernels ahead of time: one CPython extension, ``kinesync/io/_kernels_aot``,
with every kernel in every signature that kinesync calls it with, so that a command loads
machine code in a millisecond instead of importing numba (``kinesync/io/kernel.py``).

1. The kernels run on a few tiny inputs through the public mesh, BVH and text APIs (the
   workload of ``scripts/warm_kernels.py``: the calls the pipeline makes) under numba's JIT,
   and each kernel records the argument types it is called with from Python.
2. ``numba.pycc`` compiles each kernel once per recorded signature, for this machine's CPU
   (``target_cpu = "host"``, as the JIT compiles) and with the JIT kernels' options: the GIL
   released, numpy's error model, no bounds checks. (pycc takes no options: they are set on
   the ``Flags`` class it compiles with.)
3. The extension and ``_kernels_aot.json`` (the exported names, their argument types, the
   digest of the sources: :func:`kinesync.io.kernel.source_digest`) replace the old ones
   atomically, the manifest last. A process checks the digest before loading the build and
   falls back to the JIT where it differs, so an edited kernel never runs stale code.

Run by ``scripts/setup.sh`` when the digest changed (25-60 s on two cores: the workload
compiles under the JIT first where numba's cache is cold); without
a C compiler it fails and kinesync runs every kernel under the JIT, as before.

    python scripts/build_kernels.py            # build unless the build is current
    python scripts/build_kernels.py --force    # build anyway
    python scripts/build_kernels.py --check    # exit 1 unless the build is current
"""

from __future__ import annotations

import argparse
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
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _spec(t) -> list | None:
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
        items = [_spec(x) for x in t.types]
        return None if any(i is None for i in items) else ["tuple", items]
    return None


def _warm_part(part: str) -> None:
    """One part of the workload under the JIT (a forked worker: fills numba's cache)."""
    import warm_kernels

    with tempfile.TemporaryDirectory(prefix="kinesync_aot_") as d:
        with contextlib.redirect_stdout(io.StringIO()):
            (warm_kernels._obj if part == "obj" else warm_kernels._rest)(Path(d))


def _record(jobs: int) -> dict:
    """Run the workload under the JIT; every kernel's Python-call signatures. With more
    than one job the two parts are compiled into numba's cache first, in parallel, so the
    recording run only loads them."""
    sys.path.insert(0, str(HERE))
    import warm_kernels

    from kinesync.io import kernel

    if jobs > 1:
        with multiprocessing.get_context("fork").Pool(2) as pool:
            pool.map(_warm_part, ("obj", "rest"))
    kernel._RECORD = {}
    with tempfile.TemporaryDirectory(prefix="kinesync_aot_") as d:
        for part, run in (("obj", warm_kernels._obj), ("rest", warm_kernels._rest)):
            (Path(d) / part).mkdir()
            with contextlib.redirect_stdout(io.StringIO()):  # the demo's tables
                run(Path(d) / part)
    recorded, kernel._RECORD = kernel._RECORD, None
    return recorded


def _patch_flags() -> None:
    """Compile pycc's exports with the options of kinesync's JIT kernels (``nogil``,
    ``error_model="numpy"``, ``boundscheck=False``): pycc builds one ``Flags()`` and takes
    no options, so its module's ``Flags`` is replaced by a subclass with these defaults."""
    import numba.pycc.compiler as pycc_compiler
    from numba.core.compiler import Flags

    class KernelFlags(Flags):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True
            self.error_model = "numpy"
            self.boundscheck = False

    pycc_compiler.Flags = KernelFlags  # type: ignore[misc]


#: the name the shared C runtime objects are compiled under (:func:`_runtime_objects`)
RUNTIME = "kinesync_kernel_runtime"


def _runtime_objects(folder: Path) -> list[str]:
    """numba's C runtime for pycc extensions (``modulemixin.c`` with the helper library and
    NRT), compiled once for every module of the build: pycc compiles it again for each
    module (2-3 s of gcc each), under a name of the module's own that only its init
    function carries. Each module links its own copy, so nothing is shared at run time."""
    from numba.pycc import CC

    return list(CC(RUNTIME)._compile_mixins(str(folder)))


def _compile_one(job: tuple[str, str, object, str, list[str]]) -> str:
    """Compile one kernel in one signature into the extension ``module`` (its function:
    ``run``) in ``folder``; runs in a forked worker, which has the parent's kernels."""
    name, module, sig, folder, runtime = job
    from numba.pycc import CC

    from kinesync.io import kernel

    _patch_flags()
    cc = CC(module)
    cc.target_cpu = "host"  # the CPU the JIT compiles for: the build stays on this machine
    cc.output_dir = folder
    # the runtime compiled once (_runtime_objects): its init function, not this module's
    cc._init_function = f"pycc_init_{RUNTIME}"
    cc._compile_mixins = lambda build_dir: list(runtime)  # type: ignore[method-assign]
    cc.export("run", sig)(kernel.kernels()[name].py_func)
    cc.compile()
    return module


def build(jobs: int) -> int:
    """Record, compile (``jobs`` processes) and install the build; 0 when it loads."""
    from kinesync.io import kernel

    digest = kernel.source_digest()
    t0 = time.perf_counter()
    recorded = _record(jobs)
    t1 = time.perf_counter()
    kernels = kernel.kernels()
    exports: dict[str, list] = {}
    work = []
    skipped = []
    staging = Path(tempfile.mkdtemp(prefix="aot.new-", dir=kernel.AOT_DIR.parent))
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
                work.append((name, module, kernels[name].jit.overloads[argtypes].signature,
                             str(staging), runtime))
                exports.setdefault(name, []).append([module, specs])
        # one extension per kernel and signature, as the JIT links each kernel on its own:
        # in one shared module LLVM stops inlining the helpers that several kernels call
        # (the OBJ translate ran 3x slower there)
        work.sort(key=lambda w: -len(str(w[2])))  # the big kernels first
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(max(1, min(jobs, len(work)))) as pool:
            for done, module in enumerate(pool.imap_unordered(_compile_one, work), 1):
                print(f"  [{done}/{len(work)}] {module}", flush=True)
        if kernel.source_digest() != digest:
            print("error: the kernel sources changed during the build; run it again",
                  file=sys.stderr)
            return 1
        shutil.rmtree(staging / "runtime")
        (staging / "manifest.json").write_text(json.dumps({
            "digest": digest, "numba": _numba_version(),
            "built": time.strftime("%Y-%m-%d %H:%M:%S"), "exports": exports}, indent=1)
            + "\n", encoding="utf-8")
        # swap the folders: a process that reads the manifest between the two renames
        # finds none and uses the JIT
        old = kernel.AOT_DIR.with_name(f"aot.old-{os.getpid()}")
        if kernel.AOT_DIR.exists():
            os.replace(kernel.AOT_DIR, old)
        os.replace(staging, kernel.AOT_DIR)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for s in skipped:
        print(f"  left to the JIT (argument types the build does not export): {s}")
    status = _verify()
    n = sum(len(v) for v in exports.values())
    print(f"kinesync kernels built ahead of time: {len(exports)} kernels, {n} signatures, "
          f"in {time.perf_counter() - t0:.0f} s (workload {t1 - t0:.0f} s, {jobs} jobs)")
    return status


def _numba_version() -> str:
    import numba

    return str(numba.__version__)


def _verify() -> int:
    """Load the build in a fresh process as kinesync would (``KINESYNC_KERNELS=aot``)."""
    code = ("import sys; from kinesync.io import kernel, obj, ply, bvh; "
            "print(kernel.backend()); sys.exit('numba' in sys.modules)")
    env = dict(os.environ, KINESYNC_KERNELS="aot")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        print(f"error: the build does not load: {r.stdout}{r.stderr}", file=sys.stderr)
        return 1
    return 0


def current() -> bool:
    """Whether the installed build was made from these sources."""
    from kinesync.io import kernel

    try:
        meta = json.loads((kernel.AOT_DIR / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return bool(meta.get("digest") == kernel.source_digest())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="build even when current")
    ap.add_argument("--check", action="store_true", help="exit 1 unless the build is current")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="compile processes (default: every core)")
    args = ap.parse_args(argv)
    os.environ["KINESYNC_KERNELS"] = "jit"  # before kinesync.io.kernel is imported
    if args.check:
        return 0 if current() else 1
    if current() and not args.force:
        print("kinesync kernels: the ahead-of-time build is current")
        return 0
    if shutil.which(os.environ.get("CC", "cc")) is None:
        print("warning: no C compiler: kinesync's kernels will run under numba's JIT",
              file=sys.stderr)
        return 1
    if importlib.util.find_spec("setuptools") is None:  # numba.pycc's compiler driver
        print("warning: setuptools is not installed (numba.pycc needs it): kinesync's "
              "kernels will run under numba's JIT", file=sys.stderr)
        return 1
    return build(args.jobs)


if __name__ == "__main__":
    raise SystemExit(main())
