"""BVH skeletons in and out.

:func:`read_bvh` parses a ``.bvh`` (or ``.bvh.gz``) file, checks it, builds a
:class:`pybvh.Bvh` and runs pybvh's forward kinematics once: :class:`BvhTake` holds the
world position of every node in metres, in the file's own axes. :func:`write_bvh` writes an
edited take (new root path, yaw about the up axis, new timing) with the input's hierarchy
and channel order. (Which joints are feet and hands: :mod:`kinesync.joints`.)

Conventions (those of pybvh, checked against an independent FK in the tests): a joint
whose CHANNELS list ``Zrotation Yrotation Xrotation`` has the local rotation
``R = Rz @ Ry @ Rx`` (intrinsic), angles in degrees in the file; the root joint's world
position is its position channels (pybvh does not add the root's OFFSET).
"""

from __future__ import annotations

import gzip
import io
import math
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybvh
from pybvh.bvhnode import BvhEndSite, BvhJoint, BvhNode, BvhRoot
from scipy.spatial.transform import Rotation

from kinesync.errors import InputError
from kinesync.geometry import (
    euler_from_quat,
    quat_from_euler,
    quat_mul,
    slerp,
    yaw_matrices,
    yaw_matrix,
)
from kinesync.io.files import MAX_BYTES, atomic_write, open_input
from kinesync.limits import MAX_COORD_M, MAX_FPS, MAX_SOURCE_FRAMES, MIN_FPS

__all__ = ["BvhTake", "read_bvh", "world_positions", "write_bvh"]

_AXES = "XYZ"
_CONVERT_HINT = (
    "re-export it with 3 rotation channels on every joint and position channels on the "
    "root only, e.g. import it in Blender and export it with 'Root Translation Only'"
)


@dataclass(frozen=True)
class _Layout:
    """How the file stores its motion: what :func:`write_bvh` needs to write it back.

    ``raw`` is the MOTION block as read (file units, degrees, file column order). Joints
    are in pybvh joint order (file order, end sites excluded).
    """

    channels: tuple[tuple[str, ...], ...]  # per joint, declared tokens ("Xposition", ...)
    raw: np.ndarray  # (N, C) read-only
    root_pos_cols: tuple[int, int, int]  # columns of the root's X, Y, Z position
    rot_cols: tuple[tuple[int, int, int], ...]  # per joint, its rotation columns, declared order
    orders: tuple[str, ...]  # per joint, e.g. "ZYX" (R = Rz @ Ry @ Rx)


@dataclass(frozen=True, eq=False)
class BvhTake:
    """One BVH file as read: the pybvh object and the world positions of every node.

    ``positions`` is (N, J, 3), metres, the file's axes, read-only; ``node_names`` lists
    every node including end sites (pybvh names these ``"EndSite" + parent``). ``fps`` is
    1 / frame time, snapped as pybvh does (``0.0083333`` -> exactly 120).
    """

    path: Path
    bvh: pybvh.Bvh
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


def _read_text(path: Path) -> str:
    """The file's text, gzip-decompressed if it is gzip, newlines normalised to ``\\n``."""
    limit = MAX_BYTES["bvh"]
    with open_input(path, "BVH", "bvh") as f:  # a regular file within the size limit
        try:
            data = f.read(limit + 1)
        except OSError as e:
            raise InputError(f"cannot read the file: {e.strerror or e}", file=path) from e
    if data[:2] == b"\x1f\x8b":
        try:  # bounded: a small .gz can inflate to gigabytes
            with gzip.GzipFile(fileobj=io.BytesIO(data)) as gz:
                data = gz.read(limit + 1)
        except (OSError, EOFError, zlib.error) as e:  # gzip.BadGzipFile is an OSError
            raise InputError(
                f"cannot read the file: {e}", file=path,
                hint="is it a complete BVH or .bvh.gz file?"
            ) from e
    if len(data) > limit:
        raise InputError(f"the BVH is larger than {limit >> 20} MiB (uncompressed)", file=path,
                         hint="split the take")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    # universal newlines, as open(..., "rt") would do (18_01.bvh mixes CRLF and LF)
    return text.replace("\r\n", "\n").replace("\r", "\n")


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
    """A closed block has its OFFSET and a channel layout pybvh can hold."""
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
                    f"not a BVH file: expected HIERARCHY, found {line.strip()[:40]!r}",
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
                    name = "EndSite" + nodes[parent].name  # pybvh's naming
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
    """pybvh's rule: snap to an exact 1/n when within 0.01 % (0.008333 -> 1/120)."""
    rate = round(1.0 / frame_time)
    if rate >= 1 and abs(1.0 / rate - frame_time) / frame_time < 1e-4:
        return 1.0 / rate
    return frame_time


def _parse_motion(text: str, header: _Header, n_cols: int, path: Path) -> tuple[np.ndarray, float]:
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
    motion = text[header.start :]
    raw: np.ndarray | None = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data"
            raw = np.loadtxt(io.StringIO(motion), dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        raw = None
    if raw is None or raw.shape != (n_frames, n_cols):
        raise _motion_problem(motion, first_line, n_frames, n_cols, path, frames_line)
    finite = np.isfinite(raw).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise InputError(
            "NaN or infinite value in the motion",
            file=path,
            where=f"line {_row_line(motion, first_line, bad)} (frame {bad})",
            hint="fix or drop that frame (fill the gap in the capture software)",
        )
    raw.setflags(write=False)
    return raw, frame_time


def _build(nodes: list[_Node]) -> tuple[list[BvhNode], _Layout]:
    """pybvh nodes and the column layout; the root's positions may be in any order."""
    objs: list[BvhNode] = []
    channels: list[tuple[str, ...]] = []
    rot_cols: list[tuple[int, int, int]] = []
    orders: list[str] = []
    root_pos_cols = (0, 1, 2)
    col = 0
    for nd in nodes:
        parent = objs[nd.parent] if nd.parent >= 0 else None
        if nd.kind == "end":
            obj: BvhNode = BvhEndSite(nd.name, nd.offset, parent)
        else:
            assert nd.channels is not None
            rot = [c for c in nd.channels if c.endswith("rotation")]
            order = "".join(c[0] for c in rot)
            cols = {c: col + i for i, c in enumerate(nd.channels)}
            if nd.kind == "root":
                root_pos_cols = tuple(cols[a + "position"] for a in _AXES)  # type: ignore[assignment]
                obj = BvhRoot(nd.name, nd.offset, list(_AXES), list(order), [], None)
            else:
                obj = BvhJoint(nd.name, nd.offset, list(order), [], parent)
            channels.append(tuple(nd.channels))
            rot_cols.append(tuple(cols[c] for c in rot))  # type: ignore[arg-type]
            orders.append(order)
            col += len(nd.channels)
        if parent is not None:
            parent.children = parent.children + [obj]  # type: ignore[attr-defined]
        objs.append(obj)
    layout = _Layout(
        tuple(channels), np.empty((0, col)), root_pos_cols, tuple(rot_cols), tuple(orders)
    )
    return objs, layout


def read_bvh(path: str | Path, *, metres_per_unit: float = 1.0) -> BvhTake:
    """Read a ``.bvh`` or ``.bvh.gz`` file and compute world positions (metres).

    Raises :class:`InputError` naming the file and line for anything wrong with it.
    """
    p = Path(path)
    if not (math.isfinite(metres_per_unit) and metres_per_unit > 0):
        raise InputError(
            f"metres per unit must be a positive number, got {metres_per_unit!r}", file=p
        )
    text = _read_text(p)
    nodes, header = _parse_hierarchy(text, p)
    objs, layout = _build(nodes)
    raw, frame_time = _parse_motion(text, header, layout.raw.shape[1], p)
    layout = _Layout(layout.channels, raw, layout.root_pos_cols, layout.rot_cols, layout.orders)
    root_pos = raw[:, list(layout.root_pos_cols)]
    joint_angles = np.deg2rad(raw[:, np.asarray(layout.rot_cols, dtype=np.intp)])
    try:
        bvh = pybvh.Bvh(
            nodes=objs,
            root_pos=root_pos,
            joint_angles=joint_angles,
            frame_time=_snap_frame_time(frame_time),
            world_up="auto",
            source_path=str(p),
            warn_on_disagreement=False,
        )
        positions = bvh.node_positions() * metres_per_unit
    except ValueError as e:  # pybvh's own checks; should not fire after ours
        raise InputError(f"pybvh cannot use this skeleton: {e}", file=p) from e
    far = ~(np.abs(positions) <= MAX_COORD_M)  # also NaN (an overflow in the FK)
    if far.any():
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


def _layout_from_bvh(bvh: pybvh.Bvh) -> _Layout:
    """pybvh's canonical layout (root XYZ position first) for a take built without one."""
    joints = [nd for nd in bvh.nodes if not nd.is_end_site()]
    channels, rot_cols, orders = [], [], []
    col = 3
    for k, nd in enumerate(joints):
        order = "".join(nd.rot_channels)  # type: ignore[attr-defined]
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


def _hierarchy_text(bvh: pybvh.Bvh, layout: _Layout) -> str:
    joint_no = {id(nd): k for k, nd in enumerate(n for n in bvh.nodes if not n.is_end_site())}
    out: list[str] = ["HIERARCHY"]

    def emit(nd: BvhNode, depth: int) -> None:
        tab = "\t" * depth
        off = " ".join(_fmt_offset(v) for v in nd.offset)
        if nd.is_end_site():
            out.extend([f"{tab}End Site", f"{tab}{{", f"{tab}\tOFFSET {off}", f"{tab}}}"])
            return
        chans = layout.channels[joint_no[id(nd)]]
        out.extend(
            [
                f"{tab}{'ROOT' if nd.parent is None else 'JOINT'} {nd.name}",
                f"{tab}{{",
                f"{tab}\tOFFSET {off}",
                f"{tab}\tCHANNELS {len(chans)} {' '.join(chans)}",
            ]
        )
        for child in nd.children:  # type: ignore[attr-defined]
            emit(child, depth + 1)
        out.append(f"{tab}}}")

    emit(bvh.root, 0)
    return "\n".join(out) + "\n"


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
    """Write ``take`` resampled and moved: output frame j shows source frame
    ``source_frames[j]`` (fractional: rotations slerped), root at ``root_m[j]`` (metres,
    world), the root's rotation turned by ``yaw_rad`` about axis ``up`` (radians: one
    value for every frame, or an (M,) array with one per output frame; the root position
    is ``root_m[j]`` as given, not turned).

    The input's hierarchy and channel order are kept; integer source frames with no yaw
    (exactly 0) copy the source values. The file is replaced atomically.
    """
    p = Path(path)
    layout = take._layout if take._layout is not None else _layout_from_bvh(take.bvh)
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
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    per_frame = np.ndim(yaw_rad) != 0
    if per_frame:
        yaw_arr = np.asarray(yaw_rad, dtype=np.float64)
        if yaw_arr.shape != (m,):
            raise ValueError(f"yaw_rad must be a number or have shape ({m},), got {yaw_arr.shape}")
        if not np.isfinite(yaw_arr).all():
            raise ValueError("yaw_rad must be finite")
    else:
        yaw_s = float(yaw_rad)  # type: ignore[arg-type]
    if up not in (0, 1, 2) or not (per_frame or math.isfinite(yaw_s)):
        raise ValueError("up must be 0, 1 or 2 and yaw_rad finite")

    sf = np.clip(sf, 0.0, n - 1)
    near = np.round(sf)
    sf = np.where(np.abs(sf - near) < 1e-9, near, sf)  # integer frames copy exactly
    i0 = np.floor(sf).astype(np.intp)
    frac = sf - i0
    i1 = np.minimum(i0 + 1, n - 1)
    iref = np.where(frac < 0.5, i0, i1)
    a0, a1, aref = raw[i0], raw[i1], raw[iref]
    out = a0.copy()
    interp = frac > 0
    if per_frame:
        yaw = yaw_arr != 0.0  # (M,): frames whose root is turned
        yaw_q = Rotation.from_matrix(yaw_matrices(yaw_arr, up)).as_quat()  # (M, 4)
    else:
        yaw = yaw_s != 0.0
        yaw_q = Rotation.from_matrix(yaw_matrix(yaw_s, up)).as_quat()[None, :]
    # numpy quaternions: scipy 1.17's Rotation.from_euler and * cost ms per joint here
    for j, (order, cols) in enumerate(zip(layout.orders, layout.rot_cols, strict=True)):
        need = interp | yaw if j == 0 else interp
        if not need.any():
            continue
        c = list(cols)
        q0 = quat_from_euler(order, a0[need][:, c])
        q1 = quat_from_euler(order, a1[need][:, c])
        q = slerp(q0, q1, frac[need])
        if j == 0 and per_frame:
            turn = yaw[need]  # frames with yaw exactly 0 keep the slerped (or copied) value
            q[turn] = quat_mul(yaw_q[need][turn], q[turn])
        elif j == 0 and yaw:
            q = quat_mul(np.broadcast_to(yaw_q, q.shape), q)
        out[np.ix_(need, c)] = euler_from_quat(q, order, aref[need][:, c])
    out[:, list(layout.root_pos_cols)] = root / take.metres_per_unit

    row = " ".join(["%.6f"] * out.shape[1]) + "\n"
    # Written by hand rather than with pybvh.write_bvh_file: pybvh reorders the root's
    # channels to position-first XYZ, and we must keep the input's channel order.
    text = (
        _hierarchy_text(take.bvh, layout)
        + f"MOTION\nFrames: {m}\nFrame Time: {1.0 / fps!r}\n"
        + (row * m) % tuple(out.ravel().tolist())
    )
    _atomic_write(p, text)


def _atomic_write(path: Path, text: str) -> None:
    """Write the BVH text atomically (gzip-compressed for a ``.gz`` name)."""
    data = text.encode("utf-8")
    if path.name.endswith(".gz"):
        data = gzip.compress(data)
    atomic_write(path, data)
