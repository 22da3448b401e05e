"""The command line: demo, help, exit codes, output safety."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kinesync.cli import build_parser, main


def test_help_on_every_command(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage" in capsys.readouterr().out


def test_demo_result(demo):
    res = demo / "result"
    for f in ("report.json", "timeline.csv", "A.bvh", "B.bvh", "A_root.csv", "B_root.csv"):
        assert (res / f).is_file(), f
    rep = json.loads((res / "report.json").read_text())
    for seg in rep["segments"]:
        assert {"index", "duration_s", "performers"} <= seg.keys()
        for p in seg["performers"].values():
            assert {"fps", "speed", "airborne"} <= p.keys()
    for kf in rep["events"]:
        assert {"index", "time_s", "performers"} <= kf.keys()
        for p in kf["performers"].values():
            assert len(p["root"]) == 3 and isinstance(p["frame"], int)
    assert len(rep["l"]) == 3
    err = rep["metrics"]["relative_error_cm"]
    assert err["after_mean"] < err["before_mean"]
    # B skips on the way: that segment is airborne and keeps its speed (eq. 3)
    air = [s["performers"]["B"] for s in rep["segments"] if s["performers"]["B"]["airborne"]]
    assert len(air) == 1 and air[0]["speed"] == pytest.approx(1.0)


def test_existing_output_needs_force(demo, capsys):
    scene = demo / "input" / "scene.toml"
    out = demo / "result"
    before = (out / "report.json").read_text()
    assert main(["edit", str(scene), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "report.json").read_text() == before
    assert main(["edit", str(scene), "--out", str(out), "--force", "--no-report"]) == 0


def test_output_cannot_hold_inputs(demo, tmp_path, capsys):
    import shutil

    scene = demo / "input" / "scene.toml"
    # the demo folder is no result: --force refuses it before any work
    assert main(["edit", str(scene), "--out", str(demo), "--force"]) == 2
    assert "not a kinesync result folder" in capsys.readouterr().err
    # an earlier result that now holds the inputs is refused too
    res = tmp_path / "res"
    shutil.copytree(demo / "result", res)
    shutil.copytree(demo / "input", res / "input")
    assert main(["edit", str(res / "input" / "scene.toml"), "--out", str(res), "--force",
                 "--no-report"]) == 2
    assert "contains an input" in capsys.readouterr().err


def test_bad_input_exit_2_and_nothing_written(tmp_path, demo, capsys):
    import tomllib

    text = (demo / "input" / "scene.toml").read_text()
    kb = tomllib.loads(text)["performers"][1]["keyframes"]
    text = text.replace(f"keyframes = {kb}", f"keyframes = {kb[:-1] + [19000]}")
    assert "19000" in text
    bad = demo / "input" / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "res"
    assert main(["edit", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "B.bvh" in err and "keyframe 5 is frame 19000" in err
    assert not out.exists()


def test_console_script_runs():
    r = subprocess.run(
        [sys.executable, "-m", "kinesync.cli", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "edit" in r.stdout


def test_inputs_never_modified(demo, tmp_path):
    import hashlib

    inputs = sorted((demo / "input").iterdir())
    digest = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs if p.is_file()}
    assert main(["edit", str(demo / "input" / "scene.toml"), "--out", str(tmp_path / "r"),
                 "--no-report"]) == 0
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs if p.is_file()}
    assert after == digest


def test_paper_preset_rounds_rates(demo, tmp_path):
    assert main(["edit", str(demo / "input" / "scene.toml"), "--out", str(tmp_path / "p"),
                 "--preset", "paper", "--no-report"]) == 0
    rep = json.loads((tmp_path / "p" / "report.json").read_text())
    assert rep["preset"] == "paper" and rep["parameters"]["timing"]["round_rates"] is True
    for seg in rep["segments"]:
        for p in seg["performers"].values():
            assert p["fps"] == round(p["fps"])


def test_reference_frame_count_mismatch(demo, tmp_path, capsys):
    text = (demo / "input" / "scene.toml").read_text().replace(
        'reference = { A = "A.bvh"', 'reference = { A = "B.bvh"')
    bad = demo / "input" / "bad_ref.toml"
    bad.write_text(text)
    assert main(["edit", str(bad), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "reference for A has" in err and "B.bvh" in err
    assert not (tmp_path / "r").exists()


def test_mesh_frame_missing_named(demo, tmp_path, capsys):
    import shutil

    inp = tmp_path / "input"
    shutil.copytree(demo / "input", inp)
    victim = sorted((inp / "B_mesh").iterdir())[7]
    victim.write_bytes(b"not a mesh at all")
    assert main(["edit", str(inp / "scene.toml"), "--out", str(tmp_path / "r")]) == 2
    assert victim.name in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_mesh_result_lossless_translation(demo):
    import math

    from kinesync.geometry import yaw_matrix
    from kinesync.io.meshseq import read_vertices

    doc = json.loads((demo / "result" / "B" / "timeline.json").read_text())
    mpu = doc["metres_per_unit"]
    r = yaw_matrix(math.radians(doc["yaw_deg"]), 1)   # the fitted orientation of B
    for f in doc["frames"][::20]:
        src = read_vertices(Path(doc["before"]["sources"][f["source_frame"]]))
        dst = read_vertices(demo / "result" / "B" / f["file"])
        assert dst == pytest.approx(src @ r.T + np.array(f["displacement_m"]) / mpu,
                                    abs=1e-4)


def test_turned_mesh_performer_moves_with_its_skeleton(demo, tmp_path):
    """A 3D-video performer with an initial yaw and the fitted orientation: every mesh frame
    turns and moves exactly as its skeleton's root does (vertices by R p + offset)."""
    import math
    import shutil

    from kinesync.geometry import yaw_matrix
    from kinesync.io.bvh import read_bvh
    from kinesync.io.meshseq import read_vertices

    inp = tmp_path / "input"
    shutil.copytree(demo / "input", inp)
    scene = inp / "scene.toml"
    scene.write_text(scene.read_text().replace(
        "place = { yaw_deg = 0.0, translate = [0.0, 0.0, 0.0] }",
        "place = { yaw_deg = 25.0, translate = [0.3, 0.0, 0.1] }"))
    out = tmp_path / "r"
    assert main(["edit", str(scene), "--out", str(out), "--no-report"]) == 0
    rep = json.loads((out / "report.json").read_text())
    # the fitted turn of B is reported (3 relations, two of them at nearly one place: the
    # angle is loosely determined here, so it is not compared with the 25° put in)
    assert "yaw_deg" in rep["orientation"]["B"]
    err = rep["metrics"]["relative_error_cm"]
    assert err["after_mean"] < err["before_mean"]
    doc = json.loads((out / "B" / "timeline.json").read_text())
    mpu = doc["metres_per_unit"]
    r = yaw_matrix(math.radians(doc["yaw_deg"]), 1)
    src_skel = read_bvh(inp / "B.bvh", metres_per_unit=mpu)
    edited_root = {int(round(s)): np.array([x, y, z]) for s, x, y, z in np.genfromtxt(
        out / "B_root.csv", delimiter=",", skip_header=1, usecols=(1, 2, 3, 4))
        if np.isfinite(s) and abs(s - round(s)) < 1e-9}
    checked = 0
    for f in doc["frames"][::15]:
        i = f["source_frame"]
        off = np.array(f["displacement_m"]) / mpu
        src = read_vertices(Path(doc["before"]["sources"][i]))
        dst = read_vertices(out / "B" / f["file"])
        assert dst == pytest.approx(src @ r.T + off, abs=1e-4)
        if i in edited_root:   # the skeleton's root went the same way
            assert edited_root[i] == pytest.approx(r @ src_skel.root[i] + off * mpu, abs=1e-6)
            checked += 1
    assert checked > 0


def test_a_ctrl_c_inside_a_c_callback_is_delivered_to_the_main_thread(monkeypatch):
    """A KeyboardInterrupt that Python could only report as ignored (raised inside a C
    callback, as numba's cache load calls back into llvmlite) reaches the main thread again,
    so the CLI ends with 130 instead of printing a traceback and running on."""
    import sys
    import time

    from kinesync import cli

    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    cli._deliver_interrupts_raised_in_callbacks()
    cli._deliver_interrupts_raised_in_callbacks()          # once only, however often called
    assert sys.unraisablehook.kinesync_redelivers
    assert not getattr(sys.unraisablehook.__closure__[0].cell_contents,
                       "kinesync_redelivers", False)

    class Unraisable:
        exc_value = KeyboardInterrupt()

    with pytest.raises(KeyboardInterrupt):
        sys.unraisablehook(Unraisable())
        time.sleep(1.0)                                    # the interrupt arrives here
