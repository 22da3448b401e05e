"""Step 6 for 3D video: apply each frame's displacement to its mesh (spec, "Apply to the
3D video").

Frame i of a mesh performer moves rigidly by its displacement D_i; the rewrite keeps every
byte that is not a vertex position (``io/obj.py``, ``io/ply.py``). Meshes of different
topology cannot be interpolated, so each output instant shows the nearest source frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import meshjobs
from .io.meshseq import MeshSequence

if TYPE_CHECKING:
    from .result import PerformerResult
    from .run import Run


def nearest_frames(source_frames: np.ndarray) -> np.ndarray:
    """Nearest source frame per output instant (-1 after the take ended)."""
    ok = np.isfinite(source_frames)
    out = np.full(source_frames.shape, -1, dtype=np.int64)
    out[ok] = np.rint(source_frames[ok]).astype(np.int64)
    return out


def write_mesh_frames(dst: Path, p: PerformerResult, shown: np.ndarray,
                      run: Run | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Write into ``dst/`` every source frame in ``shown`` (the nearest source frame per
    output instant, -1: none) under its source file name, moved by its edit's rigid
    transform, on ``run``'s workers (:func:`kinesync.meshjobs.write_frames`; its ticks
    count the frames); returns the frames written and the shift (metres) each moved by.
    The result folder (:mod:`kinesync.result_folder`) records them in its mesh timeline."""
    t = p.take
    assert t.mesh is not None
    mpu = t.metres_per_unit
    dst.mkdir(parents=True, exist_ok=True)
    frames = np.unique(shown[shown >= 0])
    # Each frame moves by its edit's rigid transform (timeline.Edit: a turn about the up
    # axis through the file's origin, then a shift). Shifts are rounded to 1e-6 file units
    # (as the BVH writer rounds the root): the text rewrite then adds short exact decimals (OBJ
    # writes twice as fast, files do not grow), and the recorded shift is exactly what
    # every vertex moved by.
    offsets = np.round(p.after.shift[frames] / mpu, 6)
    total = len(frames)

    def tick(done: int) -> None:
        if run is not None:
            run.tick(f"meshes of {t.name}", done, total)

    # the io record of the frames (what reading the root track learnt of each: where its
    # positions end, its digest) when the take has one; any other Frames is read afresh
    seq = t.mesh if isinstance(t.mesh, MeshSequence) else MeshSequence(t.mesh.paths,
                                                                        splat=t.mesh.splat)
    meshjobs.write_frames(seq, frames, dst, offsets, p.after.yaw[frames], up=t.up,
                          run=run, progress=tick)
    return frames, offsets * mpu
