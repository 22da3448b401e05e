"""kinesync: compose separately captured human performances into one natural scene.

The Python API; the CLI, ``batch``, the demo and the studio run exactly this::

    import kinesync
    result = kinesync.edit("scene.toml", "result/")    # load, compose, write: the pipeline
    scene = kinesync.load_scene("scene.toml")          # or step by step: a validated Scene
    result = kinesync.compose(scene)                   # the method, spec §2.2-2.5, in memory
    result.timing.rates, result.performers[0].after.shift, result.metrics
    kinesync.write_result(result, "result/")           # report.json, BVH, CSV, meshes, ...
    kinesync.export_usd("result/", "scene.usdc")       # the composed scene as one USD stage
    kinesync.Composition.read("result/")               # what every output reads (or
                                                       # Composition.of_result(result))
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import layout
from ._version import __version__
from .compose import compose
from .errors import InputError, KinesyncError, OutputError
from .pipeline import edit
from .result import PerformerResult, Result
from .scene import Scene, load_scene

if TYPE_CHECKING:
    from .composition import Composition


def write_result(result: Result, out: str | Path, **kw: Any) -> Path:
    """Write a result folder (see :func:`kinesync.result_writer.write_result` for the options)."""
    from .result_writer import write_result as _write

    return _write(result, out, **kw)


def export_usd(composition: Composition | str | Path, out: str | Path, **kw: Any) -> Path:
    """Write a composition (:class:`kinesync.composition.Composition`) or a result folder as
    one USD stage (see :func:`kinesync.export.usd.export_usd`)."""
    from .export.usd import export_usd as _export

    return _export(composition, out, **kw)


def __getattr__(name: str) -> Any:
    if name == "Composition":   # imported when asked for (the CLI's start stays light)
        from .composition import Composition

        return Composition
    raise AttributeError(f"module 'kinesync' has no attribute {name!r}")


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
    from .provenance import check_same
    from .result_folder import read_result
    from .result_writer import write_report_files

    # the whole folder is checked (every file it names present), not only report.json
    recorded = read_result(out).report.get("provenance")
    if preset is None and isinstance(recorded, dict):
        preset = recorded.get("preset")
    scene = load_scene(scene_path, preset=preset)
    prov = check_same(recorded, scene, Path(out) / layout.REPORT)
    from .run import Run
    from .sound import attach

    result = attach(compose(scene, run=Run(status=progress)))   # the report's sound section
    return write_report_files(result, out, report=report, provenance=prov)


def open_studio(scene_path: str | Path, *, port: int = 0, open_browser: bool = True) -> None:
    """Author ``scene_path`` in the browser until Ctrl-C (``kinesync studio``, see the
    README); :func:`kinesync.studio.start_server` runs it in the background instead."""
    from .studio import serve

    serve(scene_path, port=port, open_browser=open_browser)


__all__ = ["Composition", "InputError", "KinesyncError", "OutputError", "PerformerResult",
           "Result", "Scene",
           "batch", "compose", "edit", "evaluate_result", "export_usd", "load_scene",
           "open_studio", "write_result", "__version__"]
