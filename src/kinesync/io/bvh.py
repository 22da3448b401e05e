"""BVH skeletons in and out.

:func:`read_bvh` parses a ``.bvh`` (or ``.bvh.gz``) file, checks it, holds its hierarchy
and motion in a :class:`Skeleton` and runs forward kinematics once (a compiled kernel):
:class:`BvhTake` holds the world position of every node in metres, in the file's own axes.
:func:`write_bvh` writes an edited take (new root path, yaw about the up axis, new timing)
with the input's hierarchy and channel order. (Which joints are feet and hands:
:mod:`kinesync.joints`.)

Conventions (the common reading of BVH, as pybvh's and Blender's; checked against an
independent FK in the tests): a joint whose CHANNELS list ``Zrotation Yrotation Xrotation``
has the local rotation ``R = Rz @ Ry @ Rx`` (intrinsic), angles in degrees in the file; the
root joint's world position is its position channels (the root's OFFSET is not added).
"""

from __future__ import annotations

import gzip
import io
import itertools
import math
import os
import re
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.errors import InputError
from kinesync.geometry import (
    euler_from_quat,
    quat_from_euler,
    quat_mul,
    slerp,
)
from kinesync.io import decimal_text as dtext
from kinesync.io.files import (
    MAX_BYTES,
    atomic_write,
    atomic_write_parts,
    file_identity,
    open_input,
)
from kinesync.io.float_text import fixed_rows, fixed_rows_bytes
from kinesync.io.kernel import borrow, kernel
from kinesync.limits import MAX_COORD_M, MAX_FPS, MAX_SOURCE_FRAMES, MIN_FPS

__all__ = ["BvhNode", "BvhTake", "ChannelLayout", "Skeleton", "channel_layout", "edited_rows",
           "read_bvh", "rows_positions", "world_positions", "write_bvh"]

_AXES = "XYZ"
_CONVERT_HINT = (
    "re-export it with 3 rotation channels on every joint and position channels on the "
    "root only, e.g. import it in Blender and export it with 'Root Translation Only'"
)


@dataclass(frozen=True)
class _Layout:
    """How the file stores its motion: what :func:`write_bvh` needs to write it back.

    ``raw`` is the MOTION block as read (file units, degrees, file column order). Joints
    are in file order, end sites excluded.
    """

    channels: tuple[tuple[str, ...], ...]  # per joint, declared tokens ("Xposition", ...)
    raw: np.ndarray  # (N, C) read-only
    root_pos_cols: tuple[int, int, int]  # columns of the root's X, Y, Z position
    rot_cols: tuple[tuple[int, int, int], ...]  # per joint, its rotation columns, declared order
    orders: tuple[str, ...]  # per joint, e.g. "ZYX" (R = Rz @ Ry @ Rx)
    #: per column, the most digits after the decimal point in the rows as read (-1: a
    #: value in another form, an exponent; None: a take built without a file)
    decimals: tuple[int, ...] | None = None
    #: where the rows lie in the file as read (None: a gzip file, a take built without a
    #: file, rows the reader's general path read): what :func:`write_bvh` copies from
    text: RowsText | None = None


@dataclass(frozen=True, eq=False)
class RowsText:
    """The MOTION rows of a plain BVH file as read: its path, its identity then
    (:func:`file_identity`: a file changed since is not copied from) and each row's bytes,
    ``spans`` (N, 2) int64 byte offsets in the file from its first value to the end of its
    last."""

    path: Path
    identity: tuple[int, ...]
    spans: np.ndarray


@dataclass(eq=False)
class BvhNode:
    """One node of a skeleton: a joint (the root has no ``parent``) or an end site (no
    rotation channels, no children). ``offset``: (3,) file units; ``rot_channels``: the
    joint's rotation axes in declared order (``["Z", "Y", "X"]``: R = Rz @ Ry @ Rx)."""

    name: str
    offset: np.ndarray
    parent: BvhNode | None = field(default=None, repr=False)
    rot_channels: list[str] = field(default_factory=list)
    children: list[BvhNode] = field(default_factory=list, repr=False)
    end_site: bool = False

    def __post_init__(self) -> None:
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(3)

    def is_end_site(self) -> bool:
        return self.end_site

    def is_root(self) -> bool:
        return self.parent is None and not self.end_site


class Skeleton:
    """A BVH's hierarchy and motion: ``nodes`` in file order (depth first, each end site
    after its joint), ``root_pos`` (N, 3) in file units, ``joint_angles`` (N, joints, 3)
    in radians in each joint's declared order, ``frame_time`` in seconds. A skeleton read
    from a file gives its MOTION rows and rotation columns as ``degrees`` instead of
    ``joint_angles``: the radians are worked out when asked for (the FK and the writer read
    the rows)."""

    def __init__(self, nodes: list[BvhNode], root_pos: np.ndarray,
                 joint_angles: np.ndarray | None = None, frame_time: float = 1.0 / 120, *,
                 degrees: tuple[np.ndarray, Sequence[Sequence[int]]] | None = None) -> None:
        if (joint_angles is None) == (degrees is None):
            raise ValueError("a Skeleton takes joint_angles or degrees, one of them")
        self.nodes = nodes
        self.root_pos = root_pos
        self.frame_time = frame_time
        self._angles = joint_angles
        self._degrees = degrees

    @property
    def joint_angles(self) -> np.ndarray:
        if self._angles is None:
            assert self._degrees is not None
            self._angles = _radians(*self._degrees)
        return self._angles

    @property
    def root(self) -> BvhNode:
        return self.nodes[0]

    @property
    def frame_count(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def euler_orders(self) -> list[str]:
        """Each joint's rotation order, e.g. ``"ZYX"``."""
        return ["".join(nd.rot_channels) for nd in self.nodes if not nd.is_end_site()]


@dataclass(frozen=True, eq=False)
class BvhTake:
    """One BVH file as read: its :class:`Skeleton` and the world positions of every node.

    ``positions`` is (N, J, 3), metres, the file's axes, read-only; ``node_names`` lists
    every node including end sites (named ``"EndSite" + parent``). ``fps`` is
    1 / frame time, snapped to an exact 1/n when within 0.01 % (``0.0083333`` -> 120).
    """

    path: Path
    bvh: Skeleton
    metres_per_unit: float
    fps: float
    node_names: tuple[str, ...]
    positions: np.ndarray
    _layout: _Layout | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.positions.shape[0])

    @property
    def root(self) -> np.ndarray:
        """(N, 3) world position of the root joint, metres."""
        return self.positions[:, 0, :]

    @cached_property
    def parents(self) -> tuple[int, ...]:
        """The index of each node's parent in :attr:`node_names` (-1 for the root)."""
        index = {id(nd): i for i, nd in enumerate(self.bvh.nodes)}
        return tuple(-1 if nd.parent is None else index[id(nd.parent)]
                     for nd in self.bvh.nodes)


# ------------------------------------------------------------------------------------------
# reading


@dataclass
class _Node:
    name: str
    kind: str  # "root" | "joint" | "end"
    parent: int  # index into the node list, -1 for the root
    line: int
    offset: list[float] | None = None
    channels: list[str] | None = None  # canonical tokens, declared order
    channels_line: int = 0


def _read_bytes(path: Path) -> bytes:
    """The file's bytes, gzip-decompressed if it is gzip (bounded), as they are (newlines
    not normalised: :func:`_text` does that)."""
    return _read_bytes_identity(path)[0]


def _read_bytes_identity(path: Path) -> tuple[bytes, tuple[int, ...] | None]:
    """:func:`_read_bytes` and the file's identity as read (:func:`file_identity`; None for
    a gzip file: its bytes are not the rows')."""
    limit = MAX_BYTES["bvh"]
    with open_input(path, "BVH", "bvh") as f:  # a regular file within the size limit
        try:
            data = f.read(limit + 1)
            ident: tuple[int, ...] | None = file_identity(os.fstat(f.fileno()))
        except OSError as e:
            raise InputError(f"cannot read the file: {e.strerror or e}", file=path) from e
    if data[:2] == b"\x1f\x8b":
        ident = None
        try:  # bounded: a small .gz can inflate to gigabytes
            data = _gunzip(data, limit + 1)
        except (OSError, EOFError, zlib.error) as e:
            raise InputError(
                f"cannot read the file: {e}", file=path,
                hint="is it a complete BVH or .bvh.gz file?"
            ) from e
    if len(data) > limit:
        raise InputError(f"the BVH is larger than {limit >> 20} MiB (uncompressed)", file=path,
                         hint="split the take")
    return data, ident


def _gunzip(data: bytes, most: int) -> bytes:
    """The gzip ``data`` inflated, at most ``most`` bytes (more are not inflated): each
    member in one call of zlib (its CRC and size checked; the zero bytes that may pad a
    member skipped, as the gzip module does). The gzip module's reader inflated in 8 KiB
    steps from Python: a third more time on the salsa takes."""
    out: list[bytes] = []
    total = 0
    while data and total < most:
        d = zlib.decompressobj(wbits=31)
        chunk = d.decompress(data, most - total)
        out.append(chunk)
        total += len(chunk)
        if d.unconsumed_tail or total >= most:
            break                       # the bound: the caller refuses the size
        if not d.eof:
            raise EOFError("Compressed file ended before the end-of-stream marker was "
                           "reached")
        data = d.unused_data.lstrip(b"\x00")
        if data and data[:2] != b"\x1f\x8b":
            raise OSError("Not a gzipped file (trailing data after the compressed stream)")
    return b"".join(out)


def _text(data: bytes) -> str:
    """``data`` decoded (UTF-8, else Latin-1) with universal newlines, as open(..., "rt")
    would read it (18_01.bvh mixes CRLF and LF); on the bytes (a CR is never part of a
    UTF-8 sequence), and only when there is a CR at all."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _read_text(path: Path) -> str:
    """The file's text, gzip-decompressed if it is gzip, newlines normalised to ``\\n``."""
    return _text(_read_bytes(path))


#: The first bytes of a BVH whose HIERARCHY and MOTION header are parsed as text (more when
#: they do not hold them); the rows are parsed from the bytes (decoding 90 MB of rows to
#: text took 0.07 s and another 90 MB of memory on a 120 000-frame take).
_HEAD_BYTES = 1 << 20

_LINE_END = re.compile(rb"\r\n|\r|\n")


def _parse_head(data: bytes, path: Path) -> tuple[list[_Node], _Header, int]:
    """:func:`_parse_hierarchy` of the first lines of ``data`` that hold the HIERARCHY and
    the MOTION header (the first megabyte to the last line end in it, four times more
    while the hierarchy goes on), and the byte offset of the first motion row. A problem
    is reported as the whole text's parse reports it."""
    k = _HEAD_BYTES
    while True:
        cut = len(data)
        if k < len(data):
            last = max(data.rfind(b"\n", 0, k), data.rfind(b"\r", 0, k))
            cut = last + 1 if last >= 0 else len(data)
        try:
            nodes, header = _parse_hierarchy(_text(data[:cut]), path)
        except InputError:
            if cut >= len(data):
                raise
            k *= 4
            continue
        # the first motion row starts after the line end of the Frame Time line
        ends = _LINE_END.finditer(data, 0, cut)
        start = cut
        for n, m in enumerate(ends, start=2):
            if n == header.first_line:
                start = m.end()
                break
        return nodes, header, start


def _parse_channels(parts: list[str], path: Path, lineno: int) -> list[str]:
    where = f"line {lineno}"
    try:
        count = int(parts[1])
    except (IndexError, ValueError):
        raise InputError(
            "CHANNELS must be followed by the number of channels and their names",
            file=path,
            where=where,
        ) from None
    tokens = parts[2:]
    if len(tokens) != count:
        raise InputError(
            f"CHANNELS says {count} channels but lists {len(tokens)}", file=path, where=where
        )
    out = []
    for tok in tokens:
        low = tok.lower()
        if len(low) < 2 or low[0] not in "xyz" or low[1:] not in ("position", "rotation"):
            raise InputError(
                f"unknown channel {tok!r}",
                file=path,
                where=where,
                hint="channels are Xposition, Yposition, Zposition, Xrotation, Yrotation, "
                "Zrotation",
            )
        out.append(low[0].upper() + low[1:])
    if len(set(out)) != len(out):
        raise InputError(f"a channel is listed twice: {' '.join(tokens)}", file=path, where=where)
    return out


def _parse_offset(parts: list[str], path: Path, lineno: int) -> list[float]:
    try:
        values = [float(x) for x in parts[1:]]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InputError(
            f"OFFSET must have 3 finite numbers, got {' '.join(parts[1:])!r}",
            file=path,
            where=f"line {lineno}",
        )
    return values


def _check_block(node: _Node, path: Path) -> None:
    """A closed block has its OFFSET and a channel layout kinesync can hold (3 rotation
    channels on every joint, position channels on the root only)."""
    label = {"root": "ROOT", "joint": "JOINT", "end": "End Site"}[node.kind]
    label = f"{label} {node.name}" if node.kind != "end" else label
    where = f"line {node.line}"
    if node.offset is None:
        raise InputError(
            f"{label} has no OFFSET",
            file=path,
            where=where,
            hint="every ROOT, JOINT and End Site block needs an OFFSET line",
        )
    if node.kind == "end":
        if node.channels:
            raise InputError(
                "an End Site cannot have CHANNELS", file=path, where=f"line {node.channels_line}"
            )
        return
    if node.channels is None:
        raise InputError(
            f"{label} has no CHANNELS",
            file=path,
            where=where,
            hint="every ROOT and JOINT block needs a CHANNELS line",
        )
    pos = [c for c in node.channels if c.endswith("position")]
    rot = [c for c in node.channels if c.endswith("rotation")]
    where = f"line {node.channels_line}"
    if node.kind == "joint" and pos:
        raise InputError(
            f"JOINT {node.name} has position channels, which are not supported (only the "
            "root may have them)",
            file=path,
            where=where,
            hint=_CONVERT_HINT,
        )
    if node.kind == "root" and len(pos) != 3:
        raise InputError(
            f"ROOT {node.name} must have 3 position channels, got {len(pos)}; this layout "
            "is not supported",
            file=path,
            where=where,
            hint=_CONVERT_HINT,
        )
    if len(rot) != 3:
        raise InputError(
            f"{label} has {len(rot)} rotation channels, which is not supported (every "
            "joint needs all 3)",
            file=path,
            where=where,
            hint=_CONVERT_HINT,
        )


@dataclass
class _Header:
    frames: str
    frames_line: int
    frame_time: str
    frame_time_line: int
    start: int  # character offset of the first motion row
    first_line: int  # its line number


def _parse_hierarchy(text: str, path: Path) -> tuple[list[_Node], _Header]:
    """Parse HIERARCHY and the MOTION header lines (checked, with line numbers)."""
    nodes: list[_Node] = []
    stack: list[int] = []  # open blocks (node indices)
    pending: int | None = None  # declared, waiting for its "{"
    seen_names: dict[str, int] = {}
    frames: tuple[str, int] | None = None
    state = "start"  # start -> hierarchy -> motion
    pos = 0
    lineno = 0
    n = len(text)

    def err(msg: str, line: int, hint: str | None = None) -> InputError:
        return InputError(msg, file=path, where=f"line {line}", hint=hint)

    while pos < n:
        end = text.find("\n", pos)
        if end < 0:
            end = n
        line = text[pos:end]
        pos = end + 1
        lineno += 1
        parts = line.split()
        if not parts:
            continue
        kw = parts[0].upper()
        if state == "start":
            if kw != "HIERARCHY":
                raise err(
                    "not a BVH file: its first line is not HIERARCHY",  # content not quoted
                    lineno,
                    "a BVH file starts with the line HIERARCHY",
                )
            state = "hierarchy"
            continue
        if state == "hierarchy":
            if kw in ("ROOT", "JOINT", "END"):
                if pending is not None:
                    raise err(f"expected '{{' after line {nodes[pending].line}", lineno)
                if kw == "END":
                    if len(parts) < 2 or parts[1].upper() != "SITE":
                        raise err(f"expected 'End Site', found {line.strip()!r}", lineno)
                    if not stack:
                        raise err("End Site outside any joint", lineno)
                    parent = stack[-1]
                    if nodes[parent].kind == "end":
                        raise err("End Site inside an End Site", lineno)
                    name = "EndSite" + nodes[parent].name  # as pybvh names them
                    nodes.append(_Node(name, "end", parent, lineno))
                else:
                    if len(parts) < 2:
                        raise err(f"{parts[0]} without a name", lineno)
                    name = " ".join(parts[1:])
                    if kw == "ROOT":
                        if nodes:
                            raise err(
                                f"second ROOT {name!r}: one skeleton per file is supported",
                                lineno,
                                "split the file into one BVH per performer",
                            )
                        parent = -1
                    else:
                        if not stack:
                            raise err(
                                f"JOINT {name!r} outside the ROOT block",
                                lineno,
                                "check the braces { } above this line",
                            )
                        parent = stack[-1]
                        if nodes[parent].kind == "end":
                            raise err(f"JOINT {name!r} inside an End Site", lineno)
                    if name in seen_names:
                        raise err(
                            f"joint name {name!r} is used twice (first at line {seen_names[name]})",
                            lineno,
                            "give every joint its own name",
                        )
                    seen_names[name] = lineno
                    nodes.append(_Node(name, kw.lower(), parent, lineno))
                pending = len(nodes) - 1
            elif kw == "{":
                if pending is None:
                    raise err("'{' without a ROOT, JOINT or End Site before it", lineno)
                stack.append(pending)
                pending = None
            elif kw == "}":
                if pending is not None:
                    raise err(f"expected '{{' after line {nodes[pending].line}", lineno)
                if not stack:
                    raise err(
                        "'}' closes nothing (unbalanced braces)",
                        lineno,
                        "remove it or check the braces above",
                    )
                node = nodes[stack.pop()]
                _check_block(node, path)
            elif kw in ("OFFSET", "CHANNELS"):
                if pending is not None or not stack:
                    raise err(f"{parts[0]} outside a joint block", lineno)
                node = nodes[stack[-1]]
                if kw == "OFFSET":
                    if node.offset is not None:
                        raise err(f"second OFFSET in the block of {node.name}", lineno)
                    node.offset = _parse_offset(parts, path, lineno)
                else:
                    if node.channels is not None:
                        raise err(f"second CHANNELS in the block of {node.name}", lineno)
                    chans = _parse_channels(parts, path, lineno)
                    node.channels = chans if (chans or node.kind != "end") else None
                    node.channels_line = lineno
            elif kw == "MOTION":
                if not nodes:
                    raise err("MOTION before any ROOT", lineno, "the HIERARCHY has no skeleton")
                if pending is not None or stack:
                    top = nodes[stack[-1]] if stack else nodes[pending]  # type: ignore[index]
                    raise err(
                        f"MOTION while {len(stack) + (pending is not None)} block(s) are "
                        f"still open (unbalanced braces: the block of {top.name!r} from "
                        f"line {top.line} is not closed)",
                        lineno,
                        "add the missing '}'",
                    )
                state = "motion"
            else:
                raise err(f"unexpected {parts[0]!r} in the HIERARCHY", lineno)
            continue
        # state == "motion": the two header lines
        if kw == "FRAMES:" and frames is None:
            frames = (parts[1] if len(parts) > 1 else "", lineno)
        elif kw == "FRAME" and len(parts) > 1 and parts[1].upper() == "TIME:":
            if frames is None:
                raise err(
                    "'Frame Time:' before 'Frames:'",
                    lineno,
                    "the MOTION section starts with 'Frames: N' then 'Frame Time: T'",
                )
            ft = parts[2] if len(parts) > 2 else ""
            return nodes, _Header(frames[0], frames[1], ft, lineno, min(pos, n), lineno + 1)
        else:
            raise err(
                f"expected 'Frames:' and 'Frame Time:' after MOTION, found {line.strip()[:40]!r}",
                lineno,
            )
    if state == "start":
        raise InputError("not a BVH file: it is empty", file=path)
    if state == "hierarchy":
        if stack or pending is not None:
            raise InputError(
                "the file ends inside the HIERARCHY (unbalanced braces, no MOTION section)",
                file=path,
                where=f"line {lineno}",
                hint="is the file complete?",
            )
        raise InputError(
            "no MOTION section", file=path, where=f"line {lineno}", hint="is the file complete?"
        )
    raise InputError(
        "MOTION section without 'Frames:' and 'Frame Time:'",
        file=path,
        where=f"line {lineno}",
        hint="is the file complete?",
    )


def _motion_problem(
    motion: str, first_line: int, n_frames: int, n_cols: int, path: Path, frames_line: int
) -> InputError:
    """Find the first bad motion row (slow path: only when the fast parse failed)."""
    row = 0
    last_line = first_line
    lines = motion.split("\n")
    last_k = max((k for k, ln in enumerate(lines) if ln.strip()), default=0)
    for k, line in enumerate(lines):
        parts = line.split()
        if not parts:
            continue
        lineno = first_line + k
        last_line = lineno
        where = f"line {lineno} (frame {row})"
        if row >= n_frames:
            return InputError(
                f"more motion rows than 'Frames: {n_frames}' (line {frames_line})",
                file=path,
                where=where,
                hint="fix the 'Frames:' count or remove the extra rows",
            )
        if len(parts) != n_cols:
            cut = k == last_k and len(parts) < n_cols
            return InputError(
                f"motion row has {len(parts)} values but the hierarchy declares {n_cols} channels",
                file=path,
                where=where,
                hint="the file looks cut off; re-export it"
                if cut
                else "every row needs one value per channel",
            )
        for tok in parts:
            try:
                float(tok)
            except ValueError:
                return InputError(f"{tok!r} is not a number", file=path, where=where)
        row += 1
    if row < n_frames:
        return InputError(
            f"the MOTION block is truncated: 'Frames: {n_frames}' (line {frames_line}) but "
            f"only {row} rows",
            file=path,
            where=f"line {last_line}",
            hint=f"the file looks cut off; re-export it, or set 'Frames: {row}'",
        )
    return InputError("cannot read the MOTION block", file=path, where=f"line {first_line}")


def _row_line(motion: str, first_line: int, row: int) -> int:
    """Line number of motion row ``row`` (blank lines skipped)."""
    r = 0
    for k, line in enumerate(motion.split("\n")):
        if line.strip():
            if r == row:
                return first_line + k
            r += 1
    return first_line


def _snap_frame_time(frame_time: float) -> float:
    """Snap to an exact 1/n when within 0.01 % (0.008333 -> 1/120), as pybvh does."""
    rate = round(1.0 / frame_time)
    if rate >= 1 and abs(1.0 / rate - frame_time) / frame_time < 1e-4:
        return 1.0 / rate
    return frame_time


@kernel
def _motion_kernel(buf, n_rows, n_cols, p10, dec, spans):
    """The MOTION rows as an (n_rows, n_cols) array in one pass (blank lines skipped);
    ok False when the shape differs or a token is not a plain decimal (then the general
    path decides and names the problem). ``dec`` (n_cols,) int64 of zeros: each column's
    most digits after the decimal point (-1 once a token has an exponent); ``spans``
    (n_rows, 2) int64: each row's bytes in ``buf`` from its first token to the end of its
    last."""
    buf, p10, dec, spans = borrow(buf), borrow(p10), borrow(dec), borrow(spans)
    out = np.empty((n_rows, n_cols))
    r = 0
    c = 0
    p = 0
    size = buf.size
    while p < size:
        ch = buf[p]
        if ch == 10:
            if c != 0:
                if c != n_cols:
                    return out, False
                r += 1
                c = 0
            p += 1
            continue
        if ch <= 32:
            p += 1
            continue
        if r >= n_rows or c >= n_cols:
            return out, False
        if c == 0:
            spans[r, 0] = p
        # one pass over a plain decimal (the common case), else the general parse
        neg, mant, _, nfrac, q, plain = dtext.scan_decimal(buf, p, size)
        if plain and mant <= dtext.MANT_MAX:
            v = mant / p10[nfrac]
            out[r, c] = -v if neg else v
            if nfrac > dec[c] >= 0:
                dec[c] = nfrac
        else:
            q = p
            while q < size and buf[q] > 32:
                q += 1
            v, ok = dtext.parse_token(buf, p, q, p10)
            if not ok:
                return out, False
            out[r, c] = v
            dec[c] = -1
        c += 1
        if c == n_cols:
            spans[r, 1] = q
        p = q
    if c != 0:
        if c != n_cols:
            return out, False
        r += 1
    return out, r == n_rows


def _loadtxt(motion: str) -> np.ndarray | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data"
            return np.loadtxt(io.StringIO(motion), dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return None


def _parse_motion(data: bytes, start: int, header: _Header, n_cols: int, path: Path
                  ) -> tuple[np.ndarray, float, tuple[int, ...] | None, np.ndarray | None]:
    """The MOTION rows of the BVH ``data`` from byte ``start`` (the first row; ``header``
    from :func:`_parse_head`) as an (N, n_cols) array, read-only, the frame time, each
    column's decimals (:attr:`_Layout.decimals`) and each row's byte span in ``data``
    (:class:`RowsText`; both None from the slow path): one compiled pass over the bytes;
    when it fails, the whole file as text finds and names the problem (or reads a number
    the pass does not)."""
    frames_line, ft_line, first_line = header.frames_line, header.frame_time_line, header.first_line
    try:
        n_frames = int(header.frames)
    except ValueError:
        raise InputError(
            f"'Frames:' must be a whole number, got {header.frames!r}",
            file=path,
            where=f"line {frames_line}",
        ) from None
    if n_frames <= 0:
        raise InputError(
            f"'Frames: {n_frames}': the file has no motion",
            file=path,
            where=f"line {frames_line}",
            hint="export at least one frame",
        )
    try:
        frame_time = float(header.frame_time)
    except ValueError:
        raise InputError(
            f"'Frame Time:' must be a number, got {header.frame_time!r}",
            file=path,
            where=f"line {ft_line}",
        ) from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InputError(
            f"'Frame Time: {header.frame_time}' must be a positive number of seconds",
            file=path,
            where=f"line {ft_line}",
            hint="e.g. 0.0083333 for 120 fps",
        )
    if not 1.0 / MAX_FPS <= frame_time <= 1.0 / MIN_FPS:
        raise InputError(
            f"'Frame Time: {header.frame_time}' is not a plausible frame time: kinesync "
            f"reads {MIN_FPS:g} to {MAX_FPS:g} frames per second "
            f"({1.0 / MAX_FPS:g} to {1.0 / MIN_FPS:g} s per frame)",
            file=path,
            where=f"line {ft_line}",
            hint="e.g. 0.0083333 for 120 fps",
        )
    if n_frames > MAX_SOURCE_FRAMES:
        raise InputError(
            f"'Frames: {n_frames}' is more than the {MAX_SOURCE_FRAMES} frames kinesync "
            "reads in one take",
            file=path,
            where=f"line {frames_line}",
            hint="split the take",
        )
    raw: np.ndarray | None = None
    rows = np.frombuffer(data, np.uint8, offset=start)  # a row with another byte fails
    ok = False
    dec = np.zeros(n_cols, np.int64)
    spans = np.zeros((n_frames, 2), np.int64) if n_frames * n_cols <= rows.size // 2 + 1 \
        else np.zeros((0, 2), np.int64)
    if spans.size:  # each value takes 2 bytes at least
        fast, ok = _motion_kernel(rows, n_frames, n_cols, dtext.P10, dec, spans)
    del rows
    motion: str | None = None

    def text() -> str:   # the rows as text, for the slow path: the whole file decoded
        full = _text(data)
        return full[_parse_hierarchy(full, path)[1].start:]

    if ok:
        raw = fast
    else:
        motion = text()
        raw = _loadtxt(motion)
    if raw is None or raw.shape != (n_frames, n_cols):
        raise _motion_problem(motion if motion is not None else text(), first_line,
                              n_frames, n_cols, path, frames_line)
    finite = np.isfinite(raw).all(axis=1)
    if not finite.all():
        motion = motion if motion is not None else text()
        bad = int(np.flatnonzero(~finite)[0])
        raise InputError(
            "NaN or infinite value in the motion",
            file=path,
            where=f"line {_row_line(motion, first_line, bad)} (frame {bad})",
            hint="fix or drop that frame (fill the gap in the capture software)",
        )
    raw.setflags(write=False)
    if not ok:
        return raw, frame_time, None, None
    spans += start
    return raw, frame_time, tuple(dec.tolist()), spans


def _build(nodes: list[_Node]) -> tuple[list[BvhNode], _Layout]:
    """The skeleton's nodes and the column layout; the root's positions may be in any
    order."""
    objs: list[BvhNode] = []
    channels: list[tuple[str, ...]] = []
    rot_cols: list[tuple[int, int, int]] = []
    orders: list[str] = []
    root_pos_cols = (0, 1, 2)
    col = 0
    for nd in nodes:
        parent = objs[nd.parent] if nd.parent >= 0 else None
        if nd.kind == "end":
            obj = BvhNode(nd.name, np.asarray(nd.offset), parent, end_site=True)
        else:
            assert nd.channels is not None
            rot = [c for c in nd.channels if c.endswith("rotation")]
            order = "".join(c[0] for c in rot)
            cols = {c: col + i for i, c in enumerate(nd.channels)}
            if nd.kind == "root":
                root_pos_cols = tuple(cols[a + "position"] for a in _AXES)  # type: ignore[assignment]
            obj = BvhNode(nd.name, np.asarray(nd.offset), parent, list(order))
            channels.append(tuple(nd.channels))
            rot_cols.append(tuple(cols[c] for c in rot))  # type: ignore[arg-type]
            orders.append(order)
            col += len(nd.channels)
        if parent is not None:
            parent.children.append(obj)
        objs.append(obj)
    layout = _Layout(
        tuple(channels), np.empty((0, col)), root_pos_cols, tuple(rot_cols), tuple(orders)
    )
    return objs, layout


# ------------------------------------------------------------------------------------------
# forward kinematics

_jit = kernel  # numba, cached; recompiled when any kernel module changes (io/kernel.py)


@_jit
def _fk_kernel(raw, cols, axes, parent, joint, offsets, root_cols, scale, out):
    """World positions ``out`` (N, nodes, 3), times ``scale``, from the MOTION rows ``raw``
    (N, C): each joint's declared angles in degrees at its columns ``cols`` (J, 3; taken to
    radians, cos and sin here, no temporaries), its rotation axes (J, 3: 0 X, 1 Y, 2 Z;
    R = R_a0 @ R_a1 @ R_a2, intrinsic), each node's parent (-1: root) and joint number (-1:
    end site), offsets (nodes, 3) and the root's position columns ``root_cols`` (3,). The
    root sits at its position channels (its OFFSET not added); a child at
    p_parent + R_parent @ offset."""
    raw, cols, axes, parent, joint = borrow(raw), borrow(cols), borrow(axes), borrow(parent), \
        borrow(joint)
    offsets, root_cols, out = borrow(offsets), borrow(root_cols), borrow(out)
    n = raw.shape[0]
    nodes = parent.size
    to_rad = math.pi / 180.0   # numpy's deg2rad: the same product
    rot = np.empty((nodes, 9))  # world rotation of each node, row-major
    for f in range(n):
        for i in range(nodes):
            p = parent[i]
            if p < 0:
                out[f, i, 0] = raw[f, root_cols[0]]
                out[f, i, 1] = raw[f, root_cols[1]]
                out[f, i, 2] = raw[f, root_cols[2]]
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
            else:
                r0, r1, r2 = rot[p, 0], rot[p, 1], rot[p, 2]
                r3, r4, r5 = rot[p, 3], rot[p, 4], rot[p, 5]
                r6, r7, r8 = rot[p, 6], rot[p, 7], rot[p, 8]
                ox, oy, oz = offsets[i, 0], offsets[i, 1], offsets[i, 2]
                out[f, i, 0] = out[f, p, 0] + (r0 * ox + r1 * oy + r2 * oz)
                out[f, i, 1] = out[f, p, 1] + (r3 * ox + r4 * oy + r5 * oz)
                out[f, i, 2] = out[f, p, 2] + (r6 * ox + r7 * oy + r8 * oz)
            j = joint[i]
            if j < 0:
                continue
            for k in range(3):  # right-multiply by the elementary rotation about axes[j, k]
                a = raw[f, cols[j, k]] * to_rad
                if a == 0.0:    # no turn (a fifth of a CMU take's angles): no sin, cos
                    continue
                c = math.cos(a)
                s = math.sin(a)
                ax = axes[j, k]
                if ax == 0:  # columns 1, 2
                    r1, r2 = c * r1 + s * r2, c * r2 - s * r1
                    r4, r5 = c * r4 + s * r5, c * r5 - s * r4
                    r7, r8 = c * r7 + s * r8, c * r8 - s * r7
                elif ax == 1:  # columns 2, 0
                    r2, r0 = c * r2 + s * r0, c * r0 - s * r2
                    r5, r3 = c * r5 + s * r3, c * r3 - s * r5
                    r8, r6 = c * r8 + s * r6, c * r6 - s * r8
                else:  # columns 0, 1
                    r0, r1 = c * r0 + s * r1, c * r1 - s * r0
                    r3, r4 = c * r3 + s * r4, c * r4 - s * r3
                    r6, r7 = c * r6 + s * r7, c * r7 - s * r6
            rot[i, 0], rot[i, 1], rot[i, 2] = r0, r1, r2
            rot[i, 3], rot[i, 4], rot[i, 5] = r3, r4, r5
            rot[i, 6], rot[i, 7], rot[i, 8] = r6, r7, r8
        if scale != 1.0:
            for i in range(nodes):
                out[f, i, 0] *= scale
                out[f, i, 1] *= scale
                out[f, i, 2] *= scale


def _radians(raw: np.ndarray, rot_cols: Sequence[Sequence[int]]) -> np.ndarray:
    """(N, J, 3) joint angles in radians from the (N, C) degree columns ``rot_cols``: one
    ``np.take`` along the columns, converted in place (numpy's fancy index ``raw[:, cols]``
    with a 2-D ``cols`` took 2.8x as long, 0.19 s for a 120 000-frame CMU take)."""
    cols = np.asarray(rot_cols, dtype=np.intp)
    rad = np.take(raw, cols.ravel(), axis=1)
    np.deg2rad(rad, out=rad)
    return rad.reshape(raw.shape[0], *cols.shape)


def _fk_positions(nodes: list[_Node], layout: _Layout, raw: np.ndarray,
                  scale: float = 1.0) -> np.ndarray:
    """(N, nodes, 3) world positions of every node (end sites included, file order) in
    file units times ``scale``: one compiled pass over the frames, straight from the
    MOTION rows ``raw`` (no array of angles in radians: 90 MB for a 120 000-frame take)."""
    axes = np.array([[_AXES.index(a) for a in o] for o in layout.orders], np.int64)
    cols = np.array(layout.rot_cols, np.int64).reshape(-1, 3)
    parent = np.array([nd.parent for nd in nodes], np.int64)
    joint = np.full(len(nodes), -1, np.int64)
    k = 0
    for i, nd in enumerate(nodes):
        if nd.kind != "end":
            joint[i] = k
            k += 1
    offsets = np.array([nd.offset for nd in nodes], np.float64).reshape(-1, 3)
    out = np.empty((raw.shape[0], len(nodes), 3))
    _fk_kernel(np.ascontiguousarray(raw, dtype=np.float64), cols, axes.reshape(-1, 3), parent,
               joint, offsets, np.array(layout.root_pos_cols, np.int64), float(scale), out)
    return out


def read_bvh(path: str | Path, *, metres_per_unit: float = 1.0) -> BvhTake:
    """Read a ``.bvh`` or ``.bvh.gz`` file and compute world positions (metres).

    Raises :class:`InputError` naming the file and line for anything wrong with it.
    """
    p = Path(path)
    if not (math.isfinite(metres_per_unit) and metres_per_unit > 0):
        raise InputError(
            f"metres per unit must be a positive number, got {metres_per_unit!r}", file=p
        )
    data, ident = _read_bytes_identity(p)
    nodes, header, start = _parse_head(data, p)
    objs, layout = _build(nodes)
    raw, frame_time, decimals, spans = _parse_motion(data, start, header,
                                                     layout.raw.shape[1], p)
    del data
    text = (RowsText(p.resolve(), ident, spans)
            if spans is not None and ident is not None else None)
    layout = _Layout(layout.channels, raw, layout.root_pos_cols, layout.rot_cols, layout.orders,
                     decimals, text)
    root_pos = raw[:, list(layout.root_pos_cols)]
    bvh = Skeleton(nodes=objs, root_pos=root_pos, frame_time=_snap_frame_time(frame_time),
                   degrees=(raw, layout.rot_cols))
    try:
        positions = _fk_positions(nodes, layout, raw, metres_per_unit)
    except ValueError as e:
        raise InputError(f"cannot compute this skeleton's positions: {e}", file=p) from e
    # two reductions (NaN, an overflow in the FK, propagates into both), no temporaries;
    # only a take that fails looks for the frame
    if not -MAX_COORD_M <= positions.min() <= positions.max() <= MAX_COORD_M:
        far = ~(np.abs(positions) <= MAX_COORD_M)
        frame = int(np.argwhere(far)[0][0])
        raise InputError(f"a joint is more than {MAX_COORD_M:g} m from the origin (or not "
                         f"finite) in frame {frame}", file=p, hint="check the units")
    positions.setflags(write=False)
    return BvhTake(
        path=p,
        bvh=bvh,
        metres_per_unit=float(metres_per_unit),
        fps=1.0 / bvh.frame_time,
        node_names=tuple(nd.name for nd in bvh.nodes),
        positions=positions,
        _layout=layout,
    )


def world_positions(take: BvhTake, source_frames: np.ndarray | None = None) -> np.ndarray:
    """(M, J, 3) world positions in metres at integer source frames (all frames if None)."""
    if source_frames is None:
        return take.positions
    idx = np.asarray(source_frames)
    if idx.dtype.kind == "f":
        if not np.all(idx == np.round(idx)):
            raise ValueError("world_positions takes integer frame indices")
        idx = idx.astype(np.intp)
    return take.positions[idx]


# ------------------------------------------------------------------------------------------
# writing


def _layout_from_bvh(bvh: Skeleton) -> _Layout:
    """The canonical layout (root XYZ position first, as pybvh writes) for a take built
    without one."""
    joints = [nd for nd in bvh.nodes if not nd.is_end_site()]
    channels, rot_cols, orders = [], [], []
    col = 3
    for k, nd in enumerate(joints):
        order = "".join(nd.rot_channels)
        toks = tuple(a + "rotation" for a in order)
        channels.append((("Xposition", "Yposition", "Zposition") if k == 0 else ()) + toks)
        rot_cols.append((col, col + 1, col + 2))
        orders.append(order)
        col += 3
    n = bvh.frame_count
    raw = np.concatenate([bvh.root_pos, np.rad2deg(bvh.joint_angles).reshape(n, -1)], axis=1)
    return _Layout(tuple(channels), raw, (0, 1, 2), tuple(rot_cols), tuple(orders))


def _fmt_offset(x: float) -> str:
    s = f"{x:.6f}"
    return s if float(s) == x else repr(float(x))


def _hierarchy_text(bvh: Skeleton, layout: _Layout) -> str:
    """The HIERARCHY block of ``bvh`` with the channels of ``layout``: an explicit stack,
    no recursion, so skeletons of any depth write."""
    joint_no = {id(nd): k for k, nd in enumerate(n for n in bvh.nodes if not n.is_end_site())}
    out: list[str] = ["HIERARCHY"]
    stack: list[tuple[BvhNode, int, bool]] = [(bvh.root, 0, False)]
    while stack:
        nd, depth, closing = stack.pop()
        tab = "\t" * depth
        if closing:
            out.append(f"{tab}}}")
            continue
        off = " ".join(_fmt_offset(v) for v in nd.offset)
        if nd.is_end_site():
            out.extend([f"{tab}End Site", f"{tab}{{", f"{tab}\tOFFSET {off}", f"{tab}}}"])
            continue
        chans = layout.channels[joint_no[id(nd)]]
        out.extend(
            [
                f"{tab}{'ROOT' if nd.parent is None else 'JOINT'} {nd.name}",
                f"{tab}{{",
                f"{tab}\tOFFSET {off}",
                f"{tab}\tCHANNELS {len(chans)} {' '.join(chans)}",
            ]
        )
        stack.append((nd, depth, True))
        for child in reversed(nd.children):
            stack.append((child, depth + 1, False))
    return "\n".join(out) + "\n"


@kernel
def _rows_kernel(raw, i0, i1, iref, frac, interp, cols, axes, yaw_q, turn, out, gimbal):
    """New Euler angles of every joint of every output row, row by row (cache friendly):
    the source rotations at frames i0 and i1 (degrees, intrinsic ``axes[j]``) slerped by
    ``frac``, the root's turned by ``yaw_q`` where ``turn``, back to Euler angles nearest
    the source at ``iref`` (the arithmetic of geometry.quat_from_euler / slerp / quat_mul /
    nearest_euler). Only rows with ``interp`` (or, for the root, ``turn``) change; rows in
    gimbal lock are flagged in ``gimbal`` (M, J) for the general path."""
    raw, i0, i1, iref, frac = borrow(raw), borrow(i0), borrow(i1), borrow(iref), borrow(frac)
    interp, cols, axes, yaw_q = borrow(interp), borrow(cols), borrow(axes), borrow(yaw_q)
    turn, out, gimbal = borrow(turn), borrow(out), borrow(gimbal)
    rm = np.empty((3, 3))
    qq = np.empty((2, 4))
    for r in range(frac.size):
        for jt in range(cols.shape[0]):
            rot = jt == 0 and turn[r]
            if not (interp[r] or rot):
                continue
            i, j, k = axes[jt, 0], axes[jt, 1], axes[jt, 2]
            par = 1.0 if (j - i) % 3 == 1 else -1.0  # cyclic order (XYZ, YZX, ZXY): +1
            for w in range(2):
                src = i0[r] if w == 0 else i1[r]
                q0, q1, q2, q3 = 0.0, 0.0, 0.0, 1.0
                for a in range(3):
                    h = np.deg2rad(raw[src, cols[jt, a]]) / 2.0
                    sh = np.sin(h)
                    ax = axes[jt, a]
                    e0 = sh if ax == 0 else 0.0
                    e1 = sh if ax == 1 else 0.0
                    e2 = sh if ax == 2 else 0.0
                    e3 = np.cos(h)
                    # q = q * e (Hamilton, scalar last)
                    x = q3 * e0 + e3 * q0 + (q1 * e2 - q2 * e1)
                    y = q3 * e1 + e3 * q1 + (q2 * e0 - q0 * e2)
                    z = q3 * e2 + e3 * q2 + (q0 * e1 - q1 * e0)
                    ww = q3 * e3 - (q0 * e0 + q1 * e1 + q2 * e2)
                    q0, q1, q2, q3 = x, y, z, ww
                qq[w, 0], qq[w, 1], qq[w, 2], qq[w, 3] = q0, q1, q2, q3
            t = frac[r]
            d = (qq[0, 0] * qq[1, 0] + qq[0, 1] * qq[1, 1] + qq[0, 2] * qq[1, 2]
                 + qq[0, 3] * qq[1, 3])
            sg = -1.0 if d < 0 else 1.0
            d = min(max(abs(d), 0.0), 1.0)
            theta = np.arccos(d)
            sn = np.sin(theta)
            if sn < 1e-9:
                w0 = 1.0 - t
                w1 = t
            else:
                w0 = np.sin((1.0 - t) * theta) / sn
                w1 = np.sin(t * theta) / sn
            w1 *= sg
            x = w0 * qq[0, 0] + w1 * qq[1, 0]
            y = w0 * qq[0, 1] + w1 * qq[1, 1]
            z = w0 * qq[0, 2] + w1 * qq[1, 2]
            ww = w0 * qq[0, 3] + w1 * qq[1, 3]
            nrm = np.sqrt(x * x + y * y + z * z + ww * ww)
            x, y, z, ww = x / nrm, y / nrm, z / nrm, ww / nrm
            if rot:
                p = yaw_q[r] if yaw_q.shape[0] > 1 else yaw_q[0]
                nx = p[3] * x + ww * p[0] + (p[1] * z - p[2] * y)
                ny = p[3] * y + ww * p[1] + (p[2] * x - p[0] * z)
                nz = p[3] * z + ww * p[2] + (p[0] * y - p[1] * x)
                nw = p[3] * ww - (p[0] * x + p[1] * y + p[2] * z)
                x, y, z, ww = nx, ny, nz, nw
            # rotation matrix of the unit quaternion
            rm[0, 0] = 1.0 - 2.0 * (y * y + z * z)
            rm[0, 1] = 2.0 * (x * y - z * ww)
            rm[0, 2] = 2.0 * (x * z + y * ww)
            rm[1, 0] = 2.0 * (x * y + z * ww)
            rm[1, 1] = 1.0 - 2.0 * (x * x + z * z)
            rm[1, 2] = 2.0 * (y * z - x * ww)
            rm[2, 0] = 2.0 * (x * z - y * ww)
            rm[2, 1] = 2.0 * (y * z + x * ww)
            rm[2, 2] = 1.0 - 2.0 * (x * x + y * y)
            cb = np.sqrt(rm[i, i] * rm[i, i] + rm[i, j] * rm[i, j])
            if cb < 1e-6:
                gimbal[r, jt] = True
                continue
            e0 = np.rad2deg(np.arctan2(-par * rm[j, k], rm[k, k]))
            e1 = np.rad2deg(np.arctan2(par * rm[i, k], cb))
            e2 = np.rad2deg(np.arctan2(-par * rm[i, j], rm[i, i]))
            ref0 = raw[iref[r], cols[jt, 0]]
            ref1 = raw[iref[r], cols[jt, 1]]
            ref2 = raw[iref[r], cols[jt, 2]]
            b0 = e0 + 360.0 * np.rint((ref0 - e0) / 360.0)
            b1 = e1 + 360.0 * np.rint((ref1 - e1) / 360.0)
            b2 = e2 + 360.0 * np.rint((ref2 - e2) / 360.0)
            t0, t1, t2 = e0 + 180.0, 180.0 - e1, e2 + 180.0
            t0 = t0 + 360.0 * np.rint((ref0 - t0) / 360.0)
            t1 = t1 + 360.0 * np.rint((ref1 - t1) / 360.0)
            t2 = t2 + 360.0 * np.rint((ref2 - t2) / 360.0)
            db = abs(b0 - ref0) + abs(b1 - ref1) + abs(b2 - ref2)
            dt = abs(t0 - ref0) + abs(t1 - ref1) + abs(t2 - ref2)
            if dt < db:
                b0, b1, b2 = t0, t1, t2
            out[r, cols[jt, 0]] = b0
            out[r, cols[jt, 1]] = b1
            out[r, cols[jt, 2]] = b2


def write_bvh(
    path: str | Path,
    take: BvhTake,
    *,
    source_frames: np.ndarray,
    root_m: np.ndarray,
    yaw_rad: float | np.ndarray = 0.0,
    up: int = 1,
    fps: float,
) -> None:
    """Write ``take`` resampled and moved (:func:`edited_rows`: output frame j shows source
    frame ``source_frames[j]``, root at ``root_m[j]``, the root's rotation turned by
    ``yaw_rad`` about axis ``up``). The input's hierarchy and channel order are kept; each
    column carries its input's digits (:func:`row_decimals`), and a row on a source frame
    keeps the input's text after the root's channels (:class:`_RowCopier`). The file is
    replaced atomically.
    """
    p = Path(path)
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    sf = np.asarray(source_frames, dtype=np.float64)
    root = np.asarray(root_m, dtype=np.float64)
    m = sf.size
    per_frame = np.ndim(yaw_rad) != 0
    if sf.ndim != 1 or m == 0 or root.shape != (m, 3) or (per_frame
                                                          and np.shape(yaw_rad) != (m,)):
        # edited_rows words the problem
        edited_rows(take, source_frames=sf, root_m=root, yaw_rad=yaw_rad, up=up)
    layout = channel_layout(take)
    # The input's channel order is kept (a root's rotations may come before its
    # positions). The rows are "%.{d}f" of each column's decimals, formatted by a compiled
    # kernel (byte for byte what Python's % gives).
    decimals = row_decimals(layout)
    head = (
        _hierarchy_text(take.bvh, layout) + f"MOTION\nFrames: {m}\nFrame Time: {1.0 / fps!r}\n"
    ).encode("utf-8")

    # one buffer for the text of every block (each block is written before the next is
    # made): a fresh one per block took a third longer
    text = np.empty(fixed_rows_bytes(min(m, _WRITE_ROWS), layout.raw.shape[1]),
                    np.uint8)

    copier = _RowCopier.of(layout, sf)
    n_root = len(layout.channels[0]) if layout.channels else 0

    def rows(lo: int, hi: int) -> np.ndarray:
        edited = edited_rows(take, source_frames=sf[lo:hi], root_m=root[lo:hi],
                             yaw_rad=yaw_rad[lo:hi] if per_frame else yaw_rad,  # type: ignore[index]
                             up=up)
        if copier is not None:
            got = copier.rows(lo, hi, fixed_rows(edited[:, :n_root], decimals[:n_root], text))
            if got is not None:
                return got
        return fixed_rows(edited, decimals, text)

    try:
        if p.name.endswith(".gz"):
            atomic_write(p, gzip.compress(b"".join((head, rows(0, m).tobytes()))))
            return
        # a block of rows at a time (the rows of a row do not depend on the others): the
        # whole of a 120 000-frame take's rows and text were 90 and 110 MB more to hold
        atomic_write_parts(p, itertools.chain((head,), (rows(lo, min(m, lo + _WRITE_ROWS))
                                                        for lo in range(0, m, _WRITE_ROWS))))
    finally:
        if copier is not None:
            copier.close()


class _RowCopier:
    """The rows of :func:`write_bvh` that show a source frame as it is (every output frame
    on a source frame: the take's own rate, or a whole fraction of it) copied from the
    input's bytes after the root's channels, which are the only values the edit changes
    there (its position, its turn): the input's text stays the input's (every digit, its
    spacing), and copying is a third of the time of formatting 90 of 96 values a row. Only
    from the file the take was read from, unchanged since (:func:`file_identity`), with
    the output's source frames in order; else (a gzip file, a resampled take, a changed
    file) the rows are formatted."""

    def __init__(self, fh: Any, spans: np.ndarray, src: np.ndarray, skip: int) -> None:
        self.fh, self.spans, self.src, self.skip = fh, spans, src, skip
        self.chunk = np.empty(0, np.uint8)
        self.out = np.empty(0, np.uint8)
        self.failed = False

    @classmethod
    def of(cls, layout: ChannelLayout, sf: np.ndarray) -> _RowCopier | None:
        t = layout.text
        n = layout.raw.shape[0]
        if t is None or len(t.spans) != n or not layout.channels or sf.size == 0:
            return None
        near = np.round(sf)
        if not (np.abs(sf - near) < 1e-9).all() or near.min() < 0 or near.max() > n - 1:
            return None
        src = near.astype(np.intp)
        if (np.diff(src) < 0).any():
            return None
        try:   # the checked opener: a FIFO put where the take was is refused, not waited on
            fh = open_input(t.path, "BVH", "bvh")
        except InputError:
            return None
        try:
            same = file_identity(os.fstat(fh.fileno())) == t.identity
        except OSError:
            same = False
        if not same:
            fh.close()
            return None
        return cls(fh, t.spans, src, len(layout.channels[0]))

    def rows(self, lo: int, hi: int, head: np.ndarray) -> np.ndarray | None:
        """Output rows ``lo:hi``: each row of ``head`` (the root's values, formatted, one
        line a row) followed by the rest of its source row as the file has it; None where
        the file cannot give those bytes (then this and every later block is formatted)."""
        if self.failed:
            return None
        src = self.src[lo:hi]
        a, e = int(self.spans[src[0], 0]), int(self.spans[src[-1], 1])
        size = e - a
        rows = int((self.spans[src, 1] - self.spans[src, 0]).sum())
        if size > 4 * rows + (1 << 20):
            return None   # a sparse sample of the take (a low output rate): this block formatted
        if self.chunk.size < size:
            self.chunk = np.empty(size, np.uint8)
        try:
            self.fh.seek(a)
            got = self.fh.readinto(self.chunk[:size].data)
        except OSError:
            got = -1
        if got != size:
            self.failed = True
            return None
        need = head.size + rows + len(src)
        if self.out.size < need:
            self.out = np.empty(need, np.uint8)
        end = _splice_rows_kernel(head, self.chunk, a, self.spans, src, self.skip, self.out)
        if end < 0:
            self.failed = True
            return None
        return self.out[:end]

    def close(self) -> None:
        self.fh.close()


@kernel
def _splice_rows_kernel(head, chunk, base, spans, src, skip, out):
    """Row j: ``head``'s line j (its newline left out), then source row ``src[j]`` of the
    file (``spans``, from byte ``base`` in ``chunk``) from the end of its first ``skip``
    values to the end of its last, then a newline; the bytes written, or -1 when a row of
    the file is not as read (fewer values than ``skip``, a newline among them)."""
    head, chunk, spans, src, out = borrow(head), borrow(chunk), borrow(spans), borrow(src), \
        borrow(out)
    q = 0
    h = 0
    nh = head.size
    for j in range(src.size):
        while h < nh and head[h] != 10:
            out[q] = head[h]
            q += 1
            h += 1
        h += 1
        a = spans[src[j], 0] - base
        e = spans[src[j], 1] - base
        p = a
        t = 0
        while t < skip:          # past the root's values: the value, then its separator
            if p >= e:
                return -1
            while p < e and chunk[p] > 32:
                p += 1
            t += 1
            if t < skip:
                while p < e and chunk[p] <= 32:
                    if chunk[p] == 10:
                        return -1
                    p += 1
        out[q:q + e - p] = chunk[p:e]   # the span holds no newline: the reader's, unchanged
        q += e - p
        out[q] = 10
        q += 1
    return q


#: Output rows formatted and written at a time by :func:`write_bvh`.
_WRITE_ROWS = 8192

#: Digits after the point that :func:`write_bvh` writes: ``ROW_DECIMALS`` where the input
#: does not say (a take built in memory, a value with an exponent), at least
#: ``MIN_ROW_DECIMALS`` for a resampled value and ``ROOT_DECIMALS`` for the root's
#: channels (what the edit moves and turns), at most ``MAX_ROW_DECIMALS``.
ROW_DECIMALS = 6
MIN_ROW_DECIMALS = 4
ROOT_DECIMALS = 6
MAX_ROW_DECIMALS = 9


def row_decimals(layout: ChannelLayout) -> np.ndarray:
    """(C,) digits after the point of each written MOTION column: the input's own (a
    capture's 4 decimals of a degree stay 4: more would be precision the capture does not
    have, and a fifth larger file), at least :data:`MIN_ROW_DECIMALS` (a slerped frame
    between two rows needs them) and :data:`ROOT_DECIMALS` for the root's channels (the
    edited trajectory, whose keyframes hold to the micrometre, and its turned heading), at
    most :data:`MAX_ROW_DECIMALS`; :data:`ROW_DECIMALS` where the input gives none."""
    k = layout.raw.shape[1]
    if layout.decimals is None or len(layout.decimals) != k:
        d = np.full(k, ROW_DECIMALS, np.int64)
    else:
        d = np.asarray(layout.decimals, np.int64)
        d = np.where(d < 0, ROW_DECIMALS, np.clip(d, MIN_ROW_DECIMALS, MAX_ROW_DECIMALS))
    cols = list(layout.root_pos_cols) + (list(layout.rot_cols[0]) if layout.rot_cols else [])
    d[cols] = np.clip(d[cols], ROOT_DECIMALS, MAX_ROW_DECIMALS)
    return d


#: How a BVH stores its motion (public name of the reader's layout): per joint its channel
#: tokens, rotation columns and Euler order, the root's position columns, the rows as read.
ChannelLayout = _Layout


def channel_layout(take: BvhTake) -> ChannelLayout:
    """The MOTION layout of ``take``: as read, or the canonical one of a take built without
    a file (root XYZ position first)."""
    return take._layout if take._layout is not None else _layout_from_bvh(take.bvh)


def rows_positions(take: BvhTake, rows: np.ndarray) -> np.ndarray:
    """(M, nodes, 3) world positions in metres of MOTION ``rows`` (M, C) in the channel
    layout of ``take`` (:func:`edited_rows`): the forward kinematics the reader runs."""
    index = {id(nd): i for i, nd in enumerate(take.bvh.nodes)}
    nodes = [_Node(name=nd.name, kind="end" if nd.is_end_site() else
                   ("root" if nd.parent is None else "joint"),
                   parent=-1 if nd.parent is None else index[id(nd.parent)], line=0,
                   offset=[float(x) for x in nd.offset])
             for nd in take.bvh.nodes]
    raw = np.ascontiguousarray(rows, dtype=np.float64).reshape(-1, rows.shape[-1])
    return _fk_positions(nodes, channel_layout(take), raw, scale=take.metres_per_unit)


def edited_rows(
    take: BvhTake,
    *,
    source_frames: np.ndarray,
    root_m: np.ndarray,
    yaw_rad: float | np.ndarray = 0.0,
    up: int = 1,
) -> np.ndarray:
    """The MOTION rows (M, C) of ``take`` resampled and moved, in its channel layout
    (:func:`channel_layout`; degrees, file units): output frame j shows source frame
    ``source_frames[j]`` (fractional: rotations slerped), root at ``root_m[j]`` (metres,
    world), the root's rotation turned by ``yaw_rad`` about axis ``up`` (radians: one
    value for every frame, or an (M,) array with one per output frame; the root position
    is ``root_m[j]`` as given, not turned). Integer source frames with no yaw (exactly 0)
    copy the source values. What :func:`write_bvh` writes, and the USD export of a
    composition in memory reads."""
    layout = channel_layout(take)
    raw = layout.raw
    n = raw.shape[0]
    sf = np.asarray(source_frames, dtype=np.float64)
    root = np.asarray(root_m, dtype=np.float64)
    if sf.ndim != 1 or sf.size == 0:
        raise ValueError("source_frames must be a non-empty 1-D array")
    m = sf.size
    if root.shape != (m, 3):
        raise ValueError(f"root_m must have shape ({m}, 3), got {root.shape}")
    if not (np.isfinite(sf).all() and np.isfinite(root).all()):
        raise ValueError("source_frames and root_m must be finite")
    if sf.min() < -1e-9 or sf.max() > n - 1 + 1e-9:
        raise ValueError(f"source_frames must lie in [0, {n - 1}]")
    per_frame = np.ndim(yaw_rad) != 0
    if per_frame:
        yaw_arr = np.asarray(yaw_rad, dtype=np.float64)
        if yaw_arr.shape != (m,):
            raise ValueError(f"yaw_rad must be a number or have shape ({m},), got {yaw_arr.shape}")
        if not np.isfinite(yaw_arr).all():
            raise ValueError("yaw_rad must be finite")
    else:
        yaw_s = float(yaw_rad)
    if up not in (0, 1, 2) or not (per_frame or math.isfinite(yaw_s)):
        raise ValueError("up must be 0, 1 or 2 and yaw_rad finite")

    sf = np.clip(sf, 0.0, n - 1)
    near = np.round(sf)
    sf = np.where(np.abs(sf - near) < 1e-9, near, sf)  # integer frames copy exactly
    i0 = np.floor(sf).astype(np.intp)
    frac = sf - i0
    i1 = np.minimum(i0 + 1, n - 1)
    iref = np.where(frac < 0.5, i0, i1)
    out = raw[i0]
    interp = frac > 0
    if per_frame:
        yaw = yaw_arr != 0.0  # (M,): frames whose root is turned
        yaw_q = _yaw_quaternions(yaw_arr, up)  # (M, 4)
    else:
        yaw = yaw_s != 0.0
        yaw_q = _yaw_quaternions(np.array([yaw_s]), up)
    # one compiled pass per joint (scipy's Rotation costs ms per joint, numpy temporaries
    # seconds on long takes); rows in gimbal lock go through geometry's numpy path
    yq = np.ascontiguousarray(yaw_q, dtype=np.float64)
    turn = yaw if per_frame else np.full(m, bool(yaw))
    turn = np.ascontiguousarray(turn, dtype=np.bool_)
    cols_all = np.array(layout.rot_cols, np.int64).reshape(-1, 3)
    axes_all = np.array([[_AXES.index(a) for a in o] for o in layout.orders], np.int64)
    gimbal = np.zeros((m, cols_all.shape[0]), dtype=np.bool_)
    if interp.any() or turn.any():
        _rows_kernel(raw, i0, i1, iref, frac, np.ascontiguousarray(interp), cols_all,
                     axes_all.reshape(-1, 3), yq, turn, out, gimbal)
    for j in np.flatnonzero(gimbal.any(axis=0)).tolist():
        order, c = layout.orders[j], list(layout.rot_cols[j])
        g = np.flatnonzero(gimbal[:, j])
        q0 = quat_from_euler(order, raw[np.ix_(i0[g], np.asarray(c))])
        q1 = quat_from_euler(order, raw[np.ix_(i1[g], c)])
        q = slerp(q0, q1, frac[g])
        tg = turn[g] if j == 0 else np.zeros(g.size, bool)
        if tg.any():
            yg = yq[g[tg]] if yq.shape[0] > 1 else np.broadcast_to(yq, (int(tg.sum()), 4))
            q[tg] = quat_mul(yg, q[tg])
        out[np.ix_(g, np.asarray(c))] = euler_from_quat(q, order,
                                                         raw[np.ix_(iref[g], np.asarray(c))])
    out[:, list(layout.root_pos_cols)] = root / take.metres_per_unit
    return out


def _yaw_quaternions(angle_rad: np.ndarray, up: int) -> np.ndarray:
    """(M, 4) unit quaternions (x, y, z, w) of the turns by ``angle_rad`` about axis ``up``
    (geometry.yaw_matrix's rotation: right-handed), in closed form."""
    q = np.zeros((len(angle_rad), 4))
    q[:, up] = np.sin(0.5 * angle_rad)
    q[:, 3] = np.cos(0.5 * angle_rad)
    return q


def trimmed(take: BvhTake, first: int) -> BvhTake:
    """``take`` without its first ``first`` frames (frame ``first`` becomes frame 0): world
    positions and the MOTION rows that :func:`write_bvh` copies; the hierarchy is kept."""
    if first == 0:
        return take
    import dataclasses

    positions = take.positions[first:]
    layout = channel_layout(take)
    text = None if layout.text is None else dataclasses.replace(
        layout.text, spans=layout.text.spans[first:])
    return dataclasses.replace(take, positions=positions,
                               _layout=dataclasses.replace(layout, raw=layout.raw[first:],
                                                           text=text))

