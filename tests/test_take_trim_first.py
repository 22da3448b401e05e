"""`trim_first` drops a take's leading frames in `kinesync edit`, as make-benchmark
--trim-first does: CMU 18_01/19_01 start with a converter's T-pose frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinesync.cli import main
from kinesync.io.bvh import read_bvh, write_bvh
from kinesync.tools.scene_file import Performer, relations_at, write_scene

CMU = 0.0254 / 0.45


def _scene(path, a, b, ref_a, ref_b, trim=None):
    """A (``a``, ``trim_first = trim``) and B (``b``) with the references ``ref_a``/``ref_b``:
    the scene file ``path``."""
    return write_scene(
        path,
        [Performer(name="A", bvh=a, units="cmu", keyframes=[0, 80, 160, 230], trim_first=trim),
         Performer(name="B", bvh=b, units="cmu", keyframes=[0, 70, 150, 240])],
        relations_at([[0.2, 0.0, -1.0], [0.1, 0.0, -0.8], [0.1, 0.0, -0.9]]), output_fps=120,
        evaluation={"reference": {"A": ref_a, "B": ref_b}})


@pytest.fixture(scope="module")
def pair(tmp_path_factory, data_dir):
    d = data_dir / "cmu" / "interaction_18_19"
    tmp = tmp_path_factory.mktemp("trim")
    for name in ("18_01", "19_01"):       # the same takes without frame 0, copied exactly
        t = read_bvh(d / f"{name}.bvh", metres_per_unit=CMU)
        keep = np.arange(1, t.n_frames, dtype=float)
        write_bvh(tmp / f"{name}_t.bvh", t, source_frames=keep, root_m=t.root[1:], fps=t.fps)
    return d, tmp


def test_trim_first_equals_a_trimmed_file(pair, tmp_path):
    d, tmp = pair
    pre = _scene(tmp_path / "pre.toml", tmp / "18_01_t.bvh", tmp / "19_01_t.bvh",
                 tmp / "18_01_t.bvh", tmp / "19_01_t.bvh")
    key = _scene(tmp_path / "key.toml", d / "18_01.bvh", tmp / "19_01_t.bvh", d / "18_01.bvh",
                 d / "19_01.bvh", trim=1)
    for s in (pre, key):
        assert main(["edit", str(s), "--out", str(tmp_path / s.stem), "--no-report"]) == 0
    r_pre = json.loads((tmp_path / "pre" / "report.json").read_text())
    r_key = json.loads((tmp_path / "key" / "report.json").read_text())
    assert r_key["segments"] == r_pre["segments"]
    assert r_key["l"] == pytest.approx(r_pre["l"], abs=1e-12)
    # the reference is trimmed with A (A's frames are the reference's frames)
    ek, ep = (r["metrics"]["relative_error_cm"] for r in (r_key, r_pre))
    assert ek["before"] == pytest.approx(ep["before"]) and ek["after"] == pytest.approx(
        ep["after"])
    a = next(p for p in r_key["performers"] if p["name"] == "A")
    assert a["trim_first"] == 1 and a["frames"] == 303
    for f in ("A.bvh", "A_before.bvh", "timeline.csv"):
        assert (tmp_path / "key" / f).read_bytes() == (tmp_path / "pre" / f).read_bytes(), f


@pytest.mark.parametrize("value", [-1, 1.5, True, 302])
def test_bad_trim_first_named(pair, tmp_path, capsys, value):
    d, tmp = pair
    s = _scene(tmp_path / "bad.toml", d / "18_01.bvh", tmp / "19_01_t.bvh", d / "18_01.bvh",
               d / "19_01.bvh", trim=value)
    assert main(["edit", str(s), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "unknown key" not in err
    assert "performers[1].trim_first" in err or ("trim_first" in err and "18_01" in err)
    assert not (tmp_path / "r").exists()


def test_keyframes_count_from_the_first_kept_frame(pair, tmp_path, capsys):
    d, tmp = pair
    s = _scene(tmp_path / "late.toml", d / "18_01.bvh", tmp / "19_01_t.bvh", d / "18_01.bvh",
               d / "19_01.bvh", trim=100)
    assert main(["edit", str(s), "--out", str(tmp_path / "r")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "trim_first = 100" in err and "204 frames" in err


def test_trim_first_of_a_mesh_sequence(data_dir, tmp_path):
    """A 3D video drops its first files: source frame 0 is then the fourth file."""
    frames = tmp_path / "mesh"
    frames.mkdir()
    for i in range(30):
        x = 0.02 * i
        (frames / f"f_{i:03d}.obj").write_text(
            f"v {x} 0 0\nv {x + 0.3} 0 0\nv {x} 1.7 0\nf 1 2 3\n")
    scene = write_scene(
        tmp_path / "scene.toml",
        [Performer(name="A", bvh=data_dir / "cmu" / "interaction_18_19" / "18_01.bvh",
                   units="cmu", keyframes=[0, 100, 200]),
         Performer(name="B", mesh="mesh/f_*.obj", fps=30, units="m", trim_first=3,
                   keyframes=[0, 10, 20])],
        relations_at([[1.0, 0.0, 0.0]] * 2), output_fps=30)
    assert main(["edit", str(scene), "--out", str(tmp_path / "r"), "--no-report"]) == 0
    doc = json.loads((tmp_path / "r" / "B" / "timeline.json").read_text())
    first = {f["source_frame"]: f["file"] for f in doc["frames"]}
    assert first[0] == "f_003.obj" and first[20] == "f_023.obj"
    assert doc["before"]["sources"][0].endswith("f_003.obj")
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    assert next(p for p in rep["performers"] if p["name"] == "B")["frames"] == 27


def test_check_finite_names_the_frame() -> None:
    """take._check_finite: two reductions pass a good array; a NaN, an infinity or a
    value beyond limits.MAX_COORD_M is refused with the frame that holds it."""
    import numpy as np

    from kinesync.errors import InputError
    from kinesync.take import _check_finite

    a = np.zeros((8, 4, 3))
    _check_finite(a, "a joint position", "x.bvh")
    for frame, value, words in ((3, np.nan, "not finite"), (5, -np.inf, "not finite"),
                                (6, 2e5, "more than 100000 m")):
        b = a.copy()
        b[frame, 2, 1] = value
        with pytest.raises(InputError, match=rf"{words}.*at frame {frame}"):
            _check_finite(b, "a joint position", "x.bvh")
