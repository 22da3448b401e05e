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
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba

__all__ = ["KERNEL_MODULES", "inline_kernel", "kernel", "source_stamp"]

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
        cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = _STAMP
        return dispatcher

    return make(fn) if fn is not None else make


#: ``@inline_kernel``: :func:`kernel` with ``inline=True``
inline_kernel = functools.partial(kernel, inline=True)
