"""Tests of kinesync.io.bvh: reading, FK (against an independent FK), writing, feet, errors."""

from __future__ import annotations

import gzip
import math
import tempfile
from pathlib import Path

import numpy as np
import pybvh
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io.bvh import BvhTake, read_bvh, world_positions, write_bvh
from kinesync.joints import find_feet
from kinesync.units import UNITS

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
F18 = DATA / "cmu" / "interaction_18_19" / "18_01.bvh"
F131 = DATA / "cmu" / "hop_131" / "scaled_131_03.bvh"
FSALSA = DATA / "cmu" / "salsa_60_61" / "60_01_scaled.bvh.gz"
CMU = UNITS["cmu"]
REAL = [(F18, CMU), (F131, 1.0), (FSALSA, 1.3)]

realdata = [
    pytest.mark.realdata,
    pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data is absent"),
]


def real(f):
    for m in realdata:
        f = m(f)
    return f


# ------------------------------------------------------------------------------------------
# generated BVH text

# (name, parent index, offset, channels or None for an end site)
Node = tuple[str, int, tuple[float, float, float], tuple[str, ...] | None]


def rot(order: str) -> tuple[str, ...]:
    return tuple(a + "rotation" for a in order)


POS = ("Xposition", "Yposition", "Zposition")

# Z-up legs + spine, every joint with its own Euler order, a rotation-first root.
ZUP: list[Node] = [
    ("Hips", -1, (0.1, 0.2, 0.3), rot("ZXY") + POS),
    ("Spine", 0, (0.0, 0.0, 10.0), rot("XYZ")),
    ("Head", 1, (0.0, 1.0, 15.0), rot("ZXY")),
    ("EndSiteHead", 2, (0.0, 0.0, 8.0), None),
    ("LeftUpLeg", 0, (5.0, 0.0, -2.0), rot("YZX")),
    ("LeftLeg", 4, (0.0, 1.0, -40.0), rot("XZY")),
    ("LeftFoot", 5, (0.0, 0.0, -40.0), rot("YXZ")),
    ("LeftToeBase", 6, (0.0, 8.0, -5.0), rot("ZYX")),
    ("EndSiteLeftToeBase", 7, (0.0, 4.0, 0.0), None),
    ("RightUpLeg", 0, (-5.0, 0.0, -2.0), rot("XYZ")),
    ("RightLeg", 9, (0.0, 1.0, -40.0), rot("ZYX")),
    ("RightFoot", 10, (0.0, 0.0, -40.0), rot("YZX")),
    ("RightToeBase", 11, (0.0, 8.0, -5.0), rot("XZY")),
    ("EndSiteRightToeBase", 12, (0.0, 4.0, 0.0), None),
]


def bvh_text(nodes: list[Node], motion: np.ndarray, frame_time: float = 1 / 120) -> str:
    """BVH text for ``nodes`` (parents before children) and motion rows (%.6f)."""
    children: dict[int, list[int]] = {}
    for i, (_, parent, _, _) in enumerate(nodes):
        children.setdefault(parent, []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, parent, off, chans = nodes[i]
        tab = "\t" * depth
        offs = " ".join(f"{v:.6f}" for v in off)
        if chans is None:
            out.extend([f"{tab}End Site", f"{tab}{{", f"{tab}\tOFFSET {offs}", f"{tab}}}"])
            return
        out.extend(
            [
                f"{tab}{'ROOT' if parent < 0 else 'JOINT'} {name}",
                f"{tab}{{",
                f"{tab}\tOFFSET {offs}",
                f"{tab}\tCHANNELS {len(chans)} {' '.join(chans)}",
            ]
        )
        for c in children.get(i, []):
            emit(c, depth + 1)
        out.append(f"{tab}}}")

    emit(0, 0)
    motion = np.atleast_2d(motion)
    out += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(out) + "\n"


def n_channels(nodes: list[Node]) -> int:
    return sum(len(c) for _, _, _, c in nodes if c is not None)


def random_motion(nodes: list[Node], n: int, seed: int = 0, spread: float = 60.0) -> np.ndarray:
    """Smooth random motion (degrees, file units), rounded to 6 decimals."""
    rng = np.random.default_rng(seed)
    cols = []
    t = np.linspace(0, 1, n)[:, None]
    for _, _, _, chans in nodes:
        for c in chans or ():
            a, b, w = rng.uniform(-1, 1, 3)
            scale = 30.0 if c.endswith("position") else spread
            cols.append(scale * (a + b * np.sin(2 * np.pi * (w + 1) * t[:, 0] + a)))
    return np.round(np.stack(cols, axis=1), 6)


def write_text(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    if name.endswith(".gz"):
        p.write_bytes(gzip.compress(text.encode()))
    else:
        p.write_bytes(text.encode())
    return p


# ------------------------------------------------------------------------------------------
# independent parser + forward kinematics (no pybvh, no scipy)


def ref_parse(text: str):
    """Nodes [(name, parent, offset, channels)] and the motion array, from the text."""
    tok = text.split()
    i, nodes, stack = 0, [], []
    while tok[i] != "MOTION":
        t = tok[i]
        if t in ("ROOT", "JOINT"):
            nodes.append([tok[i + 1], stack[-1] if stack else -1, None, []])
            i += 2
        elif t == "End":
            nodes.append(["EndSite" + nodes[stack[-1]][0], stack[-1], None, None])
            i += 2
        elif t == "{":
            stack.append(len(nodes) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            nodes[stack[-1]][2] = np.array([float(x) for x in tok[i + 1 : i + 4]])
            i += 4
        elif t == "CHANNELS":
            k = int(tok[i + 1])
            nodes[stack[-1]][3] = tok[i + 2 : i + 2 + k]
            i += 2 + k
        else:
            i += 1
    n = int(tok[i + 2])
    motion = np.array(tok[i + 6 :], dtype=float).reshape(n, -1)
    return nodes, motion


def elementary(axis: str, deg: np.ndarray) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    m[..., i, i] = 1.0
    m[..., j, j], m[..., j, k], m[..., k, j], m[..., k, k] = c, -s, s, c
    return m


def ref_fk(text: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """World positions (N, J, 3) of every node, file units, and each joint's local R."""
    nodes, motion = ref_parse(text)
    n = len(motion)
    pos = np.zeros((n, len(nodes), 3))
    glob = np.zeros((n, len(nodes), 3, 3))
    local = []
    col = 0
    for i, (_, parent, off, chans) in enumerate(nodes):
        r = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        t = np.zeros((n, 3))
        for c in chans or []:
            if c.endswith("rotation"):
                r = r @ elementary(c[0], motion[:, col])
            else:
                t[:, "XYZ".index(c[0])] = motion[:, col]
            col += 1
        if parent < 0:  # pybvh's (and Blender's) convention: root at its channels
            pos[:, i] = t
            glob[:, i] = r
        else:
            pos[:, i] = pos[:, parent] + glob[:, parent] @ off
            glob[:, i] = glob[:, parent] @ r
        if chans is not None:
            local.append(r)
    return pos, local


def channel_lines(text: str) -> list[str]:
    return [
        ln.split(None, 1)[1].strip()
        for ln in text.splitlines()
        if ln.strip().startswith("CHANNELS")
    ]


def read_text(p: Path) -> str:
    data = p.read_bytes()
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    return data.decode().replace("\r\n", "\n")


@pytest.fixture
def zup(tmp_path: Path) -> tuple[Path, str]:
    text = bvh_text(ZUP, random_motion(ZUP, 40, seed=1, spread=170.0))
    return write_text(tmp_path, "zup.bvh", text), text


def rewrite(take: BvhTake, out: Path, **kw) -> BvhTake:
    args = dict(source_frames=np.arange(take.n_frames), root_m=take.root, fps=take.fps)
    args.update(kw)
    write_bvh(out, take, **args)
    return read_bvh(out, metres_per_unit=take.metres_per_unit)


# ------------------------------------------------------------------------------------------
# reading and FK


@real
@pytest.mark.parametrize("path,mpu", REAL, ids=["18_01", "131_03", "60_01"])
def test_fk_matches_independent_fk(path: Path, mpu: float) -> None:
    take = read_bvh(path, metres_per_unit=mpu)
    ref, _ = ref_fk(read_text(path))
    assert take.positions.shape == ref.shape
    np.testing.assert_allclose(take.positions, ref * mpu, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(take.root, take.positions[:, 0])
    assert take.fps == pytest.approx(120.0)
    assert take.node_names == tuple(nd.name for nd in take.bvh.nodes)
    assert take.metres_per_unit == mpu


@real
def test_real_files_basic_facts() -> None:
    t18 = read_bvh(F18, metres_per_unit=CMU)
    assert t18.n_frames == 304 and len(t18.node_names) == 38
    assert 0.9 < t18.root[1:, 1].mean() < 1.1  # hip height about 1 m (Y up)
    salsa = read_bvh(FSALSA, metres_per_unit=1.3)
    assert salsa.n_frames == 2242
    assert salsa.path == FSALSA


def test_zup_mixed_orders_rotation_first_root(zup: tuple[Path, str]) -> None:
    path, text = zup
    take = read_bvh(path, metres_per_unit=0.01)
    ref, _ = ref_fk(text)
    np.testing.assert_allclose(take.positions, ref * 0.01, rtol=0, atol=1e-12)
    assert take.bvh.euler_orders[:3] == ["ZXY", "XYZ", "ZXY"]
    # the root is at its position channels (its OFFSET is not added; pybvh's convention)
    motion = ref_parse(text)[1]
    np.testing.assert_allclose(take.root, motion[:, 3:6] * 0.01, atol=1e-15)


def test_root_position_order_other_than_xyz(tmp_path: Path) -> None:
    nodes = [(n, p, o, c) for n, p, o, c in ZUP]
    nodes[0] = (
        "Hips",
        -1,
        (0, 0, 0),
        ("Zposition", "Xrotation", "Xposition") + rot("ZY") + ("Yposition",),
    )
    text = bvh_text(nodes, random_motion(nodes, 10, seed=3))
    path = write_text(tmp_path, "order.bvh", text)
    take = read_bvh(path)
    np.testing.assert_allclose(take.positions, ref_fk(text)[0], atol=1e-12)
    back = rewrite(take, tmp_path / "order_out.bvh")
    assert channel_lines(read_text(tmp_path / "order_out.bvh")) == channel_lines(text)
    np.testing.assert_allclose(back.positions, take.positions, atol=1e-9)


def test_gz_and_crlf_read_the_same(tmp_path: Path, zup: tuple[Path, str]) -> None:
    path, text = zup
    plain = read_bvh(path)
    lines = text.split("\n")
    mixed = "".join(ln + ("\r\n" if i % 2 else "\n") for i, ln in enumerate(lines[:-1]))
    for name, t in (("a.bvh.gz", text), ("crlf.bvh", mixed), ("crlf.bvh.gz", mixed)):
        other = read_bvh(write_text(tmp_path, name, t))
        np.testing.assert_array_equal(other.positions, plain.positions)
        assert other.node_names == plain.node_names


def test_units_scale_positions(zup: tuple[Path, str]) -> None:
    path, _ = zup
    a = read_bvh(path)
    b = read_bvh(path, metres_per_unit=0.0254)
    np.testing.assert_allclose(b.positions, a.positions * 0.0254, rtol=1e-15)
    np.testing.assert_array_equal(a.bvh.root_pos, b.bvh.root_pos)  # bvh stays in file units


def test_positions_read_only_and_world_positions(zup: tuple[Path, str]) -> None:
    take = read_bvh(zup[0])
    with pytest.raises(ValueError):
        take.positions[0, 0, 0] = 1.0
    np.testing.assert_array_equal(world_positions(take, np.array([3, 1])), take.positions[[3, 1]])
    assert world_positions(take) is take.positions
    with pytest.raises(ValueError):
        world_positions(take, np.array([0.5]))


def test_frame_time_is_snapped_like_pybvh(tmp_path: Path) -> None:
    text = bvh_text(ZUP, random_motion(ZUP, 3)).replace(
        "Frame Time: 0.0083333", "Frame Time: 0.008333"
    )
    assert read_bvh(write_text(tmp_path, "s.bvh", text)).fps == 120.0
    text = text.replace("Frame Time: 0.008333", "Frame Time: 0.0417084")  # 23.976 fps
    assert read_bvh(write_text(tmp_path, "t.bvh", text)).fps == pytest.approx(1 / 0.0417084)


# ------------------------------------------------------------------------------------------
# writing


@real
@pytest.mark.parametrize("path,mpu", REAL, ids=["18_01", "131_03", "60_01"])
def test_round_trip_real(tmp_path: Path, path: Path, mpu: float) -> None:
    take = read_bvh(path, metres_per_unit=mpu)
    out = tmp_path / "out.bvh"
    back = rewrite(take, out)
    src_text, out_text = read_text(path), out.read_text()
    assert channel_lines(out_text) == channel_lines(src_text)
    src_nodes, src_motion = ref_parse(src_text)
    out_nodes, out_motion = ref_parse(out_text)
    assert [(a[0], a[1]) for a in out_nodes] == [(a[0], a[1]) for a in src_nodes]
    for a, b in zip(src_nodes, out_nodes, strict=True):
        np.testing.assert_allclose(a[2], b[2], atol=1e-6)
    np.testing.assert_allclose(out_motion, src_motion, rtol=0, atol=1e-5)
    np.testing.assert_allclose(back.positions, take.positions, atol=1e-5 * mpu * 10)
    assert back.fps == take.fps and back.node_names == take.node_names
    # readable by pybvh itself too
    np.testing.assert_allclose(
        pybvh.read_bvh_file(out, warn_on_world_up_disagreement=False).node_positions() * mpu,
        back.positions,
        atol=1e-12,
    )


def test_round_trip_reproduces_rows_exactly(tmp_path: Path, zup: tuple[Path, str]) -> None:
    path, text = zup
    take = read_bvh(path)
    out = tmp_path / "out.bvh"
    rewrite(take, out)
    out_text = out.read_text()
    src_rows = text.split("Frame Time:")[1].splitlines()[1:]
    out_rows = out_text.split("Frame Time:")[1].splitlines()[1:]
    assert out_rows == src_rows
    assert channel_lines(out_text) == channel_lines(text)
    lines = out_text.splitlines()
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT Hips" and "MOTION" in lines
    assert f"Frames: {take.n_frames}" in lines
    assert sum(ln.strip() == "End Site" for ln in lines) == 3
    assert out_text.count("{") == out_text.count("}")
    # pybvh reads it (it reorders the rotation-first root on read, but FK is the same)
    np.testing.assert_allclose(
        pybvh.read_bvh_file(out, warn_on_world_up_disagreement=False).node_positions(),
        take.positions,
        atol=1e-9,
    )
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]


def test_resample_120_to_60_keeps_every_second_frame(tmp_path: Path, zup) -> None:
    take = read_bvh(zup[0])
    sf = np.arange(0, take.n_frames, 2)
    back = rewrite(take, tmp_path / "60.bvh", source_frames=sf, root_m=take.root[sf], fps=60.0)
    assert back.fps == 60.0 and back.n_frames == len(sf)
    np.testing.assert_array_equal(back._layout.raw, take._layout.raw[sf])
    np.testing.assert_allclose(back.positions, take.positions[sf], atol=1e-9)


def test_slerp_midpoint(tmp_path: Path) -> None:
    nodes: list[Node] = [
        ("Hips", -1, (0, 0, 0), POS + rot("ZYX")),
        ("Arm", 0, (0, 10, 0), rot("XZY")),
        ("EndSiteArm", 1, (5, 0, 0), None),
    ]
    motion = np.array(
        [[0, 0, 0, 10, 20, 30, 170, -20, 40], [2, 4, 6, 50, -10, 100, -160, 30, 80]], dtype=float
    )
    path = write_text(tmp_path, "two.bvh", bvh_text(nodes, motion))
    take = read_bvh(path)
    out = tmp_path / "mid.bvh"
    write_bvh(
        out,
        take,
        source_frames=np.array([0.0, 0.25, 0.5, 1.0]),
        root_m=np.array([[0, 0, 0], [0.5, 1, 1.5], [1, 2, 3], [2, 4, 6]], float),
        fps=1.0,
    )
    _, local = ref_fk(out.read_text())
    _, src = ref_fk(path.read_text())
    for r_out, r_src in zip(local, src, strict=True):
        r0, r1 = r_src[0], r_src[1]
        for k, frac in ((1, 0.25), (2, 0.5)):
            rm = r_out[k]
            np.testing.assert_allclose(rm @ rm.T, np.eye(3), atol=1e-6)
            assert np.linalg.det(rm) == pytest.approx(1.0, abs=1e-6)
            full = angle(r0, r1)
            assert angle(r0, rm) == pytest.approx(frac * full, abs=1e-5)
            assert angle(rm, r1) == pytest.approx((1 - frac) * full, abs=1e-5)
        np.testing.assert_allclose(r_out[0], r0, atol=1e-7)
        np.testing.assert_allclose(r_out[3], r1, atol=1e-7)
    text = out.read_text().splitlines()
    assert text[text.index("Frames: 4") + 3].split()[:3] == ["0.500000", "1.000000", "1.500000"]


def angle(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a.T @ b) - 1) / 2
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


@pytest.mark.parametrize("yaw_deg", [90.0, -37.5])
def test_yaw_rotates_every_node_about_up(tmp_path: Path, zup, yaw_deg: float) -> None:
    take = read_bvh(zup[0], metres_per_unit=0.01)  # Z up
    y = yaw_matrix(math.radians(yaw_deg), 2)
    out = tmp_path / "yaw.bvh"
    back = rewrite(take, out, root_m=take.root @ y.T, yaw_rad=math.radians(yaw_deg), up=2)
    np.testing.assert_allclose(back.positions, take.positions @ y.T, atol=1e-7)
    fk, _ = ref_fk(out.read_text())
    np.testing.assert_allclose(fk * 0.01, take.positions @ y.T, atol=1e-7)
    assert channel_lines(out.read_text()) == channel_lines(zup[1])
    # only the root's rotation changed; other joints are copied
    raw, raw0 = back._layout.raw, take._layout.raw
    np.testing.assert_array_equal(raw[:, 6:], raw0[:, 6:])


@real
def test_yaw_real_y_up(tmp_path: Path) -> None:
    take = read_bvh(F18, metres_per_unit=CMU)
    y = yaw_matrix(math.pi / 2, 1)
    back = rewrite(take, tmp_path / "y.bvh", root_m=take.root @ y.T, yaw_rad=math.pi / 2, up=1)
    np.testing.assert_allclose(back.positions, take.positions @ y.T, atol=1e-6)
    # near the Y-up gimbal lock of the Z Y X root (heading is the middle angle) the Euler
    # curves jump, but the matrices are right (checked above)


@pytest.mark.parametrize("up", [1, 2])
def test_yaw_array_of_equal_values_is_the_scalar(tmp_path: Path, zup, up: int) -> None:
    take = read_bvh(zup[0], metres_per_unit=0.01)
    sf = np.linspace(0, take.n_frames - 1, 57)  # integer and fractional source frames
    root = np.random.default_rng(3).uniform(-2, 2, (len(sf), 3))
    args = dict(source_frames=sf, root_m=root, up=up, fps=90.0)
    write_bvh(tmp_path / "s.bvh", take, yaw_rad=-1.1, **args)
    write_bvh(tmp_path / "a.bvh", take, yaw_rad=np.full(len(sf), -1.1), **args)
    assert (tmp_path / "a.bvh").read_text() == (tmp_path / "s.bvh").read_text()


@pytest.mark.parametrize("up", [1, 2])
def test_yaw_per_frame_turns_each_frame_about_its_root(tmp_path: Path, zup, up: int) -> None:
    take = read_bvh(zup[0], metres_per_unit=0.01)
    n = take.n_frames
    rng = np.random.default_rng(5)
    sf = np.concatenate([np.arange(n), rng.integers(0, n, 20)])  # integer frames, repeats
    m = len(sf)
    yaw = rng.uniform(-math.pi, math.pi, m)
    yaw[::7] = 0.0  # some frames not turned
    root = rng.uniform(-3, 3, (m, 3))
    out = tmp_path / "v.bvh"
    write_bvh(out, take, source_frames=sf, root_m=root, yaw_rad=yaw, up=up, fps=30.0)
    fk, _ = ref_fk(out.read_text())  # file units
    src, _ = ref_fk(zup[1])
    rel = src[sf] - src[sf, :1]  # root-relative node positions of each source pose
    turn = np.stack([yaw_matrix(a, up) for a in yaw])  # reference: one matrix per frame
    want = np.einsum("mab,mjb->mja", turn, rel) + (root / 0.01)[:, None]
    np.testing.assert_allclose(fk, want, rtol=0, atol=1e-5)
    back = read_bvh(out, metres_per_unit=0.01)
    raw, raw0 = back._layout.raw, take._layout.raw
    np.testing.assert_array_equal(raw[:, 6:], raw0[sf, 6:])  # non-root joints copied


def test_yaw_array_zero_frames_copy_source_rows(tmp_path: Path, zup) -> None:
    take = read_bvh(zup[0])  # 1 metre per unit: root_m = take.root is the file's values
    n = take.n_frames
    sf = np.arange(n)
    zeros = tmp_path / "z.bvh"
    back = rewrite(take, zeros, yaw_rad=np.zeros(n), up=2)
    np.testing.assert_array_equal(back._layout.raw, take._layout.raw)
    rows = zup[1].splitlines()[-n:]
    assert zeros.read_text().splitlines()[-n:] == rows
    # mixed: the frames whose yaw is exactly 0 still copy; the others are turned
    yaw = np.where(sf % 2 == 0, 0.0, 0.4)
    mixed = rewrite(take, tmp_path / "m.bvh", yaw_rad=yaw, up=2)._layout.raw
    np.testing.assert_array_equal(mixed[::2], take._layout.raw[::2])
    assert not np.allclose(mixed[1::2, :3], take._layout.raw[1::2, :3])
    np.testing.assert_array_equal(mixed[:, 3:], take._layout.raw[:, 3:])


@pytest.mark.parametrize(
    "yaw",
    [
        np.zeros(3),
        np.zeros((2, 1)),
        np.zeros((1, 2)),
        np.array([0.0, np.nan]),
        np.array([np.inf, 0.0]),
        [0.1],
    ],
)
def test_yaw_array_checked(tmp_path: Path, zup, yaw) -> None:
    take = read_bvh(zup[0])
    out = tmp_path / "o.bvh"
    out.write_text("old")
    with pytest.raises(ValueError):
        write_bvh(
            out, take, source_frames=np.zeros(2), root_m=np.zeros((2, 3)), yaw_rad=yaw, fps=30.0
        )
    assert out.read_text() == "old"


@real
def test_slerped_angles_stay_near_the_source_real(tmp_path: Path) -> None:
    take = read_bvh(F18, metres_per_unit=CMU)
    sf = np.arange(1, take.n_frames - 1) + 0.5  # frame 0 is a T-pose
    back = rewrite(take, tmp_path / "h.bvh", source_frames=sf, root_m=take.root[1:-1])
    raw0, raw = take._layout.raw, back._layout.raw
    a0, a1 = raw0[1:-1, 3:], raw0[2:, 3:]
    smooth = np.abs(a1 - a0) < 10.0  # neighbours without a wrap or a jump
    assert smooth.mean() > 0.99
    np.testing.assert_allclose(raw[:, 3:][smooth], ((a0 + a1) / 2)[smooth], atol=1.0)


def test_angles_unwrapped_to_the_source(tmp_path: Path) -> None:
    nodes: list[Node] = [
        ("Hips", -1, (0, 0, 0), POS + rot("ZYX")),
        ("Leg", 0, (0, -1, 0), rot("ZXY")),
        ("EndSiteLeg", 1, (0, -1, 0), None),
    ]
    n = 30
    motion = np.zeros((n, 9))
    motion[:, 4] = np.linspace(150, 250, n)  # root Y passes 180 and the Euler range
    motion[:, 6] = np.linspace(-400, -300, n)  # a joint far outside [-180, 180]
    motion[:, 7] = 120.0  # a middle angle beyond 90
    path = write_text(tmp_path, "wrap.bvh", bvh_text(nodes, motion))
    take = read_bvh(path)
    sf = np.linspace(0, n - 1, 2 * n - 1)
    back = rewrite(
        take,
        tmp_path / "w.bvh",
        source_frames=sf,
        root_m=np.zeros((len(sf), 3)),
        fps=240.0,
        yaw_rad=0.3,
    )
    raw = back._layout.raw
    yaw = math.degrees(0.3)  # Ry(yaw) @ Rz(0) Ry(a) Rx(0) = Ry(a + yaw)
    np.testing.assert_allclose(
        raw[:, 4], np.interp(sf, np.arange(n), motion[:, 4]) + yaw, atol=1e-4
    )
    np.testing.assert_allclose(raw[:, 6], np.interp(sf, np.arange(n), motion[:, 6]), atol=1e-4)
    np.testing.assert_allclose(raw[:, 7], 120.0, atol=1e-4)
    np.testing.assert_allclose(raw[:, [3, 5]], 0.0, atol=1e-4)


def test_write_needs_no_layout(tmp_path: Path, zup) -> None:
    """A take built by hand from a pybvh Bvh is written in pybvh's canonical order."""
    take = read_bvh(zup[0])
    bare = BvhTake(take.path, take.bvh, 1.0, take.fps, take.node_names, take.positions)
    back = rewrite(bare, tmp_path / "bare.bvh")
    np.testing.assert_allclose(back.positions, take.positions, atol=1e-5)
    assert channel_lines((tmp_path / "bare.bvh").read_text())[0].startswith("6 Xposition")


def test_write_is_atomic_and_checks_arguments(tmp_path: Path, zup) -> None:
    take = read_bvh(zup[0])
    out = tmp_path / "o.bvh"
    out.write_text("old")
    for bad in (
        dict(source_frames=np.array([0.0, take.n_frames]), root_m=np.zeros((2, 3))),
        dict(source_frames=np.array([0.0, np.nan]), root_m=np.zeros((2, 3))),
        dict(source_frames=np.array([0.0, 1.0]), root_m=np.zeros((3, 3))),
        dict(source_frames=np.array([]), root_m=np.zeros((0, 3))),
    ):
        with pytest.raises(ValueError):
            write_bvh(out, take, fps=30.0, **bad)
    with pytest.raises(ValueError):
        write_bvh(out, take, source_frames=np.zeros(1), root_m=np.zeros((1, 3)), fps=0.0)
    assert out.read_text() == "old"
    write_bvh(out, take, source_frames=np.zeros(1), root_m=np.zeros((1, 3)), fps=30.0)
    assert read_bvh(out).n_frames == 1
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o.bvh", "zup.bvh"]
    write_bvh(
        tmp_path / "o.bvh.gz", take, source_frames=np.zeros(1), root_m=np.zeros((1, 3)), fps=30.0
    )
    assert read_bvh(tmp_path / "o.bvh.gz").n_frames == 1


# hypothesis: random Euler orders and angles survive a write/read through the slerp path
ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    orders=st.lists(st.sampled_from(ORDERS), min_size=3, max_size=3),
    angles=st.lists(st.floats(-400, 400, allow_nan=False), min_size=9, max_size=9),
    root_first=st.booleans(),
    yaw=st.floats(-math.pi, math.pi, allow_nan=False),
)
def test_property_rotations_survive_write_read(orders, angles, root_first, yaw) -> None:
    root_ch = rot(orders[0]) + POS if root_first else POS + rot(orders[0])
    nodes: list[Node] = [
        ("Hips", -1, (0, 0, 0), root_ch),
        ("A", 0, (0, 1, 0), rot(orders[1])),
        ("B", 1, (1, 0, 0), rot(orders[2])),
        ("EndSiteB", 2, (0, 0, 1), None),
    ]
    ang = np.round(np.array(angles).reshape(3, 3), 6)
    row = np.concatenate([ang[0], [1, 2, 3]] if root_first else [[1, 2, 3], ang[0]])
    row = np.concatenate([row, ang[1], ang[2]])
    text = bvh_text(nodes, np.stack([row, row]))  # two equal frames: the midpoint is them
    with tempfile.TemporaryDirectory() as d:
        path = write_text(Path(d), "h.bvh", text)
        take = read_bvh(path)
        out = Path(d) / "o.bvh"
        write_bvh(
            out,
            take,
            source_frames=np.array([0.5]),
            root_m=take.root[:1],
            yaw_rad=yaw,
            up=1,
            fps=120.0,
        )
        out_text = out.read_text()
    assert channel_lines(out_text) == channel_lines(text)
    _, src = ref_fk(text)
    _, got = ref_fk(out_text)
    y = yaw_matrix(yaw, 1)
    np.testing.assert_allclose(got[0][0], y @ src[0][0], atol=1e-6)
    for k in (1, 2):
        np.testing.assert_allclose(got[k][0], src[k][0], atol=1e-6)
        # away from gimbal lock the angles come back as written (nearest equivalent)
        if abs(math.cos(math.radians(ang[k][1]))) > 1e-2:
            out_row = ref_parse(out_text)[1][0]
            np.testing.assert_allclose(
                out_row[6 + 3 * (k - 1) : 9 + 3 * (k - 1)], ang[k], atol=1e-4
            )


# ------------------------------------------------------------------------------------------
# feet


@real
@pytest.mark.parametrize(
    "path,expected",
    [
        (F18, ("EndSiteLeftToeBase", "EndSiteRightToeBase")),
        (F131, ("EndSiteLeftToe", "EndSiteRightToe")),
        (FSALSA, ("EndSitelFoot", "EndSiterFoot")),
    ],
    ids=["18_01", "131_03", "60_01"],
)
def test_find_feet_real(path: Path, expected: tuple[str, str]) -> None:
    take = read_bvh(path)
    assert find_feet(take) == expected
    assert find_feet(take, list(expected)) == expected


def _named(tmp_path: Path, names: dict[str, str], end_under: set[str]) -> BvhTake:
    """A two-leg skeleton with renamed joints (keys: lthigh, lfoot, ltoe, r...)."""
    nodes: list[Node] = [("Hips", -1, (0, 0, 0), POS + rot("ZYX"))]
    for side in "lr":
        chain = [k for k in (f"{side}thigh", f"{side}foot", f"{side}toe") if k in names]
        parent = 0
        for k in chain:
            nodes.append((names[k], parent, (1, -1, 0), rot("ZYX")))
            parent = len(nodes) - 1
            if names[k] in end_under:
                nodes.append(("EndSite" + names[k], parent, (0, -1, 0), None))
    path = write_text(tmp_path, "n.bvh", bvh_text(nodes, random_motion(nodes, 2)))
    return read_bvh(path)


@pytest.mark.parametrize(
    "names,end_under,expected",
    [
        (
            {
                "lthigh": "mixamorig:LeftUpLeg",
                "lfoot": "mixamorig:LeftFoot",
                "ltoe": "mixamorig:LeftToe_End",
                "rthigh": "mixamorig:RightUpLeg",
                "rfoot": "mixamorig:RightFoot",
                "rtoe": "mixamorig:RightToe_End",
            },
            {"mixamorig:LeftToe_End", "mixamorig:RightToe_End"},
            ("EndSitemixamorig:LeftToe_End", "EndSitemixamorig:RightToe_End"),
        ),
        (
            {
                "lthigh": "thigh.L",
                "lfoot": "foot.L",
                "ltoe": "toe.L",
                "rthigh": "thigh.R",
                "rfoot": "foot.R",
                "rtoe": "toe.R",
            },
            set(),
            ("toe.L", "toe.R"),
        ),
        (
            {"lthigh": "l_hip", "lfoot": "l_ankle", "rthigh": "r_hip", "rfoot": "r_ankle"},
            {"l_ankle", "r_ankle"},
            ("EndSitel_ankle", "EndSiter_ankle"),
        ),
        (
            {
                "lthigh": "lThigh",
                "lfoot": "lFoot",
                "ltoe": "lToe",
                "rthigh": "rThigh",
                "rfoot": "rFoot",
                "rtoe": "rToe",
            },
            {"lFoot", "rFoot"},
            ("lToe", "rToe"),
        ),
        (
            {"lthigh": "Thigh_L", "lfoot": "Foot_L", "rthigh": "Thigh_R", "rfoot": "Foot_R"},
            set(),
            ("Foot_L", "Foot_R"),
        ),
    ],
)
def test_find_feet_by_common_names(tmp_path: Path, names, end_under, expected) -> None:
    assert find_feet(_named(tmp_path, names, end_under)) == expected


def test_find_feet_errors(tmp_path: Path) -> None:
    take = _named(tmp_path, {"lthigh": "LeftUpLeg", "rthigh": "RightUpLeg"}, set())
    with pytest.raises(InputError) as e:
        find_feet(take)
    msg = str(e.value)
    assert "n.bvh" in msg and "no toe or foot joint" in msg and "feet = [" in msg
    with pytest.raises(InputError) as e:
        find_feet(take, ["LeftUpLeg", "Nope"])
    assert "'Nope'" in str(e.value) and "RightUpLeg" in str(e.value)
    assert find_feet(take, ["LeftUpLeg", "RightUpLeg"]) == ("LeftUpLeg", "RightUpLeg")


# ------------------------------------------------------------------------------------------
# bad input

SMALL: list[Node] = [
    ("Hips", -1, (0, 0, 0), POS + rot("ZYX")),
    ("Leg", 0, (0, -1, 0), rot("ZYX")),
    ("EndSiteLeg", 1, (0, -1, 0), None),
]
GOOD = bvh_text(SMALL, np.arange(27, dtype=float).reshape(3, 9))
# line numbers in GOOD: 1 HIERARCHY, 2 ROOT, 3 {, 4 OFFSET, 5 CHANNELS, 6 JOINT Leg, 7 {,
# 8 OFFSET, 9 CHANNELS, 10 End Site, ..., 15 }, 16 MOTION, 17 Frames, 18 Frame Time, 19-21 rows
assert GOOD.splitlines()[18].startswith("0.000000") and len(GOOD.splitlines()) == 21


def _lines(text: str = GOOD) -> list[str]:
    return text.splitlines()


def _edit(i: int, new: str | None) -> str:
    lines = _lines()
    if new is None:
        del lines[i - 1]
    else:
        lines[i - 1] = new
    return "\n".join(lines) + "\n"


BAD = {
    "not_bvh": ("hello world\n", "line 1", "not a BVH"),
    "empty": ("", "", "empty"),
    "missing_close_brace": (_edit(15, None), "line 15", "unbalanced"),
    "extra_close_brace": (_edit(15, "}\n}"), "line 16", "closes nothing"),
    "missing_offset": (_edit(8, None), "line 6", "no OFFSET"),
    "missing_channels": (_edit(9, None), "line 6", "no CHANNELS"),
    "bad_offset": (_edit(8, "\t\tOFFSET 0 x 1"), "line 8", "OFFSET"),
    "unknown_channel": (
        _edit(9, "\t\tCHANNELS 3 Zrotation Yrotation Wrotation"),
        "line 9",
        "unknown channel",
    ),
    "count_mismatch": (
        _edit(9, "\t\tCHANNELS 4 Zrotation Yrotation Xrotation"),
        "line 9",
        "CHANNELS says 4",
    ),
    "joint_position_channels": (
        _edit(9, "\t\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"),
        "line 9",
        "not supported",
    ),
    "joint_two_rotations": (
        _edit(9, "\t\tCHANNELS 2 Zrotation Xrotation"),
        "line 9",
        "not supported",
    ),
    "root_without_position": (
        _edit(5, "\tCHANNELS 3 Zrotation Yrotation Xrotation"),
        "line 5",
        "not supported",
    ),
    "truncated_rows": (_edit(21, None), "line 20", "truncated"),
    "cut_off_row": (_edit(21, "18.000000 19.000000"), "line 21", "cut off"),
    "wrong_row_length": (_edit(20, "1 2 3 4 5 6 7 8 9 10"), "line 20", "10 values"),
    "non_numeric": (_edit(20, "1 2 3 4 abc 6 7 8 9"), "line 20", "'abc' is not a number"),
    "nan": (_edit(20, "1 2 3 4 nan 6 7 8 9"), "line 20 (frame 1)", "NaN"),
    "inf": (_edit(21, "1 2 3 4 5 6 7 -inf 9"), "line 21 (frame 2)", "infinite"),
    "zero_frame_time": (_edit(18, "Frame Time: 0"), "line 18", "positive"),
    "negative_frame_time": (_edit(18, "Frame Time: -0.01"), "line 18", "positive"),
    "frame_time_text": (_edit(18, "Frame Time: fast"), "line 18", "number"),
    "frames_text": (_edit(17, "Frames: many"), "line 17", "whole number"),
    "zero_frames": (_edit(17, "Frames: 0"), "line 17", "no motion"),
    "extra_rows": (GOOD + "1 2 3 4 5 6 7 8 9\n", "line 22", "more motion rows"),
    "no_motion": ("\n".join(_lines()[:15]) + "\n", "line 15", "no MOTION"),
    "second_root": (GOOD.split("MOTION")[0] + "ROOT B\n{\n", "line 16", "second ROOT"),
    "duplicate_name": (_edit(6, "\tJOINT Hips"), "line 6", "used twice"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_names_file_and_line(tmp_path: Path, name: str) -> None:
    text, where, what = BAD[name]
    path = write_text(tmp_path, f"bad_{name}.bvh", text)
    with pytest.raises(InputError) as e:
        read_bvh(path)
    msg = str(e.value)
    assert f"bad_{name}.bvh" in msg
    assert where in msg, msg
    assert what in msg, msg


def test_good_fixture_reads(tmp_path: Path) -> None:
    take = read_bvh(write_text(tmp_path, "good.bvh", GOOD))
    assert take.n_frames == 3 and take.node_names == ("Hips", "Leg", "EndSiteLeg")


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nothere.bvh.*not found"):
        read_bvh(tmp_path / "nothere.bvh")
    gz = tmp_path / "cut.bvh.gz"
    gz.write_bytes(gzip.compress(GOOD.encode())[:40])
    with pytest.raises(InputError, match="cut.bvh.gz"):
        read_bvh(gz)
    binary = tmp_path / "bin.bvh"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="bin.bvh, line 1: not a BVH"):
        read_bvh(binary)
    with pytest.raises(InputError, match="folder"):
        read_bvh(tmp_path)
    with pytest.raises(InputError, match="positive"):
        read_bvh(write_text(tmp_path, "good.bvh", GOOD), metres_per_unit=0.0)


def test_deep_hierarchy_reads_and_writes(tmp_path: Path) -> None:
    """A chain of 1200 nested joints (deeper than Python's recursion limit) reads, its FK
    matches the independent FK, and it writes back (iteratively) to the same file."""
    depth = 1200
    lines = ["HIERARCHY", "ROOT j0", "{", "\tOFFSET 0 0 0",
             "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
    for k in range(1, depth):
        tab = "\t" * k
        lines += [f"{tab}JOINT j{k}", f"{tab}{{", f"{tab}\tOFFSET 0 1 0",
                  f"{tab}\tCHANNELS 3 Zrotation Xrotation Yrotation"]
    tab = "\t" * depth
    lines += [f"{tab}End Site", f"{tab}{{", f"{tab}\tOFFSET 0 1 0", f"{tab}}}"]
    lines += ["\t" * k + "}" for k in range(depth - 1, -1, -1)]
    rng = np.random.default_rng(4)
    motion = rng.uniform(-0.5, 0.5, size=(3, 3 + 3 * depth))
    text = "\n".join(lines) + "\nMOTION\nFrames: 3\nFrame Time: 0.04\n" + "\n".join(
        " ".join(f"{x:.6f}" for x in row) for row in motion) + "\n"
    src = write_text(tmp_path, "deep.bvh", text)
    take = read_bvh(src)
    assert len(take.node_names) == depth + 1
    ref, _ = ref_fk(text)
    np.testing.assert_allclose(take.positions, ref, rtol=0, atol=1e-9)
    back = rewrite(take, tmp_path / "back.bvh")
    out = (tmp_path / "back.bvh").read_text()
    assert out.split("MOTION\n")[1] == text.split("MOTION\n")[1]  # rows copied exactly
    assert channel_lines(out) == channel_lines(text)
    np.testing.assert_array_equal(back.positions, take.positions)


# ------------------------------------------------------------------------------------------
# the head parsed as text, the rows from the bytes


@pytest.mark.parametrize("head_bytes", [16, 64, 1 << 20])
@pytest.mark.parametrize("ends", ["\n", "\r\n", "\r", "mixed"])
def test_head_cut_anywhere_reads_the_same(tmp_path: Path, zup, monkeypatch, head_bytes: int,
                                          ends: str) -> None:
    """The HIERARCHY parsed from the first bytes (a cut at any line end, grown while the
    hierarchy goes on) and the rows from the bytes after the Frame Time line: the same take
    for every line ending (a lone CR goes the text's way) and every cut."""
    import kinesync.io.bvh as bvh_io

    path, text = zup
    plain = read_bvh(path)
    lines = text.split("\n")
    if ends == "mixed":
        body = "".join(ln + ("\r\n" if i % 3 == 0 else "\r" if i % 3 == 1 else "\n")
                       for i, ln in enumerate(lines[:-1]))
    else:
        body = ends.join(lines[:-1]) + ends
    monkeypatch.setattr(bvh_io, "_HEAD_BYTES", head_bytes)
    other = read_bvh(write_text(tmp_path, "cut.bvh", body))
    np.testing.assert_array_equal(other.positions, plain.positions)
    np.testing.assert_array_equal(other.bvh.joint_angles, plain.bvh.joint_angles)
    assert other.node_names == plain.node_names and other.fps == plain.fps


def test_problem_past_the_head_is_named_as_before(tmp_path: Path, zup, monkeypatch) -> None:
    """A bad row (and a truncated hierarchy) found with a head of a few bytes names the
    same line as the whole text's parse."""
    import kinesync.io.bvh as bvh_io

    path, text = zup
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time")) + 3
    lines[k] = lines[k].replace(" ", " x ", 1)
    bad = write_text(tmp_path, "bad.bvh", "\n".join(lines))
    with pytest.raises(InputError) as whole:
        read_bvh(bad)
    monkeypatch.setattr(bvh_io, "_HEAD_BYTES", 16)
    with pytest.raises(InputError) as cut:
        read_bvh(bad)
    assert str(cut.value) == str(whole.value) and f"line {k + 1}" in str(cut.value)
    short = write_text(tmp_path, "short.bvh", text[: text.index("MOTION") - 3])
    with pytest.raises(InputError, match="ends inside the HIERARCHY|no MOTION"):
        read_bvh(short)


def test_joint_angles_are_the_rows_in_radians(zup) -> None:
    """A skeleton read from a file works out joint_angles from its rows when asked: the
    declared rotation columns in radians; one given both ways, or neither, is refused."""
    from kinesync.io.bvh import Skeleton, channel_layout

    path, _ = zup
    take = read_bvh(path)
    lay = channel_layout(take)
    want = np.deg2rad(lay.raw[:, np.array(lay.rot_cols).ravel()]).reshape(take.n_frames, -1, 3)
    np.testing.assert_array_equal(take.bvh.joint_angles, want)
    with pytest.raises(ValueError, match="one of them"):
        Skeleton(take.bvh.nodes, take.bvh.root_pos, frame_time=0.01)
    with pytest.raises(ValueError, match="one of them"):
        Skeleton(take.bvh.nodes, take.bvh.root_pos, want, 0.01, degrees=(lay.raw, lay.rot_cols))


def test_written_in_blocks_is_written_whole(tmp_path: Path, zup, monkeypatch) -> None:
    """The writer's blocks of rows (one text buffer for all) give the bytes of one block,
    per-frame yaws sliced with them."""
    import kinesync.io.bvh as bvh_io

    path, _ = zup
    take = read_bvh(path)
    n = take.n_frames
    src = np.linspace(0, n - 1, 2 * n - 3)
    root = np.column_stack([np.sin(src), np.zeros_like(src), np.cos(src)])
    yaw = np.linspace(-2.0, 2.0, len(src))
    kw = dict(source_frames=src, root_m=root, yaw_rad=yaw, up=2, fps=50.0)
    write_bvh(tmp_path / "whole.bvh", take, **kw)
    monkeypatch.setattr(bvh_io, "_WRITE_ROWS", 7)
    write_bvh(tmp_path / "blocks.bvh", take, **kw)
    assert (tmp_path / "blocks.bvh").read_bytes() == (tmp_path / "whole.bvh").read_bytes()
    with pytest.raises(ValueError, match="yaw_rad"):
        write_bvh(tmp_path / "x.bvh", take, **{**kw, "yaw_rad": yaw[:-1]})


def test_gzip_members_padding_and_truncation(tmp_path: Path, zup) -> None:
    """A .bvh.gz of several members (zero padding between them) reads as their bytes
    joined; a cut one or one with trailing bytes is refused naming the file."""
    path, text = zup
    plain = read_bvh(path)
    raw = text.encode()
    k = len(raw) // 3
    members = gzip.compress(raw[:k]) + b"\0\0\0" + gzip.compress(raw[k:]) + b"\0"
    p = tmp_path / "members.bvh.gz"
    p.write_bytes(members)
    np.testing.assert_array_equal(read_bvh(p).positions, plain.positions)
    whole = gzip.compress(raw)
    for name, data, words in (("cut.bvh.gz", whole[:-20], "end-of-stream"),
                              ("tail.bvh.gz", whole + b"junk", "Not a gzipped file")):
        q = tmp_path / name
        q.write_bytes(data)
        with pytest.raises(InputError, match=words) as e:
            read_bvh(q)
        assert name in str(e.value)


# ------------------------------------------------------------------------------------------
# the digits a rewritten row carries


def _motion_rows(text: str) -> list[list[str]]:
    lines = text.splitlines()
    k = lines.index("MOTION")
    return [r.split() for r in lines[k + 3:] if r.strip()]


def _with_decimals(motion: np.ndarray, decimals: list[int]) -> str:
    """GOOD's hierarchy with ``motion`` written at ``decimals`` per column."""
    head = GOOD.split("MOTION\n")[0]
    rows = [" ".join(f"{v:.{d}f}" for v, d in zip(row, decimals, strict=True))
            for row in motion]
    return head + f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.0083333\n" + "\n".join(rows) + "\n"


@pytest.mark.parametrize("dec,want", [(4, 4), (2, 4), (8, 8), (12, 9)])
def test_rewritten_rows_carry_the_inputs_digits(tmp_path: Path, dec: int, want: int) -> None:
    """Every column keeps its input's digits after the point (at least 4 for a resampled
    value, at most 9); the root's six channels, which the edit moves and turns, at least
    6. Resampled and turned rows alike."""
    motion = random_motion(SMALL, 12, seed=3)
    src = write_text(tmp_path, "in.bvh", _with_decimals(motion, [dec] * 9))
    take = read_bvh(src)
    out = tmp_path / "out.bvh"
    write_bvh(out, take, source_frames=np.linspace(0, 11, 20),
              root_m=np.linspace(take.root[0], take.root[-1] + 0.25, 20), yaw_rad=0.3,
              fps=take.fps)
    root, rest = max(6, want), want
    for row in _motion_rows(out.read_text()):
        assert [len(tok.split(".")[1]) for tok in row] == [root] * 6 + [rest] * 3
    back = read_bvh(out)
    # the rounding is the input's: frames that land on input frames give its values back
    np.testing.assert_allclose(back._layout.raw[0, 6:], take._layout.raw[0, 6:],
                               atol=0.5 * 10.0 ** -rest)


def test_rewritten_rows_keep_each_columns_digits(tmp_path: Path) -> None:
    """Decimals per column of resampled rows: a column of 3 gets 4 (the least), one of 7
    keeps 7, one of 5 keeps 5."""
    motion = random_motion(SMALL, 5, seed=4)
    src = write_text(tmp_path, "in.bvh", _with_decimals(motion, [6] * 6 + [3, 7, 5]))
    take = read_bvh(src)
    out = tmp_path / "out.bvh"
    t = np.arange(4.0) + 0.5
    write_bvh(out, take, source_frames=t, root_m=np.zeros((4, 3)), fps=take.fps)
    for row in _motion_rows(out.read_text()):
        assert [len(v.split(".")[1]) for v in row] == [6] * 6 + [4, 7, 5]


def test_rows_without_a_files_digits_get_six(tmp_path: Path) -> None:
    """An exponent in a column (the reader's general path) or a take built without a file:
    the column is written with 6 decimals."""
    text = GOOD.replace("\n0.000000 1.000000", "\n0.000000 1e0", 1)
    take = read_bvh(write_text(tmp_path, "e.bvh", text))
    assert take._layout.decimals is None or take._layout.decimals[1] == -1
    out = tmp_path / "out.bvh"
    write_bvh(out, take, source_frames=np.arange(3.0), root_m=take.root, fps=take.fps)
    assert all(len(t.split(".")[1]) == 6 for row in _motion_rows(out.read_text())
               for t in row)


# ------------------------------------------------------------------------------------------
# rows copied from the input


def _formatted(take: BvhTake, out: Path, **kw) -> bytes:
    """What write_bvh writes with every row formatted (no copy from the input)."""
    from kinesync.io import bvh as bvh_module

    real = bvh_module._RowCopier.of
    bvh_module._RowCopier.of = classmethod(lambda cls, *a: None)  # type: ignore[assignment]
    try:
        write_bvh(out, take, **kw)
    finally:
        bvh_module._RowCopier.of = real  # type: ignore[assignment]
    return out.read_bytes()


def _rows_args(take: BvhTake, sf: np.ndarray, yaw: float = 0.0) -> dict:
    t = np.asarray(sf, dtype=float)
    return dict(source_frames=t, root_m=np.interp(t, np.arange(take.n_frames),
                                                  take.root[:, 0])[:, None]
                + np.array([0.0, 0.5, 0.25]), yaw_rad=yaw, fps=take.fps)


@real
@pytest.mark.parametrize("stride,yaw", [(1, 0.0), (1, 0.4), (2, 0.0)])
def test_copied_rows_are_the_formatted_rows_of_a_capture(tmp_path: Path, stride: int,
                                                         yaw: float) -> None:
    """On a CMU take the rows copied from the file (output frames on source frames: its
    rate, every other frame) hold exactly the values the formatting writes, turned or not,
    a trimmed take's too; after the root's channels each is the input's row as written
    (its T-pose frame's "0" and "-21" stay so, formatted they are "0.0000")."""
    from kinesync.io.bvh import trimmed

    take = read_bvh(F18, metres_per_unit=CMU)
    assert take._layout.text is not None
    src_rows = _motion_rows(F18.read_text())
    for first, t in ((0, take), (17, trimmed(take, 17))):
        frames = np.arange(0, t.n_frames, stride)
        args = _rows_args(t, frames, yaw)
        write_bvh(tmp_path / "copy.bvh", t, **args)
        _formatted(t, tmp_path / "f.bvh", **args)
        a, b = read_bvh(tmp_path / "copy.bvh"), read_bvh(tmp_path / "f.bvh")
        assert np.array_equal(a._layout.raw, b._layout.raw)
        rows = _motion_rows((tmp_path / "copy.bvh").read_text())
        assert all(r[6:] == src_rows[first + f][6:] for r, f in zip(rows, frames, strict=True))


def test_copied_rows_keep_the_inputs_text_after_the_root(tmp_path: Path) -> None:
    """Rows on source frames keep the input's bytes after the root's channels (tabs, a
    value's own digits, "+1.5", "-0"), CRLF lines ending in LF; the root's six channels
    are the edit's, formatted; a take resampled between frames is formatted throughout."""
    head = GOOD.split("MOTION\n")[0]
    rows = ["0.5 1 2 3 4 5\t+1.5  -0  7.25", "1.5 2 3 4 5 6\t6.125  7.0  8"]
    text = head + "MOTION\nFrames: 2\nFrame Time: 0.0083333\n" + "\r\n".join(rows) + "\r\n"
    take = read_bvh(write_text(tmp_path, "odd.bvh", text))
    args = _rows_args(take, np.arange(2.0))
    write_bvh(tmp_path / "out.bvh", take, **args)
    got = _motion_rows((tmp_path / "out.bvh").read_text())
    out = (tmp_path / "out.bvh").read_bytes()
    assert b"\r" not in out
    lines = out.decode().splitlines()[-2:]
    assert lines[0].endswith("5.000000\t+1.5  -0  7.25") and lines[1].endswith("\t6.125  7.0  8")
    assert [len(r) for r in got] == [9, 9]
    np.testing.assert_allclose(read_bvh(tmp_path / "out.bvh")._layout.raw[:, 6:],
                               take._layout.raw[:, 6:])
    # between frames: every value formatted (the input's digits, at least 4)
    args = _rows_args(take, np.array([0.0, 0.5, 1.0]))
    write_bvh(tmp_path / "mid.bvh", take, **args)
    assert (tmp_path / "mid.bvh").read_bytes() == _formatted(take, tmp_path / "f.bvh", **args)


def test_a_changed_input_is_not_copied_from(tmp_path: Path) -> None:
    """A file changed since it was read (or gone) is not copied from: the rows are
    formatted from the values read."""
    import os

    motion = random_motion(SMALL, 6, seed=5)
    src = write_text(tmp_path, "in.bvh", _with_decimals(motion, [4] * 9))
    take = read_bvh(src)
    args = _rows_args(take, np.arange(6.0))
    want = _formatted(take, tmp_path / "f.bvh", **args)
    st = src.stat()
    src.write_bytes(src.read_bytes().replace(b"0.", b"9."))   # other values, same size
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns))      # even at the same mtime
    write_bvh(tmp_path / "out.bvh", take, **args)
    assert (tmp_path / "out.bvh").read_bytes() == want
    src.unlink()
    write_bvh(tmp_path / "out.bvh", take, **args)
    assert (tmp_path / "out.bvh").read_bytes() == want


def test_a_gzip_take_is_formatted(tmp_path: Path) -> None:
    motion = random_motion(SMALL, 4, seed=6)
    take = read_bvh(write_text(tmp_path, "in.bvh.gz", _with_decimals(motion, [4] * 9)))
    assert take._layout.text is None
    args = _rows_args(take, np.arange(4.0))
    write_bvh(tmp_path / "out.bvh", take, **args)
    assert (tmp_path / "out.bvh").read_bytes() == _formatted(take, tmp_path / "f.bvh", **args)


def test_a_fifo_where_the_take_was_is_not_waited_for(tmp_path: Path) -> None:
    """A FIFO put in the take's place after it was read: the write neither blocks on it
    nor reads it; the rows are formatted."""
    import os

    motion = random_motion(SMALL, 4, seed=7)
    src = write_text(tmp_path, "in.bvh", _with_decimals(motion, [4] * 9))
    take = read_bvh(src)
    args = _rows_args(take, np.arange(4.0))
    want = _formatted(take, tmp_path / "f.bvh", **args)
    src.unlink()
    os.mkfifo(src)
    write_bvh(tmp_path / "out.bvh", take, **args)
    assert (tmp_path / "out.bvh").read_bytes() == want


def test_a_sparse_sample_of_a_long_take_is_formatted(tmp_path: Path, monkeypatch) -> None:
    """An output at a small fraction of the take's rate would read most of the file for
    few rows: such a block is formatted instead (the same values), never read whole."""
    from kinesync.io import bvh as bvh_module

    motion = random_motion(SMALL, 20000, seed=8)      # 1.6 MB: past the 1 MiB always read
    take = read_bvh(write_text(tmp_path, "long.bvh", _with_decimals(motion, [4] * 9)))
    reads = []
    real = bvh_module._RowCopier.rows
    monkeypatch.setattr(bvh_module._RowCopier, "rows",
                        lambda self, lo, hi, head: reads.append(real(self, lo, hi, head)) or
                        reads[-1])
    args = _rows_args(take, np.arange(0, 20000, 500))
    write_bvh(tmp_path / "sparse.bvh", take, **args)
    assert reads and all(r is None for r in reads)
    monkeypatch.undo()
    assert (tmp_path / "sparse.bvh").read_bytes() == _formatted(take, tmp_path / "f.bvh", **args)
    args = _rows_args(take, np.arange(0, 20000, 2))      # every other frame: copied
    write_bvh(tmp_path / "half.bvh", take, **args)
    assert np.array_equal(read_bvh(tmp_path / "half.bvh")._layout.raw,
                          read_bvh(_formatted_path(take, tmp_path, **args))._layout.raw)


def _formatted_path(take: BvhTake, tmp_path: Path, **kw) -> Path:
    _formatted(take, tmp_path / "formatted.bvh", **kw)
    return tmp_path / "formatted.bvh"
