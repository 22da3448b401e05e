"""The numba decorator of kinesync's file kernels: compiled on first use, cached beside the
sources (``__pycache__``), and recompiled when any kernel module changes.

numba's cache checks only the file that defines a kernel (its modification time and size).
Our kernels inline helpers of other modules (``float_text.write_shortest`` into
``obj._fast_turn``, ``decimal_text``'s exact sums into the OBJ and PLY rewrites), so a change
to a helper used to leave its callers' cached machine code stale: the turned OBJ rewrite
kept the old shortest repr after ``float_text`` changed, and its tests passed against it.
:func:`kernel` gives every kernel one cache stamp over all of :data:`KERNEL_MODULES`.
(The stamp is set on numba's cache object, ``Dispatcher._cache._cache_file``: numba 0.68
has no public hook for it; without that attribute numba's own stamp stays.)

A kernel's cached machine code is loaded without numba's registry refresh
(:func:`_lean_cache_load`): that refresh imports numba's every implementation module and
scipy.linalg and took 0.17-0.27 s of every command's serial start.

It also holds the kernels' primitives, numba intrinsics each a few LLVM instructions:
:data:`borrow` (an argument array without its owner, so no atomic reference count per
iteration), :data:`load8` / :data:`store8` (eight bytes in one unaligned load or store) and
:data:`low_zero_bits` (``tzcnt``). Hand-written: numba has no public form of any of them.
:func:`copy_short` copies the short runs between rewritten numbers with them.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
from llvmlite import ir as llir
from numba.core import cgutils
from numba.core import types as nbtypes
from numba.core.extending import intrinsic

__all__ = ["KERNEL_MODULES", "LITTLE_ENDIAN", "borrow", "copy_short", "inline_kernel", "kernel",
           "load8", "low_zero_bits", "source_stamp", "store8"]

#: the byte order :func:`load8` assumes for word-at-a-time scans (x86-64, ARM64)
LITTLE_ENDIAN = sys.byteorder == "little"

#: the modules of ``kinesync/io`` whose kernels call one another's helpers
KERNEL_MODULES = ("bvh.py", "decimal_text.py", "float_text.py", "kernel.py", "obj.py", "ply.py")
_HERE = Path(__file__).resolve().parent
_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False,
                            "error_model": "numpy"}


def source_stamp() -> tuple[tuple[str, float, int], ...]:
    """(name, modification time, size) of every kernel module: the cache stamp."""
    out = []
    for name in KERNEL_MODULES:
        st = os.stat(_HERE / name)
        out.append((name, st.st_mtime, st.st_size))
    return tuple(out)


_STAMP = source_stamp()


def kernel(fn: Callable | None = None, *, inline: bool = False) -> Any:
    """``@kernel``: ``numba.njit(cache=True, nogil=True, boundscheck=False,
    error_model="numpy")`` with the cache stamp of :func:`source_stamp`; ``inline=True``
    also inlines it into its callers in numba's IR (small helpers called per token with
    array arguments: no reference counting of the arrays per call)."""
    def make(f: Callable) -> Any:
        opts = dict(_OPTIONS, inline="always") if inline else _OPTIONS
        dispatcher = numba.njit(**opts)(f)
        cache = getattr(dispatcher, "_cache", None)
        cache_file = getattr(cache, "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = _STAMP
        _lean_cache_load(cache)
        return dispatcher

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
