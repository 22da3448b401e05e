"""Every output frame shows exactly the mesh file that timeline.json names for it, for
sped-up (frame-skipping) and slowed-down (frame-repeating) mesh performers, in the live
server and in the export.

The scene: CMU 18_01 as A with keyframes [0, 64, 130, 208], a mesh-only B at 30 fps with
keyframes [0, 40, 90, 130], output at 30 fps (B plays 2.0-3.0x and skips source frames).
B is a small generated OBJ sequence whose every frame has its own shape, so a wrong file
can never pass for the right one.
"""

from __future__ import annotations

import base64
import json
import urllib.request
import zlib
from pathlib import Path

import numpy as np
import pytest

from kinesync.tools.scene_file import Performer, relations_at, write_scene
from kinesync.viewer import export_html, start_server
from kinesync.viewer.meshframe import decode, undelta_faces
from kinesync.viewer.scene_data import load_view
from kinesync.viewer.server import encode_frame, read_export

pytestmark = pytest.mark.realdata

N_MESH = 150


def _tetra(i: int) -> str:
    """A tetrahedron walking along x; its apex height encodes the frame number."""
    x = 0.01 * i
    pts = [(x, 0.0, 0.0), (x + 0.3, 0.0, 0.0), (x, 0.0, 0.3), (x + 0.1, 1.0 + 0.001 * i, 0.1)]
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in pts]
    lines += ["f 1 2 3", "f 1 2 4", "f 2 3 4", "f 1 3 4"]
    return "\n".join(lines) + "\n"


def _scene(folder: Path, data_dir: Path, b_keys: list[int], policy: str) -> Path:
    mesh = folder / "B_mesh"
    mesh.mkdir(parents=True)
    for i in range(N_MESH):
        (mesh / f"m_{i:04d}.obj").write_text(_tetra(i))
    return write_scene(
        folder / "scene.toml",
        [Performer(name="A", bvh=data_dir / "cmu" / "interaction_18_19" / "18_01.bvh",
                   units="cmu", keyframes=[0, 64, 130, 208]),
         Performer(name="B", mesh="B_mesh/m_%04d.obj", fps=30, units="m", keyframes=b_keys)],
        relations_at([[1.0, 0.0, 0.0]] * 3), output_fps=30, timing={"policy": policy})


@pytest.fixture(scope="module", params=["faster", "slower"])
def retimed(request, tmp_path_factory, data_dir) -> Path:
    from kinesync.cli import main

    folder = tmp_path_factory.mktemp(request.param)
    if request.param == "faster":  # B 2.0-3.0x, skipping source frames
        scene = _scene(folder, data_dir, [0, 40, 90, 130], "paper")
    else:  # B slower than captured (geometric mean duration), repeating source frames
        scene = _scene(folder, data_dir, [0, 8, 16, 24], "geometric")
    assert main(["edit", str(scene), "--out", str(folder / "result")]) == 0
    return folder / "result"


def _named(result: Path) -> dict[int, str]:
    """output frame -> the file timeline.json names for it."""
    tl = json.loads((result / "B" / "timeline.json").read_text())
    by_source = {f["source_frame"]: f["file"] for f in tl["frames"]}
    return {o["output_frame"]: by_source[o["source_frame"]] for o in tl["output"]}


def _expected(result: Path, files: set[str]) -> dict[str, bytes]:
    """What the page must get for each named file: its own encoding."""
    _, arrays = load_view(result)
    info = arrays.mesh["B"]
    return {f: encode_frame(result / "B" / f, info.format, info.metres_per_unit,
                            [0.0, 0.0, 0.0], "y") for f in files}


def test_the_scene_skips_or_repeats(retimed):
    named = _named(retimed)
    shown = list(named.values())
    assert len(set(shown)) != len(shown) or len(set(shown)) < N_MESH  # not 1:1 with sources
    assert len(named) > 40


def test_server_serves_the_named_file_for_every_output_frame(retimed):
    data, _ = load_view(retimed)
    b = next(p for p in data["performers"] if p["name"] == "B")
    named = _named(retimed)
    want = _expected(retimed, set(named.values()))
    url, stop = start_server(retimed)
    try:
        for j, file in named.items():
            s = b["mesh"]["after"][j]
            assert b["mesh"]["files"][str(s)] == file, (j, s)
            with urllib.request.urlopen(f"{url}api/mesh/B/after/{s}", timeout=10) as r:
                assert r.status == 200
                assert r.headers["X-Kinesync-File"] == file
                got = decode(r.read())  # faces inline: the request says it holds none
                for a, b_ in zip(got, decode(want[file]), strict=True):
                    np.testing.assert_array_equal(a, b_, err_msg=f"{j} {file}")
    finally:
        stop()


def test_export_holds_the_named_file_for_every_output_frame(retimed, tmp_path):
    out = export_html(retimed, tmp_path / "s.html")
    data = read_export(out)
    b = next(p for p in data["performers"] if p["name"] == "B")
    named = _named(retimed)
    assert b["mesh"]["inline_stride"] == 1  # small: nothing left out
    inline = b["mesh"]["inline"]["after"]
    topo = {int(k): undelta_faces(zlib.decompress(base64.b64decode(v)), 100)
            for k, v in b["mesh"]["topologies"].items()}
    assert set(b["mesh"]["topology_bits"].values()) == {16}
    want = {f: decode(w) for f, w in _expected(retimed, set(named.values())).items()}
    for j, file in named.items():
        s = b["mesh"]["after"][j]
        got = decode(zlib.decompress(base64.b64decode(inline[str(s)])), topo)
        np.testing.assert_array_equal(got[0], want[file][0], err_msg=f"{j} {file}")
        np.testing.assert_array_equal(got[2], want[file][2])


def test_export_before_frames_moved_from_edited_ones_match_the_sources(retimed, tmp_path):
    """The export sends a source frame shown by both modes once; the unedited view moves the
    edited frame by before_from_after. That must land where the unedited scene places the
    source file (turn and shift), within the quantisation of the two frames."""
    out = export_html(retimed, tmp_path / "s.html")
    b = next(p for p in read_export(out)["performers"] if p["name"] == "B")["mesh"]
    moved = b["before_from_after"]
    assert moved and not set(moved) & set(b["inline"]["before"])
    topo = {int(k): undelta_faces(zlib.decompress(base64.b64decode(v)), 100)
            for k, v in b["topologies"].items()}
    _, arrays = load_view(retimed)
    info = arrays.mesh["B"]
    for s, mat in list(moved.items())[:: max(1, len(moved) // 12)]:
        v, _, f = decode(zlib.decompress(base64.b64decode(b["inline"]["after"][s])), topo)
        mm = np.asarray(mat).reshape(3, 4)
        got = v @ mm[:, :3].T + mm[:, 3]
        want, _, wf = decode(encode_frame(Path(info.sources[int(s)]), info.format,
                                          info.metres_per_unit, info.before_offset_m, "y",
                                          info.before_yaw_deg))
        np.testing.assert_allclose(got, want, atol=1e-4)
        np.testing.assert_array_equal(f, wf)
