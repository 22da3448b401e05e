"""Atomic outputs (kinesync.io.files): parts of any buffer kind and source-file ranges,
written in pieces of at most WRITE_CHUNK bytes, exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.io import files


class _Recorder:
    def __init__(self) -> None:
        self.sizes: list[int] = []
        self.data = bytearray()

    def write(self, b: memoryview) -> int:
        self.sizes.append(len(b))
        self.data += b
        return len(b)


@settings(max_examples=40, deadline=None)
@given(st.binary(max_size=5000), st.integers(1, 1000))
def test_write_chunked_pieces_and_bytes(data: bytes, chunk: int) -> None:
    rec = _Recorder()
    old = files.WRITE_CHUNK
    files.WRITE_CHUNK = chunk
    try:
        files._write_chunked(rec, data)  # type: ignore[arg-type]
    finally:
        files.WRITE_CHUNK = old
    assert bytes(rec.data) == data
    assert all(0 < s <= chunk for s in rec.sizes)
    assert len(rec.sizes) == -(-len(data) // chunk)


def test_atomic_write_of_large_mixed_parts(tmp_path: Path) -> None:
    """A 2-D float array, a slice of a uint8 array, bytes and a file range, more than one
    chunk each, land byte for byte and leave no temporary file behind."""
    rng = np.random.default_rng(1)
    src = tmp_path / "src.bin"
    src_bytes = rng.integers(0, 256, 3 * files.WRITE_CHUNK + 17, dtype=np.uint8).tobytes()
    src.write_bytes(src_bytes)
    grid = rng.normal(size=(3000, 100))
    raw = rng.integers(0, 256, 2 * files.WRITE_CHUNK + 5, dtype=np.uint8)
    head = b"head\n" * 300_000
    dst = tmp_path / "out" / "frame.obj"
    dst.parent.mkdir()
    files.atomic_write(dst, head, grid, raw[3:], files.FileRange(src, 11, len(src_bytes) - 11))
    want = head + grid.tobytes() + raw[3:].tobytes() + src_bytes[11:]
    assert dst.read_bytes() == want
    assert [p.name for p in dst.parent.iterdir()] == ["frame.obj"]


def test_a_non_contiguous_part_is_refused_and_nothing_written(tmp_path: Path) -> None:
    dst = tmp_path / "x.bin"
    with pytest.raises((TypeError, ValueError)):
        files.atomic_write(dst, np.arange(10.0)[::2])
    assert not list(tmp_path.iterdir())
