"""USD export: the stage read back with pxr equals the result folder.

The root joint's world position (a UsdSkel query) equals ``<name>_root.csv`` at output
frame t, the mesh points equal the rewritten frame ``timeline.json`` shows at t; USD's own
validators find no error; bad input gives exit 2 and leaves no file behind."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, UsdSkel, UsdValidation  # noqa: E402

from kinesync.cli import main  # noqa: E402
from kinesync.export.usd import read_frame  # noqa: E402
from kinesync.io.bvh import read_bvh  # noqa: E402
from kinesync.io.meshseq import read_vertices  # noqa: E402
from kinesync.tools.scene_file import Performer, relations_at, write_scene  # noqa: E402

from ..inputs import CMU_PAIR, true_relations  # noqa: E402


@pytest.fixture(scope="module")
def demo(demo_session, tmp_path_factory):
    """(the session's demo result folder, read only; its stage exported once)."""
    res = demo_session / "result"
    stage = tmp_path_factory.mktemp("usd-demo") / "scene.usdc"
    assert main(["export", str(res), "--usd", str(stage)]) == 0
    return res, stage


def _csv(path):
    return np.genfromtxt(path, delimiter=",", skip_header=1).reshape(-1, 5)


def _root_error(stage: Usd.Stage, prim: str, csv: np.ndarray, step: int = 1) -> float:
    """Largest distance (m) between the Skeleton's root joint in world space and the CSV,
    over the output frames (every ``step``-th) where the performer plays."""
    cache = UsdSkel.Cache()
    roots = [c for c in stage.GetPrimAtPath(f"/World/{prim}").GetChildren()
             if c.IsA(UsdSkel.Root)]
    assert len(roots) == 1, f"no SkelRoot for {prim}"
    root = UsdSkel.Root(roots[0])
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(
        f"{roots[0].GetPath()}/{prim}_skeleton")))
    frames = np.flatnonzero(np.isfinite(csv[:, 2]))[::step]
    assert frames.size > 10
    err = 0.0
    for t in frames.tolist():
        xf = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(t)))
        p = np.array(xf[0].ExtractTranslation())
        err = max(err, float(np.abs(p - csv[t, 2:]).max()))
    return err


def _mesh_error(stage: Usd.Stage, mesh_path: str, mesh_dir, step: int = 1) -> float:
    doc = json.loads((mesh_dir / "timeline.json").read_text())
    files = {f["source_frame"]: mesh_dir / f["file"] for f in doc["frames"]}
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(mesh_path))
    err = 0.0
    for o in doc["output"][::step]:
        t = o["output_frame"]
        frame = read_frame(files[o["source_frame"]])
        # the expected points come from the project's own vertex reader (not read_frame)
        want = read_vertices(files[o["source_frame"]])
        pts = np.array(mesh.GetPointsAttr().Get(t), dtype=float)
        assert pts.shape == want.shape, f"time code {t}"
        assert np.array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get(t)), frame.indices)
        assert np.array_equal(np.array(mesh.GetFaceVertexCountsAttr().Get(t)), frame.counts)
        err = max(err, float(np.abs(pts - want * doc["metres_per_unit"]).max()))
    return err


def _validation_errors(stage: Usd.Stage) -> list[str]:
    ctx = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error]


def test_demo_stage_metadata(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    rep = json.loads((res / "report.json").read_text())
    n_out = len(_csv(res / "A_root.csv"))
    assert stage.GetTimeCodesPerSecond() == rep["output_fps"] == 60
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == n_out - 1
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == "/World"
    # one prim per performer, named after it; B (skeleton + 3D video) has both
    assert [c.GetName() for c in stage.GetPrimAtPath("/World").GetChildren()
            if c.GetName() not in ("Guides", "Sound")] == ["A", "B"]
    assert stage.GetPrimAtPath("/World/A/A").IsA(UsdSkel.Root)
    assert [c.GetName() for c in stage.GetPrimAtPath("/World/A").GetChildren()] == ["A"]
    assert stage.GetPrimAtPath("/World/B/B_rig").IsA(UsdSkel.Root)
    assert stage.GetPrimAtPath("/World/B/B_mesh").IsA(UsdGeom.Mesh)


def _outliner(stage: Usd.Stage) -> list[str]:
    """The object names a DCC that merges an Xform with a single child into that child
    (Blender's USD importer) shows: materials, shaders, animations and guides are not
    objects; a SkelRoot, a Skeleton and a Mesh are."""
    from pxr import UsdShade

    def objects(prim) -> list:
        return [c for c in prim.GetChildren()
                if not (c.IsA(UsdShade.Material) or c.IsA(UsdShade.Shader)
                        or c.IsA(UsdSkel.Animation)
                        or c.GetName() in ("Looks", "Guides", "Sound"))]

    names: list[str] = []

    def walk(prim, depth: int) -> None:
        kids = objects(prim)
        if prim.IsA(UsdGeom.Xform) and len(kids) == 1:
            walk(kids[0], depth)   # merged into its child: the child's name shows
            return
        names.append("  " * depth + prim.GetName())
        for c in kids:
            walk(c, depth + 1)

    for c in objects(stage.GetPrimAtPath("/World")):
        walk(c, 0)
    return names


def test_each_performer_is_named_in_a_dcc_outliner(demo):
    """Read back as Blender does: A (a skeleton) shows as A (its armature A_skeleton
    under it), B (skeleton + 3D video) as B with B_rig and B_mesh under it; no Skel,
    Skeleton or Mesh, and every name unique."""
    from kinesync.export.usd import prim_paths

    _, path = demo
    stage = Usd.Stage.Open(str(path))
    tree = _outliner(stage)
    assert [n for n in tree if not n.startswith(" ")] == ["A", "B"]    # the top objects
    shown = [n.strip() for n in tree]
    assert {"A_skeleton", "B_rig", "B_mesh", "B_skeleton"} <= set(shown)
    assert not {"Skel", "Skeleton", "Mesh", "Anim"} & set(shown)
    assert len(shown) == len(set(shown))
    for prim, kinds in (("A", {"bvh": True, "mesh": False}), ("B", {"bvh": True, "mesh": True})):
        for key, p in prim_paths(prim, **kinds).items():
            assert stage.GetPrimAtPath(p), (key, p)


def test_demo_root_joint_follows_the_csv(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    for name in ("A", "B"):
        assert _root_error(stage, name, _csv(res / f"{name}_root.csv")) < 1e-3


def test_demo_skeleton_has_the_bvh_joints_and_rest_pose(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/World/A/A/A_skeleton"))
    take = read_bvh(res / "A.bvh", metres_per_unit=0.01)
    joints = [nd for nd in take.bvh.nodes if not nd.is_end_site()]
    tokens = list(skel.GetJointsAttr().Get())
    assert [t.split("/")[-1] for t in tokens] == [nd.name for nd in joints]
    assert tokens[1] == "Hips/LeftUpLeg"
    rest = skel.GetRestTransformsAttr().Get()
    for nd, m in zip(joints, rest, strict=True):
        assert np.array(m.ExtractTranslation()) == pytest.approx(nd.offset * 0.01, abs=1e-9)
    # joint world positions of a pose equal the BVH's own forward kinematics
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/World/A/A")),
                   Usd.PrimDefaultPredicate)
    q = cache.GetSkelQuery(skel)
    names = list(take.node_names)
    for t in (0, 100, 200):
        xf = q.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(t)))
        for j, nd in enumerate(joints):
            want = take.positions[t, names.index(nd.name)]
            assert np.array(xf[j].ExtractTranslation()) == pytest.approx(want, abs=1e-5)


def test_root_offset_is_not_added(demo, tmp_path):
    """A root OFFSET does not move the root (pybvh's reading, as the CSV was made)."""
    res, _ = demo
    copy = tmp_path / "result"
    shutil.copytree(res, copy)
    text = (copy / "A.bvh").read_text()
    head = "ROOT Hips\n{\n\tOFFSET 0.000000 0.000000 0.000000"
    assert head in text
    (copy / "A.bvh").write_text(text.replace(head, head.replace("0.000000 0.000000 0.000000",
                                                                "5.000000 2.000000 -3.000000")))
    usd = tmp_path / "s.usdc"
    assert main(["export", str(copy), "--usd", str(usd)]) == 0
    assert _root_error(Usd.Stage.Open(str(usd)), "A", _csv(copy / "A_root.csv")) < 1e-3


def test_demo_mesh_points_are_the_rewritten_frames(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    assert _mesh_error(stage, "/World/B/B_mesh", res / "B") < 1e-4


def test_demo_mesh_topology_colours_and_clips(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/B/B_mesh"))
    # the demo re-meshes every frame: topology is time-sampled
    assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() > 1
    colours = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor")
    assert colours.GetInterpolation() == UsdGeom.Tokens.vertex
    doc = json.loads((res / "B" / "timeline.json").read_text())
    o = doc["output"][150]
    import plyfile

    ply = plyfile.PlyData.read(str(res / "B" / f"frame_{o['source_frame']:05d}.ply"))
    rgb = np.column_stack([ply["vertex"][c] for c in ("red", "green", "blue")]) / 255.0
    assert np.array(colours.Get(o["output_frame"])) == pytest.approx(rgb, abs=1e-6)
    tris = np.stack(ply["face"]["vertex_indices"]).ravel()
    assert np.array(mesh.GetFaceVertexIndicesAttr().Get(o["output_frame"])).tolist() == \
        tris.tolist()
    # 282 output frames > 120: one value-clip layer per chunk, beside the stage
    clips = Usd.ClipsAPI(mesh.GetPrim()).GetClipAssetPaths()
    assert len(clips) == 3
    assert all((path.parent / c.path).is_file() for c in clips)
    from pxr import UsdShade

    mat, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    assert mat.GetPath() == "/World/B/Looks/Material"
    # the mesh is hidden after B's take has ended
    b = UsdGeom.Imageable(stage.GetPrimAtPath("/World/B"))
    last = doc["output"][-1]["output_frame"]
    assert b.ComputeVisibility(last) == UsdGeom.Tokens.inherited
    if last + 1 <= stage.GetEndTimeCode():
        assert b.ComputeVisibility(last + 1) == UsdGeom.Tokens.invisible


def test_demo_one_layer_equals_clips(demo, tmp_path):
    res, clipped = demo
    single = tmp_path / "single.usda"
    assert main(["export", str(res), "--usd", str(single), "--chunk-frames", "0"]) == 0
    assert not (tmp_path / "single_usda_clips").exists()
    a, b = Usd.Stage.Open(str(clipped)), Usd.Stage.Open(str(single))
    ma = UsdGeom.Mesh(a.GetPrimAtPath("/World/B/B_mesh"))
    mb = UsdGeom.Mesh(b.GetPrimAtPath("/World/B/B_mesh"))
    assert not Usd.ClipsAPI(mb.GetPrim()).GetClipAssetPaths()
    for t in range(0, int(a.GetEndTimeCode()), 13):
        assert np.array(ma.GetPointsAttr().Get(t)) == pytest.approx(
            np.array(mb.GetPointsAttr().Get(t)), abs=1e-6)  # .usda prints 9 digits
        assert np.array_equal(np.array(ma.GetFaceVertexIndicesAttr().Get(t)),
                              np.array(mb.GetFaceVertexIndicesAttr().Get(t)))
    assert _mesh_error(b, "/World/B/B_mesh", res / "B", step=5) < 1e-4


def test_each_performer_is_heard_at_its_root(demo):
    """/World/Sound/<performer>: a UsdMedia.SpatialAudio with the performer's retimed sound
    (the result's <name>.wav, resolved from the stage), spatial, from time code 0, at the
    root CSV's position frame by frame; together at gain 1 they are the mix."""
    from pxr import UsdMedia

    from kinesync.io.sound import read_sound

    res, path = demo
    stage = Usd.Stage.Open(str(path))
    assert [c.GetName() for c in stage.GetPrimAtPath("/World/Sound").GetChildren()] == ["A", "B"]
    mix = read_sound(res / "scene.wav")[0]
    total = np.zeros_like(mix)
    for name in ("A", "B"):
        a = UsdMedia.SpatialAudio(stage.GetPrimAtPath(f"/World/Sound/{name}"))
        assert a and a.GetAuralModeAttr().Get() == UsdMedia.Tokens.spatial
        assert a.GetPlaybackModeAttr().Get() == UsdMedia.Tokens.onceFromStart
        assert a.GetStartTimeAttr().Get() == 0 and a.GetGainAttr().Get() == 1.0
        file = a.GetFilePathAttr().Get()
        assert file.resolvedPath and Path(file.resolvedPath).samefile(res / f"{name}.wav")
        total += read_sound(res / f"{name}.wav")[0]
        csv = _csv(res / f"{name}_root.csv")
        last = int(np.flatnonzero(np.isfinite(csv[:, 2]))[-1])   # after it: held there
        for t in (0, 100, last):
            m = UsdGeom.Xformable(a).ComputeLocalToWorldTransform(Usd.TimeCode(t))
            np.testing.assert_allclose(np.array(m.ExtractTranslation()), csv[t, 2:], atol=1e-6)
    assert np.abs(total - mix).max() <= 2.0 / 32768          # the mix, to its rounding


def test_demo_events_and_relations(demo):
    res, path = demo
    stage = Usd.Stage.Open(str(path))
    rep = json.loads((res / "report.json").read_text())
    data = stage.GetRootLayer().customLayerData["kinesync"]
    markers = data["timeMarkers"]
    assert len(markers) == len(rep["events"])
    for k in rep["events"]:
        assert markers[f"event_{k['index']}"] == pytest.approx(k["time_s"] * 60)
    guides = stage.GetPrimAtPath("/World/Guides")
    assert UsdGeom.Imageable(guides).ComputePurpose() == UsdGeom.Tokens.guide
    lines = guides.GetChildren()
    assert len(lines) == len(rep["events"]) - 1
    k2 = rep["events"][1]
    line = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Guides/event_2_A_B"))
    p0, p1 = np.array(line.GetPointsAttr().Get())
    assert p0 == pytest.approx(k2["performers"]["A"]["root"], abs=1e-6)
    want = np.array(k2["relations"][0]["offset"])
    assert (p1 - p0)[[0, 2]] == pytest.approx(want[[0, 2]], abs=1e-6)
    # the composed B meets the relation there: the guide ends at B's root
    assert (p1 - p0)[[0, 2]] == pytest.approx(
        (np.array(k2["performers"]["B"]["root"]) - p0)[[0, 2]], abs=0.02)


def test_demo_passes_usd_validation(demo):
    _, path = demo
    assert _validation_errors(Usd.Stage.Open(str(path))) == []


def test_edit_writes_usd_in_the_same_run(demo, tmp_path):
    res, _ = demo
    scene = res.parent / "input" / "scene.toml"
    out, usd = tmp_path / "r", tmp_path / "s.usda"
    assert main(["edit", str(scene), "--out", str(out), "--usd", str(usd), "--no-report"]) == 0
    stage = Usd.Stage.Open(str(usd))
    assert _root_error(stage, "A", _csv(out / "A_root.csv"), step=9) < 1e-3
    assert usd.read_text().startswith("#usda")


def _stage_values(stage: Usd.Stage) -> dict[str, dict]:
    """Every attribute of every prim: its time samples (or its default value) as arrays,
    asset paths and tokens as text."""
    out: dict[str, dict] = {}
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            times = attr.GetTimeSamples() or [Usd.TimeCode.Default()]
            vals = {}
            for tc in times:
                v = attr.Get(tc)
                if v is None:
                    continue
                key = tc if isinstance(tc, float) else "default"
                try:
                    vals[key] = np.asarray(v, dtype=float)
                except (TypeError, ValueError):
                    vals[key] = str(v)
            out[str(attr.GetPath())] = vals
    return out


def test_edit_usd_from_memory_equals_export_of_the_folder(demo, tmp_path, monkeypatch):
    """``edit --usd`` writes the stage of the composition in memory (nothing of the folder
    is read back: the folder reader is not called); ``kinesync export`` of the folder it
    wrote gives the same stage: the same prims, attributes and time samples, values within
    1e-6 (float32 of numbers that passed through the BVH's and the frames' text)."""
    import kinesync.composition as composition
    import kinesync.result_folder as result_folder

    res, _ = demo
    scene = res.parent / "input" / "scene.toml"
    out, mem, disk = tmp_path / "r", tmp_path / "mem.usda", tmp_path / "disk.usda"

    def no_read(*_a, **_k):
        raise AssertionError("edit --usd read the result folder back")

    with monkeypatch.context() as m:
        m.setattr(composition, "read_result", no_read)
        m.setattr(result_folder, "read_result", no_read)
        assert main(["edit", str(scene), "--out", str(out), "--usd", str(mem),
                     "--no-report"]) == 0
    assert main(["export", str(out), "--usd", str(disk)]) == 0
    a, b = Usd.Stage.Open(str(mem)), Usd.Stage.Open(str(disk))
    assert [p.GetPath() for p in a.Traverse()] == [p.GetPath() for p in b.Traverse()]
    assert a.GetRootLayer().customLayerData == b.GetRootLayer().customLayerData
    va, vb = _stage_values(a), _stage_values(b)
    assert va.keys() == vb.keys()
    checked = 0
    for path, samples in va.items():
        assert samples.keys() == vb[path].keys(), path
        for tc, x in samples.items():
            y = vb[path][tc]
            if isinstance(x, str) or isinstance(y, str):
                assert x == y, (path, tc)
                continue
            assert x.shape == y.shape, (path, tc)
            assert x.size == 0 or np.abs(x - y).max() < 1e-6, (path, tc)
            checked += 1
    assert checked > 1000   # the animations and the 3D video are time sampled
    assert va["/World/B/B_mesh.points"] and va["/World/A/A/A_anim.rotations"]


# ------------------------------------------------------------------------------------------
# bad input: exit 2, one message, nothing written


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


def test_not_a_result_folder(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "report.json").write_text('{"hello": 1}')
    assert main(["export", str(tmp_path / "x"), "--usd", str(tmp_path / "s.usdc")]) == 2
    err = capsys.readouterr().err
    assert "not a kinesync result folder" in err and "Traceback" not in err
    assert main(["export", str(tmp_path / "nope"), "--usd", str(tmp_path / "s.usdc")]) == 2
    assert _leftovers(tmp_path) == ["x"]


def test_missing_frame_file(demo, tmp_path, capsys):
    res, _ = demo
    broken = tmp_path / "result"
    shutil.copytree(res, broken)
    (broken / "B" / "frame_00040.ply").unlink()
    out = tmp_path / "out"
    out.mkdir()
    assert main(["export", str(broken), "--usd", str(out / "s.usdc")]) == 2
    err = capsys.readouterr().err
    assert "frame_00040.ply" in err and "missing" in err  # the one reader checks every file
    assert _leftovers(out) == []


def test_bad_frame_leaves_nothing(demo, tmp_path, capsys):
    """A frame that fails while the stage is being written (after the first layers): exit 2
    naming it, and neither the stage, its clips nor a temporary file is left."""
    from kinesync.io.mesh import MeshData, read_mesh, write_mesh

    res, _ = demo
    broken = tmp_path / "result"
    shutil.copytree(res, broken)
    out = tmp_path / "out"
    out.mkdir()
    late = broken / "B" / "frame_00110.ply"
    late.write_bytes(late.read_bytes()[:300])  # truncated
    assert main(["export", str(broken), "--usd", str(out / "s.usdc")]) == 2
    err = capsys.readouterr().err
    assert "frame_00110.ply" in err and "Traceback" not in err
    assert _leftovers(out) == []
    # a frame without the colours the others have: named, nothing left
    shutil.copyfile(res / "B" / "frame_00110.ply", late)
    m = read_mesh(broken / "B" / "frame_00100.ply")
    write_mesh(broken / "B" / "frame_00100.ply", MeshData(m.positions, m.faces))
    assert main(["export", str(broken), "--usd", str(out / "s.usdc")]) == 2
    err = capsys.readouterr().err
    assert "frame_00100.ply" in err and "colours" in err
    assert _leftovers(out) == []


def test_python_api(demo, tmp_path):
    import kinesync

    res, _ = demo
    path = kinesync.export_usd(res, tmp_path / "api.usda", chunk_frames=0)
    assert path == tmp_path / "api.usda" and _leftovers(tmp_path) == ["api.usda"]
    with pytest.raises(kinesync.OutputError):
        kinesync.export_usd(res, tmp_path / "api.usda")
    with pytest.raises(kinesync.InputError):
        kinesync.export_usd(tmp_path, tmp_path / "x.usdc")
    with pytest.raises(kinesync.InputError, match="chunk-frames"):
        kinesync.export_usd(res, tmp_path / "x.usdc", chunk_frames=-1)
    assert _leftovers(tmp_path) == ["api.usda"]


def test_unwritable_target(demo, tmp_path, capsys):
    res, _ = demo
    (tmp_path / "file").write_text("")
    for target in (tmp_path / "file" / "s.usdc", tmp_path / "no" / "s.usdc", tmp_path,
                   tmp_path / "s.abc"):
        assert main(["export", str(res), "--usd", str(target)]) == 2
        err = capsys.readouterr().err
        assert "error:" in err and "Traceback" not in err
    assert _leftovers(tmp_path) == ["file"]
    # edit --usd refuses it before composing: no result folder either
    scene = res.parent / "input" / "scene.toml"
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"),
                 "--usd", str(tmp_path / "no" / "s.usdc")]) == 2
    assert _leftovers(tmp_path) == ["file"]


def test_existing_target_needs_force(demo, tmp_path, capsys):
    res, _ = demo
    target = tmp_path / "s.usdc"
    target.write_text("keep")
    assert main(["export", str(res), "--usd", str(target)]) == 2
    assert target.read_text() == "keep"
    assert main(["export", str(res), "--usd", str(target), "--force"]) == 0
    assert Usd.Stage.Open(str(target)).GetPrimAtPath("/World/A")


# ------------------------------------------------------------------------------------------
# a textured OBJ sequence (faceVarying UVs, a texture per material, fixed topology)


def _cube(n_frames: int, folder, dx: float):
    """A unit box sliding along x, textured OBJ frames sharing one .mtl and PNG."""
    import matplotlib.image

    folder.mkdir()
    img = np.zeros((4, 4, 3))
    img[..., 0] = 1.0
    matplotlib.image.imsave(folder / "skin.png", img)
    (folder / "box.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd skin.png\n")
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
             (1, 5, 7, 3)]
    for i in range(n_frames):
        v = corners * [0.4, 1.6, 0.3] + [dx + 0.02 * i, 0.0, 0.0]
        lines = ["# box", "mtllib box.mtl"] + [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
        lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "usemtl skin"]
        lines += ["f " + " ".join(f"{q + 1}/{k + 1}" for k, q in enumerate(face))
                  for face in quads]
        (folder / f"f_{i:03d}.obj").write_text("\n".join(lines) + "\n")


def test_textured_obj_sequence(tmp_path):
    _cube(40, tmp_path / "a", -1.0)
    _cube(40, tmp_path / "b", 1.0)
    scene = write_scene(tmp_path / "scene.toml",
                        [Performer(name=n, mesh=f"{d}/f_%03d.obj", fps=25, units="m",
                                   keyframes=[0, 39]) for n, d in (("left-box-1", "a"),
                                                                   ("B", "b"))],
                        relations_at([[1.5, 0.0, 0.0]]), output_fps=30)
    out, usd = tmp_path / "r", tmp_path / "box.usda"
    assert main(["edit", str(scene), "--out", str(out), "--usd", str(usd), "--no-report"]) == 0
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetPrimAtPath("/World/left_box_1").GetCustomDataByKey("kinesync:name") == \
        "left-box-1"
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/B/B"))
    assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0  # once: it repeats
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * 12  # read_mesh triangulates
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.vertex
    frame = read_frame(out / "B" / "f_007.obj")
    assert np.array(st.Get(7)) == pytest.approx(frame.uv)
    assert set(np.array(st.Get(7)).ravel().tolist()) == {0.0, 1.0}
    assert _mesh_error(stage, "/World/B/B", out / "B") < 1e-4
    assert _mesh_error(stage, "/World/left_box_1/left_box_1", out / "left-box-1") < 1e-4
    from pxr import UsdShade

    mat, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    tex = UsdShade.Shader(stage.GetPrimAtPath(mat.GetPath().AppendChild("Texture")))
    assert tex.GetIdAttr().Get() == "UsdUVTexture"
    asset = tex.GetInput("file").Get(0)
    assert (usd.parent / asset.path).resolve() == (out / "B" / "skin.png").resolve()
    assert _validation_errors(stage) == []
    # in value clips the repeated topology is also written once, in the root layer only
    clipped = tmp_path / "clipped.usdc"
    assert main(["export", str(out), "--usd", str(clipped), "--chunk-frames", "10"]) == 0
    stage = Usd.Stage.Open(str(clipped))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/B/B"))
    clips = Usd.ClipsAPI(mesh.GetPrim()).GetClipAssetPaths()
    assert len(clips) == -(-int(stage.GetEndTimeCode() + 1) // 10) > 2
    assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0
    for c in clips:
        layer = Sdf.Layer.FindOrOpen(str(tmp_path / c.path))
        assert layer.GetAttributeAtPath("/World/B/B.points")
        assert not layer.GetAttributeAtPath("/World/B/B.faceVertexIndices")
    assert _mesh_error(stage, "/World/B/B", out / "B") < 1e-4
    assert _validation_errors(stage) == []


# ------------------------------------------------------------------------------------------
# the real CMU pair


@pytest.mark.realdata
def test_cmu_pair(cmu_pair, tmp_path):
    a, b = cmu_pair
    keys = [0, 80, 160, 230, 303]
    scene = write_scene(
        tmp_path / "scene.toml",
        [Performer(name="A", bvh=CMU_PAIR / "18_01.bvh", units="cmu", keyframes=keys),
         Performer(name="B", bvh=CMU_PAIR / "19_01.bvh", units="cmu", keyframes=keys,
                   place={"yaw_deg": 25.0, "translate": [0.5, 0.0, -0.3]})],
        true_relations(a.root, b.root, keys), output_fps=50)
    out, usd = tmp_path / "r", tmp_path / "cmu.usdc"
    assert main(["edit", str(scene), "--out", str(out), "--usd", str(usd), "--no-report"]) == 0
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetTimeCodesPerSecond() == 50
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    for name in ("A", "B"):
        csv = _csv(out / f"{name}_root.csv")
        assert _root_error(stage, name, csv, step=3) < 1e-3
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/World/B/B/B_skeleton"))
    assert len(skel.GetJointsAttr().Get()) == 31
    assert _validation_errors(stage) == []


@pytest.mark.parametrize(("shown", "n_out"), [((0, 50), 200), ((130, 170), 200), ((0, 199), 200)])
def test_value_clips_hold_a_value_where_a_chunk_has_none(tmp_path, shown, n_out):
    """A performer shown only in part of the take: chunks without a sample get no clip
    layer, so every stage time reads what one layer gives (the value held before its first
    and after its last sample), never the manifest's empty default."""
    from kinesync.export.usd import _chunk_layers, _clip_metadata, _set_clips

    def build(chunk: int, name: str) -> Usd.Stage:
        path = tmp_path / f"{name}.usdc"
        clips_dir = tmp_path / f"{name}_clips"
        clips_dir.mkdir()
        stage = Usd.Stage.CreateNew(str(path))
        pts = UsdGeom.Points.Define(stage, "/P").CreatePointsAttr()
        a, b = shown

        def write(layer, c0: int, c1: int) -> None:
            for t in range(max(a, c0), min(b + 1, c1)):
                layer.SetTimeSample(pts.GetPath(), float(t), [(float(t), 0.0, 0.0)])

        layers = _chunk_layers(stage, {"points": pts.GetPath()}, n_out, chunk, clips_dir,
                               "P", write)
        clips: dict = {}
        files = _clip_metadata(pts.GetPrim().GetPath(), layers, n_out, clips_dir,
                               clips_dir.name, "P", clips)
        stage.GetRootLayer().Save()
        if clips:
            _set_clips(path, clips)
        assert len(files) == (0 if chunk == 0 else len(layers) + 1)
        return Usd.Stage.Open(str(path))

    one, clipped = build(0, "one"), build(40, "clipped")
    a, b = shown
    assert len([p for p in (tmp_path / "clipped_clips").glob("P_0*.usdc")]) == (
        b // 40 - a // 40 + 1)
    get = [UsdGeom.Points(s.GetPrimAtPath("/P")).GetPointsAttr() for s in (one, clipped)]
    for t in range(n_out):
        va, vb = (g.Get(float(t)) for g in get)
        assert vb is not None and np.asarray(va) == pytest.approx(np.asarray(vb)), t
        assert np.asarray(va)[0][0] == min(max(t, a), b)
