"""Atomic writes and clear read errors for every file kinesync writes or reads as bytes.

Outputs are written through a temporary file in the destination folder and moved into
place with ``os.replace``, so a reader never sees a partial file; parts of a source file
can be spliced in by the kernel (``copy_file_range``/``sendfile``) without passing through
Python (the PLY rewrite copies its face block that way).
"""

from __future__ import annotations

import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from kinesync.errors import InputError, OutputError


@dataclass(frozen=True)
class FileRange:
    """Bytes ``[offset, offset + length)`` of ``src``, to be copied into an output by the
    kernel (``copy_file_range``/``sendfile``) without passing through Python."""

    src: Path
    offset: int
    length: int


def copy_range(part: FileRange, out_fd: int) -> None:
    with open(part.src, "rb") as fin:
        in_fd = fin.fileno()
        off, left = part.offset, part.length
        while left > 0:
            try:
                n = os.copy_file_range(in_fd, out_fd, left, off)
            except (AttributeError, OSError):
                n = -1
            if n <= 0:
                try:
                    n = os.sendfile(out_fd, in_fd, off, left)
                except OSError:
                    n = -1
            if n <= 0:  # portable fallback
                fin.seek(off)
                chunk = fin.read(min(left, 1 << 24))
                if not chunk:
                    raise OSError(f"{part.src} ended early (file changed while copying)")
                os.write(out_fd, chunk)
                n = len(chunk)
            off += n
            left -= n


def _tmp_name(dst: Path) -> Path:
    return dst.with_name(f".{dst.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def atomic_write(
    dst: Path, *parts: bytes | bytearray | memoryview | np.ndarray | FileRange
) -> None:
    """Write the parts (buffers, or ranges of a source file) to ``dst`` through a temporary
    file in the same folder and ``os.replace``: readers never see a partial frame."""
    dst = Path(dst)
    tmp = _tmp_name(dst)
    try:
        with open(tmp, "xb") as fh:
            for part in parts:
                if isinstance(part, FileRange):
                    fh.flush()
                    copy_range(part, fh.fileno())
                else:
                    fh.write(memoryview(part))  # type: ignore[arg-type]
        os.replace(tmp, dst)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{dst}: cannot write ({exc.strerror or exc})") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_copy(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` byte for byte through a temporary file in dst's folder."""
    dst = Path(dst)
    tmp = _tmp_name(dst)
    try:
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except FileNotFoundError as exc:
        tmp.unlink(missing_ok=True)
        if not Path(src).exists():
            raise InputError("frame file not found", file=src) from exc
        raise OutputError(f"{dst}: cannot write ({exc.strerror or exc})") from exc
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if not os.access(src, os.R_OK):
            raise InputError(f"cannot read the frame ({exc.strerror or exc})", file=src) from exc
        raise OutputError(f"{dst}: cannot write ({exc.strerror or exc})") from exc


def open_input(path: Path) -> BinaryIO:
    """Open an input frame for reading, with an InputError naming it when that fails."""
    try:
        return open(path, "rb")  # noqa: SIM115 - the caller closes it
    except FileNotFoundError as exc:
        raise InputError("frame file not found", file=path) from exc
    except IsADirectoryError as exc:
        raise InputError("is a folder, not a mesh file", file=path) from exc
    except OSError as exc:
        raise InputError(f"cannot read the frame ({exc.strerror or exc})", file=path) from exc


def read_bytes(path: Path) -> bytes:
    """The whole input frame, with an InputError naming it when it cannot be read."""
    with open_input(path) as fh:
        try:
            return fh.read()
        except OSError as exc:
            raise InputError(f"cannot read the frame ({exc.strerror or exc})",
                             file=path) from exc
