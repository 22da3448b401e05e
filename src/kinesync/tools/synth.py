"""Synthetic "3D video" from skeleton joint positions, for tests and demos.

Each frame's body is the union of capsules around the bones (parent -> child segments); its
surface is extracted with marching cubes (``skimage.measure.marching_cubes``) from the signed
distance on a voxel grid whose origin is jittered per frame (seeded), so the vertex count
and connectivity differ in every frame, like a real visual-hull capture (the input the
spec's step 6, "Apply to the 3D video", is about). Vertices are coloured by their nearest
bone so that colour attributes exist to be preserved.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np
from skimage.measure import marching_cubes

from ..options import MeshFormat

__all__ = ["PALETTE", "synthesize_frames", "write_sequence"]

#: Bone colours (RGB), bone k gets ``PALETTE[k % len(PALETTE)]``.
PALETTE = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [170, 110, 40],
    ],
    dtype=np.uint8,
)

Frame = tuple[np.ndarray, np.ndarray, np.ndarray]


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` (..., 3) to the segment a-b (a point when a == b)."""
    ab = b - a
    den = float(ab @ ab)
    ap = p - a
    if den <= 0.0:
        return np.sqrt(np.einsum("...k,...k->...", ap, ap))
    t = np.clip((ap @ ab) / den, 0.0, 1.0)
    q = ap - t[..., None] * ab
    return np.sqrt(np.einsum("...k,...k->...", q, q))


def synthesize_frames(
    joints: np.ndarray,
    parents: Sequence[int],
    *,
    radius: float | Sequence[float] = 0.06,
    voxel: float = 0.02,
    seed: int = 0,
) -> Iterator[Frame]:
    """Yield ``(vertices (V, 3) float64, faces (F, 3) int64, colors (V, 3) uint8)`` per
    frame of ``joints`` (N, J, 3), in the joints' units (metres by default of ``radius`` and
    ``voxel``).

    ``parents[j]`` is the parent joint of j (-1 for a root); every bone parent -> j is a
    capsule of radius ``radius`` (a number, or one per joint: the radius of the bone ending
    at that joint). A skeleton without bones gives spheres at its joints. The grid (spacing
    ``voxel``) covers the frame's bounding box with a margin; its origin is shifted by a
    seeded random fraction of a voxel in every frame. Faces wind outwards.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3:
        raise ValueError(f"joints must be (N, J, 3), got shape {joints.shape}")
    n_joints = joints.shape[1]
    parents = [int(p) for p in parents]
    if len(parents) != n_joints:
        raise ValueError(f"{len(parents)} parents for {n_joints} joints")
    if any(p >= n_joints or p < -1 or p == j for j, p in enumerate(parents)):
        raise ValueError("parents must be -1 or the index of another joint")
    rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n_joints,)).copy()
    if not (np.all(rad > 0) and np.isfinite(rad).all()):
        raise ValueError("radius must be positive")
    if not voxel > 0:
        raise ValueError("voxel must be positive")
    bones = [(p, j) for j, p in enumerate(parents) if p >= 0] or [(j, j) for j in range(n_joints)]
    pa = np.array([b[0] for b in bones])
    ch = np.array([b[1] for b in bones])
    br = rad[ch]
    rng = np.random.default_rng(seed)
    margin = float(br.max()) + 2.0 * voxel
    for frame in joints:
        if not np.isfinite(frame).all():
            raise ValueError("joint positions must be finite")
        a_all, b_all = frame[pa], frame[ch]
        origin = frame.min(axis=0) - margin - rng.uniform(0.0, voxel, 3)
        shape = np.ceil((frame.max(axis=0) + margin - origin) / voxel).astype(int) + 1
        sdf = np.full(tuple(shape), np.inf, dtype=np.float64)
        for a, b, r in zip(a_all, b_all, br, strict=True):
            lo = np.maximum(np.floor((np.minimum(a, b) - r - voxel - origin) / voxel), 0)
            hi = np.minimum(np.ceil((np.maximum(a, b) + r + voxel - origin) / voxel) + 1, shape)
            lo, hi = lo.astype(int), hi.astype(int)
            axes = [origin[k] + voxel * np.arange(lo[k], hi[k]) for k in range(3)]
            pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
            sub = sdf[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
            np.minimum(sub, _segment_distance(pts, a, b) - r, out=sub)
        sdf[~np.isfinite(sdf)] = margin  # far from every bone: outside
        verts, faces, _, _ = marching_cubes(
            sdf, level=0.0, spacing=(voxel, voxel, voxel), gradient_direction="descent"
        )
        verts = verts.astype(np.float64) + origin
        dist = np.stack(
            [_segment_distance(verts, a, b) - r for a, b, r in zip(a_all, b_all, br, strict=True)],
            axis=1,
        )
        colors = PALETTE[np.argmin(dist, axis=1) % len(PALETTE)]
        yield verts, faces.astype(np.int64), colors


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray, c: np.ndarray, index: int) -> None:
    col = c.astype(np.float64) / 255.0
    rows = np.concatenate([v, col], axis=1)
    head = (
        f"# kinesync synthetic 3D video, frame {index}\n"
        f"# {len(v)} vertices, {len(f)} triangles; v x y z r g b\n"
    )
    body_v = ("v %.6f %.6f %.6f %.4f %.4f %.4f\n" * len(v)) % tuple(rows.ravel().tolist())
    body_f = ("f %d %d %d\n" * len(f)) % tuple((f + 1).ravel().tolist())
    path.write_text(head + body_v + body_f, encoding="ascii", newline="\n")


def _write_ply(
    path: Path, v: np.ndarray, f: np.ndarray, c: np.ndarray, index: int, binary: bool
) -> None:
    fmt = "binary_little_endian" if binary else "ascii"
    head = (
        f"ply\nformat {fmt} 1.0\ncomment kinesync synthetic 3D video, frame {index}\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    if binary:
        vd = np.empty(len(v), dtype=[("p", "<f4", (3,)), ("c", "u1", (3,))])
        vd["p"] = v
        vd["c"] = c
        fd = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        fd["n"] = 3
        fd["i"] = f
        path.write_bytes(head + vd.tobytes() + fd.tobytes())
        return
    pv = v.astype(np.float32).astype(np.float64)
    vals = np.concatenate([pv, c.astype(np.float64)], axis=1).ravel().tolist()
    body_v = ("%.9g %.9g %.9g %d %d %d\n" * len(v)) % tuple(vals)
    body_f = ("3 %d %d %d\n" * len(f)) % tuple(f.ravel().tolist())
    path.write_bytes(head + (body_v + body_f).encode("ascii"))


def write_sequence(
    frames: Iterable[Frame],
    out_dir: Path,
    *,
    fmt: MeshFormat,
    name: str = "frame",
    binary: bool = True,
) -> list[Path]:
    """Write frames as ``{name}_{i:05d}.{fmt}`` in ``out_dir`` (created) and return the paths.

    OBJ: ``v x y z r g b`` (vertex colours as floats 0-1) and ``f a b c`` (1-based).
    PLY: float x y z, uchar red green blue, ``list uchar int vertex_indices`` faces; binary
    little endian (or ASCII with ``binary=False``)."""
    if fmt not in ("obj", "ply"):
        raise ValueError(f"fmt must be 'obj' or 'ply', got {fmt!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (v, f, c) in enumerate(frames):
        v = np.asarray(v, dtype=np.float64)
        f = np.asarray(f, dtype=np.int64)
        c = np.asarray(c, dtype=np.uint8)
        path = out_dir / f"{name}_{i:05d}.{fmt}"
        if fmt == "obj":
            _write_obj(path, v, f, c, i)
        else:
            _write_ply(path, v, f, c, i, binary)
        paths.append(path)
    return paths
