"""io/meshdata.read_mesh: whole meshes (positions, triangles, colours, UVs) from OBJ / PLY."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.errors import InputError
from kinesync.io.meshdata import fan_triangles, read_mesh


def _fan_py(polys):
    return [(p[0], p[i], p[i + 1]) for p in polys for i in range(1, len(p) - 1)]


def test_obj_hand_worked(tmp_path):
    p = tmp_path / "a.obj"
    p.write_bytes(b"# comment\r\nmtllib x.mtl\r\nv 0 0 0 1 0 0\r\nv 1 0 0 0 1 0\r\n"
                  b"v 1 1 0 0 0 1\r\nv 0 1 0 0.5 0.5 0.5\r\nvt 0 0\r\nvt 1 0\r\nvt 1 1\r\n"
                  b"vt 0 1\r\nvn 0 0 1\r\ng quad\r\nusemtl m\r\nf 1/1/1 2/2/1 3/3/1 4/4/1\r\n"
                  b"f -4 -3 -2\r\n")
    m = read_mesh(p)
    np.testing.assert_array_equal(m.positions, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 2]])
    assert m.faces.dtype == np.int32
    np.testing.assert_array_equal(m.colours[:, 0], [255, 0, 0, 128])
    np.testing.assert_array_equal(m.uvs, [[0, 0], [1, 0], [1, 1], [0, 1]])


def test_obj_without_faces_and_bad_input(tmp_path):
    p = tmp_path / "pts.obj"
    p.write_text("v 1 2 3\nv 4 5 6\n")
    m = read_mesh(p)
    assert m.faces.shape == (0, 3) and m.colours is None and m.uvs is None
    (tmp_path / "bad.obj").write_text("v 1 2 x\nf 1 2 3\n")
    with pytest.raises(InputError, match="bad.obj"):
        read_mesh(tmp_path / "bad.obj")
    (tmp_path / "out.obj").write_text("v 1 2 3\nf 1 2 9\n")
    with pytest.raises(InputError, match="does not exist"):
        read_mesh(tmp_path / "out.obj")
    with pytest.raises(InputError, match="not a mesh file"):
        read_mesh(tmp_path / "x.txt")
    with pytest.raises(FileNotFoundError):
        read_mesh(tmp_path / "gone.obj")
    (tmp_path / "dir.obj").mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        read_mesh(tmp_path / "dir.obj")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.integers(0, 9), min_size=3, max_size=7), min_size=1, max_size=20),
       st.booleans())
def test_obj_polygons_property(tmp_path_factory, polys, slashes):
    p = tmp_path_factory.mktemp("obj") / "p.obj"
    verts = [f"v {i} {i * 2} -{i}.5" for i in range(10)]
    tok = (lambda i: f"{i + 1}/{i + 1}") if slashes else (lambda i: str(i + 1))
    faces = ["f " + " ".join(tok(i) for i in q) for q in polys]
    p.write_text("\n".join(verts + faces) + "\n")
    m = read_mesh(p)
    assert m.faces.tolist() == [list(t) for t in _fan_py(polys)]
    np.testing.assert_array_equal(m.positions[:, 2], [-(i + 0.5)
                                                      for i in range(10)])


def test_fan_triangles_counts():
    tri = fan_triangles(np.array([5, 6, 7, 8, 9, 1, 2]), np.array([4, 3]))
    assert tri.tolist() == [[5, 6, 7], [5, 7, 8], [9, 1, 2]]
    assert fan_triangles(np.array([1, 2]), np.array([2])).shape == (0, 3)


def _ply(tmp_path, text: bool, faces):
    from plyfile import PlyData, PlyElement

    v = np.array([(0, 0, 0, 255, 0, 0), (1, 0, 0, 0, 255, 0), (0, 1, 0, 0, 0, 255),
                  (0, 0, 1, 9, 9, 9)],
                 dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                        ("blue", "u1")])
    f = np.empty(len(faces), dtype=[("vertex_indices", "O")])
    f["vertex_indices"] = [np.asarray(q, dtype="i4") for q in faces]
    path = tmp_path / f"m_{text}_{len(faces)}.ply"
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")],
            text=text, byte_order="<").write(str(path))
    return path


@pytest.mark.parametrize("text", [False, True])
@pytest.mark.parametrize("faces", [[[0, 1, 2], [0, 2, 3]], [[0, 1, 2, 3], [1, 2, 3]]])
def test_ply_binary_and_ascii(tmp_path, text, faces):
    m = read_mesh(_ply(tmp_path, text, faces))
    assert m.faces.tolist() == [list(t) for t in _fan_py(faces)]
    np.testing.assert_array_equal(m.colours[0], [255, 0, 0])
    np.testing.assert_array_equal(m.positions[3], [0, 0, 1])
