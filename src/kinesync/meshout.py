"""Step 6 for 3D video: apply each frame's displacement to its mesh (spec, "Apply to the
3D video").

Frame i of a mesh performer moves rigidly by its displacement D_i; the rewrite keeps every
byte that is not a vertex position (``io/obj.py``, ``io/ply.py``). Meshes of different
topology cannot be interpolated, so each output instant shows the nearest source frame.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .io import meshseq

if TYPE_CHECKING:
    from .result import Result
    from .timeline import Timeline


def nearest_frames(source_frames: np.ndarray) -> np.ndarray:
    """Nearest source frame per output instant (-1 after the take ended)."""
    ok = np.isfinite(source_frames)
    out = np.full(source_frames.shape, -1, dtype=np.int64)
    out[ok] = np.rint(source_frames[ok]).astype(np.int64)
    return out


def write_mesh_performer(dst: Path, result: Result, index: int, after: Timeline,
                         before: Timeline, *, jobs: int | None = None,
                         executor: object | None = None,
                         materialize: bool = False,
                         progress: Callable[[str, int, int], None] | None = None) -> None:
    """Write ``dst/``: every source frame the composed timeline shows, translated by its
    displacement, under its source file name; ``timeline.json``; with ``materialize`` a
    constant-rate sequence at the output fps in ``dst/frames/`` (hard links where the
    platform allows, else copies)."""
    p = result.performers[index]
    t = p.take
    paths = t.mesh_paths
    mpu = t.metres_per_unit
    dst.mkdir(parents=True, exist_ok=True)
    shown = nearest_frames(after.source_frames[index])
    frames = np.unique(shown[shown >= 0])
    # Each frame moves by its edit's rigid transform (timeline.Edit: a turn about the up
    # axis through the file's origin, then a shift). Shifts are rounded to 1e-6 file units
    # (as the BVH writer's %.6f): the text rewrite then adds short exact decimals (OBJ
    # writes twice as fast, files do not grow), and the recorded displacement is exactly
    # what every vertex moved by.
    offsets = np.round(p.after.shift[frames] / mpu, 6)
    offsets_m = offsets * mpu
    yaws = p.after.yaw[frames]
    yaw = float(yaws[0]) if len(yaws) else 0.0
    total = len(frames)

    def tick(done: int) -> None:
        if progress:
            progress(f"meshes of {t.name}", done, total)

    assert t.mesh is not None
    meshseq.write_frames(t.mesh, frames, dst, offsets, yaws, up=t.up, jobs=jobs,
                         executor=executor, progress=tick)

    fmt = meshseq.mesh_format(paths[0])
    # the unedited scene shows the source frame as loaded (the scene's `place` only, no
    # fitted orientation), moved by eq. 4's shift: one rigid transform for the whole take
    before_yaw = math.degrees(p.before.constant_yaw or 0.0)
    before_offset = p.before.shift[0]
    shown_before = nearest_frames(before.source_frames[index])
    doc = {
        "name": t.name,
        "format": fmt,
        "metres_per_unit": mpu,
        "source_fps": t.fps,
        "output_fps": after.fps,
        "yaw_deg": math.degrees(yaw),
        "frames": [{"source_frame": int(f), "file": paths[f].name,
                    "displacement_m": [float(x) for x in off]}
                   for f, off in zip(frames, offsets_m, strict=True)],
        "output": [{"output_frame": j, "time_s": float(after.times[j]),
                    "source_frame": int(s)} for j, s in enumerate(shown) if s >= 0],
        "before": {
            "output": [{"output_frame": j, "source_frame": int(s)}
                       for j, s in enumerate(shown_before) if s >= 0],
            "sources": [str(q.resolve()) for q in paths],
            # the unedited scene: the source frame as loaded (initial placement only)
            "yaw_deg": before_yaw,
            "offset_m": [float(x) for x in before_offset],
        },
    }
    (dst / "timeline.json").write_text(json.dumps(doc, indent=1))
    if materialize:
        mat = dst / "frames"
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
