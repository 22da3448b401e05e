"""A 3D Gaussian splat performer composed beside a skeleton: the edit turns its Gaussians,
the USD stage holds them as a splat particle field, and the viewer draws them with Spark."""

from __future__ import annotations

import base64
import json
import re
import urllib.request
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinesync.geometry import yaw_matrix
from kinesync.io.ply import read_ply_header
from kinesync.result_folder import read_result
from kinesync.tools.splat import splat_sequence_of_meshes
from kinesync.viewer import start_server
from kinesync.viewer.frames import decode_splat_head


def _rows(path: Path) -> np.ndarray:
    h = read_ply_header(path)
    v = h.element("vertex")
    assert v is not None
    return np.fromfile(path, dtype=v.row_dtype("<"), offset=h.size, count=v.count)


def _splat_pixels(png: Path) -> int:
    """Pixels of the view (left of the side panel) in the splats' bright palette colours,
    apart from the two performers' own colours (A's bones, B's ring and path)."""
    import matplotlib.image as mpimg

    from kinesync.style import PERFORMER_COLOURS

    img = mpimg.imread(str(png))[..., :3] * 255.0
    img = img[:, : int(img.shape[1] * 0.7)]
    vivid = (img.max(axis=-1) - img.min(axis=-1)) > 90
    for hexc in PERFORMER_COLOURS[:2]:
        rgb = np.array([int(hexc[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)
        vivid &= np.linalg.norm(img - rgb, axis=-1) > 60
    return int(vivid.sum())


@pytest.fixture(scope="module")
def splat_result(demo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo with B as a splat performer (its meshes made into 3D Gaussian splats, no
    skeleton), edited: the result folder."""
    from kinesync.cli import main

    root = tmp_path_factory.mktemp("splat")
    src = demo_session / "input"
    meshes = sorted((src / "B_mesh").glob("frame_*.ply"))
    splat_sequence_of_meshes(meshes, root / "B_splat", per_frame=600, degree=3)
    for name in ("A.bvh", "A.wav", "B.wav"):   # the takes' sounds go with them
        (root / name).write_bytes((src / name).read_bytes())
    fps = 1.0 / float(re.search(r"Frame Time:\s*(\S+)", (src / "B.bvh").read_text())[1])
    text = (src / "scene.toml").read_text()
    text = text.replace('bvh = "B.bvh"\nmesh = "B_mesh/frame_%05d.ply"',
                        f'mesh = "B_splat/splat_%05d.ply"\nfps = {fps}\nsplat = true')
    text = text[: text.index("[evaluation]")].replace("offset = [0.8, 0.0, 0.05]",
                                                      "offset = [0.9, 0.0, 0.05]")
    assert "splat = true" in text
    (root / "scene.toml").write_text(text)
    assert main(["edit", str(root / "scene.toml"), "--out", str(root / "result")]) == 0
    return root / "result"


def test_edit_turns_each_gaussian(splat_result: Path) -> None:
    res = read_result(splat_result)
    tl = next(p.mesh for p in res.performers if p.name == "B")
    assert tl is not None and abs(tl.yaw_deg) > 1.0   # the orientation fit turned B
    s, out = next(iter(sorted(tl.file_of.items())))
    a, b = _rows(Path(tl.sources[s])), _rows(out)
    yaw = np.radians(tl.yaw_deg)
    r = yaw_matrix(yaw, 1)
    q0 = np.stack([a[f"rot_{i}"] for i in range(4)], 1).astype(np.float64)
    q1 = np.stack([b[f"rot_{i}"] for i in range(4)], 1).astype(np.float64)
    want = (Rotation.from_matrix(r) * Rotation.from_quat(np.roll(q0, -1, 1))).as_matrix()
    np.testing.assert_allclose(Rotation.from_quat(np.roll(q1, -1, 1)).as_matrix(), want,
                               atol=1e-5)
    assert a["f_rest_1"].tobytes() != b["f_rest_1"].tobytes()  # f_rest_0 (along y) stays
    assert a["opacity"].tobytes() == b["opacity"].tobytes()
    rep = json.loads((splat_result / "report.json").read_text())
    assert {p["name"]: p["label"] for p in rep["performers"]} == {
        "A": "skeleton", "B": "3D Gaussian splats"}


def test_usd_stage_holds_a_splat_field(splat_result: Path, tmp_path: Path) -> None:
    from pxr import Usd, UsdVol

    from kinesync.export.usd import export_usd

    out = tmp_path / "scene.usda"
    export_usd(splat_result, out)
    stage = Usd.Stage.Open(str(out))
    field = UsdVol.ParticleField3DGaussianSplat(stage.GetPrimAtPath("/World/B/B"))
    assert field
    t = float(stage.GetStartTimeCode())
    pos = np.asarray(field.GetPositionsAttr().Get(t))
    sh = np.asarray(field.GetRadianceSphericalHarmonicsCoefficientsAttr().Get(t))
    op = np.asarray(field.GetOpacitiesAttr().Get(t))
    assert field.GetRadianceSphericalHarmonicsDegreeAttr().Get() == 3
    assert len(pos) > 500 and sh.shape == (16 * len(pos), 3) and ((op > 0) & (op < 1)).all()
    assert len(field.GetOrientationsAttr().Get(t)) == len(pos)


def test_usd_splat_field_from_memory_equals_the_folders(splat_result: Path,
                                                       tmp_path: Path) -> None:
    """The stage of the composition in memory (``edit --usd``: each source splat frame
    turned and moved as the splat writer does, orientations and SH coefficients turned too)
    is the stage of the folder's rewritten frames."""
    from pxr import Usd, UsdVol

    from kinesync import compose, load_scene
    from kinesync.composition import Composition
    from kinesync.export.usd import export_usd
    from kinesync.sound import attach

    result = attach(compose(load_scene(splat_result.parent / "scene.toml")))
    mem, disk = tmp_path / "mem.usdc", tmp_path / "disk.usdc"
    export_usd(Composition.of_result(result, folder=splat_result), mem, chunk_frames=0)
    export_usd(splat_result, disk, chunk_frames=0)
    a, b = Usd.Stage.Open(str(mem)), Usd.Stage.Open(str(disk))
    fa = UsdVol.ParticleField3DGaussianSplat(a.GetPrimAtPath("/World/B/B"))
    fb = UsdVol.ParticleField3DGaussianSplat(b.GetPrimAtPath("/World/B/B"))
    assert fa.GetRadianceSphericalHarmonicsDegreeAttr().Get() == 3
    for g in ("GetPositionsAttr", "GetOrientationsAttr", "GetScalesAttr", "GetOpacitiesAttr",
              "GetRadianceSphericalHarmonicsCoefficientsAttr", "GetExtentAttr"):
        ta, tb = getattr(fa, g)(), getattr(fb, g)()
        assert ta.GetTimeSamples() == tb.GetTimeSamples(), g
        for t in ta.GetTimeSamples()[::5]:
            x, y = np.asarray(ta.Get(t), dtype=float), np.asarray(tb.Get(t), dtype=float)
            assert x.shape == y.shape and np.abs(x - y).max() < 1e-5, (g, t)


def test_usd_splat_field_in_value_clips_equals_one_layer(splat_result: Path,
                                                         tmp_path: Path) -> None:
    """A splat performer longer than a chunk goes into value clips as a Mesh does (the
    root layer holds no splat data); every attribute at every output frame is the one-layer
    stage's, and each shown frame is its rewritten PLY."""
    from pxr import Usd, UsdVol

    from kinesync.export.usd import export_usd

    clipped, single = tmp_path / "clipped.usdc", tmp_path / "single.usdc"
    export_usd(splat_result, clipped, chunk_frames=40)
    export_usd(splat_result, single, chunk_frames=0)
    assert not (tmp_path / "single_usdc_clips").exists()
    layers = sorted((tmp_path / "clipped_usdc_clips").glob("B_*.usdc"))
    a, b = Usd.Stage.Open(str(clipped)), Usd.Stage.Open(str(single))
    end = int(a.GetEndTimeCode())
    assert len(layers) == -(-(end + 1) // 40) > 1
    assert clipped.stat().st_size < single.stat().st_size / 10
    fa = UsdVol.ParticleField3DGaussianSplat(a.GetPrimAtPath("/World/B/B"))
    fb = UsdVol.ParticleField3DGaussianSplat(b.GetPrimAtPath("/World/B/B"))
    assert Usd.ClipsAPI(fa.GetPrim()).GetClipAssetPaths()
    getters = ("GetPositionsAttr", "GetOrientationsAttr", "GetScalesAttr",
               "GetOpacitiesAttr", "GetRadianceSphericalHarmonicsCoefficientsAttr")
    for t in [*range(0, end + 1, 7), 39, 40, 79, 80, end]:
        for g in getters:
            va, vb = (np.asarray(getattr(f, g)().Get(float(t))) for f in (fa, fb))
            assert va.shape == vb.shape and len(va) > 500, (t, g)
            # equal, but USD may hold a clip's last value through a lerp (1e-7 off)
            np.testing.assert_allclose(va, vb, rtol=0, atol=1e-6, err_msg=f"{t} {g}")
    res = read_result(splat_result)
    tl = next(q.mesh for q in res.performers if q.name == "B")
    assert tl is not None
    t = int(np.flatnonzero(tl.after >= 0)[-1])
    ply = tl.file_of[int(tl.after[t])]
    h = read_ply_header(ply)
    rows = np.frombuffer(ply.read_bytes()[h.size:], np.dtype([(q.name, "<f4")
                         for q in h.element("vertex").properties]))
    pos = np.stack([rows[k] for k in "xyz"], 1) * tl.metres_per_unit
    assert np.abs(np.asarray(fa.GetPositionsAttr().Get(float(t))) - pos).max() < 1e-6


def test_splat_route_serves_the_frame_and_its_matrix(splat_result: Path) -> None:
    url, stop = start_server(splat_result)
    try:
        res = read_result(splat_result)
        tl = next(p.mesh for p in res.performers if p.name == "B")
        assert tl is not None
        s, out = next(iter(sorted(tl.file_of.items())))
        with urllib.request.urlopen(f"{url}api/splat/B/after/{s}") as r:
            body = r.read()
        head, ply = decode_splat_head(body)
        assert ply == out.read_bytes()
        m = np.asarray(head["matrix"]).reshape(4, 4).T
        np.testing.assert_allclose(m[:3, :3], np.eye(3) * tl.metres_per_unit, atol=1e-12)
        with urllib.request.urlopen(f"{url}api/scene") as r:
            data = json.loads(r.read())
        b = next(p for p in data["performers"] if p["name"] == "B")
        assert b["mesh"]["splat"] is True
        a = next(p for p in data["performers"] if p["name"] == "A")
        assert a["mesh"] is None
    finally:
        stop()


def test_the_page_follows_the_scenes_word_on_splats(splat_result: Path, tmp_path: Path) -> None:
    """``splat = false`` (3DGS files drawn as plain point clouds) holds on every page: the
    mesh timeline records the take's word, the view of the folder, the USD export and the
    in-memory view (the studio's compose) follow it; a folder whose timeline does not say
    is recognised from its frames."""
    import shutil

    from kinesync.compose import compose
    from kinesync.composition import Composition
    from kinesync.scene import load_scene
    from kinesync.viewer.scene_data import load_view, view_of

    def splat_of(data: dict) -> bool:
        return next(p for p in data["performers"] if p["name"] == "B")["mesh"]["splat"]

    assert json.loads((splat_result / "B" / "timeline.json").read_text())["splat"] is True
    folder = tmp_path / "result"
    shutil.copytree(splat_result, folder)
    tl = folder / "B" / "timeline.json"
    doc = json.loads(tl.read_text())
    for word, seen in ((False, False), (None, True)):
        if word is None:
            del doc["splat"]
        else:
            doc["splat"] = word
        tl.write_text(json.dumps(doc))
        assert splat_of(load_view(folder)[0]) is seen
        mesh = next(q.mesh for q in read_result(folder).performers if q.name == "B")
        assert mesh is not None and mesh.is_splat() is seen   # the USD stage's test
    from kinesync.errors import InputError

    tl.write_text(json.dumps({**doc, "splat": "yes"}))
    with pytest.raises(InputError, match="splat: .*must be of type boolean or null, not 'yes'"):
        load_view(folder)
    scene = splat_result.parent / "scene.toml"
    plain = tmp_path / "scene.toml"
    plain.write_text(scene.read_text().replace("splat = true", "splat = false"))
    (tmp_path / "B_splat").symlink_to(splat_result.parent / "B_splat")
    for name in ("A.bvh", "A.wav", "B.wav"):
        (tmp_path / name).symlink_to(splat_result.parent / name)
    assert splat_of(view_of(Composition.of_result(compose(load_scene(plain))))[0]) is False
    assert splat_of(view_of(Composition.of_result(compose(load_scene(scene))))[0]) is True


@pytest.mark.browser
def test_viewer_draws_the_splat_performer_beside_the_skeleton(browser, splat_result: Path,
                                                              tmp_path: Path) -> None:
    url, stop = start_server(splat_result)
    try:
        page = browser.new_page(viewport={"width": 960, "height": 640})
        logs: list[str] = []
        page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
        page.goto(url)
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
        f = 40
        page.evaluate(f"window.kinesync.setFrame({f})")
        page.wait_for_function("window.kinesync.splats && window.kinesync.splats['B-after']",
                               timeout=60_000)
        got = page.evaluate("window.kinesync.splats['B-after']")
        assert got["splats"] > 500
        st = page.evaluate("window.kinesync.state()")
        assert [p["name"] for p in st["performers"]] == ["A", "B"]
        page.wait_for_timeout(500)
        shot = tmp_path / "after.png"
        page.screenshot(path=str(shot))
        assert _splat_pixels(shot) > 300   # Spark drew the Gaussians (in the bones' colours)
        assert page.evaluate("window.kinesync.toggleBefore()") == "before"
        page.wait_for_function("window.kinesync.splats['B-before']", timeout=60_000)
        assert page.evaluate("window.kinesync.errors") == [] and logs == []
    finally:
        stop()


@pytest.mark.browser
def test_a_shown_splat_frame_is_drawn_again_while_its_sort_settles(browser,
                                                                  splat_result: Path) -> None:
    """Spark shows a sort's order on a later render, and a sort of many splats on a slow
    machine takes seconds: after a splat frame is shown the page draws again for a few
    seconds with nothing else asking (past 1 s), then rests (an idle page draws nothing)."""
    url, stop = start_server(splat_result)
    try:
        page = browser.new_page(viewport={"width": 640, "height": 480})
        page.goto(url)
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
        page.wait_for_function("window.kinesync.splats && window.kinesync.splats['B-after']",
                               timeout=60_000)
        page.wait_for_timeout(1200)
        at_1s = page.evaluate("window.kinesync.renders")
        page.wait_for_timeout(1500)
        assert page.evaluate("window.kinesync.renders") > at_1s      # still settling
        page.wait_for_timeout(4000)
        rest = page.evaluate("window.kinesync.renders")
        page.wait_for_timeout(1500)
        assert page.evaluate("window.kinesync.renders") == rest      # then at rest
    finally:
        stop()


def _until(page, expr: str, timeout_s: float = 60.0) -> bool:
    """Poll ``expr`` in the page (the studio's CSP allows no eval, which Playwright's
    wait_for_function needs; its evaluate does not)."""
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if page.evaluate(expr):
            return True
        time.sleep(0.2)
    return False


def _studio_page(browser, url: str):
    """The studio at ``url``, ready, and the list its page errors and policy violations
    go to."""
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    logs: list[str] = []
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.on("console", lambda m: logs.append(m.text) if "Content Security" in m.text
            else None)
    page.goto(url)
    assert _until(page, "window.studio && window.studio.ready")
    return page, logs


@pytest.mark.browser
def test_studio_draws_the_composed_splat_performer(browser, splat_result: Path) -> None:
    """The studio under its own Content-Security-Policy (Spark's WebAssembly and sort
    worker allowed): after Compose, B's splats are drawn, after and before."""
    from kinesync.studio.server import start_server as start_studio

    url, stop, _ = start_studio(splat_result.parent / "scene.toml")
    try:
        page, logs = _studio_page(browser, url)
        page.locator("#compose").click()
        assert _until(page, "window.studio.composes === 1")
        assert _until(page, "!!(window.kinesync.splats && window.kinesync.splats['B-after'])")
        assert page.evaluate("window.kinesync.splats['B-after'].splats") > 500
        assert logs == []
    finally:
        stop()


@pytest.mark.browser
def test_studio_authoring_view_draws_the_splat_performer(browser, splat_result: Path,
                                                         tmp_path: Path) -> None:
    """Before any compose, the authoring view draws B (no skeleton) as Spark's splats at
    its current source frame, under the scene's place (turned and moved here); a later
    source frame is drawn too."""
    from kinesync.studio.server import start_server as start_studio

    text = (splat_result.parent / "scene.toml").read_text()
    old = "place = { yaw_deg = 0.0, translate = [0.0, 0.0, 0.0] }"
    assert text.count(old) == 1 and text.index(old) > text.index('name = "B"')
    i = text.index(old)
    placed = splat_result.parent / "scene_placed.toml"
    placed.write_text(text[:i] + "place = { yaw_deg = 35.0, translate = [0.5, 0.0, -0.4] }"
                      + text[i + len(old):])
    url, stop, _ = start_studio(placed)
    try:
        page, logs = _studio_page(browser, url)
        assert _until(page, "!!(window.kinesync.splats && window.kinesync.splats['B-source'])")
        got = page.evaluate("window.kinesync.splats['B-source']")
        assert got["frame"] == 0 and got["splats"] > 500
        assert page.evaluate("window.studio.meshShown('B')") is None   # no point cloud
        # under the scene's place: its root where the take's root track puts it
        want = page.evaluate("window.studio.shownRoot('B')")
        np.testing.assert_allclose([got["root"][0], got["root"][2]], [want[0], want[2]],
                                   atol=1e-3)
        page.wait_for_timeout(800)
        shot = tmp_path / "author.png"
        page.screenshot(path=str(shot))
        assert _splat_pixels(shot) > 300
        page.evaluate("window.studio.setFrame('B', 12)")
        assert _until(page, "window.kinesync.splats['B-source'].frame === 12")
        assert page.evaluate("window.kinesync.errors") == [] and logs == []
    finally:
        stop()


def _import_map(page: Path) -> dict[str, str]:
    m = re.search(r'<script type="importmap">(.*?)</script>', page.read_text(), re.S)
    assert m is not None
    return json.loads(m.group(1))["imports"]


def test_export_inlines_spark_only_for_a_splat_performer(demo_session: Path,
                                                         tmp_path: Path) -> None:
    """A scene without splats gets no Spark in its file (half a megabyte it never runs)."""
    from kinesync.viewer.server import export_html

    out = export_html(demo_session / "result", tmp_path / "mesh.html")
    imports = _import_map(out)
    assert "three" in imports and "@sparkjsdev/spark" not in imports


@pytest.mark.browser
def test_exported_page_draws_the_splat_performer(browser, splat_result: Path,
                                                 tmp_path: Path) -> None:
    """``view --export``: B's KSP1 frames and Spark are inlined; the file, opened from
    file:// with every network request refused, draws B's splats after and before."""
    from kinesync.viewer.server import export_html, read_export

    out = export_html(splat_result, tmp_path / "page.html")
    data = read_export(out)
    b = next(p for p in data["performers"] if p["name"] == "B")["mesh"]
    assert b["splat"] is True and b["inline"]["after"]
    k, b64 = next(iter(b["inline"]["after"].items()))
    head, ply = decode_splat_head(zlib.decompress(base64.b64decode(b64)))
    res = read_result(splat_result)
    tl = next(p.mesh for p in res.performers if p.name == "B")
    assert tl is not None and ply == tl.file_of[int(k)].read_bytes()
    assert "@sparkjsdev/spark" in _import_map(out)

    ctx = browser.new_context(viewport={"width": 960, "height": 640})
    asked: list[str] = []
    ctx.route(re.compile(r"^(https?|wss?|ftp):"), lambda r: (asked.append(r.request.url),
                                                             r.abort()))
    try:
        page = ctx.new_page()
        logs: list[str] = []
        page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
        page.goto(out.as_uri())
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
        page.evaluate("window.kinesync.setFrame(40)")
        page.wait_for_function("window.kinesync.splats && window.kinesync.splats['B-after']",
                               timeout=60_000)
        assert page.evaluate("window.kinesync.splats['B-after'].splats") > 500
        assert page.evaluate("window.kinesync.drawn('B')")
        assert "(3D Gaussian splats, 25 fps)" in page.locator("#legend").inner_text()
        page.wait_for_timeout(800)
        shot = tmp_path / "after.png"
        page.screenshot(path=str(shot))
        assert _splat_pixels(shot) > 300
        assert page.evaluate("window.kinesync.toggleBefore()") == "before"
        page.wait_for_function("window.kinesync.splats['B-before']", timeout=60_000)
        assert page.evaluate("window.kinesync.splats['B-before'].splats") > 500
        page.wait_for_timeout(800)
        page.screenshot(path=str(shot))
        assert _splat_pixels(shot) > 300
        assert page.evaluate("window.kinesync.errors") == [] and logs == [] and asked == []
        shown = page.evaluate("window.kinesync.splats")
    finally:
        ctx.close()
    # each frame lands where the live viewer puts it (a before frame the edit also shows is
    # held once, as the edited frame moved back)
    assert str(shown["B-before"]["frame"]) in b["before_from_after"]
    url, stop = start_server(splat_result)
    try:
        for mode in ("after", "before"):
            with urllib.request.urlopen(f"{url}api/splat/B/{mode}/{shown['B-' + mode]['frame']}"
                                        ) as r:
                live = decode_splat_head(r.read())[0]
            np.testing.assert_allclose(shown["B-" + mode]["root"], live["root"], atol=1e-4)
    finally:
        stop()


def test_page_policy_allows_spark_and_no_more() -> None:
    """The studio's CSP widens the base policy only by what Spark needs (each one removed,
    the studio's splat tests draw nothing): WebAssembly compile, not JavaScript eval; a
    blob: worker and no other; data: fetches beside the server's own."""
    from kinesync.web import PAGE_CSP

    policy = {d.split()[0]: set(d.split()[1:]) for d in PAGE_CSP.split(";") if d.strip()}
    assert policy["script-src"] == {"'self'", "'unsafe-inline'", "'wasm-unsafe-eval'"}
    assert policy["worker-src"] == {"blob:"}
    assert policy["connect-src"] == {"'self'", "data:"}
    assert policy["media-src"] == {"'self'", "blob:", "data:"}   # the sound's mix
    assert policy["default-src"] == {"'self'"}
