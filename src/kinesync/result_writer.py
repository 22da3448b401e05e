"""The result folder's one writer (:func:`write_result`); its layout is
:mod:`kinesync.layout`, its reader :mod:`kinesync.result_folder`.

Everything is written into a staging folder beside ``out`` and moved into place at the
end, so ``out`` holds either the previous complete result or the new complete one, never
a half-written mix. An existing ``out`` is replaced only with ``force``.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import functools
import hashlib
import io
import json
import math
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from . import contract, layout
from ._version import __version__
from .errors import OutputError
from .io.files import atomic_write
from .pool import process_alive
from .result import Result
from .result_folder import SCHEMA, read_report
from .run import Run
from .summary import json_default


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    """CSV of a whole array: the header by the csv module, every value as ``%.9g`` (empty
    when not finite), formatted by a compiled kernel from the whole array (the bytes
    csv.writer gave, without Python per row)."""
    from .io.decimal_text import join_rows
    from .io.float_text import general_texts

    buf = io.StringIO()
    csv.writer(buf).writerow(header)
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, len(header))
    text, starts, lens = general_texts(rows, 9)
    lens = np.where(np.isfinite(rows).ravel(), lens, 0)
    n, k = rows.shape
    body = join_rows((text, starts, lens), n, k, seps=b"," * (k - 1), eol=b"\r\n")
    atomic_write(path, buf.getvalue().encode("utf-8"), body)  # the body as it is: no copy


#: Written into every result folder: ``--force`` replaces only a folder that has it (or a
#: report.json written by kinesync).
MARKER = layout.MARKER
#: Characters that kinesync adds to the name of --out for its staging folder
#: (``_stage_prefix``: ".", ".partial-", pid, ".", host tag, ".", 8 random; with room).
_STAGE_EXTRA = 48


def is_result_folder(path: Path) -> bool:
    """Whether ``path`` is a folder written by kinesync: it holds the marker file, or a
    report.json whose top-level ``kinesync`` key (its version) says so."""
    path = Path(path)
    if (path / MARKER).is_file():
        return True
    rep = path / layout.REPORT
    try:
        if not rep.is_file() or rep.stat().st_size > 64 << 20:
            return False
        doc = json.loads(rep.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and isinstance(doc.get("kinesync"), str)


def check_out_path(out: str | Path, force: bool) -> None:
    """Check ``--out`` before any work (OutputError saying what is wrong): its name fits
    the file system, the nearest existing folder above it is a folder in which kinesync can
    create folders (not under a file, not in /proc or /sys), it is not a symbolic link, and
    an existing ``out`` is replaced only with ``force`` and only when it is a kinesync
    result (or empty)."""
    raw = os.fspath(out)
    if not raw or "\0" in raw:
        raise OutputError(f"--out {raw!r} is not a usable path")
    out = Path(os.path.abspath(raw))
    if os.path.islink(out):
        target = os.readlink(out)
        raise OutputError(f"{out} is a symbolic link (to {target}"
                          + ("" if out.exists() else ", which does not exist")
                          + "); give the folder itself as --out")
    base = out.parent
    while not os.path.lexists(base) and base != base.parent:
        base = base.parent
    if not base.is_dir():
        what = "a broken symbolic link" if os.path.islink(base) else "a file"
        raise OutputError(f"cannot write {out}: {base} is {what}, not a folder")
    try:
        name_max = os.pathconf(base, "PC_NAME_MAX")
        path_max = os.pathconf(base, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in out.relative_to(base).parts:
        limit = name_max - _STAGE_EXTRA if part == out.name else name_max
        if len(os.fsencode(part)) > limit:
            raise OutputError(f"--out: the name {part[:40]!r}... is {len(os.fsencode(part))} "
                              f"bytes long; at most {limit} fit here", )
    if len(os.fsencode(str(out))) > path_max - 1024:
        raise OutputError(f"--out is {len(str(out))} characters long; give a shorter path "
                          f"(at most {path_max - 1024})")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{out} exists and is not a folder")
        if not force:
            raise OutputError(f"{out} already exists; pass --force to replace it")
        if not is_result_folder(out) and any(out.iterdir()):
            raise OutputError(
                f"{out} is not a kinesync result folder (no {MARKER} file, no report.json "
                "written by kinesync): --force replaces only an earlier result; remove it "
                "yourself or choose another --out")
    try:  # can kinesync create its staging folder there? (read-only, /proc, /sys, ...)
        os.rmdir(tempfile.mkdtemp(prefix=".kinesync-probe-", dir=base))
    except OSError as e:
        raise OutputError(f"cannot write {out}: cannot create a folder in {base} "
                          f"({e.strerror or e})") from None


def _make_parents(folder: Path) -> list[Path]:
    """mkdir -p ``folder``; returns the folders it created (deepest last)."""
    made: list[Path] = []
    missing = [q for q in [folder, *folder.parents] if not q.exists()]
    for q in reversed(missing):
        try:
            q.mkdir()
        except FileExistsError:
            continue
        except OSError as e:
            _remove_made(made)
            raise OutputError(f"cannot create {q} ({e.strerror or e})") from None
        made.append(q)
    return made


def _remove_made(made: list[Path]) -> None:
    for q in reversed(made):
        try:
            q.rmdir()
        except OSError:
            break


def check_output(out: Path, result: Result, force: bool) -> None:
    """Refuse an output folder that exists (without ``force``), that is not an earlier
    result (with ``force``), that cannot be written, or that holds an input."""
    out = Path(out)
    resolved = out.resolve()
    inputs = [result.scene.path.resolve()]
    for p in result.performers:
        t = p.take
        if t.skeleton is not None:
            inputs.append(Path(t.skeleton.path).resolve())
        inputs.extend(Path(m).resolve() for m in t.mesh_paths)
    for src in inputs:
        if src == resolved or resolved in src.parents:
            raise OutputError(f"the output folder {resolved} contains an input ({src}); "
                              "choose another --out")
    check_out_path(out, force)


def write_result(result: Result, out: str | Path, *, force: bool = False,
                 report: bool = True, materialize: bool = False,
                 run: Run | None = None) -> Path:
    """Write the result folder atomically; returns its path. ``run``
    (:class:`~kinesync.run.Run`, None: ``Run()``): its ticks get (what, done, total) while
    files are written, its jobs (local threads) or its executor (a concurrent.futures
    Executor or a ``distributed.Client``) rewrite the mesh frames (see
    :func:`kinesync.meshjobs.run_jobs`). Staging folders that an earlier, killed run left
    beside ``out`` are removed first."""
    run = Run() if run is None else run
    out = Path(out)
    check_output(out, result, force)
    made = _make_parents(out.parent)  # removed again if the write fails
    try:
        remove_stale_staging(out)
        stage = Path(tempfile.mkdtemp(prefix=_stage_prefix(out, "partial"), dir=out.parent))
    except OSError as e:
        _remove_made(made)
        raise OutputError(f"cannot write {out} ({e.strerror or e})") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(stage, 0o777 & ~umask)  # mkdtemp makes it private; a result folder is not
    try:
        _write_into(stage, result, run, report, materialize)
        if out.exists():
            trash = Path(tempfile.mkdtemp(prefix=_stage_prefix(out, "old"), dir=out.parent))
            os.replace(out, trash / "old")
            os.replace(stage, out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        _remove_made(made)
        raise
    return out


def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]


def _stage_prefix(out: Path, kind: str) -> str:
    """``.<name>.<kind>-<pid>.<host>.``: the owner of a staging folder, in its name."""
    return f".{out.name}.{kind}-{os.getpid()}.{_host_tag()}."


def remove_stale_staging(out: Path) -> list[Path]:
    """Remove the staging folders (``.<name>.partial-*``, ``.<name>.old-*``) beside ``out``
    whose owning process, on this host, has ended (a run killed by SIGKILL or a power cut);
    returns them. Folders of live processes, of other hosts (a shared filesystem) or not
    named by this module are left alone."""
    out = Path(out)
    rx = re.compile(re.escape(f".{out.name}.") + r"(?:partial|old)-(\d+)\.([0-9a-f]{8})\.")
    here = _host_tag()
    removed: list[Path] = []
    try:
        entries = list(os.scandir(out.parent))
    except OSError:
        return removed
    for e in entries:
        m = rx.match(e.name)
        if m and m.group(2) == here and e.is_dir(follow_symlinks=False) \
                and not process_alive(int(m.group(1))):
            shutil.rmtree(e.path, ignore_errors=True)
            removed.append(Path(e.path))
    return removed


def _write_into(out: Path, result: Result, run: Run, report: bool,
                materialize: bool) -> None:
    from .provenance import fingerprint, known_digests

    tick = run.tick
    if result.sound is None:   # composed without its sound read (kinesync.compose): read it
        from .sound import attach

        result = attach(result)
    # the BLAKE3 of every input frame (those the root-track read hashed, the rest now): the
    # mesh timelines record them (the viewer shows an input frame only when it is that
    # one), the provenance hashes them
    known = known_digests(p.take for p in result.performers)
    _atomic_text(out / MARKER, f"a result folder written by kinesync {__version__}\n")
    after = result.timeline("after")
    before = result.timeline("before")
    names = result.names
    # timeline.csv: output frame -> source frame of each performer
    rows = np.column_stack([np.arange(len(after.times)), after.times, after.source_frames.T])
    csv_writes: list[Callable[[], None]] = [functools.partial(
        _write_csv, out / layout.TIMELINE,
        ["output_frame", "time_s"] + [f"{n}_source_frame" for n in names], rows)]
    steps = len(result.performers) * 2
    bvh_writes: list[tuple[str, Callable[[], None]]] = []
    for i, p in enumerate(result.performers):
        rows = np.column_stack([after.times, after.source_frames[i], after.roots[i]])
        csv_writes.append(functools.partial(
            _write_csv, out / layout.root_csv(p.name), ["time_s", "source_frame", "x", "y", "z"],
            rows))
        t = p.take
        if t.skeleton is not None:
            for which, tl, fname in (("after", after, layout.bvh(p.name)),
                                     ("before", before, layout.bvh_before(p.name))):
                ok = np.isfinite(tl.source_frames[i])
                src = tl.source_frames[i][ok]
                edit = getattr(p, which)
                yaw: float | np.ndarray = edit.constant_yaw
                if yaw is None:  # a slowly varying turn: one yaw per output frame
                    yaw = edit.yaw_at(src)
                bvh_writes.append((fname, functools.partial(
                    _write_bvh, out / fname, t.skeleton, source_frames=src,
                    root_m=tl.roots[i][ok], yaw_rad=yaw, up=t.up,
                    fps=result.scene.output_fps)))
        if t.mesh_paths:
            _write_mesh_performer(out / p.name, p, after, before, i, run=run,
                                  materialize=materialize, known=known)
    # the BVH writes, then the CSVs, two at a time: their kernels and file writes release
    # the GIL (the CSVs of two 120 000-frame takes are 0.3 s: beside the BVH writes, not
    # before them)
    with cf.ThreadPoolExecutor(max_workers=max(1, min(2, len(bvh_writes) + len(csv_writes),
                                                      os.cpu_count() or 1))) as ex:
        futs = [ex.submit(fn) for _name, fn in bvh_writes]
        csv_futs = [ex.submit(fn) for fn in csv_writes]
        for k, ((fname, _fn), fut) in enumerate(zip(bvh_writes, futs, strict=True)):
            tick(f"writing {fname}", k, steps)
            fut.result()
        for fut in csv_futs:
            fut.result()
    tick("done", steps, steps)
    rep = _written(result.summary)
    _write_sound(out, result, rep)
    # what `kinesync evaluate` checks; every input frame was hashed above
    rep["provenance"] = fingerprint(result.scene, known=known)
    rep["schema"] = SCHEMA
    _atomic_text(out / layout.REPORT, report_text(rep))
    if report:
        from .report import write_report

        write_report(result, out, rep)


def _written(summary: contract.Summary) -> dict[str, Any]:
    """report.json's dict to fill from the result's summary (shared, never modified): a
    copy of the parts the writer adds to (each performer's files, the sound)."""
    rep: dict[str, Any] = dict(summary)
    rep["performers"] = [{**p, "files": dict(p["files"])} for p in summary["performers"]]
    if "sound" in summary:
        rep["sound"] = dict(summary["sound"])
    return rep


def _write_sound(out: Path, result: Result, rep: dict[str, Any]) -> None:
    """The scene's sound (:mod:`kinesync.sound`): ``<name>.wav`` of every performer with a
    sound (on the edited timeline), ``scene.wav`` (their mix, with the music),
    ``scene_before.wav`` (the unedited takes' sounds as captured) and ``music.wav``; the
    files and the mix's level go into report.json (``sound.mix``, each performer's
    ``files.audio``)."""
    from . import sound
    from .io.sound import encode

    r = sound.render(result)
    if r is None:
        return
    for name, (y, rate) in r.tracks.items():
        atomic_write(out / layout.audio(name), encode(y, rate, deep=r.deep))
    atomic_write(out / sound.MIX_FILE, encode(r.after, r.rate, deep=r.deep))
    atomic_write(out / sound.BEFORE_FILE, encode(r.before, r.rate, deep=r.deep))
    if r.music is not None:
        atomic_write(out / sound.MUSIC_FILE, encode(r.music[0], r.music[1], deep=r.deep))
    rep["sound"]["mix"] = sound.mix_report(r, list(result.names))
    for entry in rep["performers"]:
        if entry["name"] in r.tracks:
            entry["files"]["audio"] = layout.audio(entry["name"])


def _write_mesh_performer(dst: Path, p: Any, after: Any, before: Any, index: int, *,
                          run: Run, materialize: bool, known: dict[str, str]) -> None:
    """``<name>/``: the rewritten frames (:func:`kinesync.meshout.write_mesh_frames`), the
    mesh timeline ``timeline.json`` (which file each output frame shows, each frame's
    shift, the unedited scene's source frames and their one transform: what
    :func:`read_mesh_timeline` reads) and, with ``materialize``, ``frames/``: a
    constant-rate sequence at the output fps (hard links where the platform allows, else
    copies)."""
    from .io.meshseq import mesh_format
    from .meshout import nearest_frames, write_mesh_frames
    from .provenance import frame_digests

    t = p.take
    paths = t.mesh_paths
    digests = frame_digests(list(paths), known, run=run)
    known.update((os.path.abspath(q), d) for q, d in zip(paths, digests, strict=True))
    shown = nearest_frames(after.source_frames[index])
    frames, shifts = write_mesh_frames(dst, p, shown, run)
    yaws = p.after.yaw[frames]
    shown_before = nearest_frames(before.source_frames[index])
    doc: contract.MeshTimeline = {
        "name": t.name,
        "format": cast(Literal["obj", "ply"], mesh_format(paths[0])),
        "metres_per_unit": t.metres_per_unit,
        "source_fps": t.fps,
        "output_fps": after.fps,
        "yaw_deg": math.degrees(float(yaws[0]) if len(yaws) else 0.0),
        "splat": t.splat,
        "frames": [{"source_frame": int(f), "file": paths[f].name,
                    "displacement_m": [float(x) for x in off]}
                   for f, off in zip(frames, shifts, strict=True)],
        "output": [{"output_frame": j, "time_s": float(after.times[j]),
                    "source_frame": int(s)} for j, s in enumerate(shown) if s >= 0],
        "before": {
            "output": [{"output_frame": j, "source_frame": int(s)}
                       for j, s in enumerate(shown_before) if s >= 0],
            "sources": [str(q.resolve()) for q in paths],
            # each source frame's BLAKE3: the viewer reads an input frame only when it is
            # the one named here (a tampered name never reads another file)
            "digests": digests,
            # the unedited scene: the source frame as loaded (the scene's `place`, no
            # fitted turn), moved by eq. 4's shift: one rigid transform for the whole take
            "yaw_deg": math.degrees(p.before.constant_yaw or 0.0),
            "offset_m": [float(x) for x in p.before.shift[0]],
        },
    }
    _atomic_text(dst / layout.MESH_TIMELINE, json.dumps(doc, indent=1))
    if materialize:
        mat = dst / layout.MATERIALIZED
        mat.mkdir()
        ext = paths[0].suffix
        for j, s in enumerate(shown):
            if s < 0:
                continue
            src = dst / paths[s].name
            link = mat / f"frame_{j:05d}{ext}"
            try:
                os.link(src, link)
            except OSError:
                shutil.copyfile(src, link)


def _write_bvh(path: Path, skeleton: Any, **kw: Any) -> None:
    from .io import bvh as bvh_io  # heavy (pybvh, scipy): only for a skeleton

    bvh_io.write_bvh(path, skeleton, **kw)


def _atomic_text(path: Path, text: str) -> None:
    atomic_write(path, text.encode("utf-8"))


def write_report_files(result: Result, out: str | Path, report: bool = True,
                       provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Rewrite only ``report.json`` (and the HTML report) of an existing result folder;
    ``provenance`` (what the result was made from) is kept in report.json."""
    out = Path(out)
    old = read_report(out)
    rep = _written(result.summary)
    if "sound" in rep:   # the sound files stay as written: their record too
        rep["sound"]["mix"] = old["sound"].get("mix") if "sound" in old else None
        was = {p["name"]: p.get("files") or {} for p in old["performers"]}
        for entry in rep["performers"]:
            if "audio" in was.get(entry["name"], {}):
                entry["files"]["audio"] = was[entry["name"]]["audio"]
    if provenance is not None:
        rep["provenance"] = provenance
    rep["schema"] = SCHEMA
    _atomic_text(out / layout.REPORT, report_text(rep))
    if report:
        from .report import write_report

        write_report(result, out, rep)
    return rep


def report_text(rep: dict[str, Any]) -> str:
    """report.json's text of a report dict (numpy values as plain JSON; NaN refused)."""
    return json.dumps(rep, indent=2, allow_nan=False, default=json_default)
