"""kinesync: compose separately captured human performances into one natural scene.

The Python API (the CLI uses exactly this)::

    import kinesync
    scene = kinesync.load_scene("scene.toml")          # validated Scene
    result = kinesync.compose(scene)                   # the method, spec §2.2-2.5
    result.timing.rates, result.performers[0].edited_root, result.metrics
    kinesync.write_result(result, "result/")           # report.json, BVH, CSV, ...
    kinesync.export_usd("result/", "scene.usdc")       # the composed scene as one USD stage
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ._version import __version__
from .compose import compose
from .errors import InputError, KinesyncError, OutputError
from .result import PerformerResult, Result
from .scene import Scene, load_scene


def write_result(result: Result, out: str | Path, **kw: Any) -> Path:
    """Write a result folder (see :func:`kinesync.result_folder.write_result` for the options)."""
    from .result_folder import write_result as _write

    return _write(result, out, **kw)


def export_usd(result_dir: str | Path, out: str | Path, **kw: Any) -> Path:
    """Write a result folder as one USD stage (see :func:`kinesync.export.usd.export_usd`)."""
    from .export.usd import export_usd as _export

    return _export(result_dir, out, **kw)


def edit(scene_path: str | Path, out: str | Path | None = None, *, preset: str | None = None,
         force: bool = False, usd: str | Path | None = None, executor: Any = None,
         client: Any = None, **kw: Any) -> Result:
    """Load a scene, compose it and (when ``out`` is given) write the result folder; with
    ``usd`` also its USD stage.

    ``executor`` (a ``concurrent.futures.Executor``) or ``client`` (a Dask
    ``distributed.Client``, e.g. ``kinesync.cluster.connect("tcp://HOST:8786")``) runs the
    mesh root-track reading and the mesh rewrite; with a client the workers must see the
    inputs and ``out`` at the same paths (checked first, :func:`kinesync.cluster.check_scene`).
    """
    if usd is not None:
        from .export.usd import check_target

        if out is None:
            raise ValueError("usd needs out: the stage is written from the result folder")
        check_target(usd, force)
    scene = load_scene(scene_path, preset=preset)
    ex = client if client is not None else executor
    if client is not None:
        from .cluster import check_scene
        from .take import mesh_sequences

        check_scene(client, mesh_sequences(scene), out)
    result = compose(scene, executor=ex)
    if out is not None:
        write_result(result, out, force=force, executor=ex, **kw)
    if usd is not None:
        export_usd(out, usd, force=force)  # type: ignore[arg-type]
    return result


def batch(scenes: Sequence[str | Path], out: str | Path, **kw: Any) -> list:
    """Compose many scenes, each into its own sub-folder of ``out``; ``out/batch.json``
    lists them (see :func:`kinesync.tools.batch.run_batch` for ``jobs``, ``client``, ...)."""
    from .tools.batch import run_batch

    return run_batch(scenes, out, **kw)


def evaluate_result(scene_path: str | Path, out: str | Path, *, preset: str | None = None,
                    report: bool = True,
                    progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Recompute the metrics and the report of the result folder ``out``, which must have
    been made from ``scene_path``: the scene's settings, its input files (SHA-256) and the
    preset (by default the one report.json records) must be those report.json records,
    else InputError (exit 2) and the folder is left untouched. Returns the new report."""
    from .result_folder import read_report, write_report_files
    from .provenance import check_same

    recorded = read_report(out).get("provenance")
    if preset is None and isinstance(recorded, dict):
        preset = recorded.get("preset")
    scene = load_scene(scene_path, preset=preset)
    prov = check_same(recorded, scene, Path(out) / "report.json")
    result = compose(scene, progress=progress)
    return write_report_files(result, out, report=report, provenance=prov)


def open_studio(scene_path: str | Path, *, port: int = 0, open_browser: bool = True) -> None:
    """Author ``scene_path`` in the browser until Ctrl-C (``kinesync studio``, see the
    README); :func:`kinesync.studio.start_server` runs it in the background instead."""
    from .studio import serve

    serve(scene_path, port=port, open_browser=open_browser)


__all__ = ["InputError", "KinesyncError", "OutputError", "PerformerResult", "Result", "Scene",
           "batch", "compose", "edit", "evaluate_result", "export_usd", "load_scene",
           "open_studio", "write_result", "__version__"]
