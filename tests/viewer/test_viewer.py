"""Viewer: scene data, server routes, static export, and the page in headless Chromium."""

from __future__ import annotations

import argparse
import base64
import csv
import json
import os
import re
import shutil
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from kinesync.errors import InputError
from kinesync.io.bvh import read_bvh
from kinesync.io.mesh import read_mesh
from kinesync.style import PERFORMER_COLOURS as PALETTE
from kinesync.viewer import export_html, load_scene_data, start_server
from kinesync.viewer.meshframe import decode
from kinesync.viewer.scene_data import mesh_payload, to_view_axes
from kinesync.viewer.server import read_export

CUBE_RGB = (0.1, 0.8, 0.2)  # the vertex colour of conftest.make_mesh_result's cubes


def _f32(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype="<f4")


def _timeline(root: Path) -> list[dict[str, str]]:
    with (root / "timeline.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


# ----------------------------------------------------------------------------- scene data
def test_load_scene_data_demo(demo_result):
    d = load_scene_data(demo_result)
    json.dumps(d)  # serialisable
    rep = json.loads((demo_result / "report.json").read_text())
    assert d["names"] == ["A", "B"] == [p["name"] for p in d["performers"]]
    assert d["output_fps"] == rep["output_fps"]
    assert [k["index"] for k in d["events"]] == [k["index"] for k in rep["events"]]
    assert len(d["timeline"]["time_s"]) == len(_timeline(demo_result))
    for p, pr in zip(d["performers"], rep["performers"], strict=True):
        sk = p["skeleton"]
        take = read_bvh(demo_result / pr["files"]["bvh"], metres_per_unit=pr["metres_per_unit"])
        pos = _f32(sk["after"]["data"]).reshape(sk["after"]["n"], sk["after"]["joints"], 3)
        np.testing.assert_allclose(pos, take.positions, atol=1e-5)  # metres, Y-up kept
        assert len(sk["bones"]) == len(take.node_names) - 1
        assert sk["before"]["n"] >= 1 and not sk["after"]["chunked"]
        assert p["color"] in PALETTE
        assert set(p["paths"]) == {"after", "before"}
    # relation arrow: from A's root at the event to root + offset
    k = next(k for k in rep["events"] if k.get("relations"))
    kd = next(x for x in d["events"] if x["index"] == k["index"])
    a = np.asarray(k["performers"]["A"]["root"])
    np.testing.assert_allclose(kd["relations"][0]["to"],
                               a + np.asarray(k["relations"][0]["offset"]))
    assert kd["frame"] == round(k["time_s"] * rep["output_fps"])


def test_z_up_is_turned_to_y_up():
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(to_view_axes(p, "z"), [[1.0, 3.0, -2.0]])
    np.testing.assert_allclose(to_view_axes(p, "y"), p)


def test_not_a_result_folder(tmp_path):
    with pytest.raises(InputError, match="no report.json"):
        load_scene_data(tmp_path)
    with pytest.raises(InputError, match="no such folder"):
        load_scene_data(tmp_path / "nope")
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_scene_data(tmp_path)
    (tmp_path / "report.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(InputError, match="not written by kinesync"):
        load_scene_data(tmp_path)


@pytest.mark.parametrize("victim", ["B.bvh", "A_before.bvh", "timeline.csv"])
def test_deleted_file_is_named(demo_result, victim):
    (demo_result / victim).unlink()
    with pytest.raises(InputError) as ei:
        load_scene_data(demo_result)
    assert victim in str(ei.value) and "missing" in str(ei.value)


def test_view_command_exit_2_on_bad_folder(tmp_path, capsys):
    from kinesync.cli import build_parser, cmd_view

    ap = build_parser()
    args = ap.parse_args(["view", str(tmp_path), "--export", str(tmp_path / "x.html")])
    assert args.func is cmd_view and args.host == "127.0.0.1" and args.port == 0
    with pytest.raises(InputError):
        args.func(args)
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert "--export" in sub.choices["view"].format_help()


def test_mesh_result_data_and_payload(mesh_result):
    d = load_scene_data(mesh_result)
    (p,) = d["performers"]
    assert p["kind"] == "mesh" and p["skeleton"] is None
    assert p["mesh"]["after"][:4] == [0, 0, 1, 1] and p["mesh"]["before"][:3] == [0, 1, 2]
    assert set(p["paths"]) == {"after", "before"}
    tl = json.loads((mesh_result / "M" / "timeline.json").read_text())
    body = mesh_payload(mesh_result / "M" / tl["frames"][2]["file"], "obj", 0.01, [0, 0, 0], "y")
    v, col, faces = decode(body)
    assert (len(v), len(faces), col is not None) == (8, 12, True)
    step = (v.max(axis=0) - v.min(axis=0)) / 65535  # quantisation step per axis
    np.testing.assert_allclose(v.mean(axis=0), [0.4 + 0.7, 0.5, 0.2], atol=1e-5)
    src = read_mesh(mesh_result / "M" / tl["frames"][2]["file"])
    np.testing.assert_allclose(v, src.positions * 0.01, atol=float(step.max()) / 2 + 1e-7)
    np.testing.assert_array_equal(faces, src.faces)
    assert tuple(col[0]) == tuple(round(c * 255) for c in CUBE_RGB)
    # z-up mesh: (x, y, z) -> (x, z, -y)
    bz = mesh_payload(mesh_result / "M" / tl["frames"][2]["file"], "obj", 0.01, [0, 0, 0], "z")
    vz = decode(bz)[0]
    np.testing.assert_allclose(vz, to_view_axes(v, "z"), atol=1e-5)


def test_mesh_result_deleted_frame(mesh_result):
    (mesh_result / "M" / "frame_00003.obj").unlink()
    with pytest.raises(InputError, match="frame_00003.obj"):
        load_scene_data(mesh_result)
    (mesh_result / "M" / "timeline.json").unlink()
    with pytest.raises(InputError, match="timeline.json"):
        load_scene_data(mesh_result)


def test_mesh_missing_before_sources_is_a_warning(mesh_result, tmp_path):
    shutil.rmtree(tmp_path / "input")
    d = load_scene_data(mesh_result)
    assert d["warnings"] and "source mesh frame" in d["warnings"][0]


# ----------------------------------------------------------------------------- server
def test_server_routes(mesh_result):
    url, stop = start_server(mesh_result)
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/", url)
        code, body = _get(url)
        assert code == 200 and b"importmap" in body
        code, body = _get(url + "api/scene")
        assert code == 200 and json.loads(body)["names"] == ["M"]
        code, body = _get(url + "static/vendor/three/three.module.min.js")
        assert code == 200 and len(body) > 100_000
        assert _get(url + "static/../server.py")[0] == 404
        code, body = _get(url + "api/mesh/M/after/1")
        assert code == 200 and len(decode(body)[0]) == 8
        assert _get(url + "api/mesh/M/before/1")[0] == 200
        (mesh_result / "M" / "frame_00004.obj").unlink()
        code, body = _get(url + "api/mesh/M/after/4")
        assert code == 404 and "frame_00004.obj" in json.loads(body)["error"]
    finally:
        stop()


def test_serve_warns_off_loopback(demo_result, capsys, monkeypatch):
    from kinesync.viewer import server

    def boom():
        raise KeyboardInterrupt

    monkeypatch.setattr(server, "_block", boom)
    with pytest.raises(KeyboardInterrupt):      # Ctrl-C goes on to the command: exit 130
        server.serve(demo_result, host="0.0.0.0", port=0)
    out = capsys.readouterr()
    assert "warning" in out.err and "network" in out.err
    assert re.search(r"http://0\.0\.0\.0:\d+/", out.out)
    with pytest.raises(KeyboardInterrupt):
        server.serve(demo_result)
    out = capsys.readouterr()
    assert "warning" not in out.err and "http://127.0.0.1:" in out.out


def test_view_exits_130_on_ctrl_c(demo_result, capsys, monkeypatch):
    """`kinesync view` interrupted by Ctrl-C: the server stops and the exit status is 130,
    as the README says of every command."""
    from kinesync.cli import main
    from kinesync.viewer import server

    def boom():
        raise KeyboardInterrupt

    monkeypatch.setattr(server, "_block", boom)
    assert main(["view", str(demo_result)]) == 130
    assert "interrupted" in capsys.readouterr().err


# ----------------------------------------------------------------------------- export
def test_export_html_is_self_contained(demo_result, tmp_path):
    out = export_html(demo_result, tmp_path / "scene.html")
    text = out.read_text()
    assert out.is_file() and out.stat().st_size > 500_000
    assert not re.search(r"https?://", text), re.findall(r".{40}https?://.{40}", text)[:3]
    assert 'src="./static' not in text and 'href="./static' not in text
    data = read_export(out)
    assert data["names"] == ["A", "B"] and data["exported"] is True
    assert data["performers"][0]["skeleton"]["after"]["data"]


def test_export_mesh_result_inlines_frames(mesh_result, tmp_path):
    out = export_html(mesh_result, tmp_path / "m.html")
    data = read_export(out)
    mesh = data["performers"][0]["mesh"]
    inline = mesh["inline"]
    assert len(inline["after"]) == 6  # every before frame is an edited one, moved:
    assert len(inline["before"]) == 0 and len(mesh["before_from_after"]) == 6
    assert len(mesh["topologies"]) == 1  # the cubes' one face list, sent once
    assert not data["warnings"]


def test_export_over_budget_keeps_every_kth_frame_and_says_so(mesh_result, tmp_path,
                                                              monkeypatch):
    from kinesync.viewer import server

    monkeypatch.setattr(server, "EXPORT_MESH_BYTES", 200)
    out = export_html(mesh_result, tmp_path / "m.html")
    data = read_export(out)
    mesh = data["performers"][0]["mesh"]
    k = mesh["inline_stride"]
    assert k > 1 and len(mesh["inline"]["after"]) == len(range(0, 6, k))
    assert any(f"holds 1 mesh frame in {k}" in w for w in data["warnings"])


# ----------------------------------------------------------------------------- browser
def _open(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    logs: list[str] = []
    page.on("console", lambda m: logs.append(f"{m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.goto(url)
    page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
    return page, logs


def _colour_pixels(img: np.ndarray, hex_colour: str, tol: float = 40.0) -> int:
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)], dtype=float)
    return int((np.linalg.norm(img[..., :3] * 255.0 - rgb, axis=-1) < tol).sum())


def _src(page, name) -> float | None:
    t = page.inner_text(f"#src-{name}").strip()
    return None if t in ("–", "") else float(t)


def _assert_whole_in_view(page) -> None:
    """The default camera frames every performer whole (feet to head, over the
    take): every corner of the box of all joints / mesh extents projects into the view."""
    bounds = page.evaluate("window.kinesync.data.bounds")
    assert bounds and bounds["max"][1] - bounds["min"][1] > 0.5  # feet to head (or cube)
    for preset in ("free", "side", "top"):
        page.evaluate(f"window.kinesync.preset('{preset}')")
        for x, y, z in page.evaluate("window.kinesync.boxInView()"):
            assert -1 < x < 1 and -1 < y < 1 and -1 < z < 1, (preset, x, y, z)
    page.evaluate("window.kinesync.preset('free')")


@pytest.mark.browser
def test_page_end_to_end(browser, demo_root, tmp_path):
    import matplotlib.image as mpimg

    rep = json.loads((demo_root / "report.json").read_text())
    fps = rep["output_fps"]
    rows = _timeline(demo_root)
    url, stop = start_server(demo_root)
    try:
        page, logs = _open(browser, url)
        st = page.evaluate("window.kinesync.state()")
        assert [p["name"] for p in st["performers"]] == ["A", "B"] and st["mode"] == "after"
        assert page.evaluate("window.kinesync.errors") == []
        _assert_whole_in_view(page)

        k3 = rep["events"][-2]         # the demo's "hands meet" keyframe
        f = round(k3["time_s"] * fps)
        assert page.evaluate(f"window.kinesync.setFrame({f})") == f
        assert page.inner_text("#frame").split("/")[0].strip() == str(f)
        for n in ("A", "B"):
            want = rows[f][f"{n}_source_frame"]
            got = _src(page, n)
            assert got is not None and abs(got - float(want)) < 0.006, (n, got, want)
        st = page.evaluate("window.kinesync.state()")
        ends = np.cumsum([sg["duration_s"] for sg in rep["segments"]])
        want_seg = int(np.searchsorted(ends, f / fps + 1e-9, side="right")) + 1
        assert st["frame"] == f and st["segment"] == want_seg
        seg = rep["segments"][st["segment"] - 1]
        for p in st["performers"]:
            assert p["speed"] == pytest.approx(seg["performers"][p["name"]]["speed"])
        shot = tmp_path / "after.png"
        page.screenshot(path=str(shot))

        # keyboard step
        page.keyboard.press("ArrowRight")
        assert page.evaluate("window.kinesync.state().frame") == f + 1
        page.keyboard.press("ArrowLeft")

        # before: original timing, source frame = i / output_fps * source_fps
        assert page.evaluate("window.kinesync.toggleBefore()") == "before"
        st = page.evaluate("window.kinesync.state()")
        assert st["mode"] == "before"
        for pr in rep["performers"]:
            want = f / fps * pr["source_fps"]
            assert abs(_src(page, pr["name"]) - want) < 0.006
        assert _src(page, "B") != pytest.approx(float(rows[f]["B_source_frame"]), abs=0.01)
        page.screenshot(path=str(tmp_path / "before.png"))
        page.evaluate("window.kinesync.toggleBefore()")
        assert page.evaluate("window.kinesync.state().mode") == "after"

        # past the edit's end (the unedited takes run longer): the edited view shows nothing
        # and says so; the unedited view still shows its takes there
        nm = page.evaluate("window.kinesync.data.n_frames_mode")
        n = page.evaluate("window.kinesync.data.n_frames")
        assert nm["after"] == len(rows) < n and nm["before"] == n
        assert page.locator(".marker.end").count() == 1
        page.evaluate(f"window.kinesync.setFrame({nm['after'] - 1})")
        page.evaluate("window.kinesync.settled()")
        st = page.evaluate("window.kinesync.state()")
        assert not st["past_end"] and page.evaluate("window.kinesync.drawn('A')")
        page.evaluate(f"window.kinesync.setFrame({n - 1})")
        page.evaluate("window.kinesync.settled()")
        st = page.evaluate("window.kinesync.state()")
        assert st["past_end"] and all(p["source_frame"] is None for p in st["performers"])
        assert "past the end of the edit" in page.inner_text("#segment")
        assert not any(page.evaluate(f"window.kinesync.drawn('{q}')") for q in ("A", "B"))
        page.evaluate("window.kinesync.toggleBefore()")
        page.evaluate("window.kinesync.settled()")
        assert not page.evaluate("window.kinesync.state().past_end")
        assert page.evaluate("window.kinesync.drawn('A')")
        page.evaluate("window.kinesync.toggleBefore()")
        page.evaluate(f"window.kinesync.setFrame({f})")

        # play / pause at 2x, camera presets
        page.select_option("#speed", "2")
        page.click("#play")
        page.wait_for_function(f"window.kinesync.frame > {f + 5}", timeout=10_000)
        page.click("#play")
        for cam in ("#cam-top", "#cam-side", "#cam-follow"):
            page.click(cam)
        assert page.evaluate("window.kinesync.errors") == []
        assert logs == []
        page.close()
    finally:
        stop()

    img = mpimg.imread(str(shot))
    assert img[..., :3].var() > 1e-3
    canvas = img[:700, :1000]  # the 3D view, without the side panel
    assert canvas[..., :3].reshape(-1, 3).std(axis=0).max() > 0.02
    for colour in PALETTE[:2]:
        assert _colour_pixels(canvas, colour) > 150, colour
    keep = os.environ.get("KINESYNC_VIEWER_SHOTS")  # a folder to keep the screenshots in
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(keep) / "viewer_after.png")
        shutil.copy(tmp_path / "before.png", Path(keep) / "viewer_before.png")


@pytest.mark.browser
def test_exported_html_renders_from_file(browser, demo_root, tmp_path):
    import matplotlib.image as mpimg

    out = export_html(demo_root, tmp_path / "scene.html")
    page, logs = _open(browser, out.as_uri())
    assert [p["name"] for p in page.evaluate("window.kinesync.state()")["performers"]] == ["A", "B"]
    page.evaluate("window.kinesync.setFrame(120)")
    page.screenshot(path=str(tmp_path / "export.png"))
    assert logs == [] and page.evaluate("window.kinesync.errors") == []
    # the unedited view draws the edited frames moved (before_from_after), without errors
    assert page.evaluate("window.kinesync.toggleBefore()") == "before"
    page.wait_for_timeout(300)
    assert logs == [] and page.evaluate("window.kinesync.errors") == []
    page.close()
    img = mpimg.imread(str(tmp_path / "export.png"))[:700, :1000]
    for colour in PALETTE[:2]:
        assert _colour_pixels(img, colour) > 150, colour


@pytest.mark.browser
def test_mesh_page_and_missing_frame_banner(browser, mesh_result, tmp_path):
    import matplotlib.image as mpimg

    url, stop = start_server(mesh_result)
    try:
        page, logs = _open(browser, url)
        assert page.evaluate("window.kinesync.errors") == []
        _assert_whole_in_view(page)
        page.evaluate("window.kinesync.setFrame(2)")
        page.wait_for_timeout(300)
        page.screenshot(path=str(tmp_path / "mesh.png"))
        if os.environ.get("KINESYNC_VIEWER_SHOTS"):
            shutil.copy(tmp_path / "mesh.png", Path(os.environ["KINESYNC_VIEWER_SHOTS"]))
        img = mpimg.imread(str(tmp_path / "mesh.png"))[:700, :1000]
        green = img[..., 1] - np.maximum(img[..., 0], img[..., 2])
        assert (green > 0.25).sum() > 200  # the vertex-coloured cube is drawn
        assert _src(page, "M") == 1.0
        (mesh_result / "M" / "frame_00004.obj").unlink()
        page.evaluate("window.kinesync.setFrame(8)")
        page.wait_for_function("window.kinesync.errors.length > 0", timeout=10_000)
        assert page.is_visible("#banner")
        assert "frame_00004.obj" in page.inner_text("#banner")
        page.close()
    finally:
        stop()


# ----------------------------------------------------------------------------- frame budget
@pytest.fixture
def tiny_budget(monkeypatch):
    from kinesync.viewer import scene_data

    monkeypatch.setattr(scene_data, "INLINE_FLOATS", 3000)
    monkeypatch.setattr(scene_data, "CHUNK_FLOATS", 1500)


def test_over_budget_is_streamed_by_the_server(demo_root, tiny_budget):
    d = load_scene_data(demo_root)
    a = d["performers"][0]["skeleton"]["after"]
    assert a["chunked"] and a["data"] is None and a["chunk_frames"] == 1500 // (a["joints"] * 3)
    take = read_bvh(demo_root / "A.bvh", metres_per_unit=0.01)
    url, stop = start_server(demo_root)
    try:
        code, body = _get(url + "api/pos/A/after/3")
        cf = a["chunk_frames"]
        got = np.frombuffer(body, "<f4").reshape(-1, a["joints"], 3)
        assert code == 200
        np.testing.assert_allclose(got, take.positions[3 * cf : 4 * cf], atol=1e-5)
    finally:
        stop()


def test_over_budget_export_is_decimated(demo_root, tiny_budget, tmp_path):
    data = read_export(export_html(demo_root, tmp_path / "s.html"))
    a = data["performers"][0]["skeleton"]["after"]
    assert a["stride"] > 1 and not a["chunked"]
    assert len(_f32(a["data"])) <= 3000


@pytest.mark.browser
def test_page_streams_chunks(browser, demo_root, tiny_budget):
    url, stop = start_server(demo_root)
    try:
        page, logs = _open(browser, url)
        page.evaluate("window.kinesync.setFrame(200)")
        page.wait_for_timeout(500)
        assert page.evaluate("window.kinesync.errors") == [] and logs == []
        assert page.evaluate("window.kinesync.state().frame") == 200
    finally:
        stop()


def test_ply_mesh_payload(tmp_path):
    from plyfile import PlyData, PlyElement

    v = np.array(
        [
            (0, 0, 0, 255, 0, 0),
            (100, 0, 0, 0, 255, 0),
            (0, 100, 0, 0, 0, 255),
            (0, 0, 100, 9, 9, 9),
        ],
        dtype=[
            ("x", "f4"),
            ("y", "f4"),
            ("z", "f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
        ],
    )
    f = np.array([([0, 1, 2, 3],)], dtype=[("vertex_indices", "i4", (4,))])
    path = tmp_path / "q.ply"
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")], text=True).write(
        str(path)
    )
    body = mesh_payload(path, "ply", 0.01, [1.0, 0.0, 0.0], "y")
    pos, col, faces = decode(body)
    assert (len(pos), len(faces), col is not None) == (4, 2, True)  # quad fanned: 2 triangles
    np.testing.assert_allclose(pos[1], [2.0, 0.0, 0.0], atol=1e-4)
    assert list(col[0]) == [255, 0, 0]
    with pytest.raises(FileNotFoundError):
        mesh_payload(tmp_path / "gone.ply", "ply", 1.0, [0, 0, 0], "y")


def test_export_reports_progress(mesh_result, tmp_path):
    """The export of a mesh scene says how far it is (the CLI shows a bar)."""
    calls: list[tuple[str, int, int]] = []
    export_html(mesh_result, tmp_path / "m.html", progress=lambda *a: calls.append(a))
    assert calls and all(0 <= i <= n for _, i, n in calls)
    assert calls[-1][1] == calls[-1][2] > 0 and "M" in calls[-1][0]
    assert [i for _, i, _ in calls] == sorted(i for _, i, _ in calls)


def test_view_export_cli_passes_progress(mesh_result, tmp_path, monkeypatch):
    from kinesync import viewer
    from kinesync.cli import main

    seen = {}

    def fake(result, out, progress=None, force=False):
        seen["progress"] = progress
        progress("mesh frames of M", 1, 1)
        return out

    monkeypatch.setattr(viewer, "export_html", fake)
    assert main(["view", str(mesh_result), "--export", str(tmp_path / "x.html")]) == 0
    assert callable(seen["progress"])


def test_scene_bounds_hold_every_joint(demo_root):
    d = load_scene_data(demo_root)
    lo, hi = np.asarray(d["bounds"]["min"]), np.asarray(d["bounds"]["max"])
    for p in d["performers"]:
        for mode in ("after", "before"):
            e = p["skeleton"][mode]
            pos = _f32(e["data"]).reshape(-1, 3)
            assert (pos >= lo - 1e-6).all() and (pos <= hi + 1e-6).all()
    assert lo[1] <= d["floor_y"] + 1e-9


@pytest.mark.parametrize("nv", [10, 70_000])
def test_delta_faces_round_trip(nv):
    from kinesync.viewer.meshframe import delta_faces, face_bytes, undelta_faces

    rng = np.random.default_rng(nv)
    faces = rng.integers(0, nv, size=(33, 3))
    assert undelta_faces(delta_faces(faces, nv), nv)[:faces.size * (2 if nv < 65536 else 4)] \
        == face_bytes(faces, nv)[:faces.size * (2 if nv < 65536 else 4)]


def test_kmf1_round_trip_within_a_quantisation_step():
    from kinesync.viewer.meshframe import decode, encode

    rng = np.random.default_rng(3)
    v = rng.normal(size=(500, 3)) * [0.3, 0.9, 0.2] + [1.0, 0.9, -2.0]
    faces = rng.integers(0, 500, size=(900, 3))
    col = rng.integers(0, 256, size=(500, 3)).astype(np.uint8)
    got_v, got_c, got_f = decode(encode(v, col, faces))
    step = (v.max(axis=0) - v.min(axis=0)) / 65535
    assert (np.abs(got_v - v) <= step / 2 + 1e-6 * np.abs(v).max()).all()
    np.testing.assert_array_equal(got_c, col)
    np.testing.assert_array_equal(got_f, faces)
