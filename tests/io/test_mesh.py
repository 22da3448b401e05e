"""The mesh I/O registry (io/mesh.py): read_mesh of OBJ and PLY, write_mesh round trips in
every encoding, and the viewer's view of a real frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinesync.errors import InputError, OutputError
from kinesync.io.mesh import (
    FORMATS,
    MeshData,
    mesh_format,
    read_mesh,
    read_vertices,
    translate_frame,
    write_mesh,
)

OBJ = (
    b"# rich\r\nmtllib a.mtl\no thing\n"
    b"v 0 0 0 1 0 0\nv 1 0 0 0 1 0\r\n  v 1 1 0 0 0 1\nv 0 1 0 255 255 255\n"
    b"vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
    b"g quad\nusemtl m\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"
    b"v 0 0 1 0.5 0.5 0.5\n"
    b"f -1 1 2\n"
    b"f 5//1 2//1 3//1\n"
)


def test_read_obj_mesh(tmp_path: Path) -> None:
    p = tmp_path / "a.obj"
    p.write_bytes(OBJ)
    m = read_mesh(p)
    assert isinstance(m, MeshData)
    np.testing.assert_array_equal(
        m.positions, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]]
    )
    # the quad fans into (0 1 2) (0 2 3); "f -1 1 2" refers to the 5th vertex
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [4, 0, 1], [4, 1, 2]])
    assert m.faces.dtype == np.int32
    # colours: one line says 255 -> every colour is 0-255
    assert m.colours is not None and m.colours.max() == 1.0
    np.testing.assert_allclose(m.colours[0], [1 / 255, 0, 0])
    np.testing.assert_array_equal(m.uvs[:4], [[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(read_vertices(p), m.positions)


@pytest.mark.parametrize(
    ("body", "message", "line"),
    [
        (b"v 0 0 0\nv 1 0 0\nf 1 2\n", "fewer than three corners", "line 3"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "does not exist", "line 4"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "not a vertex index", "line 4"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/5 2 3\n", "does not exist", "line 4"),
        (b"v 0 0\n", "fewer than three", "line 1"),
    ],
)
def test_read_obj_mesh_errors(tmp_path: Path, body: bytes, message: str, line: str) -> None:
    p = tmp_path / "bad.obj"
    p.write_bytes(body)
    with pytest.raises(InputError, match=message) as info:
        read_mesh(p)
    assert info.value.file == str(p) and info.value.where == line


@pytest.mark.parametrize(
    ("name", "encoding"),
    [
        ("m.obj", None),
        ("m.ply", None),
        ("m.ply", "ply_binary_big_endian"),
        ("m.ply", "ply_ascii"),
    ],
)
@pytest.mark.parametrize("extras", [False, True])
def test_write_read_round_trip(tmp_path: Path, name: str, encoding, extras: bool) -> None:
    rng = np.random.default_rng(1)
    v = rng.normal(size=(30, 3)) * 10.0 ** rng.integers(-5, 5, size=(30, 1))
    f = rng.integers(0, 30, size=(40, 3)).astype(np.int32)
    c = rng.integers(0, 256, size=(30, 3)) / 255.0 if extras else None
    uv = rng.random((30, 2)) if extras else None
    path = tmp_path / name
    write_mesh(path, MeshData(v, f, c, uv), encoding)
    m = read_mesh(path)
    np.testing.assert_array_equal(m.positions, v)  # shortest repr / double: exact
    np.testing.assert_array_equal(m.faces, f)
    if extras:
        np.testing.assert_allclose(m.colours, c, atol=1e-12)
        np.testing.assert_array_equal(m.uvs, uv)
    else:
        assert m.colours is None and m.uvs is None
    # every written frame also goes through the lossless translate
    moved = tmp_path / ("moved" + path.suffix)
    translate_frame(path, moved, (1.0, 0.0, -2.0))
    np.testing.assert_allclose(read_vertices(moved), v + [1.0, 0.0, -2.0], rtol=1e-15,
                               atol=1e-12)


def test_registry_and_errors(tmp_path: Path) -> None:
    assert set(FORMATS) == {"obj", "ply"}
    assert mesh_format(Path("A.OBJ")) == "obj"
    with pytest.raises(InputError, match="unknown mesh file type"):
        mesh_format(Path("a.stl"))
    with pytest.raises(ValueError):
        write_mesh(tmp_path / "a.ply", MeshData(np.zeros((2, 3)), np.array([[0, 1, 2]])))
    with pytest.raises(ValueError, match="encoding"):
        write_mesh(tmp_path / "a.ply", MeshData(np.zeros((3, 3)), np.array([[0, 1, 2]])), "x")
    src = tmp_path / "a.obj"
    write_mesh(src, MeshData(np.zeros((3, 3)), np.array([[0, 1, 2]])))
    with pytest.raises(OutputError, match="extension"):
        translate_frame(src, tmp_path / "b.ply", (1, 0, 0))


@pytest.mark.realdata
def test_real_frames_read_the_same_as_obj_and_ply(dancer_frames: list[Path],
                                                  tmp_path: Path) -> None:
    """A real frame read by read_mesh, written as PLY (all encodings) and OBJ, reads back
    the same; its faces match an independent line-by-line reader."""
    src = dancer_frames[0]
    m = read_mesh(src)
    faces = []
    for line in src.read_bytes().split(b"\n"):
        t = line.split()
        if t and t[0] == b"f":
            idx = [int(c.split(b"/")[0]) - 1 for c in t[1:]]
            faces += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]
    np.testing.assert_array_equal(m.faces, np.array(faces))
    for name, enc in (("a.ply", None), ("b.ply", "ply_ascii"),
                      ("c.ply", "ply_binary_big_endian"), ("d.obj", None)):
        write_mesh(tmp_path / name, m, enc)
        back = read_mesh(tmp_path / name)
        np.testing.assert_array_equal(back.positions, m.positions)
        np.testing.assert_array_equal(back.faces, m.faces)


@pytest.mark.parametrize("kind", ["obj", "ply_ascii", "ply_le", "ply_be"])
def test_big_polygons_grow_the_triangle_buffers(tmp_path: Path, kind: str) -> None:
    """A 150-corner polygon between two triangles: more corners than the OBJ kernel's
    scratch (64) and more triangles than the room first made (2 per face + 16): both grow,
    and the kernels go on from the face they stopped at."""
    n = 200
    v = np.column_stack([np.cos(np.arange(n)), np.sin(np.arange(n)), np.zeros(n)])
    polys = [[0, 1, 2], list(range(3, 153)), [153, 154, 155]]
    want = [[0, 1, 2]] + [[3, 3 + k, 4 + k] for k in range(1, 149)] + [[153, 154, 155]]
    if kind == "obj":
        path = tmp_path / "p.obj"
        text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in v.tolist())
        text += "".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in polys)
        path.write_text(text)
    else:
        path = tmp_path / "p.ply"
        fmt = {"ply_ascii": "ascii", "ply_le": "binary_little_endian",
               "ply_be": "binary_big_endian"}[kind]
        head = (f"ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty double x\n"
                "property double y\nproperty double z\nelement face 3\n"
                "property list uchar int vertex_indices\nend_header\n").encode()
        if kind == "ply_ascii":
            body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v.tolist())
            body += "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in polys)
            path.write_bytes(head + body.encode())
        else:
            e = "<" if kind == "ply_le" else ">"
            body = v.astype(e + "f8").tobytes() + b"".join(
                np.array([len(f)], "u1").tobytes() + np.array(f, e + "i4").tobytes()
                for f in polys)
            path.write_bytes(head + body)
    m = read_mesh(path)
    np.testing.assert_array_equal(m.positions, v)
    np.testing.assert_array_equal(m.faces, want)
