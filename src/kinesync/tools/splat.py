"""3D Gaussian splat sequences from mesh sequences, for demos and tests.

Each frame's Gaussians lie on the mesh surface (random points of its triangles, area
weighted, seeded per frame), coloured from the mesh (vertex colours interpolated, as the
degree-0 SH ``f_dc``), with small random orientations (``rot``, w first, of random norm as
the 3DGS optimiser leaves them), small random SH of degrees 1..``degree`` and flat log
scales. A few nearly transparent "floaters" (``sigmoid(opacity)`` about 0.02) hang below
the body, as real captures have them: the floor test must ignore them. Frames are binary
little-endian PLYs in the layout of the 3DGS code (:mod:`kinesync.io.splat`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..io.splat import SH_C0

__all__ = ["splat_dtype", "splat_sequence_of_meshes", "splats_of_mesh", "synth_splats",
           "write_splat_ply", "write_splat_sequence"]


def splat_dtype(degree: int = 3) -> np.dtype:
    """The vertex row of a 3DGS PLY (little endian float32) with SH up to ``degree``."""
    rest = 3 * ((degree + 1) ** 2 - 1)
    names = (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
             + [f"f_rest_{i}" for i in range(rest)]
             + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
    return np.dtype([(n, "<f4") for n in names])


def splats_of_mesh(v: np.ndarray, f: np.ndarray, c: np.ndarray | None, n: int, *,
                   seed: int = 0, degree: int = 3, floaters: int = 8,
                   size: float | None = None, up: int = 1) -> np.ndarray:
    """``n`` Gaussians on the surface of the mesh ``v`` (V, 3), ``f`` (F, 3) coloured by
    ``c`` (V, 3) uint8 (grey when None), plus ``floaters`` transparent ones below it
    (module docstring, axis ``up`` up); a structured array of :func:`splat_dtype`.
    ``size``: the Gaussians' standard deviation in the mesh's units (default: 0.6 of the
    mean spacing of ``n`` splats over the surface, so that they cover it)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(f), size=n, p=area / area.sum())
    if size is None:
        size = 0.6 * float(np.sqrt(area.sum() / max(n, 1)))
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    bary = np.column_stack([1 - u.sum(axis=1), u])
    pos = np.einsum("nk,nkj->nj", bary, tri[face])
    col = (np.full((n, 3), 0.6) if c is None
           else np.einsum("nk,nkj->nj", bary, np.asarray(c, np.float64)[f[face]] / 255.0))
    out = np.zeros(n + floaters, dtype=splat_dtype(degree))
    lo, hi = v.min(axis=0), v.max(axis=0)
    below = lo + rng.random((floaters, 3)) * (hi - lo)
    below[:, up] = lo[up] - 0.05 - 0.1 * rng.random(floaters)  # under the body
    allpos = np.concatenate([pos, below])
    for k, a in enumerate("xyz"):
        out[a] = allpos[:, k]
    for k in range(3):
        out[f"f_dc_{k}"] = np.concatenate([(col[:, k] - 0.5) / SH_C0, np.zeros(floaters)])
    per = (degree + 1) ** 2 - 1
    for i in range(3 * per):
        out[f"f_rest_{i}"] = rng.normal(0.0, 0.1, n + floaters)
    out["opacity"] = np.concatenate([rng.normal(2.5, 0.5, n), np.full(floaters, -4.0)])
    for k in range(3):
        flat = np.log(size * (0.3 if k == 2 else 1.0))
        out[f"scale_{k}"] = flat + rng.normal(0, 0.1, n + floaters)
    axis = rng.normal(size=(n + floaters, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = 0.5 * rng.normal(0.0, 0.3, n + floaters)
    norm = rng.uniform(0.5, 2.0, n + floaters)
    out["rot_0"] = norm * np.cos(half)
    for k in range(3):
        out[f"rot_{k + 1}"] = norm * np.sin(half) * axis[:, k]
    return out


def write_splat_ply(path: Path, rows: np.ndarray, comment: str = "kinesync splats") -> Path:
    """Write a structured array of :func:`splat_dtype` as a binary little-endian PLY."""
    head = ["ply", "format binary_little_endian 1.0", f"comment {comment}",
            f"element vertex {len(rows)}"]
    head += [f"property float {n}" for n in rows.dtype.names or ()]
    head.append("end_header\n")
    path = Path(path)
    body = rows.astype(rows.dtype.newbyteorder("<")).tobytes()
    path.write_bytes("\n".join(head).encode("ascii") + body)
    return path


def write_splat_sequence(meshes: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                         out_dir: Path, *, per_frame: int = 4000, degree: int = 3,
                         name: str = "splat", seed: int = 0) -> list[Path]:
    """One splat PLY per mesh ``(v, f, colours)`` as ``{name}_{i:05d}.ply`` in ``out_dir``
    (created); returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (v, f, c) in enumerate(meshes):
        rows = splats_of_mesh(v, f, c, per_frame, seed=seed + i, degree=degree)
        paths.append(write_splat_ply(out_dir / f"{name}_{i:05d}.ply", rows,
                                     f"kinesync splats of frame {i}"))
    return paths


def splat_sequence_of_meshes(paths: Sequence[Path], out_dir: Path, **kw) -> list[Path]:
    """:func:`write_splat_sequence` of mesh frame files (OBJ or PLY, read whole)."""
    from ..io.mesh import read_mesh

    def meshes():
        for p in paths:
            m = read_mesh(p)
            col = None if m.colours is None else np.rint(m.colours * 255).astype(np.uint8)
            yield m.positions, m.faces, col

    return write_splat_sequence(meshes(), out_dir, **kw)


def synth_splats(bvh_path: Path, metres_per_unit: float, out_dir: Path, *, seed: int = 0,
                 voxel: float = 0.025, per_frame: int = 4000, force: bool = False
                 ) -> list[Path]:
    """A synthetic splat performer from a BVH take (``kinesync synth --format splat``): the
    synthetic 3D video's body (:func:`kinesync.tools.synth.synthesize_frames`) made into
    splats each frame, ``frame_NNNNN.ply`` in the BVH's units, written into ``out_dir``
    through the checked writer (:func:`kinesync.io.files.staged_outputs`: a frame there
    with other bytes replaced only with ``force``)."""
    from ..io.bvh import read_bvh
    from ..io.files import staged_outputs
    from ..joints import parent_indices
    from .synth import synthesize_frames

    take = read_bvh(bvh_path, metres_per_unit=metres_per_unit)
    parents = parent_indices(take.bvh.nodes)
    frames = ((v / metres_per_unit, f, c) for v, f, c in
              synthesize_frames(take.positions, parents, voxel=voxel, seed=seed))
    with staged_outputs(out_dir, force=force, inputs=[bvh_path]) as stage:
        paths = write_splat_sequence(frames, stage, per_frame=per_frame, name="frame",
                                     seed=seed)
    return [Path(out_dir) / p.name for p in paths]
