"""Many scenes at once (``kinesync batch``): each scene into its own sub-folder of ``out``,
locally in parallel or on a Dask cluster; a bad scene is isolated (the others finish) and
``out/batch.json`` records every scene's status, folder, warnings and, for a failure, the
message ``kinesync edit`` would print."""

from __future__ import annotations

import functools
import json
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from .. import layout
from ..errors import InputError, KinesyncError, OutputError

__all__ = ["SceneRun", "check_jobs", "folder_names", "run_batch", "run_scene"]

BATCH_FILE = "batch.json"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class SceneRun:
    """The outcome of one scene of a batch. ``status``: "ok", "failed" (the scene or its
    output was refused, ``message`` as ``kinesync edit`` prints it) or "error" (a bug, or
    the process running the scene died)."""

    scene: str
    folder: str
    status: str
    message: str | None = None
    seconds: float = 0.0
    duration_s: float | None = None
    error_before_cm: float | None = None
    error_after_cm: float | None = None
    usd: str | None = None  # the stage written into the folder (``batch --usd``)
    #: the result's warnings (``report.json`` → warnings): code, performer, message, hint
    warnings: tuple[dict[str, Any], ...] = ()


def folder_names(scenes: Sequence[str | Path]) -> list[str]:
    """A unique sub-folder name per scene, in order: the file's stem, or its folder's name
    when the file is called ``scene.*`` (``takes/t1/scene.toml`` -> ``t1``); characters
    other than letters, digits, ``_ . -`` become ``_``; a name already taken (ignoring
    case, ``batch.json`` itself and its stem) gets ``-2``, ``-3``, ..."""
    taken: set[str] = {Path(BATCH_FILE).stem.lower(), BATCH_FILE.lower()}
    out: list[str] = []
    for s in scenes:
        p = Path(s)
        base = p.stem
        if base.lower() == "scene" and p.resolve().parent.name:
            base = p.resolve().parent.name
        base = _UNSAFE.sub("_", base).lstrip(".") or "scene"
        name, k = base, 1
        while name.lower() in taken:
            k += 1
            name = f"{base}-{k}"
        taken.add(name.lower())
        out.append(name)
    return out


#: The stage ``batch --usd`` writes into each result folder.
USD_FILE = layout.BATCH_USD


def run_scene(scene: str | Path, dst: str | Path, *, preset: str | None = None,
              force: bool = False, report: bool = True, jobs: int | None = None,
              usd: bool = False) -> SceneRun:
    """``kinesync.edit(scene, dst)`` as one batch item (with ``usd`` also the result as
    one USD stage, ``dst/scene.usdc``): never raises for a bad scene."""
    from ..composition import Composition
    from ..pipeline import edit

    t0 = time.perf_counter()
    folder = Path(dst).name
    try:
        stage_path = Path(dst) / USD_FILE if usd else None
        result = edit(scene, dst, preset=preset, force=force, report=report, jobs=jobs,
                      usd=stage_path)
        comp = Composition.of_result(result)
        stage = None if stage_path is None else str(stage_path)
    except KinesyncError as exc:
        return SceneRun(str(scene), folder, "failed", str(exc), time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - isolate a bug to its scene, record it
        return SceneRun(str(scene), folder, "error", f"{type(exc).__name__}: {exc}",
                        time.perf_counter() - t0)
    err = comp.metrics.get("relative_error_cm") or {}
    duration = max((p.entry["duration_s"]["after"] for p in comp.performers), default=None)
    warned = tuple({k: w.get(k) for k in ("code", "performer", "message", "hint")}
                   for w in comp.warnings)
    return SceneRun(str(scene), folder, "ok", None, time.perf_counter() - t0,
                    duration, err.get("before_mean"), err.get("after_mean"), stage, warned)


Progress = Callable[[SceneRun, int, int], None]


def run_batch(scenes: Sequence[str | Path], out: str | Path, *, jobs: int | None = None,
              client: Any = None, preset: str | None = None, force: bool = False,
              report: bool = True, progress: Progress | None = None,
              usd: bool = False) -> list[SceneRun]:
    """Compose every scene into ``out/<name>`` (:func:`folder_names`) and write
    ``out/batch.json``; returns the runs in scene order. ``jobs`` scenes at a time in
    worker processes (None: one per core; 1: one after another in this process, the mesh
    frames then in a pool), or each scene as one task on the Dask ``client`` (after
    :func:`kinesync.cluster.check_shared` of the scene files and ``out``).
    ``usd``: also write each result as one USD stage (``<folder>/scene.usdc``).
    ``progress(run, done, total)`` after each scene."""
    import os

    from ..io.files import check_output_file, check_output_folder, write_output

    paths = [Path(s) for s in scenes]
    if not paths:
        raise OutputError("no scene given; name one or more scene files")
    check_jobs(jobs)
    seen: dict[Path, Path] = {}
    for p in paths:
        key = p.resolve()
        if key in seen:
            raise InputError(f"the scene is listed twice (also as {seen[key]}); name each "
                             "scene once", file=p)
        seen[key] = p
    out = Path(out)
    check_output_folder(out)   # as `edit --out`: never through a link
    out.mkdir(parents=True, exist_ok=True)
    check_output_file(out / BATCH_FILE, force=force, replace=True, where="batch.json in --out")
    names = folder_names(paths)
    dsts = [out / n for n in names]
    runs: list[SceneRun | None] = [None] * len(paths)
    kw: dict[str, Any] = {"preset": preset, "force": force, "report": report, "usd": usd}

    def record(i: int, run: SceneRun) -> None:
        run = replace(run, scene=str(paths[i]))
        runs[i] = run
        if progress:
            progress(run, sum(r is not None for r in runs), len(runs))

    from ..parallel import map_jobs
    from ..run import Run

    items: list[tuple[Path | str, Path | str]] = list(zip(paths, dsts, strict=True))
    if client is not None:
        from ..cluster import check_shared

        check_shared(client, [s for s in paths if s.is_file()], out)
        items = [(str(s.resolve()), str(d.resolve())) for s, d in zip(paths, dsts, strict=True)]
    n = min(int(jobs) if jobs else (os.cpu_count() or 1), len(paths))
    # a scene in a worker (process or cluster task) rewrites its mesh frames itself; the
    # scenes one after another here: each one's frames in a pool
    alone = client is None and n <= 1
    one = functools.partial(_run_item, jobs=None if alone else 1, **kw)
    map_jobs(one, items, Run(jobs=n, executor=client), processes=True, batch=1, what="scenes",
             on_done=record, on_error=functools.partial(_item_failed, client is not None))
    done = [r for r in runs if r is not None]
    doc = {"out": str(out.resolve()), "scenes": [asdict(r) for r in done],
           "ok": sum(r.status == "ok" for r in done),
           "failed": sum(r.status != "ok" for r in done),
           "warnings": sum(len(r.warnings) for r in done)}
    write_output(out / BATCH_FILE, json.dumps(doc, indent=2).encode(), force=force,
                 replace=True, where="batch.json in --out")
    return done


def check_jobs(jobs: int | None, where: str = "--jobs") -> None:
    """Refuse a worker count that is not a whole number >= 0 (0 and None: one per core)."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0):
        raise InputError(f"must be a whole number of workers >= 1 (0: one per core), got "
                         f"{jobs!r}", where=where)


def _run_item(item: tuple[Path | str, Path | str], **kw: Any) -> SceneRun:
    return run_scene(item[0], item[1], **kw)


def _item_failed(on_cluster: bool, item: tuple[Path | str, Path | str],
                 exc: Exception) -> SceneRun:
    """The run of a scene whose worker died (memory?), or that the cluster could not run
    (KilledWorker and the like)."""
    what = ("the cluster could not run this scene" if on_cluster
            else "the worker process running this scene died")
    return SceneRun(str(item[0]), Path(item[1]).name, "error",
                    f"{what} ({type(exc).__name__}: {exc})")
