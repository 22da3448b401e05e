"""Bad inputs end in one clear message and exit 2: no traceback, no hang, nothing written,
nothing left behind. Implausible BVH numbers, scene values of the wrong type or size,
performer names that would write outside their files, FIFOs, devices, sparse and compressed
bombs, bad mesh frames; on small generated inputs (tests/end_to_end/test_fuzz.py mutates
the real data).
"""

from __future__ import annotations

import dataclasses
import errno
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kinesync import limits
from kinesync.cli import main
from kinesync.errors import InputError
from kinesync.io import files
from kinesync.io.bvh import read_bvh
from kinesync.result_writer import MARKER
from kinesync.scene import load_scene

from ..inputs import tiny_bvh, tiny_performers, tiny_scene, write_tiny_inputs

compose_mod = importlib.import_module("kinesync.compose")
SCENE = tiny_scene()


def run(scene: Path, out: Path, *extra: str) -> int:
    return main(["edit", str(scene), "--out", str(out), "--no-report", *extra])


def test_tiny_scene_runs(tiny_inputs: Path, tmp_path: Path) -> None:
    assert run(tiny_inputs, tmp_path / "out") == 0
    assert (tmp_path / "out" / MARKER).is_file()


# ---------------------------------------------------------------- plausible bounds


@pytest.mark.parametrize("ft", ["5e-324", "1e300", "100", "2", "0.00001"])
def test_implausible_frame_time(tmp_path: Path, ft: str) -> None:
    p = tmp_path / "a.bvh"
    p.write_text(tiny_bvh(frame_time=ft))
    with pytest.raises(InputError, match=r"line \d+: 'Frame Time: .*not a plausible"):
        read_bvh(p)


def test_plausible_frame_time_edges(tmp_path: Path) -> None:
    p = tmp_path / "a.bvh"
    for ft in ("1", "0.0001"):
        p.write_text(tiny_bvh(frame_time=ft))
        assert read_bvh(p).fps == pytest.approx(1 / float(ft))


def test_frames_count_checked_before_reading(tmp_path: Path) -> None:
    p = tmp_path / "a.bvh"
    p.write_text(tiny_bvh().replace("Frames: 60", f"Frames: {limits.MAX_SOURCE_FRAMES + 1}"))
    with pytest.raises(InputError, match="more than the 1000000 frames"):
        read_bvh(p)


@pytest.mark.parametrize("fps", [1e6, 1e7, 0.5, 1001])
def test_output_fps_bounded(tmp_path: Path, fps: float, capsys) -> None:
    scene = write_tiny_inputs(tmp_path, tiny_scene(output_fps=fps))
    assert run(scene, tmp_path / "out") == 2
    assert "scene.output_fps" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_output_frames_bounded_before_sampling(tmp_path: Path, monkeypatch, capsys) -> None:
    # 60 frames at 30 fps (about 2 s) at 1000 output fps: about 2000 output frames
    scene = write_tiny_inputs(tmp_path, tiny_scene(output_fps=1000))
    monkeypatch.setattr(limits, "MAX_OUTPUT_FRAMES", 1500)

    def no_timeline(*a, **k):
        raise AssertionError("a timeline was sampled")

    monkeypatch.setattr("kinesync.timeline.sample_timeline", no_timeline)
    monkeypatch.setattr("kinesync.result.sample_timeline", no_timeline, raising=False)
    assert run(scene, tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert re.search(r"output frames at output_fps = 1000, more than the 1500", err)
    monkeypatch.setattr(limits, "MAX_OUTPUT_FRAMES", 2500)
    monkeypatch.undo()
    assert run(scene, tmp_path / "out") == 0


# ---------------------------------------------------------------- scene type confusions

SCENE_CASES = [
    ("[scene]\n", "timing = []\n[scene]\n", r"key 'timing': must be a table"),
    ('[scene]\nup = "y"\noutput_fps = 30\n', "scene = 5\n", r"key 'scene': must be a table"),
    ("[scene]\n", "evaluation = 1.5\n[scene]\n", r"key 'evaluation': must be a table"),
    ("[scene]\n", "path = \"x\"\n[scene]\n", r"key 'path': must be a table"),
    ("[scene]\n", "placement = 3\n[scene]\n", r"key 'placement': must be a table"),
    ('bvh = "a.bvh"', 'bvh = ""', r"performers\[1\].bvh': must be a non-empty path"),
    ('bvh = "a.bvh"', 'bvh = 5', r"performers\[1\].bvh': must be a non-empty path"),
    ('bvh = "a.bvh"', 'bvh = "' + "a" * 5000 + '.bvh"', r"performers\[1\].bvh': .*5004 char"),
    ('bvh = "a.bvh"', 'bvh = "a\\u0000.bvh"', r"performers\[1\].bvh': .*NUL"),
    ("output_fps = 30\n", "output_fps = 30\n[path]\nhold = 1e15\n", r"path.hold': must be in"),
    ("output_fps = 30\n", "output_fps = 30\n[path]\nalpha = 1e300\n", r"path.alpha"),
    ('units = "m"', "units = 1e300", r"performers\[1\].units': 1e\+300 metres per unit"),
    ('units = "m"', "units = 1e-300", r"performers\[1\].units'"),
    ("offset = [1.0, 0.0, 0.0]", "offset = [1e200, 0.0, 0.0]", r"relations\[1\].offset'"),
    ('keyframes = [0, 25, 45]', 'keyframes = [0, 25, 45]\nplace = { translate = [0, 0, 1e200] }',
     r"performers\[2\].place.translate'"),
    ('keyframes = [0, 25, 45]', 'keyframes = [0, 25, 45]\nplace = { yaw_deg = 1e300 }',
     r"performers\[2\].place.yaw_deg'"),
    ('keyframes = [0, 25, 45]', 'keyframes = [0, 25, 45]\nfloor = 1e300',
     r"performers\[2\].floor'"),
    ("output_fps = 30\n", "output_fps = 30\nfloor = -1e300\n", r"scene.floor'"),
    ('bvh = "b.bvh"', 'mesh = "m/*.obj"\nfps = 1e9', r"performers\[2\].fps'"),
    ("offset = [0.8, 0.0, 0.0]\n",
     'offset = [0.8, 0.0, 0.0]\n[evaluation]\nreference = { A = 5, B = "b.bvh" }\n',
     r"evaluation.reference.A': must be a non-empty path string, got 5"),
    ("offset = [0.8, 0.0, 0.0]\n",
     'offset = [0.8, 0.0, 0.0]\n[evaluation]\nreference = { A = ["a"], B = "b.bvh" }\n',
     r"evaluation.reference.A'"),
]


@pytest.mark.parametrize(("old", "new", "match"), SCENE_CASES)
def test_scene_type_confusions(tmp_path: Path, old: str, new: str, match: str,
                               capsys) -> None:
    assert old in SCENE
    scene = write_tiny_inputs(tmp_path, SCENE.replace(old, new, 1))
    with pytest.raises(InputError, match=match):
        load_scene(scene)
    assert run(scene, tmp_path / "out") == 2
    assert "scene.toml" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_joint_far_away_refused(tmp_path: Path) -> None:
    """Finite values that become astronomic in metres are refused (report.json would hold
    non-finite numbers)."""
    text = tiny_bvh()
    rows = text.split("Frame Time: 0.0333333\n")
    body = rows[1].split("\n")
    body[3] = "1e200 " + " ".join(body[3].split()[1:])
    (tmp_path / "a.bvh").write_text(rows[0] + "Frame Time: 0.0333333\n" + "\n".join(body))
    with pytest.raises(InputError, match="more than 100000 m from the origin"):
        read_bvh(tmp_path / "a.bvh")


def test_scene_encoding_error_names_the_line(tmp_path: Path) -> None:
    scene = write_tiny_inputs(tmp_path)
    data = scene.read_bytes().replace(b'name = "B"', b'name = "B\xff"')
    scene.write_bytes(data)
    line = data[: data.index(b"\xff")].count(b"\n") + 1
    with pytest.raises(InputError, match=rf"scene.toml, line {line}: not UTF-8 text"):
        load_scene(scene)


def test_replace_cannot_make_an_invalid_scene(tiny_inputs: Path) -> None:
    scene = load_scene(tiny_inputs)
    for bad in (-5.0, 0.0, 1e7, float("nan")):
        with pytest.raises(InputError, match="Scene.output_fps"):
            dataclasses.replace(scene, output_fps=bad)
    with pytest.raises(InputError, match="name"):
        dataclasses.replace(scene.performers[0], name="..")
    with pytest.raises(InputError, match="metres_per_unit"):
        dataclasses.replace(scene.performers[0], metres_per_unit=1e300)
    with pytest.raises(InputError, match="hold"):
        dataclasses.replace(scene, path_params=dataclasses.replace(scene.path_params,
                                                                   hold=1e15))
    a, b = scene.performers
    with pytest.raises(InputError, match="A_before.bvh"):
        dataclasses.replace(scene, performers=(a, dataclasses.replace(b, name="A_before")))


def test_singular_path_problem_is_an_input_error(tiny_inputs: Path, monkeypatch) -> None:


    def singular(*a, **k):
        raise np.linalg.LinAlgError("3-th leading minor not positive definite")

    monkeypatch.setattr(compose_mod.path, "solve_segment", singular)
    with pytest.raises(InputError, match="path problem .* cannot be solved"):
        compose_mod.compose(load_scene(tiny_inputs))


# ---------------------------------------------------------------- performer names


def _named(a: str, b: str) -> str:
    """The tiny scene with performers named ``a`` and ``b``."""
    pa, pb = tiny_performers()
    return tiny_scene([dataclasses.replace(pa, name=a), dataclasses.replace(pb, name=b)])



@pytest.mark.parametrize("name", ["..", ".", "A.bvh", "timeline.csv", "a/b", "A B", "Ä",
                                  "x" * 65, "-\n", "con\0"])
def test_unsafe_performer_names(tmp_path: Path, name: str, capsys) -> None:
    scene = write_tiny_inputs(tmp_path, _named(name, "B"))
    with pytest.raises(InputError, match=r"performers\[1\].name"):
        load_scene(scene)
    assert run(scene, tmp_path / "out") == 2
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh", "b.bvh", "scene.toml"]


@pytest.mark.parametrize(("a", "b", "file"), [("A", "A_before", "A_before.bvh"),
                                              ("A", "a", "a.bvh"),
                                              ("X_root", "X_root", None)])
def test_colliding_performer_names(tmp_path: Path, a: str, b: str, file: str | None) -> None:
    scene = write_tiny_inputs(tmp_path, _named(a, b))
    match = f"would both write '{file}'" if file else "two performers are named"
    with pytest.raises(InputError, match=match):
        load_scene(scene)


def test_safe_names_accepted(tmp_path: Path) -> None:
    scene = write_tiny_inputs(tmp_path, _named("Lead_1", "follow-2"))
    assert load_scene(scene).names == ("Lead_1", "follow-2")


# ---------------------------------------------------------------- special files


def _subprocess_edit(scene: Path, out: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    code = ("import sys; from kinesync.cli import main; "
            "sys.exit(main(['edit', sys.argv[1], '--out', sys.argv[2], '--no-report']))")
    return subprocess.run([sys.executable, "-c", code, str(scene), str(out)],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("which", ["bvh", "scene"])
def test_fifo_input_does_not_hang(tmp_path: Path, which: str) -> None:
    scene = write_tiny_inputs(tmp_path)
    target = tmp_path / "a.bvh" if which == "bvh" else scene
    target.unlink()
    os.mkfifo(target)
    r = _subprocess_edit(scene, tmp_path / "out", timeout=60)  # a hang fails here
    assert r.returncode == 2, r.stderr
    assert "FIFO" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("dev", ["/dev/zero", "/dev/urandom"])
def test_device_as_input(tmp_path: Path, dev: str, capsys) -> None:
    if not Path(dev).exists():
        pytest.skip(f"no {dev}")
    a, b = tiny_performers()
    scene = write_tiny_inputs(tmp_path, tiny_scene([dataclasses.replace(a, bvh=dev), b]))
    assert run(scene, tmp_path / "out") == 2
    assert "character device" in capsys.readouterr().err
    with pytest.raises(InputError, match="character device"):
        load_scene(Path(dev))


@pytest.mark.parametrize("which", ["bvh", "scene"])
def test_huge_sparse_file_not_read(tmp_path: Path, which: str, capsys) -> None:
    scene = write_tiny_inputs(tmp_path)
    big = tmp_path / "a.bvh" if which == "bvh" else scene
    with open(big, "r+b") as fh:
        fh.truncate(8 << 30)  # 8 GiB, sparse: no disk used
    if which == "scene":
        with pytest.raises(InputError, match="8192 MiB, more than the 16 MiB"):
            load_scene(scene)
    else:
        assert run(scene, tmp_path / "out") == 2
        assert "8192 MiB, more than the 512 MiB" in capsys.readouterr().err


def test_gzip_bomb_bounded(tmp_path: Path, monkeypatch) -> None:
    import gzip

    p = tmp_path / "a.bvh.gz"
    p.write_bytes(gzip.compress(tiny_bvh().encode() + b" " * 5_000_000))
    assert p.stat().st_size < 100_000
    monkeypatch.setitem(files.MAX_BYTES, "bvh", 1_000_000)
    with pytest.raises(InputError, match="larger than 0 MiB|larger than"):
        read_bvh(p)


def test_folder_as_bvh_and_scene(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is a folder"):
        read_bvh(tmp_path)
    with pytest.raises(InputError, match="is a folder"):
        load_scene(tmp_path)


def test_symlink_loop_input(tmp_path: Path) -> None:
    loop = tmp_path / "loop.bvh"
    loop.symlink_to(loop)
    with pytest.raises(InputError, match="symbolic link loop"):
        read_bvh(loop)


# ---------------------------------------------------------------- mesh frames

OBJ = b"# frame\nv 0 0 0\nv 1 0 0\nv 0 1 1\nf 1 2 3\n"


def _mesh_scene(tmp_path: Path, n: int = 50) -> Path:
    m = tmp_path / "m"
    m.mkdir(parents=True)
    for i in range(n):
        (m / f"f_{i:03d}.obj").write_bytes(OBJ.replace(b"v 0 0 0", f"v {i * 0.02} 0 0".encode()))
    b = {"bvh": None, "mesh": "m/f_%03d.obj", "fps": 25, "root": "centroid"}
    return write_tiny_inputs(tmp_path, tiny_scene(tiny_performers(b)))


def test_mesh_scene_runs(tmp_path: Path) -> None:
    assert run(_mesh_scene(tmp_path), tmp_path / "out", "--jobs", "1") == 0


@pytest.mark.parametrize("kind", ["folder", "fifo", "loop", "dangling"])
def test_bad_mesh_frame_named(tmp_path: Path, kind: str, capsys) -> None:
    scene = _mesh_scene(tmp_path)
    frame = tmp_path / "m" / "f_007.obj"
    frame.unlink()
    if kind == "folder":
        frame.mkdir()
        want = "is a folder, not a mesh frame file"
    elif kind == "fifo":
        os.mkfifo(frame)
        want = "is a FIFO (named pipe), not a mesh frame file"
    elif kind == "loop":
        frame.symlink_to(frame)
        want = "symbolic link loop"
    else:
        frame.symlink_to(tmp_path / "nowhere.obj")
        want = "mesh frame file not found"
    assert run(scene, tmp_path / "out", "--jobs", "1") == 2
    err = capsys.readouterr().err
    assert "f_007.obj" in err and want in err, err
    assert "missing" not in err


def test_unreadable_obj_frame_eio(tmp_path: Path, monkeypatch, capsys) -> None:
    """An I/O error while reading a frame (a failing disk) is an InputError naming it."""
    scene = _mesh_scene(tmp_path)
    real_fdopen = os.fdopen

    class Failing:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.fh.close()

        def read(self, *a):
            raise OSError(errno.EIO, "Input/output error")

        def close(self):
            self.fh.close()

    def fdopen(fd, *a, **k):
        fh = real_fdopen(fd, *a, **k)
        return Failing(fh) if fh.name and str(tmp_path / "m") in _fd_path(fd) else fh

    monkeypatch.setattr(files.os, "fdopen", fdopen)
    assert run(scene, tmp_path / "out", "--jobs", "1") == 2
    err = capsys.readouterr().err
    assert "f_000.obj" in err and "Input/output error" in err


def _fd_path(fd: int) -> str:
    try:
        return os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return ""


def test_cr_only_obj_message(tmp_path: Path, capsys) -> None:
    scene = _mesh_scene(tmp_path)
    frame = tmp_path / "m" / "f_003.obj"
    frame.write_bytes(OBJ.replace(b"\n", b"\r"))
    assert run(scene, tmp_path / "out", "--jobs", "1") == 2
    err = capsys.readouterr().err
    assert "CR only" in err and "f_003.obj" in err and "empty mesh" not in err


def test_ply_nan_frame_without_numpy_warning(tmp_path: Path, capsys) -> None:


    scene = _mesh_scene(tmp_path, n=50)
    for f in (tmp_path / "m").iterdir():
        v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], dtype="<f4")
        if f.name == "f_004.obj":
            v.view(np.uint32)[0, 0] = 0x7FA00000  # a signalling NaN: warns when cast
        head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
                b"property float y\nproperty float z\nend_header\n")
        f.with_suffix(".ply").write_bytes(head + v.tobytes())
        f.unlink()
    scene.write_text(scene.read_text().replace("f_%03d.obj", "f_%03d.ply"))
    with warnings_as_errors():
        assert run(scene, tmp_path / "out", "--jobs", "1") == 2
    err = capsys.readouterr().err
    assert "f_004.ply" in err and "not finite" in err and "Warning" not in err


class warnings_as_errors:
    def __enter__(self):
        import warnings

        self.cm = warnings.catch_warnings()
        self.cm.__enter__()
        warnings.simplefilter("error", RuntimeWarning)

    def __exit__(self, *a):
        self.cm.__exit__(*a)


def test_an_unknown_contact_joint_names_the_performer_and_the_nearest(tmp_path, capsys):
    """`contact = ["LeftFot", ...]`: exit 2, naming the performer, the nearest joint names
    and that "root" is every performer's joint."""
    from kinesync.tools.scene_file import scene_document, scene_text

    text = scene_text(scene_document(
        tiny_performers(), [{"keyframe": 2, "contact": ["LeftFot", "root"]},
                            {"keyframe": 3, "offset": [0.8, 0.0, 0.0]}], output_fps=30))
    scene = write_tiny_inputs(tmp_path, text)
    assert main(["edit", str(scene), "--out", str(tmp_path / "r")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "A has no joint 'LeftFot'; nearest: LeftFoot" in err
    assert '"root" is its root' in err
    assert not (tmp_path / "r").exists()
