"""The result folder's one reader (:func:`read_result`, :func:`read_report`): every file
checked against its published schema (:mod:`kinesync.contract`), then what relates them
(names, frames, files inside the folder, input frames by their digests). Its layout is
:mod:`kinesync.layout`, its writer :mod:`kinesync.result_writer`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from . import contract, layout, limits
from .errors import InputError

SCHEMA = contract.SCHEMA

_NOT_RESULT_HINT = "pass the folder written by 'kinesync edit --out DIR' (or 'kinesync demo')"
_MOVED_HINT = ("the result folder was moved or some of its files were deleted; re-run "
               "'kinesync edit' to write it again")
_TAMPERED_HINT = ("a kinesync result names only files inside its own folder; the file was "
                  "edited by hand or damaged: re-run 'kinesync edit'")
_DAMAGED_HINT = "the file is damaged or from another version; re-run 'kinesync edit'"


def read_report(out: str | Path) -> contract.Report:
    """``report.json`` of a result folder, checked: a folder written by kinesync in this
    layout version (:data:`SCHEMA`), with the keys every reader relies on; InputError
    naming the folder, the file and the key otherwise."""
    root = Path(out)
    if not root.exists():
        raise InputError("no such folder", file=root, hint=_NOT_RESULT_HINT)
    if not root.is_dir():
        raise InputError("not a folder: a kinesync result is a folder", file=root,
                         hint=_NOT_RESULT_HINT)
    if not (root / layout.REPORT).is_file():
        raise InputError("not a kinesync result folder: it has no report.json", file=root,
                         hint=_NOT_RESULT_HINT)
    path = inside(root.resolve(), layout.REPORT, file=root, where=layout.REPORT)
    try:
        rep = json.loads(_read_json_bytes(path).decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as e:
        raise InputError("report.json is not UTF-8 text", file=path, hint=_NOT_RESULT_HINT) from e
    except json.JSONDecodeError as e:
        raise InputError(f"report.json is not valid JSON: {e.msg}", file=path,
                         where=f"line {e.lineno}", hint=_NOT_RESULT_HINT) from e
    except _Constant as e:
        raise InputError(f"report.json holds {e} (kinesync never writes it)", file=path,
                         hint=_DAMAGED_HINT) from None
    except (OSError, RecursionError, ValueError) as e:
        raise InputError(f"report.json cannot be read ({type(e).__name__})", file=path,
                         hint=_NOT_RESULT_HINT) from None
    if not isinstance(rep, dict) or "kinesync" not in rep:
        raise InputError("not a kinesync result folder: this report.json was not written by "
                         "kinesync (no 'kinesync' key)",
                         file=path, hint=_NOT_RESULT_HINT)
    schema = rep.get("schema")
    if isinstance(schema, bool) or schema != SCHEMA:   # `true` is not version 1
        made = rep.get("kinesync")
        raise InputError(f"this result folder has layout version {limits.short(schema, 40)} "
                         f"(kinesync {str(made)[:40]}); this kinesync reads version {SCHEMA}",
                         file=path, where="schema",
                         hint="compose it again with this kinesync ('kinesync edit')")
    found = contract.problem(rep, "report")
    if found is not None:
        raise InputError(f"does not match the report's schema: {found[1]}", file=path,
                         where=found[0], hint=_DAMAGED_HINT)
    _check_report(rep, path)
    return cast(contract.Report, rep)


class _Constant(ValueError):
    """NaN or Infinity in a JSON file kinesync wrote (it writes neither)."""


def _no_constant(name: str) -> Any:
    raise _Constant(name)


def _check_report(rep: dict[str, Any], path: Path) -> None:
    """What relates report.json's fields to each other (its types and ranges are the
    schema's, :mod:`kinesync.contract`): the names are the performers', every frame an
    event or a segment names lies in its performer's take, every performer an event, a
    relation or a segment names is one of the scene's. InputError naming the key."""

    def bad(where: str, what: str) -> InputError:
        return InputError(f"must be {what}", file=path, where=where, hint=_DAMAGED_HINT)

    names = [p["name"] for p in rep["performers"]]
    if rep["names"] != names:
        raise bad("names", f"the performers' names {limits.short(names, 200)}")
    frames = {p["name"]: p["frames"] for p in rep["performers"]}
    for i, p in enumerate(rep["performers"]):
        for k, fl in enumerate(p["flights"]):
            if max(fl) > frames[p["name"]]:
                raise bad(f"performers[{i}].flights[{k}]", "frames of the take")

    def frame_in(name: str, f: int, where: str) -> None:
        if name not in frames:
            raise bad(where, f"tables of the performers {limits.short(names, 200)}")
        if f > frames[name] - 1:
            raise bad(where, f"a frame of performer '{name}' (0..{frames[name] - 1})")

    for k, ev in enumerate(rep["events"]):
        for name, v in ev["performers"].items():
            frame_in(name, v["frame"], f"events[{k}].performers.{name}.frame")
        for j, rel in enumerate(ev["relations"]):
            if any(x not in frames for x in rel["between"]):
                raise bad(f"events[{k}].relations[{j}].between",
                          f"two of the performers {limits.short(names, 200)}")
    for k, sg in enumerate(rep["segments"]):
        for name, v in sg["performers"].items():
            frame_in(name, max(v["frames"]), f"segments[{k}].performers.{name}.frames")


def inside(root: Path, name: object, *, file: Path, where: str) -> Path:
    """``root / name`` resolved, refused (InputError) unless it stays inside ``root``.

    A result folder names its files relative to itself; an absolute name, a ``..`` that
    climbs out, a symlink that points out, a NUL byte or an over-long name is a tampered
    or damaged result, never followed.
    """
    if not isinstance(name, str) or not name or "\0" in name or len(name) > 1024:
        raise InputError(f"bad file name {str(name)[:80]!r}", file=file, where=where,
                         hint=_TAMPERED_HINT)
    if Path(name).is_absolute():
        raise InputError(f"absolute file name {name[:200]!r} (outside the result folder)",
                         file=file, where=where, hint=_TAMPERED_HINT)
    try:
        path = (root / name).resolve()
    except (OSError, RuntimeError, ValueError) as e:
        raise InputError(f"bad file name {name[:200]!r}: {e}", file=file, where=where,
                         hint=_TAMPERED_HINT) from e
    if not path.is_relative_to(root.resolve()):
        raise InputError(f"file name {name[:200]!r} points outside the result folder",
                         file=file, where=where, hint=_TAMPERED_HINT)
    return path


def _read_json_bytes(path: Path) -> bytes:
    """A JSON file of the folder (report.json, a mesh timeline.json): a regular file within
    ``MAX_BYTES["report"]``, checked from its size before it is read (a 3 GiB report.json
    is refused at once, not read into memory)."""
    from .io.files import read_bytes

    return read_bytes(path, path.name, "report")


#: Longest line of a result's CSV read (bytes): a timeline row of 800 performers fits; a
#: longer line (a field of 128 KiB, a binary file named timeline.csv) is damage.
MAX_CSV_LINE = 1 << 16


def _csv_rows(path: Path, max_rows: int) -> Any:
    """The rows of a CSV file kinesync wrote, read line by line (a regular file within
    ``MAX_BYTES["result"]``; no whole file in memory), each line at most
    :data:`MAX_CSV_LINE` bytes, at most ``max_rows`` rows: ``(line number, fields)``.
    InputError naming the file and the line for a longer line, more rows, bytes that are
    not UTF-8, a NUL byte or a line the csv module refuses."""
    from .io.files import open_input

    with open_input(path, path.name, "result") as fh:
        ln = 0
        while True:
            raw = fh.readline(MAX_CSV_LINE + 1)
            if not raw:
                return
            ln += 1
            where = f"line {ln}"
            if len(raw) > MAX_CSV_LINE:
                raise InputError(f"a line longer than {MAX_CSV_LINE} bytes (kinesync writes "
                                 "none)", file=path, where=where, hint=_DAMAGED_HINT)
            if ln > max_rows + 1:
                raise InputError(f"more than {max_rows} rows", file=path, where=where,
                                 hint=_DAMAGED_HINT)
            try:
                text = raw.decode("utf-8")
                fields = next(csv.reader([text]), [])
            except UnicodeDecodeError:
                raise InputError("not UTF-8 text (is it a CSV file kinesync wrote?)",
                                 file=path, where=where, hint=_DAMAGED_HINT) from None
            except csv.Error as e:
                raise InputError(f"unreadable CSV line ({e})", file=path, where=where,
                                 hint=_DAMAGED_HINT) from None
            yield ln, fields


def need_file(path: Path, what: str) -> Path:
    """``path`` when it is a file of the result, else InputError (moved or deleted)."""
    if not path.is_file():
        raise InputError(f"{what} is missing", file=path, hint=_MOVED_HINT)
    return path


def _read_timeline(root: Path, names: list[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """timeline.csv: output times (M,) and each performer's source frame (M,), NaN where
    its take has ended."""
    path = need_file(inside(root, layout.TIMELINE, file=root, where=layout.TIMELINE),
                     "the timeline (timeline.csv)")
    lines = _csv_rows(path, limits.MAX_OUTPUT_FRAMES)
    first = next(lines, None)
    if first is None or first[1][:2] != ["output_frame", "time_s"]:
        raise InputError("timeline.csv does not start with 'output_frame,time_s'", file=path,
                         where="line 1")
    head = first[1]
    cols: dict[str, int] = {}
    for n in names:
        c = f"{n}_source_frame"
        if c not in head:
            raise InputError(f"timeline.csv has no column '{c}'", file=path, where="line 1")
        cols[n] = head.index(c)
    times: list[float] = []
    src: dict[str, list[float]] = {n: [] for n in names}
    for ln, r in lines:
        if not r:
            continue
        if len(r) != len(head):
            raise InputError(f"row of {len(r)} fields; the header names {len(head)}",
                             file=path, where=f"line {ln}", hint=_DAMAGED_HINT)
        if r[0].strip() != str(len(times)):
            raise InputError(f"output_frame {r[0][:20]!r} where {len(times)} belongs",
                             file=path, where=f"line {ln}", hint=_DAMAGED_HINT)
        try:
            times.append(float(r[1]))
            for n, col in cols.items():
                v = r[col].strip() if col < len(r) else ""
                src[n].append(float(v) if v else math.nan)
        except (ValueError, IndexError) as e:
            raise InputError(f"unreadable row: {e}", file=path, where=f"line {ln}") from e
    t = np.asarray(times, dtype=np.float64)
    if not np.isfinite(t).all() or (t.size and (t[0] < 0 or (np.diff(t) < 0).any())):
        raise InputError("the times must be finite, from 0 and never decreasing", file=path,
                         hint=_DAMAGED_HINT)
    out = {n: np.asarray(v, dtype=np.float64) for n, v in src.items()}
    for who, frames in out.items():
        with np.errstate(invalid="ignore"):
            wrong = np.isinf(frames) | (frames < 0) | (frames > limits.MAX_OUTPUT_FRAMES * 1000)
        if wrong.any():
            raise InputError(f"{who}_source_frame {frames[wrong][0]!r} is not a source frame",
                             file=path, where=f"line {int(np.flatnonzero(wrong)[0]) + 2}",
                             hint=_DAMAGED_HINT)
    return t, out


def read_root_csv(path: Path) -> np.ndarray | None:
    """``<name>_root.csv``: the edited root (N, 3) per output frame, NaN rows after the
    take ended; None when the file is absent."""
    if not path.is_file():
        return None
    out = []
    lines = _csv_rows(path, limits.MAX_OUTPUT_FRAMES)
    next(lines, None)  # the header
    for ln, r in lines:
        if not r:
            continue
        if len(r) != 5:
            raise InputError(f"row of {len(r)} fields; a root CSV row has 5 (time_s, "
                             "source_frame, x, y, z)", file=path, where=f"line {ln}",
                             hint=_DAMAGED_HINT)
        try:
            out.append([float(v) if v.strip() else np.nan for v in r[2:5]])
        except ValueError as e:
            raise InputError(f"unreadable root CSV row: {e}", file=path, where=f"line {ln}") from e
    a = np.asarray(out, dtype=np.float64).reshape(-1, 3)
    return a if len(a) else None


@dataclass(frozen=True)
class MeshTimeline:
    """``<name>/timeline.json`` of a mesh performer, checked: ``after`` (M,) the source
    frame each output frame shows (-1: none), ``file_of`` the rewritten file of each shown
    source frame (inside the folder), ``displacement_of`` its recorded shift (metres);
    the unedited scene: ``before`` (output frame -> source frame, -1: none), the input
    frames ``sources`` and their one rigid transform (``before_yaw_deg``,
    ``before_offset_m``)."""

    dir: Path
    path: Path
    format: str
    metres_per_unit: float
    yaw_deg: float
    after: np.ndarray
    file_of: dict[int, Path]
    displacement_of: dict[int, list[float]]
    before: np.ndarray
    sources: list[str]
    before_yaw_deg: float
    before_offset_m: list[float]
    #: the frames are 3D Gaussian splats (the take's word: the scene's ``splat``, else the
    #: frames' properties); None in a folder that does not say
    splat: bool | None = None
    #: the BLAKE3 (hex) of each of ``sources`` as the edit read it; None in a folder that
    #: does not record them (its input frames are then never read: :meth:`source`)
    digests: tuple[str, ...] | None = None

    def source(self, s: int) -> Path:
        """Input frame ``s`` of the unedited scene, the only file outside the folder a
        reader opens: returned only when its bytes are the ones the edit read (their BLAKE3
        is the recorded one), so a tampered ``sources`` entry never reads another file.
        InputError otherwise (FileNotFoundError when it is gone)."""
        return checked_source(Path(self.sources[s]), None if self.digests is None
                              else self.digests[s], self.path, f"before.sources[{s}]")

    def is_splat(self) -> bool:
        """Are the frames 3D Gaussian splats: the recorded word, else (a folder that does
        not say) the first rewritten frame's PLY header."""
        if self.splat is not None:
            return self.splat
        from .io.meshseq import is_splat_file

        return bool(self.file_of) and is_splat_file(self.file_of[min(self.file_of)])


_HEX64 = re.compile(r"[0-9a-f]{64}")
#: input frames found to be the ones recorded: (path, size, mtime_ns, digest)
_VERIFIED: dict[tuple[str, int, int, str], bool] = {}


def checked_source(path: Path, digest: str | None, timeline: Path, where: str) -> Path:
    """``path`` (an input frame a mesh timeline names) when its BLAKE3 is ``digest``;
    InputError naming the timeline's key when it is not, or when none is recorded (a folder
    of an older kinesync: its input frames are not read), FileNotFoundError when it is
    gone. Kept per file size and modification time, so each file is hashed once."""
    from .io.files import check_input
    from .provenance import file_blake3

    if digest is None:
        raise InputError("this result records no digests of its input frames, so the "
                         "unedited scene's frames are not read", file=timeline, where=where,
                         hint="compose it again with this kinesync ('kinesync edit')")
    if not os.path.lexists(path):
        raise FileNotFoundError(path)
    check_input(path)
    st = os.stat(path)
    key = (str(path), st.st_size, st.st_mtime_ns, digest)
    if key not in _VERIFIED:
        ok = file_blake3(path) == digest   # streamed: a frame is never read whole here
        if len(_VERIFIED) > 100_000:
            _VERIFIED.clear()
        _VERIFIED[key] = ok
    if not _VERIFIED[key]:
        raise InputError(f"the input frame {path.name} is not the one the result was made "
                         "from (its BLAKE3 differs from the recorded one); not read",
                         file=timeline, where=where,
                         hint="the inputs changed since the edit, or the result was edited "
                              "by hand: re-run 'kinesync edit'")
    return path


def _index(v: object, bound: int, tl: Path, where: str) -> int:
    if limits.number_problem(v, 0, bound - 1, whole=True):
        raise InputError(f"{limits.short(v, 40)} is not a frame in 0..{bound - 1}", file=tl,
                         where=where, hint=_TAMPERED_HINT)
    return int(v)  # type: ignore[call-overload]


def _finite(v: Any, tl: Path, where: str, n: int | None = None) -> Any:
    """``v`` as a float (``n`` None) or a list of ``n`` floats, each finite; InputError
    naming the field otherwise."""
    vals = [v] if n is None else v
    if not isinstance(vals, list) or (n is not None and len(vals) != n) or any(
            limits.number_problem(x, -contract.MAX_REAL, contract.MAX_REAL) for x in vals):
        raise InputError(f"{limits.short(v)} is not {'a number' if n is None else f'{n} numbers'}",
                         file=tl, where=where, hint=_TAMPERED_HINT)
    out = [float(x) for x in vals]
    return out if n is not None else out[0]


def read_mesh_timeline(root: Path, perf: Mapping[str, Any], n_out: int,
                       report_fps: float | None = None) -> MeshTimeline:
    """The checked mesh timeline of performer ``perf`` (a report.json entry): every index
    bounded by the timeline it belongs to, every file inside the folder, finite numbers."""
    name = perf["name"]
    mdir = inside(root, perf.get("files", {}).get("mesh_dir", name),
                  file=root / layout.REPORT, where=f"performer '{name}' files.mesh_dir")
    tpath = need_file(inside(root, f"{mdir.relative_to(root)}/{layout.MESH_TIMELINE}",
                             file=mdir, where=layout.MESH_TIMELINE),
                      f"the mesh timeline of performer '{name}'")
    try:
        tl = json.loads(_read_json_bytes(tpath).decode("utf-8"), parse_constant=_no_constant)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
        raise InputError(f"malformed mesh timeline ({type(e).__name__})", file=tpath,
                         hint=_DAMAGED_HINT) from None
    found = contract.problem(tl, "timeline")
    if found is not None:
        raise InputError(f"does not match the mesh timeline's schema: {found[1]}", file=tpath,
                         where=found[0], hint=_TAMPERED_HINT)
    fmt = str(tl.get("format", "obj")).lower()
    if fmt not in ("obj", "ply"):
        raise InputError(f"mesh format must be 'obj' or 'ply', not {fmt[:20]!r}", file=tpath,
                         where="format")
    n_src = perf.get("frames")
    n_src = n_src if isinstance(n_src, int) and not isinstance(n_src, bool) and n_src > 0 \
        else limits.MAX_OUTPUT_FRAMES
    file_of: dict[int, Path] = {}
    disp_of: dict[int, list[float]] = {}
    for k, fr in enumerate(tl["frames"]):
        w = f"frames[{k}]"
        if not isinstance(fr, dict):
            raise InputError("not a table", file=tpath, where=w, hint=_TAMPERED_HINT)
        s = _index(fr.get("source_frame"), n_src, tpath, f"{w}.source_frame")
        f = inside(mdir, fr.get("file"), file=tpath, where=f"frames[source_frame={s}].file")
        if f.suffix.lower() != f".{fmt}":
            raise InputError(f"frame file {f.name!r} is not a .{fmt} file", file=tpath,
                             where=f"frames[source_frame={s}].file", hint=_TAMPERED_HINT)
        file_of[s] = f
        disp_of[s] = _finite(fr.get("displacement_m", [0.0, 0.0, 0.0]), tpath,
                             f"{w}.displacement_m", 3)
    after = np.full(n_out, -1, dtype=np.int64)
    for k, o in enumerate(tl["output"]):
        if not isinstance(o, dict):
            raise InputError("not a table", file=tpath, where=f"output[{k}]",
                             hint=_TAMPERED_HINT)
        j = _index(o.get("output_frame"), n_out, tpath, f"output[{k}].output_frame")
        after[j] = _index(o.get("source_frame"), n_src, tpath, f"output[{k}].source_frame")
    unnamed = sorted(set(after[after >= 0].tolist()) - set(file_of))
    if unnamed:
        raise InputError(f"output shows source frame {unnamed[0]}, which 'frames' does not "
                         f"name", file=tpath, where="output", hint=_TAMPERED_HINT)
    bdoc = tl.get("before") or {}
    if not isinstance(bdoc, dict):
        raise InputError("not a table", file=tpath, where="before", hint=_TAMPERED_HINT)
    bout = bdoc.get("output", [])
    srcs = bdoc.get("sources", [])
    if not isinstance(bout, list) or not isinstance(srcs, list):
        raise InputError("before.output and before.sources must be lists", file=tpath,
                         where="before", hint=_TAMPERED_HINT)
    # the unedited scene's own timeline: as long as the performer's take plays at the
    # output rate (report.json's duration_s.before), and never longer than any timeline
    dur = (perf.get("duration_s") or {}).get("before")
    fps_out = float(report_fps) if report_fps else 0.0
    n_before = limits.MAX_OUTPUT_FRAMES
    if isinstance(dur, int | float) and not isinstance(dur, bool) and fps_out > 0:
        n_before = min(n_before, int(math.ceil(float(dur) * fps_out)) + 2)
    if len(srcs) > n_src:
        raise InputError(f"before.sources names {len(srcs)} frames; the take has {n_src}",
                         file=tpath, where="before.sources", hint=_TAMPERED_HINT)
    pairs = []
    for k, o in enumerate(bout):
        if not isinstance(o, dict):
            raise InputError("not a table", file=tpath, where=f"before.output[{k}]",
                             hint=_TAMPERED_HINT)
        pairs.append((_index(o.get("output_frame"), n_before, tpath,
                             f"before.output[{k}].output_frame"),
                      _index(o.get("source_frame"), n_src, tpath,
                             f"before.output[{k}].source_frame")))
    before = np.full(max((j for j, _ in pairs), default=-1) + 1, -1, dtype=np.int64)
    for j, s in pairs:
        before[j] = s
    # the unedited scene reads the input frames; they must be mesh files of this format,
    # each the source of the edited frame of its index (meshout keeps the source file name)
    sources: list[str] = []
    for s, src in enumerate(srcs):
        if not isinstance(src, str) or "\0" in src or len(src) > 4096 or \
                Path(src).suffix.lower() != f".{fmt}" or (
                s in file_of and Path(src).name != file_of[s].name):
            raise InputError(f"before.sources[{s}] {str(src)[:200]!r} is not the source frame "
                             f"of {file_of[s].name if s in file_of else f'a .{fmt} frame'!r}",
                             file=tpath, where=f"before.sources[{s}]", hint=_TAMPERED_HINT)
        if sources and Path(src).parent != Path(sources[0]).parent:
            raise InputError(f"before.sources[{s}] {src[:200]!r} is not in the folder of the "
                             "other source frames", file=tpath, where=f"before.sources[{s}]",
                             hint=_TAMPERED_HINT)
        sources.append(src)
    mpu = _finite(tl.get("metres_per_unit", perf.get("metres_per_unit", 1.0)), tpath,
                  "metres_per_unit")
    if mpu <= 0:
        raise InputError("metres_per_unit must be positive", file=tpath,
                         where="metres_per_unit", hint=_TAMPERED_HINT)
    digests = bdoc.get("digests")
    if digests is not None and (not isinstance(digests, list) or len(digests) != len(sources)
                                or not all(isinstance(d, str) and _HEX64.fullmatch(d)
                                           for d in digests)):
        raise InputError("must list one BLAKE3 digest (64 hex digits) per source frame",
                         file=tpath, where="before.digests", hint=_TAMPERED_HINT)
    splat = tl.get("splat")
    return MeshTimeline(
        dir=mdir, path=tpath, format=fmt, metres_per_unit=mpu, splat=splat,
        digests=None if digests is None else tuple(digests),
        yaw_deg=_finite(tl.get("yaw_deg", 0.0), tpath, "yaw_deg"), after=after,
        file_of=file_of, displacement_of=disp_of, before=before, sources=sources,
        before_yaw_deg=_finite(bdoc.get("yaw_deg", 0.0), tpath, "before.yaw_deg"),
        before_offset_m=_finite(bdoc.get("offset_m", [0.0, 0.0, 0.0]), tpath,
                                "before.offset_m", 3))


@dataclass(frozen=True)
class PerformerFiles:
    """One performer of a result folder: its report.json entry and its files, each
    resolved inside the folder (None where the performer has none)."""

    name: str
    entry: contract.Performer
    bvh: Path | None
    bvh_before: Path | None
    root_csv: Path | None
    mesh: MeshTimeline | None
    audio: Path | None = None   # the performer's sound on the edited timeline (<name>.wav)

    @property
    def kind(self) -> str:
        return str(self.entry.get("kind", "bvh"))

    @property
    def metres_per_unit(self) -> float:
        return float(self.entry.get("metres_per_unit", 1.0))


@dataclass(frozen=True)
class SoundFiles:
    """The scene's sound in a result folder, checked: the mix of the composition
    (``mix``), of the unedited takes (``before``), the music as played (or None), each a
    sound file inside the folder whose header was read; ``gain_db`` the one level applied."""

    mix: Path
    before: Path
    music: Path | None
    gain_db: float
    sample_rate: int


def _sound_file(root: Path, name: object, report: Path, where: str, what: str,
                longest: float) -> Path:
    """A sound file the report names: inside the folder, present, a sound file kinesync
    wrote (its header read) no longer than ``longest`` seconds."""
    from .io.sound import sound_info

    path = need_file(inside(root, name, file=report, where=where), what)
    info = sound_info(path)
    if info.format != "WAV" or info.duration > longest:
        raise InputError(f"{what} is not the WAV file kinesync wrote ({info.format}, "
                         f"{info.duration:.3f} s; the timeline lasts {longest:.3f} s)",
                         file=path, hint=_DAMAGED_HINT)
    return path


def _read_sound(root: Path, rep: Mapping[str, Any], times: np.ndarray) -> SoundFiles | None:
    """report.json's ``sound.mix``, its files checked (:func:`_sound_file`); None when the
    scene has no sound."""
    sec = rep.get("sound")
    if sec is None:
        return None
    report = root / layout.REPORT
    mix = sec.get("mix") if isinstance(sec, dict) else None
    if not isinstance(mix, dict):
        raise InputError("must be a table naming the sound files", file=report,
                         where="sound.mix", hint=_DAMAGED_HINT)
    frame = 1.0 / float(rep["output_fps"])
    after = (float(times[-1]) if len(times) else 0.0) + frame + 0.01
    before = max([after] + [float(x) for p in rep["performers"]
                            for k, x in (p.get("duration_s") or {}).items()
                            if k == "before" and isinstance(x, int | float)]) + frame + 0.01
    music = mix.get("music")
    rate = mix.get("sample_rate")
    if isinstance(rate, bool) or not isinstance(rate, int) or not 1 <= rate <= 10**6:
        raise InputError(f"must be a sample rate, not {str(rate)[:40]!r}", file=report,
                         where="sound.mix.sample_rate", hint=_DAMAGED_HINT)
    return SoundFiles(
        mix=_sound_file(root, mix.get("file"), report, "sound.mix.file",
                        "the mix of the composition", after),
        before=_sound_file(root, mix.get("before"), report, "sound.mix.before",
                           "the mix of the unedited takes", before),
        music=None if music is None else _sound_file(root, music, report, "sound.mix.music",
                                                     "the music", after),
        gain_db=_finite(mix.get("gain_db", 0.0), report, "sound.mix.gain_db"),
        sample_rate=rate)


@dataclass(frozen=True)
class ResultFolder:
    """A result folder as read once and checked (:func:`read_result`): report.json, the
    composed timeline (``times`` (M,), ``source_frames`` per performer (M,), NaN after its
    take ended) and every performer's files."""

    path: Path
    report: contract.Report
    times: np.ndarray
    source_frames: dict[str, np.ndarray]
    performers: tuple[PerformerFiles, ...]
    sound: SoundFiles | None = None   # the scene's sound (kinesync.sound), when it has one

    @property
    def up(self) -> str:
        return str(self.report.get("up", "y"))

    @property
    def output_fps(self) -> float:
        return float(self.report["output_fps"])

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.performers]


def read_result(folder: str | Path) -> ResultFolder:
    """Read and check a result folder written by :func:`write_result` (InputError naming
    the file and the field for anything missing, malformed or pointing outside)."""
    root = Path(folder).expanduser().resolve()
    rep = read_report(root)
    report = root / layout.REPORT
    names = [p["name"] for p in rep["performers"]]
    times, src = _read_timeline(root, names)
    perfs = []
    for p in rep["performers"]:
        name, files = p["name"], p.get("files") or {}

        def file_of(key: str, default: str | None = None) -> Path | None:
            v = files.get(key, default)  # noqa: B023 - used at once
            return None if v is None else inside(root, v, file=report,  # noqa: B023
                                                 where=f"performer '{name}' files.{key}")  # noqa: B023

        skeleton = "bvh" in files and "bvh_before" in files
        mesh = None
        if p.get("kind") == "mesh" or "mesh_dir" in files:
            mesh = read_mesh_timeline(root, p, len(times), float(rep["output_fps"]))
        bvh = file_of("bvh") if skeleton else None
        bvh_before = file_of("bvh_before") if skeleton else None
        for f, what in ((bvh, "the edited skeleton"), (bvh_before, "the unedited skeleton")):
            if f is not None:
                need_file(f, f"{what} of performer '{name}'")
        if mesh is not None:
            for f in mesh.file_of.values():
                need_file(f, f"edited mesh frame of performer '{name}'")
        audio = None
        if "audio" in files:
            audio = _sound_file(root, files["audio"], report,
                                f"performer '{name}' files.audio",
                                f"the sound of performer '{name}'",
                                (float(times[-1]) if len(times) else 0.0)
                                + 1.0 / float(rep["output_fps"]) + 0.01)
        perfs.append(PerformerFiles(
            name=name, entry=p, bvh=bvh, bvh_before=bvh_before,
            root_csv=file_of("root_csv", layout.root_csv(name)), mesh=mesh, audio=audio))
    return ResultFolder(path=root, report=rep, times=times, source_frames=src,
                        performers=tuple(perfs), sound=_read_sound(root, rep, times))
