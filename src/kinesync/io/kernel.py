"""kinesync's file kernels: built ahead of time where a build matches, else numba's JIT.

A kernel (``@kernel``) is a :class:`Kernel`: a plain Python function written for numba, and
two ways to run it.

- **Ahead of time.** ``kinesync kernels --build`` (:mod:`kinesync.tools.kernels`, run by
  ``scripts/setup.sh``) compiles every kernel, in each signature that kinesync calls it
  with, into a CPython extension of its own (``numba.pycc``) in :data:`AOT_DIR`, with
  ``manifest.json``: the modules, their argument types, and the digest of the sources and
  the machine they were built for (:func:`source_digest`). A kernel's module is imported
  on its first call, in about a millisecond and without numba: numba's import and first
  dispatch were 0.2-0.3 s of every command's serial start
  (``docs/decisions/mesh-edit-pipeline.md``, "Seventh stop"). A call whose arguments match
  an export's types exactly (dtype, dimensions, layout, writable where the kernel writes;
  :func:`_checker`) runs it; the exports release the GIL as the JIT kernels do.
- **Just in time**, for every other call: no build (no C compiler), a build older than the
  sources or made on another CPU (the digest differs), ``KINESYNC_KERNELS=jit``, arguments
  of another type, or inside :func:`jit_only`. numba is imported then, on first use. The
  machine code is cached beside the sources (``__pycache__``) and recompiled when any kernel
  module changes: numba's cache checks only the file that defines a kernel (its modification
  time and size), while our kernels inline helpers of other modules
  (``float_text.write_shortest`` into ``obj._fast_turn``), so a changed helper used to leave
  its callers' cached code stale. Every kernel gets one cache stamp over all of
  :data:`KERNEL_MODULES` (set on numba's cache object, ``Dispatcher._cache._cache_file``:
  numba 0.68 has no public hook for it). Cached machine code is loaded without numba's
  registry refresh (:func:`_lean_cache_load`).

Kernels call one another through the same objects: numba types a :class:`Kernel` as its
dispatcher (``_numba_type_``) and inlines it where ``inline=True`` (``targetoptions``,
``py_func``). :func:`backend` says which way this process runs them.

It also holds the kernels' primitives, numba intrinsics each a few LLVM instructions:
:data:`borrow` (an argument array without its owner, so no atomic reference count per
iteration), :data:`load8` / :data:`store8` (eight bytes in one unaligned load or store) and
:data:`low_zero_bits` (``tzcnt``). Hand-written: numba has no public form of any of them.
They are :class:`Intrinsic` objects, made numba intrinsics when numba first types them.
:func:`copy_short` copies the short runs between rewritten numbers with them.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import hashlib
import importlib
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.errors import KinesyncError

__all__ = ["AOT_DIR", "KERNEL_MODULES", "LITTLE_ENDIAN", "MODE_ENV", "Intrinsic", "Kernel",
           "KernelsError", "backend", "borrow", "copy_short", "inline_kernel", "intrinsic",
           "jit_calls", "jit_only", "kernel", "kernels", "load8", "low_zero_bits",
           "source_digest", "source_stamp", "store8"]

#: the byte order :func:`load8` assumes for word-at-a-time scans (x86-64, ARM64)
LITTLE_ENDIAN = sys.byteorder == "little"

#: the modules of ``kinesync/io`` whose kernels call one another's helpers
KERNEL_MODULES = ("bvh.py", "decimal_text.py", "float_text.py", "kernel.py", "obj.py", "ply.py")
#: ``auto`` (the ahead-of-time build where it matches, else the JIT), ``jit`` (never the
#: build) or ``aot`` (the build required: an error at import if it is missing or stale)
MODE_ENV = "KINESYNC_KERNELS"
_HERE = Path(__file__).resolve().parent
#: where ``kinesync kernels --build`` puts the ahead-of-time build: one extension module
#: per kernel and signature (a namespace package, ``kinesync.io.aot``) and manifest.json
AOT_DIR = _HERE / "aot"
_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False,
                            "error_model": "numpy"}


def source_stamp() -> tuple[tuple[str, float, int], ...]:
    """(name, modification time, size) of every kernel module: the JIT cache's stamp."""
    out = []
    for name in KERNEL_MODULES:
        st = os.stat(_HERE / name)
        out.append((name, st.st_mtime, st.st_size))
    return tuple(out)


def _cpu() -> bytes:
    """The CPU's model and instruction-set flags (the first processor of /proc/cpuinfo,
    Linux; else the platform's name): the build is compiled for this CPU's instructions,
    and a process on another CPU (a cluster worker sharing the checkout) must not run it."""
    try:
        with open("/proc/cpuinfo", "rb") as f:
            head = f.read(16384).split(b"\n\n", 1)[0]
    except OSError:
        import platform

        return f"{platform.machine()} {platform.processor()}".encode()
    keep = (b"model name", b"flags", b"Features", b"CPU implementer", b"CPU part")
    return b"\n".join(line for line in head.splitlines() if line.startswith(keep))


def source_digest() -> str:
    """SHA-256 of every kernel module's text, with the Python, numpy and CPU it is built
    for (:func:`_cpu`): what an ahead-of-time build must match to be used (a checkout, an
    edit, an upgrade or another machine changes it; modification times do not)."""
    h = hashlib.sha256(f"{sys.version_info[:2]} {np.__version__} {sys.platform} "
                       f"{os.uname().machine}\n".encode() + _cpu() + b"\n")
    for name in KERNEL_MODULES:
        h.update(name.encode() + b"\0" + (_HERE / name).read_bytes() + b"\0")
    return h.hexdigest()


_STAMP = source_stamp()


class KernelsError(KinesyncError, RuntimeError):
    """The kernels cannot run the way asked (:data:`MODE_ENV`) or cannot be built here: a
    message for the user, not a bug."""


def _load_build() -> tuple[dict[str, list], str]:
    """The ahead-of-time exports by kernel name (``[(module, argument specs)]``), and a line
    saying which way kernels run."""
    mode = os.environ.get(MODE_ENV, "auto").strip().lower() or "auto"
    if mode not in ("auto", "jit", "aot"):
        raise KernelsError(f"{MODE_ENV}={mode!r}: use auto, jit or aot")
    if mode == "jit":
        return {}, f"jit ({MODE_ENV}=jit)"
    manifest = AOT_DIR / "manifest.json"
    why = ""
    try:
        meta = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        why = "not built (kinesync kernels --build)"
    except (OSError, ValueError) as exc:
        why = f"unreadable ({manifest}: {exc})"
    else:
        if meta.get("digest") != source_digest():
            why = "built from other sources (kinesync kernels --build)"
        else:
            exports = meta["exports"]
            return exports, f"aot ({len(exports)} kernels built ahead of time)"
    if mode == "aot":
        raise KernelsError(f"{MODE_ENV}=aot but the ahead-of-time kernels are {why}")
    return {}, f"jit (ahead-of-time kernels {why})"


_EXPORTS, _BACKEND = _load_build()
_KERNELS: dict[str, Kernel] = {}
_AOT_ON = True  # False inside jit_only()
#: calls that ran under the JIT, by kernel name (:func:`jit_calls`)
_JIT_CALLS: collections.Counter[str] = collections.Counter()
#: while not None: every argument type a kernel is called with from Python, by kernel name
#: (``kinesync.tools.kernels`` records the signatures to build)
_RECORD: dict[str, set] | None = None


def backend() -> str:
    """Which way this process runs kinesync's kernels, and why: ``aot (...)`` or
    ``jit (...)``."""
    return _BACKEND


@contextlib.contextmanager
def jit_only() -> Iterator[None]:
    """Run every kernel under numba's JIT while inside (tests compare the two ways; not
    thread-safe: it switches the whole process)."""
    global _AOT_ON
    before, _AOT_ON = _AOT_ON, False
    try:
        yield
    finally:
        _AOT_ON = before


def jit_calls() -> dict[str, int]:
    """How many calls of each kernel ran under numba's JIT in this process so far (calls
    from Python; with a current build, those whose argument types it was not built for)."""
    return dict(_JIT_CALLS)


def kernels() -> dict[str, Kernel]:
    """Every kernel defined so far, by name (``module.function``)."""
    return dict(_KERNELS)


def _checker(spec: list) -> Callable[[Any], bool] | None:
    """A test of one argument against the type an export was built for (the manifest's
    form of a numba type), or None for a type it cannot test.

    The exports' wrappers unbox an array by its data pointer and shape and do not check its
    dtype, so the test must be exact: the same dtype and dimensions, contiguous where the
    build assumed it, writable where the kernel writes."""
    kind = spec[0]
    if kind == "array":
        _, dt, ndim, layout, mutable = spec
        def check(x: Any) -> bool:
            if type(x) is not np.ndarray or x.ndim != ndim or x.dtype.str != dt:
                return False
            f = x.flags
            return (f.aligned and (not mutable or f.writeable)
                    and (layout == "A" or (f.c_contiguous if layout == "C" else f.f_contiguous)))
        return check
    if kind == "int64":
        return lambda x: ((type(x) is int and -2**63 <= x < 2**63)
                          or type(x) is np.int64)
    if kind == "float64":
        return lambda x: type(x) is float or type(x) is np.float64
    if kind == "bool":
        return lambda x: type(x) is bool or type(x) is np.bool_
    if kind == "scalar":  # another numpy scalar type, by its dtype
        t = np.dtype(spec[1]).type
        return lambda x: type(x) is t
    if kind == "tuple":
        items = [_checker(s) for s in spec[1]]
        if any(c is None for c in items):
            return None
        n = len(items)
        return lambda x: (type(x) is tuple and len(x) == n
                          and all(c(v) for c, v in zip(items, x, strict=True)))  # type: ignore[misc]
    return None


class Kernel:
    """One kernel: :meth:`__call__` runs the ahead-of-time export whose argument types
    match, else numba's dispatcher (:attr:`jit`, made on first use)."""

    def __init__(self, fn: Callable, inline: bool) -> None:
        functools.update_wrapper(self, fn)
        self.py_func = fn
        self.name = f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__qualname__}"
        self.inline = inline
        self._jit: Any = None
        built = []
        for module, specs in _EXPORTS.get(self.name, ()):
            checks = [_checker(s) for s in specs]
            if all(c is not None for c in checks):
                built.append([module, tuple(checks), None])
        #: [module name, argument checks, its function once imported (False: it did not
        #: load)] per export
        self._aot: list = built
        _KERNELS[self.name] = self

    def _export(self, args: tuple) -> Any:
        """The ahead-of-time export built for the types of ``args`` (imported on its first
        call), or None."""
        n = len(args)
        for entry in self._aot:
            module, checks, fn = entry
            if fn is False or len(checks) != n:
                continue
            if all(c(a) for c, a in zip(checks, args, strict=True)):
                if fn is None:
                    try:
                        fn = entry[2] = importlib.import_module(
                            f"{__package__}.aot.{module}").run
                    except (ImportError, AttributeError):  # a build replaced meanwhile
                        entry[2] = False  # never again; threads may race here, harmlessly
                        return None
                return fn
        return None

    def __call__(self, *args: Any) -> Any:
        export = self._export(args) if _AOT_ON else None
        if export is not None:
            return export(*args)
        _JIT_CALLS[self.name] += 1
        if _RECORD is not None:
            from numba import typeof
            _RECORD.setdefault(self.name, set()).add(tuple(typeof(a) for a in args))
        return self.jit(*args)

    def aot(self, *args: Any) -> Any:
        """Run the ahead-of-time export that matches ``args``; LookupError if none does."""
        export = self._export(args)
        if export is not None:
            return export(*args)
        raise LookupError(f"{self.name}: no ahead-of-time build for these arguments "
                          f"({backend()})")

    @property
    def jit(self) -> Any:
        """numba's dispatcher of this kernel (numba is imported on first use)."""
        if self._jit is None:
            self._jit = _dispatcher(self.py_func, self.inline)
        return self._jit

    # numba's side: a Kernel in a kernel's globals is typed, called and inlined as its
    # dispatcher (numba.core.typing.typeof reads _numba_type_; its inlining pass reads
    # targetoptions and py_func)
    @property
    def _numba_type_(self) -> Any:
        return self.jit._numba_type_

    @property
    def targetoptions(self) -> dict:
        return self.jit.targetoptions

    def __repr__(self) -> str:
        return f"<kinesync kernel {self.name}>"


def _dispatcher(fn: Callable, inline: bool) -> Any:
    """``numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")`` of
    ``fn`` (``inline="always"`` with ``inline``), with the cache stamp of
    :func:`source_stamp` and the lean cache load."""
    import numba

    opts = dict(_OPTIONS, inline="always") if inline else _OPTIONS
    dispatcher = numba.njit(**opts)(fn)
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is not None and hasattr(cache_file, "_source_stamp"):
        cache_file._source_stamp = _STAMP
    _lean_cache_load(cache)
    return dispatcher


def kernel(fn: Callable | None = None, *, inline: bool = False) -> Any:
    """``@kernel``: ``fn`` as a :class:`Kernel`; ``inline=True`` also inlines it into its
    callers in numba's IR (small helpers called per token with array arguments: no
    reference counting of the arrays per call)."""
    def make(f: Callable) -> Kernel:
        return Kernel(f, inline)

    return make(fn) if fn is not None else make


def _lean_cache_load(cache: Any) -> None:
    """Make ``cache`` (one kernel's numba cache) load its machine code without numba's
    registry refresh.

    Before loading a cached overload numba calls ``target_context.refresh()``
    (``numba.core.caching.Cache.load_overload``), which imports every implementation
    module of numba (and, through its linear algebra, scipy.linalg) and installs their
    typing and lowering registries: 0.17-0.27 s on the first kernel call of every process,
    holding the GIL, before any frame is read (``docs/decisions/mesh-edit-pipeline.md``,
    "Sixth stop"). Loading machine code needs none of it: the code is compiled and linked
    already, and needs only numba's runtime (the reference counts and allocator its arrays
    use, ``rtsys.initialize``; skipping that as well crashed the process). A cache miss
    still compiles through numba's pipeline, which refreshes the registries itself
    (``numba.core.compiler.compile_extra``). Only kinesync's kernels take this path: the
    override is set on each kernel's own cache object, never on numba's class, so other
    numba code in the process keeps numba's behaviour. Without the private methods this
    needs (another numba), numba's own load stays."""
    load = getattr(cache, "_load_overload", None)
    guard = getattr(cache, "_guard_against_spurious_io_errors", None)
    if load is None or guard is None:
        return
    from numba.core.runtime import nrt

    def load_overload(sig: Any, target_context: Any) -> Any:
        nrt.rtsys.initialize(target_context)
        with guard():
            return load(sig, target_context)

    cache.load_overload = load_overload


#: ``@inline_kernel``: :func:`kernel` with ``inline=True``
inline_kernel = functools.partial(kernel, inline=True)


class Intrinsic:
    """A numba intrinsic made on first use (``numba.extending.intrinsic`` of the typing
    function), so that defining one imports no numba. numba types it through
    ``_numba_type_``; :attr:`jit` is the intrinsic itself."""

    def __init__(self, typer: Callable) -> None:
        functools.update_wrapper(self, typer)
        self._typer = typer
        self._jit: Any = None

    @property
    def jit(self) -> Any:
        if self._jit is None:
            from numba.core.extending import intrinsic as make

            self._jit = make(self._typer)
        return self._jit

    @property
    def _numba_type_(self) -> Any:
        from numba.core.registry import cpu_target

        made = self.jit
        ctx = cpu_target.typing_context
        ctx.refresh()  # the intrinsic's template is installed on the next refresh
        return ctx.resolve_value_type(made)

    def __call__(self, *args: Any) -> Any:
        raise TypeError(f"{self._typer.__name__} is a numba intrinsic: call it from a kernel")


def intrinsic(typer: Callable) -> Intrinsic:
    """``@intrinsic``: a numba intrinsic (its typing function: ``(typingctx, *args) ->
    (signature, codegen)``), made when numba first types it (:class:`Intrinsic`)."""
    return Intrinsic(typer)


@intrinsic
def _borrow(typingctx, arr):
    """``borrow(a)``: the array ``a`` without its owner (a null meminfo), for the hot loops
    of a kernel whose caller keeps ``a`` alive for the whole call (an argument, never an
    array the kernel allocates).

    numba counts references to arrays with atomic increments: every helper inlined into a
    loop with an array argument, and every array variable that a loop rebinds, costs a
    ``lock inc`` and a ``lock dec`` per iteration that its reference-count pruning does not
    remove across branches. Those were 40 % of the OBJ translate kernel's time (``perf``:
    ``NRT_incref``/``NRT_decref``). numba skips the count of a null meminfo with one test,
    so a borrowed view costs nothing per iteration."""
    from numba.core import cgutils
    from numba.core import types as nbtypes

    if not isinstance(arr, nbtypes.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(signature.args[0])(context, builder, value=args[0])
        dst = context.make_array(signature.return_type)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(dst, name, getattr(src, name))
        dst.meminfo = cgutils.get_null_value(dst.meminfo.type)
        dst.parent = cgutils.get_null_value(dst.parent.type)
        return dst._getvalue()

    return arr(arr), codegen


@intrinsic
def _load8(typingctx, arr, i):
    """``load8(buf, i)``: the eight bytes ``buf[i:i + 8]`` of a contiguous uint8 array as one
    uint64 (in the machine's byte order, one unaligned load); the caller keeps ``i + 8 <=
    buf.size``. For word-at-a-time scans (eight bytes per step instead of one)."""
    from llvmlite import ir as llir
    from numba.core import types as nbtypes

    if not (isinstance(arr, nbtypes.Array) and arr.dtype == nbtypes.uint8 and arr.ndim == 1
            and arr.layout == "C"):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, value=args[0])
        idx = context.cast(builder, args[1], signature.args[1], nbtypes.intp)
        ptr = builder.bitcast(builder.gep(ary.data, [idx]), llir.IntType(64).as_pointer())
        return builder.load(ptr, align=1)

    return nbtypes.uint64(arr, i), codegen


@intrinsic
def _store8(typingctx, arr, i, v):
    """``store8(buf, i, v)``: the uint64 ``v`` written as the eight bytes ``buf[i:i + 8]`` of
    a contiguous uint8 array (machine byte order, one unaligned store); the caller keeps
    ``i + 8 <= buf.size``."""
    from llvmlite import ir as llir
    from numba.core import types as nbtypes

    if not (isinstance(arr, nbtypes.Array) and arr.dtype == nbtypes.uint8 and arr.ndim == 1
            and arr.layout == "C" and arr.mutable and v == nbtypes.uint64):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, value=args[0])
        idx = context.cast(builder, args[1], signature.args[1], nbtypes.intp)
        ptr = builder.bitcast(builder.gep(ary.data, [idx]), llir.IntType(64).as_pointer())
        builder.store(args[2], ptr, align=1)
        return context.get_dummy_value()

    return nbtypes.none(arr, i, v), codegen


@intrinsic
def _low_zero_bits(typingctx, x):
    """The number of trailing zero bits of a uint64 != 0, as int64 (one ``tzcnt``)."""
    from llvmlite import ir as llir
    from numba.core import types as nbtypes

    if x != nbtypes.uint64:
        return None

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], llir.Constant(llir.IntType(1), 1))

    return nbtypes.int64(x), codegen


# the intrinsics as kernels call them (mypy sees numba's typing signature otherwise)
borrow: Any = _borrow
load8: Any = _load8
store8: Any = _store8
low_zero_bits: Any = _low_zero_bits


@inline_kernel
def copy_short(out, w, buf, s, g):
    """``out[w:w + g] = buf[s:s + g]`` for the short runs a rewrite copies between the
    numbers it changes (a line's keyword, the separators, a kept coordinate): eight bytes a
    step (:data:`load8` / :data:`store8`) while both arrays have eight bytes of room, then
    byte by byte. The last step may write up to seven bytes past ``w + g``: the caller
    writes on from ``w + g``, so they are overwritten or lie past what it returns. Returns
    ``w + g``. (numba's slice assignment costs a call and a loop set-up per run: the runs
    are 2-10 bytes, three or four a vertex line.)"""
    j = 0
    while j < g and s + j + 8 <= buf.size and w + j + 8 <= out.size:
        store8(out, w + j, load8(buf, s + j))
        j += 8
    while j < g:
        out[w + j] = buf[s + j]
        j += 1
    return w + g
