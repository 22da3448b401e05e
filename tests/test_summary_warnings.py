"""Warnings that matter, and only those: a fitted turn held at its bound, a turn whose
uncertainty is visible, a performer played at an extreme speed. Each reaches the terminal,
report.json → warnings and report.html; a together-captured pair warns nothing."""

from __future__ import annotations

import json
import tarfile
from pathlib import Path

import pytest

from kinesync.cli import main
from kinesync.tools.scene_file import Performer, relations_at, write_scene

from .inputs import CMU_PAIR, true_relations

SAMBA = "mesh4d/vlasic_samba/samba_mesh_0000-0174.obj.tar.xz"


@pytest.fixture(scope="module")
def samba_scene(tmp_path_factory, data_dir):
    """18_01 as A, the samba 3D video as B at 30 fps placed 1.2 m to one side at every
    keyframe (B plays about 2.5-3x)."""
    tmp = tmp_path_factory.mktemp("samba")
    frames = tmp / "samba"
    frames.mkdir()
    with tarfile.open(data_dir / SAMBA, "r:xz") as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".obj") and int(m.name[-8:-4]) <= 130:
                (frames / Path(m.name).name).write_bytes(tar.extractfile(m).read())
    return write_scene(
        tmp / "scene.toml",
        [Performer(name="A", bvh=CMU_PAIR / "18_01.bvh", units="cmu",
                   keyframes=[0, 64, 130, 208]),
         Performer(name="B", mesh="samba/mesh_*.obj", fps=30, units="m",
                   keyframes=[0, 40, 90, 130])],
        relations_at([[1.2, 0.0, 0.0]] * 3), output_fps=30)


def _edit_at_80_columns(scene: Path, out: Path) -> tuple[str, dict]:
    """``kinesync edit`` in a subprocess whose output is a pipe at 80 columns: its output
    and report.json."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "kinesync.cli", "edit", str(scene),
                           "--out", str(out)], capture_output=True, text=True,
                          env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    return proc.stdout + proc.stderr, json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def samba_result(samba_scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("samba_out") / "r"
    return out, *_edit_at_80_columns(samba_scene, out)


def test_samba_is_not_turned_around(samba_result):
    """A free fit would turn the dancer -158° and move her to the other side. Her keyframes
    do not follow a rigid motion of A's, so the prior keeps the placed orientation and the
    terminal says the turn is loosely determined."""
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
    out = tmp_path / "r"
    text, rep = _edit_at_80_columns(turned_pair, out)
    o = rep["orientation"]["B"]
    assert o["fitted_yaw_deg"] == pytest.approx(-100.0, abs=0.01)  # what the keyframes ask
    assert o["yaw_deg"] == pytest.approx(-45.0) and o["bound_hit"]
    w = [x for x in rep["warnings"] if x["code"] == "turn_bound"]
    assert len(w) == 1 and w[0]["performer"] == "B"
    flat = " ".join(text.split())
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
    # COLUMNS=80 through a pipe: the table keeps every number
    assert "…" not in text and "30→90.91" in text and "3.030" in text
    assert "max_speed_change" in (out / "report.html").read_text()


def test_max_turn_deg_key(turned_pair_scene, tmp_path):
    scene = turned_pair_scene(placement={"max_turn_deg": 180})
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    o = rep["orientation"]["B"]
    assert not o["bound_hit"] and o["yaw_deg"] == pytest.approx(-100.0, abs=0.01)
    assert rep["warnings"] == []


def test_together_pair_with_true_relations_warns_nothing(cmu_pair, tmp_path, capsys):
    """The together-captured 18_01/19_01 with their true relations (the fit turns -0.0°)
    must not say "loosely determined"."""
    ta, tb = cmu_pair
    keys = [0, 100, 180, 260]
    scene = write_scene(
        tmp_path / "scene.toml",
        [Performer(name=n, bvh=CMU_PAIR / f, units="cmu", keyframes=keys)
         for n, f in (("A", "18_01.bvh"), ("B", "19_01.bvh"))],
        true_relations(ta.root, tb.root, keys), output_fps=120)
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


def test_bound_holds_with_the_varying_turn(turned_pair_scene, tmp_path):
    """[placement] vary = true refits the rigid turn after the varying one: the whole
    rigid turn still stays within max_turn_deg."""
    scene = turned_pair_scene(placement={"vary": True})
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    o = json.loads((tmp_path / "r" / "report.json").read_text())["orientation"]["B"]
    assert abs(o["yaw_deg"]) <= 45.0 + 1e-9 and o["bound_hit"]
