"""kinesync batch: real CMU scenes plus a bad one, locally in parallel and on a
Dask cluster; a bad scene is isolated, batch.json lists every scene, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from kinesync.cli import main
from kinesync.tools.batch import folder_names
from kinesync.tools.benchmark import simulate_separate
from kinesync.units import UNITS


def test_folder_names_unique() -> None:
    scenes = ["a/t1/scene.toml", "b/t1/scene.toml", "c/walk.toml", "d/walk.toml",
              "e/Walk.toml", "f/batch.toml", "g/.hidden.toml", "h/x y.toml"]
    assert folder_names(scenes) == ["t1", "t1-2", "walk", "walk-2", "Walk-3", "batch-2",
                                    "hidden", "x_y"]


@pytest.fixture(scope="module")
def cmu_scenes(data_dir: Path, tmp_path_factory) -> list[Path]:
    """Two benchmark scenes from CMU 18_01/19_01 (every file is called scene.toml) and a
    scene whose BVH is missing."""
    d = data_dir / "cmu" / "interaction_18_19"
    root = tmp_path_factory.mktemp("cmu_batch")
    good = [simulate_separate(d / "18_01.bvh", d / "19_01.bvh", seed=s, units=UNITS["cmu"],
                              out_dir=root / f"pair_seed{s}", a_frames=slice(1, None))
            for s in (1, 2)]
    bad = root / "broken" / "scene.toml"
    bad.parent.mkdir()
    bad.write_text(good[0].read_text().replace("A.bvh", "missing.bvh"))
    assert bad.read_text() != good[0].read_text()
    return [good[0], bad, good[1]]


def _edit_message(scene: Path, out: Path, capsys) -> str:
    capsys.readouterr()
    assert main(["edit", str(scene), "--out", str(out), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ")
    return err.removeprefix("error: ")


def _check(out: Path, scenes: list[Path], message: str) -> None:
    doc = json.loads((out / "batch.json").read_text())
    rows = doc["scenes"]
    assert [r["scene"] for r in rows] == [str(s) for s in scenes]
    assert [r["folder"] for r in rows] == ["pair_seed1", "broken", "pair_seed2"]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert doc["ok"] == 2 and doc["failed"] == 1
    assert rows[1]["message"] == message and "missing.bvh" in message
    for r in (rows[0], rows[2]):
        rep = json.loads((out / r["folder"] / "report.json").read_text())
        err = rep["metrics"]["relative_error_cm"]
        assert r["error_before_cm"] == err["before_mean"]
        assert r["error_after_cm"] == err["after_mean"] < err["before_mean"]
        assert r["duration_s"] > 1.0 and r["message"] is None
    assert not (out / "broken").exists()
    assert not list(out.glob(".*partial*"))


def test_batch_local(cmu_scenes, tmp_path, capsys) -> None:
    message = _edit_message(cmu_scenes[1], tmp_path / "one", capsys)
    out = tmp_path / "batch"
    assert main(["batch", *map(str, cmu_scenes), "--out", str(out), "--jobs", "2",
                 "--no-report"]) == 2
    printed = capsys.readouterr().out
    assert "pair_seed1" in printed and "failed" in printed  # the summary table
    _check(out, cmu_scenes, message)


def test_batch_on_cluster(cmu_scenes, local_cluster, tmp_path, capsys) -> None:
    message = _edit_message(cmu_scenes[1], tmp_path / "one", capsys)
    out = tmp_path / "batch"
    assert main(["batch", *map(str, cmu_scenes), "--out", str(out), "--no-report",
                 "--cluster", local_cluster.scheduler_address]) == 2
    _check(out, cmu_scenes, message)


def test_batch_usd_writes_a_stage_per_scene(demo_scene: Path, tmp_path: Path) -> None:
    """`batch --usd`: every composed scene also as one USD stage in its folder, named in
    batch.json; the stage holds both performers."""
    from pxr import Usd

    out = tmp_path / "batch"
    assert main(["batch", str(demo_scene), "--out", str(out), "--usd", "--jobs", "1",
                 "--no-report"]) == 0
    doc = json.loads((out / "batch.json").read_text())
    (run,) = doc["scenes"]
    stage_path = Path(run["usd"])
    assert stage_path.resolve() == (out / run["folder"] / "scene.usdc").resolve()
    stage = Usd.Stage.Open(str(stage_path))
    names = {p.GetName() for p in stage.Traverse()}
    assert {"A", "B"} <= names


def test_batch_shows_warnings(tmp_path: Path, capsys) -> None:
    """A scene whose result has warnings (B plays far from its captured speed): the batch
    table counts them and batch.json lists them (code, performer, message, hint)."""
    from ..inputs import tiny_performers, tiny_scene, write_tiny_inputs

    scene = write_tiny_inputs(tmp_path / "hs",
                              tiny_scene(tiny_performers({"keyframes": [0, 5, 45]})))
    out = tmp_path / "batch"
    assert main(["batch", str(scene), "--out", str(out), "--jobs", "1", "--no-report"]) == 0
    doc = json.loads((out / "batch.json").read_text())
    (run,) = doc["scenes"]
    assert run["status"] == "ok" and run["warnings"]
    assert {w["code"] for w in run["warnings"]} >= {"speed"}
    assert all(set(w) == {"code", "performer", "message", "hint"} for w in run["warnings"])
    assert doc["warnings"] == len(run["warnings"])
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if "hs" in line and "ok" in line)
    assert row.rstrip("│ ").endswith(str(len(run["warnings"])))


def test_batch_table_keeps_a_short_scene_path_on_its_line() -> None:
    """At 80 columns a scene such as hs/scene.toml keeps its line: the headers wrap."""
    from rich.console import Console

    from kinesync.cli import batch_table
    from kinesync.tools.batch import SceneRun

    con = Console(width=80, record=True)
    con.print(batch_table([SceneRun("hs/scene.toml", "hs", "ok", None, 3.2, 5.0, 10.0, 2.0),
                           SceneRun("samba/scene.toml", "samba", "failed", "x", 1.0)]))
    text = con.export_text()
    assert "hs/scene.toml" in text and "samba/scene.toml" in text
    assert max(len(line) for line in text.splitlines()) <= 80
