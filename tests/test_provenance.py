"""provenance: the inputs' hashes recorded for `kinesync evaluate`, computed in the
background while the scene is composed (prefetch) or on the spot; the same either way."""

from __future__ import annotations

import shutil
from pathlib import Path

from kinesync import provenance
from kinesync.scene import load_scene


def test_prefetched_fingerprint_equals_the_direct_one(demo_session: Path, tmp_path: Path):
    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    scene = load_scene(inp / "scene.toml")
    direct = provenance.fingerprint(scene)
    provenance.prefetch(scene)
    assert provenance.fingerprint(scene) == direct
    assert id(scene) not in provenance._PENDING  # taken, not kept


def test_a_failed_prefetch_is_hashed_again(demo_session: Path, tmp_path: Path):
    """The background hash met a missing file; by the time the result is written the file
    is back, and the fingerprint is that of the files as they are then."""
    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    scene = load_scene(inp / "scene.toml")
    direct = provenance.fingerprint(scene)
    bvh = inp / "A.bvh"
    kept = bvh.read_bytes()
    bvh.unlink()
    provenance.prefetch(scene)
    provenance._PENDING[id(scene)][1].exception()  # wait for it: it failed
    bvh.write_bytes(kept)
    assert provenance.fingerprint(scene) == direct


def test_a_changed_input_changes_the_mesh_hash(demo_session: Path, tmp_path: Path):
    inp = tmp_path / "input"
    shutil.copytree(demo_session / "input", inp)
    scene = load_scene(inp / "scene.toml")
    before = provenance.inputs(scene)
    frame = sorted((inp / "B_mesh").iterdir())[3]
    frame.write_bytes(frame.read_bytes() + b"\n")
    after = provenance.inputs(scene)
    assert after["B"]["mesh"]["sha256"] != before["B"]["mesh"]["sha256"]
    assert after["A"] == before["A"]
