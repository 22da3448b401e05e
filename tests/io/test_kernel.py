"""kinesync.io.kernel: every numba kernel of kinesync is cached under one stamp over all the
kernel modules, so a changed helper recompiles the kernels that inline it."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numba
import numpy as np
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
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                assert obj._cache._cache_file._source_stamp == stamp, obj.py_func.__qualname__
                seen += 1
    assert seen >= 20  # the OBJ, PLY, BVH and number kernels


def test_the_stamp_moves_with_any_module(tmp_path, monkeypatch) -> None:
    for name in kernel.KERNEL_MODULES:
        (tmp_path / name).write_text("# a module\n")
    monkeypatch.setattr(kernel, "_HERE", tmp_path)
    before = kernel.source_stamp()
    (tmp_path / "float_text.py").write_text("# a module, changed\n")
    assert kernel.source_stamp() != before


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
