"""The composed timeline: source frame times and sampling."""

import numpy as np
import pytest

from kinesync import timeline


def test_sample_and_end():
    ft = np.array([0.0, 0.5, 1.0])
    s = timeline.source_frames_at(ft, np.array([0.0, 0.25, 1.0, 1.5]))
    assert s[:3] == pytest.approx([0, 0.5, 2]) and np.isnan(s[3])
    vals = np.array([[0.0], [10.0], [20.0]])
    out = timeline.interp_frames(vals, s)
    assert out[:3, 0] == pytest.approx([0, 5, 20]) and np.isnan(out[3, 0])


def test_output_times_include_end():
    assert timeline.output_times(1.0, 4.0) == pytest.approx([0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.parametrize("up", [1, 2])
@pytest.mark.parametrize("varying", [False, True])
def test_the_displacement_is_a_view_of_the_transform(up: int, varying: bool) -> None:
    """An Edit stores the rigid transform; its displacement is R_up(yaw) source_root +
    shift - root on the ground (vertical 0), as compose's transform of a displacement D
    gives D back."""
    from kinesync.geometry import yaw_matrices, yaw_matrix

    rng = np.random.default_rng(3)
    n = 40
    src = rng.normal(size=(n, 3))
    root = src @ yaw_matrix(0.4, up).T + np.array([1.0, 0.2, -0.5])   # the placed take
    want = rng.normal(size=(n, 3))
    want[:, up] = 0.0
    yaw = 0.4 + (np.linspace(0.0, 0.3, n) if varying else np.zeros(n))
    turned = np.einsum("nij,nj->ni", yaw_matrices(yaw, up), src)
    e = timeline.Edit(np.arange(n) / 30.0, yaw, root + want - turned, src, root, up)
    assert (e.constant_yaw is None) == varying
    assert np.abs(e.displacement - want).max() < 1e-12
    assert np.all(e.displacement[:, up] == 0.0)
    assert np.abs(e.world_root - (root + want)).max() < 1e-12
    assert e.displacement is e.displacement   # derived once


def test_the_core_reads_takes_through_protocols(demo_composed):
    """A Take holds its skeleton and frames as take.Skeleton and take.Frames (the io
    classes implement them): compose, its clearance and metrics read no io class."""
    from kinesync.io.bvh import BvhTake
    from kinesync.io.meshseq import MeshSequence
    from kinesync.take import Frames, Skeleton

    for p in demo_composed.performers:
        if p.take.skeleton is not None:
            sk = p.take.skeleton
            assert isinstance(sk, BvhTake)
            for name in ("path", "fps", "node_names", "positions", "n_frames", "root",
                         "parents"):
                assert hasattr(sk, name) and name in dir(Skeleton), name
            assert len(sk.parents) == len(sk.node_names) and sk.parents[0] == -1
            assert all(-1 <= q < j for j, q in enumerate(sk.parents))
        if p.take.mesh is not None:
            assert isinstance(p.take.mesh, MeshSequence)
            assert all(hasattr(p.take.mesh, n) for n in ("paths", "splat", "known_digests"))
            assert "paths" in dir(Frames)
