"""The studio on 3D video and on suggestions, through its HTTP API: compose reads no mesh
frame, the page gets each shown frame's rigid transform and the untransformed source frames
(cached across composes, streamed before any compose), accepting a suggestion fills in the
relation of the composed scene, and the edit history is the server's."""

from __future__ import annotations

import copy
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from kinesync.studio import start_server

from ..inputs import CMU_PAIR, true_relations
from .test_mesh_route import _cube_scene


@pytest.fixture
def cube_scene(tmp_path: Path) -> Path:
    """Two fixed-topology cube videos (test_mesh_route), B placed turned and shifted."""
    scene = _cube_scene(tmp_path)
    text = scene.read_text().replace(
        'name = "B"\n', 'name = "B"\nplace = { yaw_deg = 30.0, translate = [0.4, 0.0, 0.2] }\n')
    scene.write_text(text)
    return scene


def test_compose_reads_no_mesh_frame_once_warm(cube_scene, studio_client, monkeypatch):
    """A second compose reads no mesh file: what it sends does not grow with the capture."""
    import kinesync.io.mesh as mesh

    url, stop, _ = start_server(cube_scene)
    try:
        c = studio_client(url)
        assert c.call("POST", "/api/compose")[0] == 200
        calls: list[Path] = []
        real = mesh.read_mesh
        monkeypatch.setattr(mesh, "read_mesh", lambda p, *a, **k: calls.append(p) or real(
            p, *a, **k))
        st, body = c.call("POST", "/api/compose")
        assert st == 200 and calls == []
        tr = body["view"]["performers"][1]["mesh"]["transform"]
        assert tr["up"] == "y" and tr["frames"] == sorted(tr["frames"])
        assert len(tr["yaw_deg"]) == len(tr["shift_m"]) == len(tr["frames"])
    finally:
        stop()


def test_source_frames_are_placed_by_the_reported_transform(cube_scene, studio_client):
    """The source frame the page fetches, moved by the view's transform of that frame
    (turn about Y, then the shift, Y-up), is the frame the server placed before (the
    ``after`` route); the source bytes are the same after another compose, and stream
    before any compose."""
    from kinesync.geometry import yaw_matrix
    from kinesync.viewer.meshframe import decode

    url, stop, session = start_server(cube_scene)
    try:
        c = studio_client(url)
        st, src0 = c.call("GET", "/api/mesh/B/source/2")   # nothing composed yet
        assert st == 200, src0
        st, body = c.call("POST", "/api/compose")
        assert st == 200
        tr = body["view"]["performers"][1]["mesh"]["transform"]
        k = tr["frames"].index(2)
        v, _, _ = decode(src0)
        r = yaw_matrix(math.radians(tr["yaw_deg"][k]), 1)
        placed = v @ r.T + np.asarray(tr["shift_m"][k])
        after, _, _ = decode(c.call("GET", "/api/mesh/B/after/2")[1])
        np.testing.assert_allclose(placed, after, atol=1e-4)
        # B is turned: the transform is not the identity
        assert abs(tr["yaw_deg"][k]) > 1.0
        # the before view: one constant map, the scene's place
        assert tr["before"]["yaw_deg"] == pytest.approx(30.0)
        assert c.call("POST", "/api/compose")[0] == 200
        assert c.call("GET", "/api/mesh/B/source/2")[1] == src0
        st, err = c.call("GET", "/api/mesh/B/source/99")
        assert st == 404 and "source" in err["error"]
    finally:
        stop()


def test_takes_carry_the_place_of_a_3d_video(cube_scene, studio_client):
    """/api/takes gives a 3D-video performer its source frame count, whether its frames
    are 3D Gaussian splats, and the scene's place, which the authoring view draws its mesh
    under."""
    url, stop, _ = start_server(cube_scene)
    try:
        st, tj = studio_client(url).call("GET", "/api/takes")
        assert st == 200 and tj["topology_session"]
        a, b = tj["performers"]
        assert a["mesh"]["place"] == {"up": "y", "yaw_deg": 0.0, "shift_m": [0.0, 0.0, 0.0]}
        assert b["mesh"] == {"n_sources": 6, "format": "obj", "splat": False,
                             "place": {"up": "y", "yaw_deg": 30.0, "shift_m": [0.4, 0.0, 0.2]}}
    finally:
        stop()


def test_history_is_the_servers(handshake, studio_client):
    """Undo and redo step the server's history (so a reloaded page has it): accepted PUTs
    record, a refused one does not (undo after it returns to the scene held), undo holds
    the earlier scene, a new edit drops the redo steps."""
    url, stop, session = start_server(handshake)
    try:
        c = studio_client(url)
        st, sj = c.call("GET", "/api/scene")
        assert sj["history"] == {"pos": 0, "length": 1}
        s1 = copy.deepcopy(sj["scene"])
        s1["relations"][0]["offset"] = [0.5, 0.0, -1.0]
        assert c.call("PUT", "/api/scene", {"scene": s1})[1]["history"] == {"pos": 1,
                                                                             "length": 2}
        bad = copy.deepcopy(s1)
        bad["performers"][1]["keyframes"][1] = 999
        assert c.call("PUT", "/api/scene", {"scene": bad})[0] == 400
        assert c.call("GET", "/api/history")[1] == {"pos": 1, "length": 2}
        st, u = c.call("POST", "/api/undo")   # back from the refused edit: the scene held
        assert st == 200 and u["error"] is None and u["scene"] == s1
        assert u["history"] == {"pos": 1, "length": 2}
        st, u = c.call("POST", "/api/undo")
        assert u["scene"]["relations"][0]["offset"] == [0.05, 0.0, -1.0]
        assert session.data["relations"][0]["offset"] == [0.05, 0.0, -1.0]
        assert c.call("POST", "/api/undo")[1]["history"] == {"pos": 0, "length": 2}
        st, r = c.call("POST", "/api/redo")
        assert r["error"] is None and r["scene"] == s1 and session.data == s1
        st, r = c.call("POST", "/api/redo")   # at the end: nothing moves
        assert r["error"] is None and r["history"] == {"pos": 1, "length": 2}
        c.call("POST", "/api/undo")
        c.call("PUT", "/api/scene", {"scene": s1})
        assert c.call("GET", "/api/scene")[1]["history"] == {"pos": 1, "length": 2}
    finally:
        stop()


@pytest.fixture
def placed_handshake(data_dir, tmp_path, cmu_pair) -> Path:
    """The handshake of the issue: CMU 18_01 (A) and 19_01 (B), captured together, B placed
    at yaw 25° and shifted (1.5, 0.8) m, the true relations at five keyframes, the
    together-captured takes as the reference."""
    from kinesync.tools.scene_file import Performer, write_scene

    ta, tb = cmu_pair
    keys = [0, 80, 160, 230, 303]
    for n in ("18_01", "19_01"):
        shutil.copy(CMU_PAIR / f"{n}.bvh", tmp_path / f"{n}.bvh")
    return write_scene(
        tmp_path / "scene.toml",
        [Performer(name="A", bvh="18_01.bvh", units="cmu", keyframes=keys),
         Performer(name="B", bvh="19_01.bvh", units="cmu", keyframes=keys,
                   place={"yaw_deg": 25.0, "translate": [1.5, 0.0, 0.8]})],
        true_relations(ta.root, tb.root, keys), output_fps=120,
        evaluation={"reference": {"A": "18_01.bvh", "B": "19_01.bvh"}})


@pytest.mark.realdata
def test_accepting_a_suggestion_keeps_the_scene(placed_handshake, studio_client, cmu_pair):
    """Keyframes 3-5 deleted, the suggestion near "A 125, B 133" accepted as the scene
    stands (POST /api/relation: B - A of the composed scene at those frames) and composed:
    the relative error against the together-captured truth does not rise and no foot slide
    is added; the relation filled in is near the true one, unlike the raw B - A of the
    placed takes (which still holds B's place)."""
    ta, tb = cmu_pair
    url, stop, _ = start_server(placed_handshake)
    try:
        c = studio_client(url)
        scene = c.call("GET", "/api/scene")[1]["scene"]
        for p in scene["performers"]:
            p["keyframes"] = p["keyframes"][:2]
        scene["relations"] = [r for r in scene["relations"] if r["keyframe"] <= 2]
        assert c.call("PUT", "/api/scene", {"scene": scene})[0] == 200

        def measure() -> tuple[float, dict[str, float]]:
            st, body = c.call("POST", "/api/compose")
            assert st == 200, body
            m = body["report"]["metrics"]
            return (m["relative_error_cm"]["after_mean"],
                    {n: v["added_slide_cm"] for n, v in m["foot_skate"].items()})

        err0, slide0 = measure()
        pairs = c.call("GET", "/api/takes")[1]["suggestions"]["pairs"]
        sg = min(pairs, key=lambda q: abs(q["frames"]["A"] - 125) + abs(q["frames"]["B"] - 133))
        assert abs(sg["frames"]["A"] - 125) <= 3
        st, rel = c.call("POST", "/api/relation", {"frames": sg["frames"]})
        assert st == 200 and rel["source"] == "last compose"
        off = np.asarray(rel["offsets"][0]["offset"])
        assert rel["offsets"][0]["between"] == ["A", "B"] and off[1] == 0.0
        truth = tb.root[sg["frames"]["B"]] - ta.root[sg["frames"]["A"]]
        assert np.hypot(*(off - truth)[[0, 2]]) < 0.15
        assert np.hypot(*(np.asarray(sg["offset"]) - truth)[[0, 2]]) > 0.5  # the raw one
        for i, p in enumerate(scene["performers"]):
            p["keyframes"].insert(2, sg["frames"]["AB"[i]])
        scene["relations"].append({"keyframe": 3, "offset": off.tolist()})
        assert c.call("PUT", "/api/scene", {"scene": scene})[0] == 200
        err1, slide1 = measure()
        assert err1 <= err0 + 0.05
        for n in ("A", "B"):
            assert slide1[n] <= slide0[n] + 0.5
        st, e = c.call("POST", "/api/relation", {"frames": {"A": 10}})
        assert st == 400 and "'B'" in e["error"]
    finally:
        stop()


def test_relation_composes_when_nothing_was(cube_scene, studio_client):
    """With no compose yet, the relation comes from a compose of the held scene."""
    url, stop, session = start_server(cube_scene)
    try:
        st, rel = studio_client(url).call("POST", "/api/relation",
                                          {"frames": {"A": 5, "B": 5}})
        assert st == 200 and rel["source"] == "compose of the current scene"
        res = session.result
        pa, pb = res.performers
        want = (pb.take.root[5] + pb.after.displacement[5]) - (
            pa.take.root[5] + pa.after.displacement[5])
        want[1] = 0.0
        np.testing.assert_allclose(rel["offsets"][0]["offset"], want, atol=1e-6)
    finally:
        stop()


def test_relation_after_a_rename_composes_again(cube_scene, studio_client):
    """A last compose whose performers are not the held scene's any more is not used."""
    url, stop, _ = start_server(cube_scene)
    try:
        c = studio_client(url)
        assert c.call("POST", "/api/compose")[0] == 200
        scene = c.call("GET", "/api/scene")[1]["scene"]
        scene["performers"][1]["name"] = "Cubey"
        assert c.call("PUT", "/api/scene", {"scene": scene})[0] == 200
        st, rel = c.call("POST", "/api/relation", {"frames": {"A": 1, "Cubey": 1}})
        assert st == 200 and rel["source"] == "compose of the current scene"
        assert rel["offsets"][0]["between"] == ["A", "Cubey"]
    finally:
        stop()
