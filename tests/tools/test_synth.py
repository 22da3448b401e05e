"""Synthetic 3D video (capsule bodies, marching cubes, per-frame jittered grids)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import plyfile
import pytest

from kinesync.io.meshseq import resolve_sequence
from kinesync.io.obj import read_obj_vertices
from kinesync.io.ply import read_ply_header, read_ply_vertices
from kinesync.meshjobs import FrameJob, read_track, run_jobs
from kinesync.run import Run
from kinesync.tools.synth import PALETTE, synthesize_frames, write_sequence

# a small stick figure (metres, +Y up): pelvis, chest, head, hands, knees, feet
BASE = np.array(
    [
        [0, 1.0, 0],
        [0, 1.4, 0],
        [0, 1.7, 0],
        [-0.4, 1.3, 0],
        [0.4, 1.3, 0],
        [-0.1, 0.5, 0],
        [0.1, 0.5, 0],
        [-0.1, 0.05, 0.1],
        [0.1, 0.05, 0.1],
    ],
    dtype=np.float64,
)
PARENTS = [-1, 0, 1, 1, 1, 0, 0, 5, 6]


def walk(n: int = 4) -> np.ndarray:
    return np.stack([BASE + [0.15 * i, 0.0, 0.02 * i] for i in range(n)])


def edges_of(faces: np.ndarray) -> Counter:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return Counter(map(tuple, e.tolist()))


def segment_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1) if ab @ ab > 0 else np.zeros(len(p))
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1)


def test_frames_shapes_and_types() -> None:
    frames = list(synthesize_frames(walk(), PARENTS))
    assert len(frames) == 4
    for v, f, c in frames:
        assert v.dtype == np.float64 and v.ndim == 2 and v.shape[1] == 3
        assert np.issubdtype(f.dtype, np.integer) and f.shape[1] == 3
        assert c.dtype == np.uint8 and c.shape == v.shape
        assert f.min() >= 0 and f.max() < len(v)
        assert {tuple(x) for x in c.tolist()} <= {tuple(x) for x in PALETTE.tolist()}


def test_topology_differs_every_frame_even_standing_still() -> None:
    still = np.repeat(BASE[None], 4, axis=0)
    frames = list(synthesize_frames(still, PARENTS, seed=1))
    counts = [len(v) for v, _, _ in frames]
    assert len(set(counts)) > 1 or not all(np.array_equal(frames[0][1], fr[1]) for fr in frames[1:])
    assert len(set(counts)) >= 3


def test_surface_is_closed_outward_and_on_the_capsules() -> None:
    r, voxel = 0.06, 0.02
    j = walk(2)
    for (v, f, _), frame in zip(
        synthesize_frames(j, PARENTS, radius=r, voxel=voxel), j, strict=True
    ):
        assert all(k == 2 for k in edges_of(f).values())  # watertight: each edge in 2 faces
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
        assert volume > 0  # faces wind outwards
        d = np.min(
            [segment_distance(v, frame[p], frame[k]) for k, p in enumerate(PARENTS) if p >= 0],
            axis=0,
        )
        assert np.all(np.abs(d - r) < voxel)


def test_seed_and_per_joint_radius() -> None:
    j = walk(2)
    a = [v for v, _, _ in synthesize_frames(j, PARENTS, seed=7)]
    b = [v for v, _, _ in synthesize_frames(j, PARENTS, seed=7)]
    c = [v for v, _, _ in synthesize_frames(j, PARENTS, seed=8)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    radii = [0.1, 0.08, 0.09, 0.04, 0.04, 0.07, 0.07, 0.05, 0.05]
    thick = next(synthesize_frames(j[:1], PARENTS, radius=radii))[0]
    thin = next(synthesize_frames(j[:1], PARENTS, radius=0.03))[0]
    assert np.ptp(thick[:, 0]) > np.ptp(thin[:, 0])


def test_no_bones_gives_spheres() -> None:
    v, f, _ = next(synthesize_frames(np.zeros((1, 1, 3)), [-1], radius=0.1, voxel=0.02))
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.1, atol=0.02)


@pytest.mark.parametrize(
    ("joints", "parents", "kw"),
    [
        (np.zeros((2, 3)), [-1, 0, 1], {}),
        (np.zeros((1, 3, 3)), [-1, 0], {}),
        (np.zeros((1, 3, 3)), [-1, 0, 5], {}),
        (np.zeros((1, 3, 3)), [-1, 0, 1], {"radius": -1.0}),
        (np.zeros((1, 3, 3)), [-1, 0, 1], {"voxel": 0.0}),
        (np.full((1, 3, 3), np.nan), [-1, 0, 1], {}),
    ],
)
def test_bad_arguments(joints, parents, kw) -> None:
    with pytest.raises(ValueError):
        list(synthesize_frames(joints, parents, **kw))


@pytest.mark.parametrize(("fmt", "binary"), [("obj", True), ("ply", True), ("ply", False)])
def test_write_sequence_roundtrip(tmp_path: Path, fmt: str, binary: bool) -> None:
    frames = list(synthesize_frames(walk(3), PARENTS))
    paths = write_sequence(frames, tmp_path / "seq", fmt=fmt, name="body", binary=binary)
    assert [p.name for p in paths] == [f"body_{i:05d}.{fmt}" for i in range(3)]
    assert resolve_sequence(f"seq/body_%05d.{fmt}", tmp_path) == paths
    for p, (v, f, c) in zip(paths, frames, strict=True):
        if fmt == "obj":
            got = read_obj_vertices(p)
            np.testing.assert_allclose(got, v, atol=5e-7)
            text = p.read_text().splitlines()
            vline = next(ln for ln in text if ln.startswith("v "))
            assert len(vline.split()) == 7  # v x y z r g b
            assert sum(ln.startswith("f ") for ln in text) == len(f)
        else:
            assert read_ply_header(p).format == ("binary_little_endian" if binary else "ascii")
            got = read_ply_vertices(p)
            np.testing.assert_allclose(got, v, rtol=1e-6, atol=1e-6)
            ply = plyfile.PlyData.read(str(p))
            np.testing.assert_array_equal(
                np.stack([ply["vertex"][k] for k in ("red", "green", "blue")], axis=1), c
            )
            np.testing.assert_array_equal(np.stack(ply["face"]["vertex_indices"]), f)
    with pytest.raises(ValueError):
        write_sequence(frames, tmp_path / "x", fmt="stl")  # type: ignore[arg-type]


def test_synthetic_video_through_step6(tmp_path: Path) -> None:
    """synth -> files -> root track -> per-frame translate -> the track moves by exactly the
    displacements (spec, step 6 "Apply to the 3D video")."""
    frames = synthesize_frames(walk(4), PARENTS)
    paths = write_sequence(frames, tmp_path / "in", fmt="ply")
    before = read_track(paths, run=Run(jobs=1))
    disp = np.array([[0.5 * k, 0.0, 0.25] for k in range(4)])
    out = tmp_path / "out"
    out.mkdir()
    run_jobs(
        [FrameJob(p, out / p.name, tuple(d)) for p, d in zip(paths, disp.tolist(), strict=True)],
        run=Run(jobs=2),
    )
    after = read_track(sorted(out.glob("*.ply")), run=Run(jobs=1))
    np.testing.assert_allclose(after.centroid, before.centroid + disp, atol=1e-6)
    np.testing.assert_array_equal(after.n_vertices, before.n_vertices)
