"""`kinesync evaluate` measures the result it is given: it recomputes the metrics and the
report only when the scene's settings, its inputs (SHA-256) and the preset are those that
report.json records; otherwise exit 2 and the folder is untouched."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from kinesync.cli import main
from kinesync.provenance import frame_digests, inputs
from kinesync.scene import load_scene
from kinesync.tools.scene_file import Performer, relations_at, write_scene


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def edited(demo):
    """The session demo's inputs (``demo``: this module's copy) edited once, --no-report."""
    res = demo / "edited"
    assert main(["edit", str(demo / "input" / "scene.toml"), "--out", str(res),
                 "--no-report"]) == 0
    return demo / "input", res


@pytest.fixture
def result(edited, tmp_path):
    """A private copy of the demo's inputs and of their edited result (evaluate does not
    depend on where the folders are: test_evaluate_the_same_scene_rewrites_the_report)."""
    inp, res = tmp_path / "input", tmp_path / "result"
    shutil.copytree(edited[0], inp)
    shutil.copytree(edited[1], res)
    return inp, res


def test_report_records_provenance(result):
    inp, res = result
    prov = json.loads((res / "report.json").read_text())["provenance"]
    assert prov["preset"] == "default"
    assert len(prov["settings_sha256"]) == 64
    a = prov["inputs"]["A"]["bvh"]
    assert a["sha256"] == hashlib.sha256((inp / "A.bvh").read_bytes()).hexdigest()
    assert prov["inputs"]["B"]["mesh"]["files"] > 0


def test_evaluate_the_same_scene_rewrites_the_report(result, capsys):
    inp, res = result
    before = json.loads((res / "report.json").read_text())
    # comments and the location of the scene file do not matter
    moved = inp / "copy.toml"
    moved.write_text("# a comment\n" + (inp / "scene.toml").read_text())
    assert main(["evaluate", str(moved), "--out", str(res), "--no-report"]) == 0
    after = json.loads((res / "report.json").read_text())
    assert after["provenance"] == before["provenance"]
    assert after["metrics"] == before["metrics"]       # the composition is deterministic


def test_evaluate_refuses_another_scene(result, capsys):
    inp, res = result
    text = (inp / "scene.toml").read_text()
    other = inp / "other.toml"
    other.write_text(text.replace("output_fps = 60", "output_fps = 50"))
    assert other.read_text() != text
    snap = _snapshot(res)
    assert main(["evaluate", str(other), "--out", str(res)]) == 2
    err = capsys.readouterr().err
    assert "settings" in err and "kinesync edit" in err
    # the key that differs and both values
    assert "output_fps: 60.0 in the result, 50.0 in the scene" in " ".join(err.split())
    assert _snapshot(res) == snap


def test_settings_difference_names_nested_keys():
    from kinesync.provenance import settings_difference

    old = {"timing": {"policy": "paper"}, "performers": [{"keyframes": [0, 10]},
                                                         {"keyframes": [0, 12]}]}
    new = {"timing": {"policy": "paper"}, "performers": [{"keyframes": [0, 10]},
                                                         {"keyframes": [0, 14]}]}
    assert settings_difference(old, new) == [
        "performers[2].keyframes: [0, 12] in the result, [0, 14] in the scene"]


def test_evaluate_refuses_another_preset(result, capsys):
    inp, res = result
    snap = _snapshot(res)
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res),
                 "--preset", "paper"]) == 2
    err = capsys.readouterr().err
    assert "preset" in err and "'default'" in err
    assert _snapshot(res) == snap


def test_evaluate_refuses_changed_inputs(result, capsys):
    inp, res = result
    bvh = inp / "A.bvh"
    bvh.write_text(bvh.read_text().replace("MOTION", "MOTION", 1) + "\n")
    snap = _snapshot(res)
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res)]) == 2
    err = capsys.readouterr().err
    assert "A.bvh" in err and "changed" in err
    assert _snapshot(res) == snap


def test_evaluate_refuses_a_result_without_provenance(result, capsys):
    inp, res = result
    rep = json.loads((res / "report.json").read_text())
    del rep["provenance"]
    (res / "report.json").write_text(json.dumps(rep))
    snap = _snapshot(res)
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res)]) == 2
    assert "kinesync edit" in capsys.readouterr().err
    assert _snapshot(res) == snap


def _frames(inp: Path) -> list[Path]:
    from kinesync.io.meshseq import resolve_sequence
    from kinesync.scene import load_scene

    scene = load_scene(inp / "scene.toml")
    spec = next(s for s in scene.performers if s.mesh is not None)
    return resolve_sequence(spec.mesh, scene.base_dir)


def _over_digests(frames, digest) -> str:
    h = hashlib.sha256()
    for p in frames:
        h.update(p.name.encode() + b"\0" + digest(p.read_bytes()).encode() + b"\n")
    return h.hexdigest()


def _blake3(data: bytes) -> str:
    import blake3

    return blake3.blake3(data).hexdigest()


def test_mesh_hash_is_over_frame_digests(result):
    """The mesh sequence's hash: SHA-256 over `name NUL blake3(frame) LF` in frame order
    (frames hash in parallel), recorded with the scheme's name."""
    inp, res = result
    mesh = json.loads((res / "report.json").read_text())["provenance"]["inputs"]["B"]["mesh"]
    assert mesh["sha256"] == _over_digests(_frames(inp), _blake3)
    assert mesh["sha256_of"] == "frame blake3 digests"


def test_evaluate_accepts_the_sha256_frame_digests(result, capsys):
    """A result recorded with each frame's SHA-256 (`sha256_of = "frame digests"`, the
    scheme before BLAKE3) is recognised, and a changed frame is still caught under it."""
    inp, res = result
    rep = json.loads((res / "report.json").read_text())
    mesh = rep["provenance"]["inputs"]["B"]["mesh"]
    mesh["sha256_of"] = "frame digests"
    mesh["sha256"] = _over_digests(_frames(inp), lambda b: hashlib.sha256(b).hexdigest())
    (res / "report.json").write_text(json.dumps(rep))
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res), "--no-report"]) == 0
    mesh["sha256"] = _over_digests(_frames(inp), _blake3)  # not what that scheme makes
    (res / "report.json").write_text(json.dumps(rep))
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res), "--no-report"]) == 2
    assert "mesh input of performer 'B'" in capsys.readouterr().err


def test_evaluate_accepts_the_older_mesh_hash(result):
    """A result recorded with the hash over every frame's name and bytes (no `sha256_of`)
    is still recognised as made from these inputs."""
    inp, res = result
    rep = json.loads((res / "report.json").read_text())
    old = hashlib.sha256()
    for p in _frames(inp):
        old.update(p.name.encode() + b"\0" + p.read_bytes())
    mesh = rep["provenance"]["inputs"]["B"]["mesh"]
    del mesh["sha256_of"]
    mesh["sha256"] = old.hexdigest()
    (res / "report.json").write_text(json.dumps(rep))
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res), "--no-report"]) == 0


def test_evaluate_refuses_a_changed_mesh_frame(result, capsys):
    inp, res = result
    frame = _frames(inp)[-1]
    frame.write_bytes(frame.read_bytes() + b"\n")
    snap = _snapshot(res)
    assert main(["evaluate", str(inp / "scene.toml"), "--out", str(res)]) == 2
    err = capsys.readouterr().err
    assert "mesh input of performer 'B'" in err and "changed" in err
    assert _snapshot(res) == snap


def test_known_digests_are_used_and_the_rest_hashed(tmp_path: Path):
    """`frame_digests` takes a frame's SHA-256 from `known` (what the root-track read
    hashed) and reads only the frames it lacks."""
    files = [tmp_path / f"f{k}.obj" for k in range(4)]
    for k, f in enumerate(files):
        f.write_bytes(b"v %d 0 0\n" % k)
    known = {os.path.abspath(files[1]): "a" * 64, os.path.abspath(files[3]): "b" * 64}
    got = frame_digests(files, known)
    assert got == [_blake3(files[0].read_bytes()), "a" * 64,
                   _blake3(files[2].read_bytes()), "b" * 64]
    assert frame_digests(files) == [_blake3(f.read_bytes()) for f in files]
    # known digests are BLAKE3: the SHA-256 scheme hashes every file itself
    assert frame_digests(files, known, "frame digests") == [
        hashlib.sha256(f.read_bytes()).hexdigest() for f in files]


def test_an_obj_edit_hashes_each_frame_once(tmp_path: Path, monkeypatch):
    """Editing a 3D-video scene records the same provenance as hashing the files afresh,
    without reading the OBJ frames a second time (the root-track read hashed them)."""
    from kinesync import provenance
    from kinesync.compose import compose
    from kinesync.result_writer import write_result

    for name, x0 in (("A", 0.0), ("B", 3.0)):
        d = tmp_path / name
        d.mkdir()
        for i in range(6):
            (d / f"f_{i:02d}.obj").write_text(
                f"v {x0 + 0.1 * i} 0 0\nv {x0 + 0.1 * i} 1 0\nv {x0 + 0.1 * i + 0.2} 0 1\n"
                "f 1 2 3\n")
    scene = load_scene(write_scene(
        tmp_path / "scene.toml",
        [Performer(name=n, mesh=f"{n}/f_%02d.obj", fps=25, units="m", keyframes=[0, 5])
         for n in "AB"], relations_at([[1.0, 0.0, 0.0]]), output_fps=25))
    result = compose(scene)
    hashed: list[Path] = []
    real = provenance.file_sha256, provenance.file_blake3
    monkeypatch.setattr(provenance, "file_sha256",
                        lambda p, *a, **k: hashed.append(Path(p)) or real[0](p, *a, **k))
    monkeypatch.setattr(provenance, "file_blake3",
                        lambda p: hashed.append(Path(p)) or real[1](p))
    write_result(result, tmp_path / "out", report=False)
    assert not [p for p in hashed if p.suffix == ".obj"]
    monkeypatch.setattr(provenance, "file_sha256", real[0])
    monkeypatch.setattr(provenance, "file_blake3", real[1])
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["provenance"]["inputs"] == inputs(scene)


# ---------------------------------------------------------------- the inputs


def test_a_changed_input_changes_the_mesh_hash(demo_session: Path, tmp_path: Path):
    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    scene = load_scene(inp / "scene.toml")
    before = inputs(scene)
    frame = sorted((inp / "B_mesh").iterdir())[3]
    frame.write_bytes(frame.read_bytes() + b"\n")
    after = inputs(scene)
    assert after["B"]["mesh"]["sha256"] != before["B"]["mesh"]["sha256"]
    assert after["A"] == before["A"]


def test_a_fifo_input_is_refused_not_waited_on(demo_session: Path, tmp_path: Path):
    """Hashing opens only regular files: a FIFO in place of an input is an InputError at
    once (a plain open would wait for a writer forever)."""
    import os

    import pytest

    from kinesync.errors import InputError

    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    scene = load_scene(inp / "scene.toml")
    (inp / "A.bvh").unlink()
    os.mkfifo(inp / "A.bvh")
    with pytest.raises(InputError, match="FIFO"):
        inputs(scene)


def test_hashed_ahead_is_the_file_as_it_is_now(result):
    """hash_ahead's digests (worked out beside the compose) are those file_sha256 gives
    the files, and a file changed since is hashed again: the report records the inputs as
    they are when it is written."""
    import time

    from kinesync.provenance import _AHEAD, file_sha256, hash_ahead

    inp, _ = result
    scene = load_scene(inp / "scene.toml")
    bvh = next(s.bvh for s in scene.performers if s.bvh is not None)
    hash_ahead(scene)
    assert any(k is not None and k[0] == os.path.realpath(bvh) for k in _AHEAD)
    assert file_sha256(bvh) == hashlib.sha256(bvh.read_bytes()).hexdigest()
    time.sleep(0.01)
    bvh.write_bytes(bvh.read_bytes() + b"\n")
    assert file_sha256(bvh) == hashlib.sha256(bvh.read_bytes()).hexdigest()
    assert inputs(scene)[next(s.name for s in scene.performers if s.bvh == bvh)]["bvh"][
        "sha256"] == hashlib.sha256(bvh.read_bytes()).hexdigest()


def test_hash_ahead_waits_for_the_loads(tmp_path):
    """The hashes beside the compose start only once the takes are read (``after``, the
    run's ``loaded``): beside the loads they took a core the loads use."""
    import threading

    from kinesync.provenance import _AHEAD, hash_ahead

    bvh = tmp_path / "A.bvh"
    bvh.write_bytes(b"HIERARCHY\n" * 1000)
    scene = SimpleNamespace(performers=[SimpleNamespace(bvh=bvh, audio=None)], music=None)
    _AHEAD.clear()
    loaded = threading.Event()
    hash_ahead(scene, loaded)
    (fut,) = _AHEAD.values()
    assert not fut.done()
    threading.Event().wait(0.2)
    assert not fut.done()          # nothing hashed while the loads run
    loaded.set()
    assert fut.result(timeout=10) == hashlib.sha256(bvh.read_bytes()).hexdigest()
    _AHEAD.clear()
