"""kinesync's file kernels: numba's JIT through its public API, cached per version of the
kernel sources.

A kernel is a function written for numba, compiled on its first call by
``numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")``
(:func:`kernel`). :func:`inline_kernel` also inlines it into its callers in numba's IR:
small helpers called per token with array arguments. The kernels release the GIL, so
threads run them in parallel.

**The cache.** numba caches a kernel's machine code on disk and, before loading it, checks
only the file that defines the kernel (its modification time and size). Our kernels inline
helpers of other modules (``float_text.write_shortest`` into the OBJ turn, :func:`copy_short`
into every rewrite), so a changed helper would leave its callers' cached code stale. So all
of kinesync's kernels are cached in one folder per version of all the kernel sources,
:data:`CACHE_DIR`: ``kinesync/io/__pycache__/kernels-<digest>`` beside the sources (as
numba's own cache), or ``$XDG_CACHE_HOME/kinesync/kernels-<digest>`` where that is not
writable, the digest being :func:`source_digest` (every module of :data:`KERNEL_MODULES`
and the Python, numpy, numba and llvmlite versions). A change to any kernel module, or an
upgrade, starts an empty folder, and every kernel compiles afresh on first use (about a
minute on two cores; ``kinesync kernels --build`` does it ahead of the first command).

The folder reaches numba as its documented ``NUMBA_CACHE_DIR``, set before this module
imports numba (numba reads its configuration when imported). Where numba was imported
before kinesync (a program that uses numba itself), it is also set as
``numba.config.CACHE_DIR``, the value numba's cache reads when a ``cache=True`` function
is decorated, which happens after this point for every kernel. Either way the variable
stays set for the rest of the process and its child processes: other numba functions with
``cache=True`` decorated after kinesync's import are cached in the same folder.

**The primitives**, each a few instructions, with numba's public extension API
(``numba.extending.overload`` / ``intrinsic``, ``numba.carray``) and llvmlite:
:func:`borrow` (an argument array as a view without an owner: no atomic reference count
per loop iteration), :func:`load8` / :func:`store8` (eight bytes in one unaligned load or
store) and :func:`low_zero_bits` (``tzcnt``). Each is also a plain Python function with
the same result, for tests. :func:`copy_short` copies the short runs between rewritten
numbers with them.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CACHE_DIR", "KERNEL_MODULES", "LITTLE_ENDIAN", "OPTIONS", "WARM_RECORD",
           "backend", "borrow", "cache_dir", "copy_short", "inline_kernel", "intrinsic",
           "kernel", "kernels", "load8", "low_zero_bits", "source_digest", "store8",
           "warm_record"]

#: the byte order :func:`load8` assumes for word-at-a-time scans (x86-64, ARM64)
LITTLE_ENDIAN = sys.byteorder == "little"

#: the modules of ``kinesync/io`` whose kernels call one another's helpers
KERNEL_MODULES = ("bvh.py", "decimal_text.py", "float_text.py", "kernel.py", "obj.py", "ply.py")
_HERE = Path(__file__).resolve().parent
#: numba's options for every kernel
OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False,
                           "error_model": "numpy"}
_VERSIONED = ("numpy", "numba", "llvmlite")


def source_digest(folder: Path | None = None) -> str:
    """SHA-256 of the text of every kernel module (in ``folder``, default this package's),
    with the Python, numpy, numba and llvmlite versions: what names the cache folder."""
    here = _HERE if folder is None else folder
    h = hashlib.sha256(f"python {sys.version_info[:3]} {sys.implementation.cache_tag}\n"
                       .encode())
    for dist in _VERSIONED:
        try:
            h.update(f"{dist} {metadata.version(dist)}\n".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{dist} ?\n".encode())
    for name in KERNEL_MODULES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    return h.hexdigest()


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def cache_dir(digest: str | None = None) -> Path:
    """The cache folder of the kernels of ``digest`` (default: these sources):
    ``kernels-<first 16 hex digits>`` in this package's ``__pycache__``, else in the user's
    cache folder (``$XDG_CACHE_HOME/kinesync``, default ``~/.cache/kinesync``)."""
    name = f"kernels-{(digest or source_digest())[:16]}"
    beside = _HERE / "__pycache__"
    if _writable(beside):
        return beside / name
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "kinesync"
    return user / name


#: where numba caches kinesync's kernels in this process
CACHE_DIR = cache_dir()
os.environ["NUMBA_CACHE_DIR"] = str(CACHE_DIR)
#: the record ``kinesync kernels --build`` writes into :data:`CACHE_DIR` once every kernel
#: the commands call has loaded from the cache in a fresh process
WARM_RECORD = CACHE_DIR / "kinesync-kernels.json"

import numba  # noqa: E402  (after NUMBA_CACHE_DIR is set: numba reads it when imported)
from llvmlite import ir  # noqa: E402
from numba import types  # noqa: E402
from numba.extending import intrinsic as _intrinsic  # noqa: E402
from numba.extending import overload  # noqa: E402

_config: Any = numba.config
if _config.CACHE_DIR != str(CACHE_DIR):  # numba was imported before kinesync
    _config.CACHE_DIR = str(CACHE_DIR)

#: ``numba.extending.intrinsic``, typed ``Any`` for mypy: an intrinsic is called from
#: kernels with its arguments only, not with the typing context of its definition
intrinsic: Any = _intrinsic

_KERNELS: dict[str, Any] = {}


def kernel(fn: Callable | None = None, *, contract: bool = False) -> Any:
    """``@kernel``: ``fn`` compiled by numba with :data:`OPTIONS` on first use (a numba
    dispatcher, listed by :func:`kernels`). ``@kernel(contract=True)``: LLVM may also fuse
    a multiply and the add that takes its product into one instruction (FMA: one rounding
    where there were two; numba's ``fastmath={"contract"}``, no other fast-math liberty)."""
    if fn is None:
        return lambda f: kernel(f, contract=contract)
    opts: dict[str, Any] = {**OPTIONS, "fastmath": {"contract"}} if contract else OPTIONS
    dispatcher = numba.njit(**opts)(fn)
    _KERNELS[f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__qualname__}"] = dispatcher
    return dispatcher


def inline_kernel(fn: Callable) -> Any:
    """``@inline_kernel``: :func:`kernel` that numba also inlines into its callers in its IR
    (``inline="always"``: no reference counting of array arguments per call)."""
    return numba.njit(**OPTIONS, inline="always")(fn)


def kernels() -> dict[str, Any]:
    """Every :func:`kernel` defined so far, by name (``module.function``): numba
    dispatchers (``signatures``, ``stats`` and the rest of numba's public interface)."""
    return dict(_KERNELS)


def warm_record() -> dict | None:
    """The record of the last ``kinesync kernels --build`` in :data:`CACHE_DIR` (the kernels
    it loaded from the cache and their signatures), or None: the cache is cold or partly
    filled by commands."""
    try:
        record = json.loads(WARM_RECORD.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def backend(warm: bool | None = None) -> str:
    """How this process runs kinesync's kernels: numba's JIT, its version and the cache
    (``warm``: whether the cache holds every kernel as built, as ``kinesync kernels``
    checks it; None: whether a build recorded it)."""
    if warm is None:
        warm = warm_record() is not None
    state = "warm" if warm else "cold: kinesync kernels --build"
    return f"numba {numba.__version__} JIT, cached in {CACHE_DIR} ({state})"


# ---------------------------------------------------------------- the primitives

@intrinsic
def _pointer(typingctx, address, like):
    """A pointer to the dtype of the array ``like`` at the integer ``address`` (numba's
    documented ``inttoptr`` intrinsic), for :func:`numba.carray`."""
    if not (isinstance(address, types.Integer) and isinstance(like, types.Array)):
        return None
    sig = types.CPointer(like.dtype)(types.uintp, like)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


def borrow(a: np.ndarray) -> np.ndarray:
    """``borrow(a)`` in a kernel: the C-contiguous array ``a`` as a view without an owner
    (``numba.carray`` over its data), for the hot loops of a kernel whose caller keeps
    ``a`` alive for the whole call (an argument, never an array the kernel allocates);
    another layout is returned as it is. In Python: ``a``.

    numba counts references to arrays with atomic increments: every helper inlined into a
    loop with an array argument, and every array variable that a loop rebinds, costs a
    ``lock inc`` and a ``lock dec`` per iteration that its reference-count pruning does not
    remove across branches. Those were 40 % of the OBJ translate kernel's time (``perf``:
    ``NRT_incref``/``NRT_decref``). An array without an owner is not counted."""
    return a


@overload(borrow)
def _borrow(a):
    if isinstance(a, types.Array) and a.layout == "C":
        def view(a):
            return numba.carray(_pointer(a.ctypes.data, a), a.shape)
        return view
    if isinstance(a, types.Array):
        return lambda a: a
    return None


@intrinsic
def _load_u64(typingctx, address):
    """The eight bytes at ``address`` as one uint64 (machine byte order, unaligned)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], ir.IntType(64).as_pointer())
        return builder.load(ptr, align=1)

    return types.uint64(types.uintp), codegen


@intrinsic
def _store_u64(typingctx, address, value):
    """Write the uint64 ``value`` as the eight bytes at ``address`` (unaligned)."""
    if not (isinstance(address, types.Integer) and value == types.uint64):
        return None

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], ir.IntType(64).as_pointer())
        builder.store(args[1], ptr, align=1)
        return context.get_dummy_value()

    return types.none(types.uintp, types.uint64), codegen


def _bytes_array(buf: Any, mutable: bool = False) -> bool:
    return (isinstance(buf, types.Array) and buf.dtype == types.uint8 and buf.ndim == 1
            and buf.layout == "C" and (buf.mutable or not mutable))


def load8(buf: np.ndarray, i: Any) -> int:
    """``load8(buf, i)``: the eight bytes ``buf[i:i + 8]`` of a contiguous uint8 array as one
    uint64 (in the machine's byte order, one unaligned load); the caller keeps ``i + 8 <=
    buf.size``. For word-at-a-time scans (eight bytes per step instead of one)."""
    return int.from_bytes(bytes(buf[i:i + 8]), sys.byteorder)


@overload(load8)
def _load8(buf, i):
    if _bytes_array(buf) and isinstance(i, types.Integer):
        return lambda buf, i: _load_u64(buf.ctypes.data + np.uintp(i))
    return None


def store8(buf: np.ndarray, i: Any, v: Any) -> None:
    """``store8(buf, i, v)``: the uint64 ``v`` written as the eight bytes ``buf[i:i + 8]`` of
    a contiguous uint8 array (machine byte order, one unaligned store); the caller keeps
    ``i + 8 <= buf.size``."""
    buf[i:i + 8] = np.frombuffer(int(v).to_bytes(8, sys.byteorder), np.uint8)


@overload(store8)
def _store8(buf, i, v):
    if _bytes_array(buf, mutable=True) and isinstance(i, types.Integer) and v == types.uint64:
        def impl(buf, i, v):
            _store_u64(buf.ctypes.data + np.uintp(i), v)
        return impl
    return None


@intrinsic
def _cttz(typingctx, x):
    """The number of trailing zero bits of a uint64 != 0, as int64 (``tzcnt``)."""
    if x != types.uint64:
        return None

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], ir.Constant(ir.IntType(1), 1))

    return types.int64(x), codegen


def low_zero_bits(x: Any) -> int:
    """The number of trailing zero bits of a uint64 != 0, as int64 (one ``tzcnt``)."""
    x = int(x)
    return (x & -x).bit_length() - 1


@overload(low_zero_bits)
def _low_zero_bits(x):
    if x == types.uint64:
        return lambda x: _cttz(x)
    return None


@inline_kernel
def copy_short(out, w, buf, s, g):
    """``out[w:w + g] = buf[s:s + g]`` for the short runs a rewrite copies between the
    numbers it changes (a line's keyword, the separators, a kept coordinate): eight bytes a
    step (:func:`load8` / :func:`store8`) while both arrays have eight bytes of room, then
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
