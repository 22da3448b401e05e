"""Hardened III (issue 37): every writer checked, every reader bounded, a studio nobody can
hold. One test (or a few) per point of the third adversarial campaign; each fails on the
code before it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import stat
from pathlib import Path

import pytest

from kinesync.cli import main
from kinesync.errors import InputError, OutputError
from kinesync.io import files


def run(*args: str) -> tuple[int, str]:
    """``kinesync ARGS`` in this process: exit status and what it printed."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        try:
            rc = main(list(args))
        except SystemExit as e:
            rc = int(e.code or 0)
    text = buf.getvalue()
    assert "Traceback" not in text, text
    return rc, text


def tree(folder: Path) -> dict[str, bytes | str]:
    """Every entry under ``folder``: a file's bytes, a link's target, a FIFO as "fifo"."""
    out: dict[str, bytes | str] = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif stat.S_ISFIFO(os.lstat(p).st_mode):
            out[rel] = "fifo"
        elif p.is_file():
            out[rel] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def result(demo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the demo's result folder (skeleton A, 3D video B)."""
    dst = tmp_path_factory.mktemp("hardened3") / "result"
    shutil.copytree(demo_session / "result", dst)
    return dst


@pytest.fixture
def mesh_take(demo_session: Path, tmp_path: Path) -> Path:
    """The first 12 frames of the demo's 3D video B (``frame_%05d.ply``) in a folder of
    their own."""
    d = tmp_path / "M"
    d.mkdir()
    for f in sorted((demo_session / "input" / "B_mesh").glob("*.ply"))[:12]:
        shutil.copy(f, d / f.name)
    return d


# ----------------------------------------------------------------- 1-4: the one writer

def test_new_never_replaces_a_take(tiny_inputs: Path, mesh_take: Path,
                                   tmp_path: Path) -> None:
    """1. ``new --out`` naming a take, a link to a take or a frame inside a mesh take is
    refused, --force or not, before any work; the takes are unchanged."""
    a, b = tiny_inputs.parent / "a.bvh", tiny_inputs.parent / "b.bvh"
    before = tree(tiny_inputs.parent), tree(mesh_take)
    link = tmp_path / "scene_link.toml"
    link.symlink_to(a)
    frame = sorted(mesh_take.iterdir())[0]
    for takes, out in (((a, b), a), ((a, b), link), ((a, mesh_take), frame),
                       ((a, mesh_take / "frame_%05d.ply"), frame)):
        rc, text = run("new", *map(str, takes), "--out", str(out), "--force",
                       *(["--fps", "25"] if mesh_take in (takes[1], takes[1].parent) else []))
        assert rc == 2, text
        assert "input" in text or "symbolic link" in text, text
    assert (tree(tiny_inputs.parent), tree(mesh_take)) == before
    rc, text = run("new", str(a), str(b), "--out", str(tmp_path / "s.toml"), "--max", "0")
    assert rc == 2 and "--max" in text and not (tmp_path / "s.toml").exists()


def test_synth_writes_frames_through_the_checked_writer(tiny_inputs: Path,
                                                        tmp_path: Path) -> None:
    """2. ``synth --out``: a link planted as a frame name is never written through, a FIFO
    named like a frame is refused at once (no hang), an existing frame with other bytes is
    replaced only with --force; on a refusal nothing in the folder changes."""
    a = tiny_inputs.parent / "a.bvh"
    out = tmp_path / "video"
    args = ("synth", str(a), "--units", "cm", "--format", "obj", "--voxel", "0.08",
            "--out", str(out))
    assert run(*args)[0] == 0
    frames = sorted(out.iterdir())
    assert len(frames) > 3 and frames[0].name == "frame_00000.obj"
    assert run(*args)[0] == 0        # the same frames again: nothing to replace
    victim = tmp_path / "victim.txt"
    victim.write_text("victim")
    frames[1].unlink()
    frames[1].symlink_to(victim)
    mine = frames[2].read_bytes() + b"# mine\n"
    frames[2].write_bytes(mine)
    os.unlink(frames[3])
    os.mkfifo(frames[3])
    kept = tree(out)
    for extra in ((), ("--force",)):
        rc, text = run(*args, *extra)
        assert rc == 2 and ("symbolic link" in text or "FIFO" in text), text
        assert tree(out) == kept and victim.read_text() == "victim"
    frames[1].unlink()
    os.unlink(frames[3])
    rc, text = run(*args)
    assert rc == 2 and "--force" in text and frames[2].read_bytes() == mine
    assert run(*args, "--force")[0] == 0 and frames[2].read_bytes() != mine
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_demo_keeps_a_saved_scene_and_never_writes_through_a_link(tmp_path: Path,
                                                                  demo_session: Path) -> None:
    """3. ``demo --out D`` again leaves an identical D/input as it is, refuses to replace a
    scene the studio saved (other bytes) without --force, and never writes through a link
    planted as one of its inputs."""
    d = tmp_path / "D"
    shutil.copytree(demo_session / "input", d / "input")
    scene = d / "input" / "scene.toml"
    assert run("demo", "--out", str(d))[0] == 0
    saved = scene.read_text() + "# saved by the studio\n"
    scene.write_text(saved)
    rc, text = run("demo", "--out", str(d))
    assert rc == 2 and "--force" in text and scene.read_text() == saved
    victim = tmp_path / "victim.bvh"
    victim.write_text("victim")
    (d / "input" / "A.bvh").unlink()
    (d / "input" / "A.bvh").symlink_to(victim)
    rc, text = run("demo", "--out", str(d), "--force")
    assert rc == 2 and "symbolic link" in text
    assert victim.read_text() == "victim" and scene.read_text() == saved
    (d / "input" / "A.bvh").unlink()
    assert run("demo", "--out", str(d), "--force")[0] == 0
    assert scene.read_text() == (demo_session / "input" / "scene.toml").read_text()


def test_make_benchmark_writes_through_the_checked_writer(tiny_inputs: Path,
                                                          tmp_path: Path) -> None:
    """3. ``make-benchmark --out``: benchmark.json is never written through a link, a
    scene.toml with other bytes is replaced only with --force, an input never."""
    a, b = tiny_inputs.parent / "a.bvh", tiny_inputs.parent / "b.bvh"
    out = tmp_path / "bench"
    args = ("make-benchmark", str(a), str(b), "--seed", "1", "--units", "0.01", "--out",
            str(out))
    assert run(*args)[0] == 0
    assert run(*args)[0] == 0
    victim = tmp_path / "victim.json"
    victim.write_text("victim")
    (out / "benchmark.json").unlink()
    (out / "benchmark.json").symlink_to(victim)
    (out / "scene.toml").write_text("# mine\n")
    kept = tree(out)
    rc, text = run(*args, "--force")
    assert rc == 2 and "symbolic link" in text and tree(out) == kept
    (out / "benchmark.json").unlink()
    rc, text = run(*args)
    assert rc == 2 and "--force" in text and (out / "scene.toml").read_text() == "# mine\n"
    assert run(*args, "--force")[0] == 0 and "[[performers]]" in (out / "scene.toml").read_text()
    assert victim.read_text() == "victim"
    taken = tiny_inputs.parent / "A.bvh"   # --out the takes' own folder: A.bvh is new there,
    shutil.copy(a, taken)                  # but an input named A.bvh is never replaced
    rc, text = run("make-benchmark", str(taken), str(b), "--seed", "1", "--units", "0.01",
                   "--out", str(tiny_inputs.parent), "--force")
    assert rc == 2 and "input" in text and taken.read_bytes() == a.read_bytes()


def test_two_stages_of_one_stem_keep_their_own_clips(demo: Path, tmp_path: Path) -> None:
    """4. ``s.usdc`` then ``s.usda`` (one stem): each has its own clip folder, and the first
    stage still shows B's mesh with all its points."""
    from pxr import Usd, UsdGeom

    res = demo / "result"
    c, a = tmp_path / "s.usdc", tmp_path / "s.usda"
    assert run("export", str(res), "--usd", str(c), "--chunk-frames", "50")[0] == 0
    assert run("export", str(res), "--usd", str(a), "--chunk-frames", "50", "--force")[0] == 0
    for path in (c, a):
        stage = Usd.Stage.Open(str(path))
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/B/B_mesh"))
        for t in (10, 120, 200):
            assert len(mesh.GetPointsAttr().Get(t)) > 100, (path, t)
    assert (tmp_path / "s_usdc_clips").is_dir() and (tmp_path / "s_usda_clips").is_dir()


def test_writer_refuses_every_link(tmp_path: Path) -> None:
    """The one checked writer never writes through a symbolic link (to a file, to a missing
    file), --force or not."""
    victim = tmp_path / "victim"
    victim.write_text("victim")
    link = tmp_path / "out.html"
    link.symlink_to(victim)
    for kw in ({}, {"force": True}, {"replace": True}):
        with pytest.raises(OutputError, match="symbolic link"):
            files.write_output(link, b"x", **kw)
    assert victim.read_text() == "victim" and link.is_symlink()


def test_batch_out_never_through_a_link(tiny_inputs: Path, tmp_path: Path) -> None:
    """19. ``batch --out`` a link to a folder is refused as ``edit --out`` refuses it."""
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "results"
    link.symlink_to(real)
    rc, text = run("batch", str(tiny_inputs), "--out", str(link), "--no-report")
    assert rc == 2 and "symbolic link" in text and not list(real.iterdir())
    rc, text = run("edit", str(tiny_inputs), "--out", str(link))
    assert rc == 2 and "symbolic link" in text


def test_edit_out_and_usd_never_inside_a_take_frames(tiny_inputs: Path, mesh_take: Path,
                                                     tmp_path: Path) -> None:
    """19. ``edit --out`` and ``--usd`` inside a mesh take's folder of frames are refused
    before any work."""
    text = tiny_inputs.read_text().replace('bvh = "b.bvh"',
                                           f'mesh = "{mesh_take}/frame_%05d.ply"\nfps = 25', 1)
    tiny_inputs.write_text(text)
    kept = tree(mesh_take)
    rc, out = run("edit", str(tiny_inputs), "--out", str(mesh_take / "result"))
    assert rc == 2 and "inside the frames" in out
    rc, out = run("edit", str(tiny_inputs), "--out", str(tmp_path / "r"), "--usd",
                  str(mesh_take / "s.usdc"))
    assert rc == 2 and "inside the frames" in out
    assert tree(mesh_take) == kept and not (tmp_path / "r").exists()


def test_studio_save_never_through_a_link_nor_onto_a_fifo(tiny_inputs: Path,
                                                          tmp_path: Path) -> None:
    """13/19. Save onto a scene file that became a link is refused (the link's file is
    unchanged), onto one that became a FIFO refused at once (the lock is not held)."""
    from kinesync.studio.session import Session

    s = Session(tiny_inputs)
    text = tiny_inputs.read_text()
    victim = tmp_path / "victim.toml"
    victim.write_text(text)
    tiny_inputs.unlink()
    tiny_inputs.symlink_to(victim)
    with pytest.raises((InputError, OutputError), match="symbolic link"):
        s.save()
    assert victim.read_text() == text
    tiny_inputs.unlink()
    os.mkfifo(tiny_inputs)
    with pytest.raises((InputError, OutputError), match="FIFO"):
        s.save()
    assert stat.S_ISFIFO(os.lstat(tiny_inputs).st_mode)


# ----------------------------------------------------------------- 9: one number check

BIG = "9" * 400   # an integer no float holds (TOML and JSON read it)


@pytest.mark.parametrize(("key", "change"), [
    ("scene.output_fps", lambda t: t.replace("output_fps = 30", f"output_fps = {BIG}")),
    ("performers[1].units", lambda t: t.replace('units = "m"', f"units = {BIG}", 1)),
    ("path.gamma", lambda t: t.replace("[[performers]]", f"[path]\ngamma = {BIG}\n\n"
                                       "[[performers]]", 1)),
    ("performers[2].place.yaw_deg", lambda t: t.replace(
        'bvh = "b.bvh"', f'bvh = "b.bvh"\nplace = {{ yaw_deg = {BIG} }}', 1)),
    ("relations[1].offset", lambda t: t.replace("offset = [1.0, 0.0, 0.0]",
                                                f"offset = [{BIG}, 0.0, 0.0]", 1)),
    ("performers[1].keyframes", lambda t: t.replace("keyframes = [0, 20, 40]",
                                                    f"keyframes = [0, 20, {BIG}]", 1)),
    ("performers[1].trim_first", lambda t: t.replace(
        'bvh = "a.bvh"', f'bvh = "a.bvh"\ntrim_first = {BIG}', 1)),
])
def test_huge_integers_in_a_scene_are_refused(tiny_inputs: Path, tmp_path: Path, key: str,
                                              change) -> None:
    """9. A scene value of 400 digits is exit 2 naming its key (not an OverflowError)."""
    text = change(tiny_inputs.read_text())
    assert BIG in text
    tiny_inputs.write_text(text)
    rc, out = run("edit", str(tiny_inputs), "--out", str(tmp_path / "r"))
    assert rc == 2 and key in out, out
    assert len(out) < 2000


def test_one_number_check() -> None:
    from kinesync.limits import number_problem

    assert number_problem(10 ** 400) == "is beyond what a float holds"
    assert number_problem(-(10 ** 400), lo=0) == "is beyond what a float holds"
    assert number_problem(float("nan")) == "is not finite"
    assert number_problem(True) == "is not a number" and number_problem("1") == "is not a number"
    assert number_problem(2.5, whole=True) == "is not a whole number"
    assert number_problem(10 ** 300, hi=1e9) == "must be at most 1e+09"
    assert number_problem(3, 0, 3, whole=True) is None and number_problem(0.5, 0.0, 1.0) is None


@pytest.mark.parametrize(("file", "change"), [
    ("B/timeline.json", lambda t: t.__setitem__("yaw_deg", 10 ** 400)),
    ("B/timeline.json", lambda t: t["output"][0].__setitem__("source_frame", 10 ** 400)),
    ("B/timeline.json", lambda t: t["before"].__setitem__("offset_m", [10 ** 400, 0, 0])),
    ("report.json", lambda r: r.__setitem__("output_fps", 10 ** 400)),
    ("report.json", lambda r: r["keyframes"][1].__setitem__("time_s", 10 ** 400)),
    ("report.json", lambda r: r["metrics"].__setitem__("count", 10 ** 400)),
    ("report.json", lambda r: r.__setitem__("schema", True)),
])
def test_huge_integers_in_a_result_are_refused(result: Path, tmp_path: Path, file: str,
                                               change) -> None:
    """9/19. A result's field of 400 digits (or ``"schema": true``) is exit 2 in view and
    export, never a traceback."""
    d = tmp_path / "r"
    shutil.copytree(result, d)
    doc = json.loads((d / file).read_text())
    change(doc)
    (d / file).write_text(json.dumps(doc))
    assert run("view", str(d), "--export", str(tmp_path / "x.html"))[0] == 2
    assert run("export", str(d), "--usd", str(tmp_path / "x.usdc"))[0] == 2
    assert not (tmp_path / "x.html").exists()


def test_studio_refuses_huge_integers_with_400(tiny_inputs: Path) -> None:
    """9. PUT /api/scene and POST /api/relation with a 400-digit integer are 400."""
    from kinesync.studio import start_server

    from .test_hardened import _Raw

    url, stop, session = start_server(tiny_inputs)
    try:
        c = _Raw(url)
        data = json.loads(json.dumps(session.data))
        data["scene"]["output_fps"] = 10 ** 400
        code, body = c.call("PUT", "/api/scene", json.dumps(data).encode())
        assert code == 400 and "output_fps" in body["error"], body
        code, body = c.call("POST", "/api/relation", json.dumps(
            {"frames": {"A": 10 ** 400, "B": 3}}).encode())
        assert code == 400, body
        assert c.call("GET", "/api/scene")[0] == 200
    finally:
        stop()
