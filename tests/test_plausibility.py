"""Plausibility of each take (kinesync.plausibility): the wrong ``units`` or ``up`` of a
scene is named as the likely mistake in summary.warnings, on the real CMU handshake."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinesync import plausibility
from kinesync.compose import compose
from kinesync.scene import load_scene
from kinesync.summary import warnings
from kinesync.tools.scene_file import Performer, relations_at, write_scene

from .inputs import CMU_PAIR


def _scene(tmp_path: Path, units: str = "cmu", up: str = "y") -> Path:
    keys = [0, 100, 180, 260]
    return write_scene(
        tmp_path / "scene.toml",
        [Performer(name=n, bvh=CMU_PAIR / f, units=units, keyframes=keys)
         for n, f in (("A", "18_01.bvh"), ("B", "19_01.bvh"))],
        relations_at([[1.0, 0.0, 0.0]] * 3), up=up, output_fps=120)


def _codes(scene: Path) -> list[tuple[str, str, str]]:
    ws = warnings(compose(load_scene(scene)))
    return [(w["code"], w["performer"], " ".join(w["message"].split())) for w in ws
            if w["code"] in ("units", "up", "floor")]


def test_metres_on_cmu_data_names_the_cmu_unit(tmp_path, data_dir):
    got = _codes(_scene(tmp_path, units="m"))
    assert [(c, p) for c, p, _ in got] == [("units", "A"), ("units", "B")]
    for _, name, msg in got:
        assert msg.startswith(f"{name} stands ") and "m tall" in msg
        assert msg.endswith("are the units `cmu`?")


def test_z_up_on_y_up_data_asks_about_up(tmp_path, data_dir):
    got = _codes(_scene(tmp_path, up="z"))
    assert [(c, p) for c, p, _ in got] == [("up", "A"), ("up", "B")]
    assert all(m.endswith("is `up` right?") for _, _, m in got)
    ws = warnings(compose(load_scene(_scene(tmp_path, up="z"))))
    assert {w["likely_up"] for w in ws if w["code"] == "up"} == {"y"}


def test_right_units_and_up_warn_nothing(cmu_pair):
    from types import SimpleNamespace

    for t in cmu_pair:
        take = SimpleNamespace(name="A", up=1, metres_per_unit=0.0254 / 0.45, fps=t.fps,
                               skeleton=t, root=t.root, bottom=t.positions[:, :, 1].min(1))
        h, how = plausibility.standing_height(take, 0.0)
        assert how == "joints" and 1.4 < h < 1.7
        flight = np.zeros(t.n_frames, dtype=bool)
        assert plausibility.check_take(take, 0.0, flight, np.zeros(3, dtype=bool)) == []


@pytest.mark.parametrize("height, mpu, unit", [
    (26.6, 1.0, "cmu"),    # CMU 18_01 read as metres (1.50 m in CMU units)
    (170.0, 1.0, "cm"), (1700.0, 1.0, "mm"), (5.6, 1.0, "ft"), (66.0, 1.0, "inch"),
    (17.0, 0.01, "mm"),    # 1700 file units read as cm
    (0.0017, 1.0, None)])
def test_likely_unit(height, mpu, unit):
    """The common unit that makes a height (measured with ``mpu`` metres per unit) about
    1.7 m; None where none does."""
    assert plausibility.likely_unit(height, mpu) == unit


def test_airborne_everywhere_and_a_floor_too_high():
    """A mesh-only take (no joints): airborne in every segment asks about up; a given floor
    above most lowest points asks about the floor."""
    from types import SimpleNamespace

    n = 200
    root = np.zeros((n, 3))
    root[:, 1] = 0.9
    take = SimpleNamespace(name="B", up=1, metres_per_unit=1.0, fps=30.0, skeleton=None,
                           root=root, bottom=np.zeros(n))
    ws = plausibility.check_take(take, 0.0, np.ones(n, dtype=bool), np.ones(3, dtype=bool))
    assert [w["code"] for w in ws] == ["up"]
    assert ws[0]["message"] == "B is airborne in every segment: is `up` right?"
    flight = np.zeros(n, dtype=bool)
    ws = plausibility.check_take(take, 0.3, flight, np.zeros(3, dtype=bool), floor_given=True)
    assert [w["code"] for w in ws] == ["floor"]
    assert plausibility.check_take(take, 0.0, flight, np.zeros(3, dtype=bool),
                                   floor_given=True) == []
