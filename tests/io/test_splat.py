"""3D Gaussian splat frames: a turn turns each Gaussian's orientation and SH colour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.special import sph_harm_y

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io import meshseq, splat
from kinesync.io.ply import read_ply_header, translate_ply
from kinesync.meshjobs import read_track
from kinesync.run import Run
from kinesync.tools.splat import splat_dtype, splats_of_mesh, write_splat_ply

# a unit cube's surface (12 triangles), coloured per vertex
_V = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
               [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
_C = (np.arange(24).reshape(8, 3) * 10).astype(np.uint8)


def _real_sh(l: int, d: np.ndarray) -> np.ndarray:
    """The real SH of degree ``l`` of the 3DGS code, built here from scipy's complex SH
    (Condon-Shortley phase included): sqrt2 Im Y_l^|m| (m < 0), Y_l^0, sqrt2 Re Y_l^m (m > 0),
    m = -l..l. (N, 2l+1)."""
    theta = np.arccos(np.clip(d[:, 2], -1, 1))
    phi = np.arctan2(d[:, 1], d[:, 0])
    out = []
    for m in range(-l, l + 1):
        y = sph_harm_y(l, abs(m), theta, phi)
        out.append(np.sqrt(2) * y.imag if m < 0 else (y.real if m == 0 else np.sqrt(2) * y.real))
    return np.stack(out, axis=1)


def _colour(rows: np.ndarray, d: np.ndarray, degree: int, upto: int | None = None,
            only: int | None = None) -> np.ndarray:
    """The SH colour (N, 3) of each splat seen along its own direction d (N, 3), from the
    test's own basis; ``only``: degree ``only``'s part alone."""
    per = (degree + 1) ** 2 - 1
    out = np.zeros((len(rows), 3))
    for l in range(0, degree + 1 if upto is None else upto + 1):
        if only is not None and l != only:
            continue
        y = _real_sh(l, d)
        for c in range(3):
            if l == 0:
                coef = rows[f"f_dc_{c}"].astype(np.float64)[:, None]
            else:
                coef = np.stack([rows[f"f_rest_{c * per + k}"].astype(np.float64)
                                 for k in range(l * l - 1, (l + 1) ** 2 - 1)], axis=1)
            out[:, c] += (y * coef).sum(axis=1)
    return out


def _unit(n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _frame(tmp_path: Path, degree: int = 3, n: int = 500, name: str = "f.ply") -> Path:
    rows = splats_of_mesh(_V, _F, _C, n, seed=3, degree=degree)
    rows["nx"], rows["ny"], rows["nz"] = 0.3, -0.4, 0.5
    return write_splat_ply(tmp_path / name, rows)


def _rows(path: Path) -> np.ndarray:
    h = read_ply_header(path)
    v = h.element("vertex")
    assert v is not None
    return np.fromfile(path, dtype=v.row_dtype("<"), offset=h.size, count=v.count)


def test_basis_is_the_3dgs_real_sh() -> None:
    d = _unit(200, np.random.default_rng(0))
    for l in range(4):
        np.testing.assert_allclose(splat.sh_basis(d, 3)[:, l * l:(l + 1) ** 2], _real_sh(l, d),
                                   atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_sh_rotation_is_the_wigner_d(seed: int) -> None:
    """f'(R d) = f(d) for random rotations, coefficients and directions, degrees 0-3, with
    D_l orthogonal."""
    rng = np.random.default_rng(seed)
    r = Rotation.random(random_state=seed).as_matrix()
    d = _unit(50, rng)
    for l in range(4):
        dl = splat.sh_rotation(r, l)
        np.testing.assert_allclose(dl @ dl.T, np.eye(2 * l + 1), atol=1e-12)
        c = rng.normal(size=2 * l + 1)
        np.testing.assert_allclose(_real_sh(l, d @ r.T) @ (dl @ c), _real_sh(l, d) @ c,
                                   atol=1e-12)


def test_quaternion_of_a_matrix_and_product() -> None:
    for seed in range(5):
        rot = Rotation.random(random_state=seed)
        q = splat.quat_of_matrix(rot.as_matrix())
        ref = np.roll(rot.as_quat(), 1)  # scipy is scalar-last
        assert np.allclose(q, ref if ref[0] >= 0 else -ref)
        other = Rotation.random(random_state=seed + 10)
        prod = splat.quat_multiply(q, np.roll(other.as_quat(), 1))
        np.testing.assert_allclose(Rotation.from_quat(np.roll(prod, -1)).as_matrix(),
                                   (rot * other).as_matrix(), atol=1e-12)


@pytest.mark.parametrize(("degree", "up"), [(3, 1), (2, 2), (1, 1), (0, 2)])
def test_turned_splat_frame_is_the_reference_transform(tmp_path: Path, degree: int,
                                                       up: int) -> None:
    src = _frame(tmp_path, degree)
    dst = tmp_path / "out.ply"
    yaw, o = 0.6, (0.25, -0.5, 1.5)
    translate_ply(src, dst, o, yaw=yaw, up=up)
    a, b = _rows(src), _rows(dst)
    r = yaw_matrix(yaw, up)
    rot = Rotation.from_matrix(r)
    f32 = dict(rtol=2e-6, atol=2e-6)
    p = np.stack([a[k].astype(np.float64) for k in "xyz"], axis=1) @ r.T + o
    np.testing.assert_allclose(np.stack([b[k] for k in "xyz"], axis=1), p, **f32)
    n = np.stack([a[k].astype(np.float64) for k in ("nx", "ny", "nz")], axis=1) @ r.T
    np.testing.assert_allclose(np.stack([b[k] for k in ("nx", "ny", "nz")], axis=1), n, **f32)
    # quaternion: rotation matrix R R_q, norm as stored
    q0 = np.stack([a[f"rot_{i}"].astype(np.float64) for i in range(4)], axis=1)
    q1 = np.stack([b[f"rot_{i}"].astype(np.float64) for i in range(4)], axis=1)
    np.testing.assert_allclose(np.linalg.norm(q1, axis=1), np.linalg.norm(q0, axis=1), **f32)
    want = (rot * Rotation.from_quat(np.roll(q0, -1, axis=1))).as_matrix()
    got = Rotation.from_quat(np.roll(q1, -1, axis=1)).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-5)
    # each SH degree: the colour seen along R d after is the colour seen along d before
    d = _unit(len(a), np.random.default_rng(1))
    for l in range(degree + 1):
        np.testing.assert_allclose(_colour(b, d @ r.T, degree, only=l),
                                   _colour(a, d, degree, only=l), atol=1e-5)
    # scale, opacity and f_dc keep their bytes
    for k in ("opacity", "scale_0", "scale_1", "scale_2", "f_dc_0", "f_dc_1", "f_dc_2"):
        assert a[k].tobytes() == b[k].tobytes()
    assert src.read_bytes()[:read_ply_header(src).size] == \
        dst.read_bytes()[:read_ply_header(dst).size]


def test_rendering_identity_random_splats(tmp_path: Path) -> None:
    """The whole SH colour (degrees 0-3) of a turned splat seen from R d equals the original
    seen from d, random splats and directions, several turns."""
    src = _frame(tmp_path, 3, n=300)
    a = _rows(src)
    rng = np.random.default_rng(7)
    for yaw in (0.26, -1.9, 3.0):
        dst = tmp_path / f"t{yaw}.ply"
        translate_ply(src, dst, (0.0, 0.0, 0.0), yaw=yaw, up=1)
        b = _rows(dst)
        r = yaw_matrix(yaw, 1)
        d = _unit(len(a), rng)
        np.testing.assert_allclose(_colour(b, d @ r.T, 3), _colour(a, d, 3), atol=1e-5)
        # and it was not so before the turn (the turn matters)
        assert np.abs(_colour(a, d @ r.T, 3) - _colour(a, d, 3)).max() > 1e-2


def test_moved_splat_frame_changes_only_positions(tmp_path: Path) -> None:
    src = _frame(tmp_path)
    dst = tmp_path / "out.ply"
    translate_ply(src, dst, (0.5, 0.0, -0.25))
    a, b = _rows(src), _rows(dst)
    assert len(src.read_bytes()) == len(dst.read_bytes())
    for k in a.dtype.names or ():
        if k in ("x", "z"):
            np.testing.assert_allclose(b[k], a[k] + (0.5 if k == "x" else -0.25), atol=1e-6)
        else:
            assert a[k].tobytes() == b[k].tobytes(), k


def test_splat_false_turns_only_positions_and_normals(tmp_path: Path) -> None:
    src = _frame(tmp_path)
    dst = tmp_path / "out.ply"
    translate_ply(src, dst, (0.0, 0.0, 0.0), yaw=0.5, up=1, splat=False)
    a, b = _rows(src), _rows(dst)
    for k in ("rot_0", "rot_1", "f_rest_0", "f_rest_44"):
        assert a[k].tobytes() == b[k].tobytes()
    assert a["x"].tobytes() != b["x"].tobytes()


def test_splat_true_on_a_plain_ply_is_an_input_error(tmp_path: Path) -> None:
    p = tmp_path / "plain.ply"
    rows = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    write_splat_ply(p, rows)
    with pytest.raises(InputError, match="splat = true"):
        translate_ply(p, tmp_path / "o.ply", (0.0, 0.0, 0.0), yaw=0.5, splat=True)
    with pytest.raises(InputError, match="splat = true"):
        read_track([p], splat=True, run=Run(jobs=1))


def test_recognised_from_property_names() -> None:
    names = splat_dtype(3).names or ()
    assert splat.is_splat(names) and splat.sh_degree(names) == 3
    assert splat.is_splat(splat_dtype(0).names or ())
    assert not splat.is_splat([n for n in names if n != "rot_3"])
    assert not splat.is_splat([n for n in names if n != "f_rest_7"])  # a gap in f_rest
    assert not splat.is_splat(["x", "y", "z", "nx", "ny", "nz"])


def test_root_is_opacity_weighted_and_floor_ignores_floaters(tmp_path: Path) -> None:
    rows = np.zeros(3, dtype=splat_dtype(0))
    rows["x"] = [0.0, 1.0, 5.0]
    rows["y"] = [1.0, 2.0, -3.0]          # the third is a floater, far below
    rows["opacity"] = [0.0, np.log(3.0), -6.0]   # sigmoid: 0.5, 0.75, 0.0025
    rows["rot_0"] = 1.0
    p = write_splat_ply(tmp_path / "s.ply", rows)
    track = read_track([p], run=Run(jobs=1))
    w = np.array([0.5, 0.75, 1 / (1 + np.exp(6.0))])
    np.testing.assert_allclose(track.centroid[0, 0], (w @ [0.0, 1.0, 5.0]) / w.sum())
    assert track.bbox_min[0, 1] == pytest.approx(1.0)   # the floater decides no floor
    assert track.bbox_max[0, 0] == pytest.approx(1.0)
    plain = read_track([p], splat=False, run=Run(jobs=1))
    assert plain.bbox_min[0, 1] == pytest.approx(-3.0)
    np.testing.assert_allclose(plain.centroid[0], [2.0, 0.0, 0.0])


SAMBA = "mesh4d/vlasic_samba/samba_mesh_0000-0174.obj.tar.xz"


def test_samba_splats_root_floor_and_turn(data_dir: Path, tmp_path: Path) -> None:
    """Real motion: splats made from every 10th samba frame (a captured dancer, metres, y up).
    The splat root follows the mesh's centroid, the floor is the mesh's lowest point (the
    floaters below it are ignored), and a turned rewrite of the sequence keeps each frame's
    SH colour seen from the turned direction."""
    import tarfile

    from kinesync.io.mesh import read_mesh
    from kinesync.io.meshseq import MeshSequence
    from kinesync.meshjobs import write_frames
    from kinesync.tools.splat import splat_sequence_of_meshes

    objs = tmp_path / "samba"
    objs.mkdir()
    with tarfile.open(data_dir / SAMBA, "r:xz") as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".obj") and int(m.name[-8:-4]) % 10 == 0:
                data = tar.extractfile(m)
                assert data is not None
                (objs / Path(m.name).name).write_bytes(data.read())
    meshes = sorted(objs.glob("*.obj"))
    paths = splat_sequence_of_meshes(meshes, tmp_path / "splats", per_frame=3000)
    track = read_track(paths, run=Run(jobs=1))
    mesh_lo = np.array([read_mesh(p).positions[:, 1].min() for p in meshes])
    mesh_c = np.array([read_mesh(p).positions.mean(axis=0) for p in meshes])
    assert np.abs(track.bbox_min[:, 1] - mesh_lo).max() < 0.02       # floaters: 5-15 cm below
    assert np.linalg.norm(track.centroid - mesh_c, axis=1).max() < 0.1
    assert np.ptp(track.centroid[:, 0]) > 0.3                         # she travels
    out = tmp_path / "out"
    out.mkdir()
    yaw = np.linspace(0.2, 1.2, len(paths))
    write_frames(MeshSequence(tuple(paths)), range(len(paths)), out,
                 np.zeros((len(paths), 3)), yaw, up=1, run=Run(jobs=1))
    rng = np.random.default_rng(5)
    for p, y in zip(paths, yaw, strict=True):
        a, b = _rows(p), _rows(out / p.name)
        d = _unit(len(a), rng)
        r = yaw_matrix(float(y), 1)
        np.testing.assert_allclose(_colour(b, d @ r.T, 3), _colour(a, d, 3), atol=2e-5)


@pytest.mark.parametrize("up", [0, 1, 2])
def test_compiled_turn_equals_the_column_turn(up: int) -> None:
    """The one compiled pass over all-float rows (io/ply.py ``_turn_float_rows``) gives what
    the column path of any layout gives (``_Turn.columns``): positions (moved too), normals
    and quaternions bit for bit, SH to one float32 rounding; degrees 0-3, each up axis, and a
    plain float point cloud with normals; any other property is left as it was."""
    from kinesync.io.ply import PlyElement, PlyProperty, _plan_turn, _turn_float_rows

    for degree in [*range(4), None]:
        rows = splats_of_mesh(_V, _F, _C, 300, seed=degree or 0, degree=degree or 0)
        if degree is None:   # a point cloud: x y z nx ny nz and a float colour
            cloud = np.empty(len(rows), [(n, "<f4") for n in ("x", "y", "z", "nx", "ny", "nz",
                                                               "f_dc_0")])
            for n in cloud.dtype.names or ():
                cloud[n] = rows[n]
            rows = cloud
        for k, n in enumerate(("nx", "ny", "nz")):   # the 3DGS code writes zeros
            rows[n] = np.random.default_rng(k).normal(size=len(rows))
        names = rows.dtype.names or ()
        el = PlyElement("vertex", len(rows), tuple(PlyProperty(n, "f4") for n in names))
        o = (0.25, -0.5, 1.5)
        turn = _plan_turn(el, o, 0.7, up, Path("frame.ply"))
        assert bool(turn.splat) == (degree is not None)
        a, b = rows.copy(), rows.copy()
        for n, col in turn.columns(a.__getitem__, Path("frame.ply")).items():
            a[n] = col
        assert _turn_float_rows(b, turn)
        for n in names:
            if n.startswith("f_rest_"):
                np.testing.assert_allclose(b[n], a[n], rtol=1e-6, atol=1e-7, err_msg=n)
            else:
                assert b[n].tobytes() == a[n].tobytes(), n
        changed = {n for n in names if b[n].tobytes() != rows[n].tobytes()}
        ka, kb = (up + 1) % 3, (up + 2) % 3
        assert changed >= {"x", "y", "z", f"n{'xyz'[ka]}", f"n{'xyz'[kb]}"}
        assert not changed & {f"n{'xyz'[up]}", "f_dc_0", "opacity", "scale_0"}


def test_synth_format_splat_makes_splat_frames(tmp_path: Path) -> None:
    """``kinesync synth --format splat``: one 3DGS PLY a frame on the synthetic body, its
    root track that of the body."""
    from kinesync.cli import main

    from ..inputs import tiny_bvh

    bvh = tmp_path / "take.bvh"
    bvh.write_text(tiny_bvh(3))
    out = tmp_path / "splats"
    assert main(["synth", str(bvh), "--format", "splat", "--out", str(out)]) == 0
    frames = sorted(out.glob("frame_*.ply"))
    assert len(frames) == 3 and all(meshseq.is_splat_file(p) for p in frames)
    track = read_track(frames, run=Run(jobs=1))
    assert 0.2 < track.centroid[0, 1] < 1.2        # the legs of the two-legged body
    assert abs(track.bbox_min[0, 1]) < 0.1         # the floor at the feet, floaters aside
