"""The one pipeline: scene file -> composed :class:`~kinesync.result.Result` -> result folder
(and USD stage). ``kinesync edit``, ``kinesync demo``, ``kinesync batch`` and the Python API
all run :func:`edit`; the studio runs its first half (:func:`kinesync.compose.compose`)
and keeps the result in memory.

0. make the edit's one :class:`~kinesync.run.Run` (its workers or executor, its progress
   callbacks, its stop event), passed to every stage that fans out;
1. check the outputs before any work (``--out``, ``--usd``), load and validate the scene
   (:func:`kinesync.scene.load_scene`) and the headers of its sound files
   (:func:`kinesync.sound.check_inputs`);
2. compose it (:func:`kinesync.compose.compose`: every step of the method, in memory), and
   read the part of each sound that plays (:func:`kinesync.sound.attach`);
3. write the result folder (:func:`kinesync.result_writer.write_result`), then the stage
   (:func:`kinesync.export.usd.export_usd` of the composition in memory,
   :meth:`kinesync.composition.Composition.of_result`: nothing is read back).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import scene as scene_file
from .compose import compose
from .result import Result
from .run import Run, Status, Ticks

__all__ = ["Status", "Ticks", "edit"]


def edit(scene: str | Path | scene_file.Scene, out: str | Path | None = None, *,
         preset: str | None = None, force: bool = False, usd: str | Path | None = None,
         report: bool = True, jobs: int | None = None, materialize: bool = False,
         executor: Any = None, client: Any = None, chunk_frames: int | None = None,
         progress: Status | None = None, write_progress: Ticks | None = None,
         on_composed: Callable[[Result], None] | None = None) -> Result:
    """Load ``scene`` (a scene file, or a :class:`~kinesync.scene.Scene` already loaded),
    compose it and, when ``out`` is given, write the result folder; with ``usd`` also the
    composed scene as one USD stage. Returns the in-memory result.

    ``jobs``: workers for the mesh frames, read and rewritten (:func:`kinesync.parallel.
    map_jobs`); ``executor`` (a ``concurrent.futures.Executor``) or ``client`` (a Dask
    ``distributed.Client``, e.g. ``kinesync.cluster.connect("tcp://HOST:8786")``) runs the
    mesh root-track reading and the mesh rewrite instead; with a client the workers must
    see the inputs and ``out`` at the same paths (checked first,
    :func:`kinesync.cluster.check_scene`). ``report``: also report.html and its plots;
    ``materialize``: also a constant-rate mesh sequence; ``chunk_frames``: output frames
    per USD value-clip layer. ``progress`` receives a line of text per step,
    ``write_progress`` (what, done, total) while files are written,
    ``on_composed`` the result before anything is written. ``jobs``, the executor or
    client and the two progress callbacks make the edit's one :class:`~kinesync.run.Run`
    (with its stop event), the only thing compose, the take loads and the writer receive.
    """
    run = Run(jobs=jobs, executor=client if client is not None else executor,
              status=progress, ticks=write_progress)
    if out is not None:
        from .result_writer import check_out_path

        check_out_path(out, force)  # before any work: it could fail only at the end
    if usd is not None:
        from .export.usd import check_target

        if out is None:
            raise ValueError("usd needs out: the stage refers to the result folder's sounds "
                             "and textures")
        parent = Path(usd).resolve().parent
        new = Path(out).resolve()
        check_target(usd, force, in_new_folder=parent == new or new in parent.parents)
    if not isinstance(scene, scene_file.Scene):
        scene = scene_file.load_scene(scene, preset=preset)
    _check_outside_frames(scene, out, usd)
    if client is not None:
        from .cluster import check_scene
        from .take import mesh_sequences

        run.say("checking the cluster's view of the files")
        check_scene(client, mesh_sequences(scene), out)
    from . import sound

    heard = sound.check_inputs(scene)   # every sound's header, before any work
    if out is not None:
        from .provenance import hash_ahead

        hash_ahead(scene, run.loaded)     # what report.json records, beside the compose
    result = compose(scene, run=run)
    if heard:
        run.say("sound")
        result = sound.attach(result, heard)
    if on_composed is not None:
        on_composed(result)
    if out is not None:
        from .result_writer import write_result

        write_result(result, out, force=force, report=report, materialize=materialize,
                     run=run)
    if usd is not None:
        from .composition import Composition
        from .export.usd import CHUNK_FRAMES, export_usd

        # the composition in memory (nothing of the folder just written is read back);
        # the folder names the sound files the stage refers to
        export_usd(Composition.of_result(result, folder=out), usd, force=force,
                   progress=run.ticks,
                   chunk_frames=CHUNK_FRAMES if chunk_frames is None else chunk_frames)
    return result


def _check_outside_frames(scene: scene_file.Scene, out: str | Path | None,
                          usd: str | Path | None) -> None:
    """Refuse (OutputError) ``--out`` or ``--usd`` inside a performer's folder of frames,
    an input (a recursive pattern would take the outputs in the next time it is read). The
    scene file's own folder, when it holds the frames too, is the project's: a sub-folder
    of it is refused only under a recursive pattern (``**``)."""
    if all(spec.mesh is None for spec in scene.performers):
        return   # skeletons only: no folder of frames (and the mesh readers stay unloaded)
    from .errors import OutputError
    from .io.files import is_within
    from .io.meshseq import sequence_folder

    for spec in scene.performers:
        if spec.mesh is None:
            continue
        folder = sequence_folder(spec.mesh, scene.base_dir)
        if folder.resolve() == scene.base_dir.resolve() and "**" not in spec.mesh:
            continue
        for flag, target in (("--out", out), ("--usd", usd)):
            if target is not None and is_within(Path(target), folder):
                raise OutputError(f"{target} is inside the frames of performer "
                                  f"'{spec.name}' ({folder}); {flag} must name a place "
                                  "outside them")
