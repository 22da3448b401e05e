"""The view of a composition held in memory (the studio's compose) is the view of the result
folder that composition writes: the same timeline, paths and skeleton poses, and every
mesh frame the page asks for is the same points, although one comes from the rewritten
file and the other from the source file under the frame's rigid transform."""

from __future__ import annotations

import base64

import numpy as np
import pytest

from kinesync.composition import Composition
from kinesync.viewer.frames import Topologies, mesh_parts
from kinesync.viewer.meshframe import decode, with_faces
from kinesync.viewer.scene_data import load_view, view_of


def _floats(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f4")


@pytest.fixture(scope="module")
def both(demo_session, demo_composed):
    return view_of(Composition.of_result(demo_composed)), load_view(demo_session / "result")


def test_page_data_matches_the_written_folder(both):
    (mem, _), (disk, _) = both
    for key in ("up", "output_fps", "n_frames", "n_frames_mode", "names"):
        assert mem[key] == disk[key], key
    # timeline.csv holds 9 significant digits; memory holds the numbers themselves
    tm, td = mem["timeline"], disk["timeline"]
    assert tm["n"] == td["n"]
    assert tm["time_s"] == pytest.approx(td["time_s"], rel=1e-8, abs=1e-9)
    for name, frames in td["source_frame"].items():
        got = tm["source_frame"][name]
        assert [v is None for v in got] == [v is None for v in frames]
        assert [v for v in got if v is not None] == pytest.approx(
            [v for v in frames if v is not None], rel=1e-8, abs=1e-9)
    assert [s["index"] for s in mem["segments"]] == [s["index"] for s in disk["segments"]]
    assert [s["end_s"] for s in mem["segments"]] == pytest.approx(
        [s["end_s"] for s in disk["segments"]])
    assert [k["index"] for k in mem["events"]] == [k["index"] for k in disk["events"]]
    for pm, pd in zip(mem["performers"], disk["performers"], strict=True):
        assert pm["name"] == pd["name"] and pm["kind"] == pd["kind"]
        for mode in pd["paths"]:
            a, b = _floats(pm["paths"][mode]), _floats(pd["paths"][mode])
            assert a.shape == b.shape
            assert np.abs(a - b).max() < 1e-5, (pm["name"], mode)
        if pd["skeleton"] is not None:
            for mode in ("after", "before"):
                a = _floats(pm["skeleton"][mode]["data"])
                b = _floats(pd["skeleton"][mode]["data"])
                assert a.shape == b.shape
                # between source frames the BVH slerps each joint's rotation and memory
                # blends positions: apart by millimetres on a fast limb (a wrong turn or
                # shift would be decimetres); on whole frames they agree to the file's 1e-6
                assert np.abs(a - b).max() < 1e-2, (pm["name"], mode)
                assert np.median(np.abs(a - b)) < 1e-5, (pm["name"], mode)
        if pd["mesh"] is not None:
            for key in ("after", "before", "after_n", "n_sources", "format"):
                assert pm["mesh"][key] == pd["mesh"][key], key


def test_mesh_frames_from_sources_equal_the_rewritten_frames(both):
    (mem, am), (disk, ad) = both
    mesh = [p for p in disk["performers"] if p["mesh"] is not None]
    assert mesh, "the demo has a 3D-video performer"
    name = mesh[0]["name"]
    shown = sorted({s for s in mesh[0]["mesh"]["after"] if s is not None})
    for s in (shown[0], shown[len(shown) // 2], shown[-1]):
        got = []
        for arrays in (am, ad):
            bare, faces, tid = mesh_parts(arrays, name, "after", s, Topologies())
            got.append(decode(with_faces(bare, faces)))
        (va, ca, fa), (vb, cb, fb) = got
        assert np.array_equal(fa, fb)
        assert np.abs(va - vb).max() < 2e-3  # the page's quantised positions
        assert (ca is None) == (cb is None)


def test_page_places_source_frames_by_the_view_transform(both):
    """The view from memory carries each shown source frame's rigid transform, and the
    ``source`` frame under it (a turn about Y by ``yaw_deg``, then ``shift_m``: the page's
    matrix) is the rewritten frame of the folder; the folder's view has no transform (its
    files come placed)."""
    from kinesync.geometry import yaw_matrix

    (mem, am), (disk, ad) = both
    pm = next(p for p in mem["performers"] if p["mesh"] is not None)
    pd = next(p for p in disk["performers"] if p["name"] == pm["name"])
    assert "transform" not in pd["mesh"]
    tr = pm["mesh"]["transform"]
    shown = sorted({s for s in pm["mesh"]["after"] if s is not None})
    assert tr["frames"] == shown
    for k in (0, len(shown) // 2, len(shown) - 1):
        s = shown[k]
        src, _, _ = decode(with_faces(*mesh_parts(am, pm["name"], "source", s,
                                                  Topologies())[:2]))
        placed = src @ yaw_matrix(np.radians(tr["yaw_deg"][k]), 1).T + tr["shift_m"][k]
        bare, faces, _ = mesh_parts(ad, pm["name"], "after", s, Topologies())
        np.testing.assert_allclose(placed, decode(with_faces(bare, faces))[0], atol=2e-3)
