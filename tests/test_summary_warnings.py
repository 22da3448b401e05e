"""Warnings that matter, and only those (issue 9, points 4-6): a fitted turn held at its
bound, a turn whose uncertainty is visible, a performer played at an extreme speed. Each
reaches the terminal, report.json → warnings and report.html."""

from __future__ import annotations

import json
import tarfile
from pathlib import Path

import pytest

from kinesync.cli import main

SAMBA = "mesh4d/vlasic_samba/samba_mesh_0000-0174.obj.tar.xz"


@pytest.fixture(scope="module")
def samba_scene(tmp_path_factory, data_dir):
    """18_01 as A, the samba 3D video as B at 30 fps placed 1.2 m to one side at every
    keyframe (B plays about 2.5-3x): the issue's case."""
    tmp = tmp_path_factory.mktemp("samba")
    frames = tmp / "samba"
    frames.mkdir()
    with tarfile.open(data_dir / SAMBA, "r:xz") as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".obj") and int(m.name[-8:-4]) <= 130:
                (frames / Path(m.name).name).write_bytes(tar.extractfile(m).read())
    bvh = data_dir / "cmu" / "interaction_18_19" / "18_01.bvh"
    rel = "".join(f"[[relations]]\nkeyframe = {k}\noffset = [1.2, 0.0, 0.0]\n" for k in (2, 3, 4))
    scene = tmp / "scene.toml"
    scene.write_text(f"""
[scene]
up = "y"
output_fps = 30
[[performers]]
name = "A"
bvh = "{bvh}"
units = "cmu"
keyframes = [0, 64, 130, 208]
[[performers]]
name = "B"
mesh = "samba/mesh_*.obj"
fps = 30
units = "m"
keyframes = [0, 40, 90, 130]
{rel}""")
    return scene


@pytest.fixture(scope="module")
def samba_result(samba_scene, tmp_path_factory):
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("samba_out") / "r"
    proc = subprocess.run([sys.executable, "-m", "kinesync.cli", "edit", str(samba_scene),
                           "--out", str(out)], capture_output=True, text=True,
                          env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout + proc.stderr, json.loads((out / "report.json").read_text())


def test_samba_is_not_turned_around(samba_result):
    """The issue's case: the free fit turned the dancer -158° and moved her to the other
    side. Her keyframes do not follow a rigid motion of A's, so the prior keeps the placed
    orientation and the terminal says the turn is loosely determined."""
    out, text, rep = samba_result
    o = rep["orientation"]["B"]
    assert abs(o["yaw_deg"]) < 20.0 and not o["bound_hit"]
    assert [w["code"] for w in rep["warnings"] if w["performer"] == "B"][0] == "turn_loose"
    flat = " ".join(text.split())
    assert "loosely determined" in flat and "orient = false" in flat


@pytest.fixture(scope="module")
def turned_pair(turned_pair_scene):
    """19_01 turned 100° about the vertical and shifted, with the true relations: a turn the
    keyframes determine well but the bound does not allow."""
    return turned_pair_scene()


def test_turn_is_bounded_and_the_bound_named(turned_pair, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-m", "kinesync.cli", "edit", str(turned_pair),
                           "--out", str(out)], capture_output=True, text=True,
                          env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    rep = json.loads((out / "report.json").read_text())
    o = rep["orientation"]["B"]
    assert o["fitted_yaw_deg"] == pytest.approx(-100.0, abs=0.01)  # what the keyframes ask
    assert o["yaw_deg"] == pytest.approx(-45.0) and o["bound_hit"]
    w = [x for x in rep["warnings"] if x["code"] == "turn_bound"]
    assert len(w) == 1 and w[0]["performer"] == "B"
    flat = " ".join(proc.stdout.split())
    assert "max_turn_deg = 45" in flat and "place.yaw_deg to about -100" in flat
    html = (out / "report.html").read_text()
    assert "place.yaw_deg" in html and "max_turn_deg" in html


def test_extreme_speed_is_flagged(samba_result):
    out, text, rep = samba_result
    w = [x for x in rep["warnings"] if x["code"] == "speed"]
    assert len(w) == 1 and w[0]["performer"] == "B"
    assert max(w[0]["speeds"]) == pytest.approx(3.03, abs=0.01)
    flat = " ".join(text.split())
    assert "3.03×" in flat and "max_speed_change" in flat
    # COLUMNS=80 through a pipe: the table keeps every number (issue 9, point 9)
    assert "…" not in text and "30→90.91" in text and "3.030" in text
    assert "max_speed_change" in (out / "report.html").read_text()


def test_max_turn_deg_key(turned_pair, tmp_path):
    text = turned_pair.read_text().replace("[[performers]]",
                                           "[placement]\nmax_turn_deg = 180\n[[performers]]", 1)
    scene = turned_pair.parent / "wide.toml"
    scene.write_text(text)
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    o = rep["orientation"]["B"]
    assert not o["bound_hit"] and o["yaw_deg"] == pytest.approx(-100.0, abs=0.01)
    assert rep["warnings"] == []


def _pair_scene(tmp, data_dir, b_name, keyframes_b, relations):
    d = data_dir / "cmu" / "interaction_18_19"
    rel = "".join(f"[[relations]]\nkeyframe = {k}\noffset = [{x!r}, 0.0, {z!r}]\n"
                  for k, (x, z) in relations.items())
    scene = tmp / "scene.toml"
    scene.write_text(f"""
[scene]
up = "y"
output_fps = 120
[[performers]]
name = "A"
bvh = "{d / '18_01.bvh'}"
units = "cmu"
keyframes = [0, 100, 180, 260]
[[performers]]
name = "B"
bvh = "{d / b_name}"
units = "cmu"
keyframes = {keyframes_b}
{rel}""")
    return scene


def test_together_pair_with_true_relations_warns_nothing(data_dir, tmp_path, capsys):
    """Issue 9, point 5: the together-captured 18_01/19_01 with their true relations (the
    fit turns -0.0°) must not say "loosely determined"."""
    from kinesync.io.bvh import read_bvh

    d = data_dir / "cmu" / "interaction_18_19"
    m = 0.0254 / 0.45
    a = read_bvh(d / "18_01.bvh", metres_per_unit=m).root
    b = read_bvh(d / "19_01.bvh", metres_per_unit=m).root
    rel = {k + 1: (float(b[f, 0] - a[f, 0]), float(b[f, 2] - a[f, 2]))
           for k, f in enumerate([100, 180, 260]) if k >= 0}
    rel = {k + 1: v for k, v in rel.items()}
    scene = _pair_scene(tmp_path, data_dir, "19_01.bvh", [0, 100, 180, 260], rel)
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    assert abs(rep["orientation"]["B"]["yaw_deg"]) < 0.05
    assert rep["warnings"] == []
    assert "loosely" not in out and "warning" not in out


def test_loose_turn_warns_when_visible(data_dir, tmp_path, capsys):
    """18/19 with a drifting B (make-benchmark --difficulty hard): the turn's uncertainty
    moves B by tens of centimetres, and the terminal says so."""
    d = data_dir / "cmu" / "interaction_18_19"
    bm = tmp_path / "bm"
    assert main(["make-benchmark", str(d / "18_01.bvh"), str(d / "19_01.bvh"), "--seed", "1",
                 "--difficulty", "hard", "--trim-first", "1", "--out", str(bm)]) == 0
    capsys.readouterr()
    assert main(["edit", str(bm / "scene.toml"), "--out", str(tmp_path / "r"),
                 "--no-report"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    o = rep["orientation"]["B"]
    assert not o["well_determined"] and o["uncertainty_m"] >= 0.10
    assert [w["code"] for w in rep["warnings"]] == ["turn_loose"]
    assert "loosely determined" in out and "orient = false" in out


def test_bound_holds_with_the_varying_turn(turned_pair, tmp_path):
    """[placement] vary = true refits the rigid turn after the varying one: the whole
    rigid turn still stays within max_turn_deg."""
    text = turned_pair.read_text().replace("[[performers]]",
                                           "[placement]\nvary = true\n[[performers]]", 1)
    scene = turned_pair.parent / "vary.toml"
    scene.write_text(text)
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    o = json.loads((tmp_path / "r" / "report.json").read_text())["orientation"]["B"]
    assert abs(o["yaw_deg"]) <= 45.0 + 1e-9 and o["bound_hit"]
