"""Hardened III: every writer checked, every reader bounded, a studio nobody can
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
    ("report.json", lambda r: r["performers"][1]["duration_s"].__setitem__("before",
                                                                           10 ** 400)),
    ("B/timeline.json", lambda t: t["before"].__setitem__("offset_m", [10 ** 400, 0, 0])),
    ("report.json", lambda r: r.__setitem__("output_fps", 10 ** 400)),
    ("report.json", lambda r: r["events"][1].__setitem__("time_s", 10 ** 400)),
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


# ----------------------------------------------------------------- 5-7, 15-17: bounded reads

@pytest.fixture(scope="module")
def splat_inputs(demo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo with B as 3D Gaussian splats (degree 3, 200 a frame, no skeleton, its
    ``splat`` key left out: recognised by the frames): the scene's path."""
    import re

    from kinesync.tools.splat import splat_sequence_of_meshes

    root = tmp_path_factory.mktemp("splat3")
    src = demo_session / "input"
    splat_sequence_of_meshes(sorted((src / "B_mesh").glob("frame_*.ply")), root / "B_splat",
                             per_frame=200, degree=3)
    shutil.copy(src / "A.bvh", root / "A.bvh")
    for w in src.glob("*.wav"):           # the demo's sounds go with its scene
        shutil.copy(w, root / w.name)
    fps = 1.0 / float(re.search(r"Frame Time:\s*(\S+)", (src / "B.bvh").read_text())[1])
    text = (src / "scene.toml").read_text()
    text = text.replace('bvh = "B.bvh"\nmesh = "B_mesh/frame_%05d.ply"',
                        f'mesh = "B_splat/splat_%05d.ply"\nfps = {fps}')
    (root / "scene.toml").write_text(text[: text.index("[evaluation]")])
    return root / "scene.toml"


@pytest.fixture
def splat_copy(splat_inputs: Path, tmp_path: Path) -> Path:
    """A private copy of :func:`splat_inputs` (its scene's path)."""
    d = tmp_path / "in"
    shutil.copytree(splat_inputs.parent, d)
    return d / "scene.toml"


@pytest.fixture(scope="module")
def splat_result(splat_inputs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("splat3_out") / "result"
    assert run("edit", str(splat_inputs), "--out", str(out), "--no-report")[0] == 0
    return out


def _claim_vertices(path: Path, n: int) -> None:
    """Rewrite the PLY header of ``path`` to claim ``n`` vertices (the body as it is)."""
    data = path.read_bytes()
    head_end = data.index(b"end_header\n")
    head = data[:head_end].decode()
    import re

    head = re.sub(r"element vertex \d+", f"element vertex {n}", head)
    path.write_bytes(head.encode() + data[head_end:])


def test_splat_header_beyond_its_file_is_truncated(splat_result: Path, tmp_path: Path) -> None:
    """5. A rewritten splat frame whose header claims 10^9 vertices over its short body:
    exit 2 "truncated" in view --export and export --usd, 400 from /api/splat (not a
    MemoryError, an OverflowError or a 500)."""
    from kinesync.io.ply import read_ply_columns
    from kinesync.viewer import start_server
    from kinesync.viewer.frames import splat_frame

    d = tmp_path / "r"
    shutil.copytree(splat_result, d)
    tl = json.loads((d / "B" / "timeline.json").read_text())
    frames = [d / "B" / f["file"] for f in tl["frames"]]
    for f in frames:
        _claim_vertices(f, 10 ** 9)
    with pytest.raises(InputError, match="truncated"):
        read_ply_columns(frames[0], ("x", "y", "z"))
    with pytest.raises(InputError, match="truncated"):
        splat_frame(frames[0], 1.0, [0.0, 0.0, 0.0], "y")
    rc, text = run("view", str(d), "--export", str(tmp_path / "x.html"))
    assert rc == 2 and "truncated" in text, text
    rc, text = run("export", str(d), "--usd", str(tmp_path / "x.usdc"))
    assert rc == 2 and "truncated" in text, text
    import urllib.error
    import urllib.request

    url, stop = start_server(d, port=0)
    try:
        s = tl["frames"][0]["source_frame"]
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"{url}api/splat/B/after/{s}", timeout=30)
        assert e.value.code == 400 and b"truncated" in e.value.read()
    finally:
        stop()


def test_a_sequence_is_one_kind_of_frame(splat_copy: Path, demo_session: Path,
                                         tmp_path: Path) -> None:
    """15. A plain mesh among splat frames, or a splat frame of another SH degree, is
    refused at edit, naming the frame (not taken for the first frame's kind)."""
    from kinesync.tools.splat import splat_sequence_of_meshes

    folder = splat_copy.parent / "B_splat"
    odd = folder / "splat_00005.ply"
    kept = odd.read_bytes()
    shutil.copy(demo_session / "input" / "B_mesh" / "frame_00005.ply", odd)
    rc, text = run("edit", str(splat_copy), "--out", str(tmp_path / "r1"))
    assert rc == 2 and "splat_00005.ply" in text and "first frame" in text, text
    one = splat_sequence_of_meshes([demo_session / "input" / "B_mesh" / "frame_00005.ply"],
                                   tmp_path / "deg1", per_frame=50, degree=1)[0]
    shutil.copy(one, odd)
    rc, text = run("edit", str(splat_copy), "--out", str(tmp_path / "r2"))
    assert rc == 2 and "SH degree 1" in text and "SH degree 3" in text, text
    odd.write_bytes(kept)
    assert run("edit", str(splat_copy), "--out", str(tmp_path / "r3"), "--no-report")[0] == 0


@pytest.mark.parametrize(("field", "value", "words"), [
    ("rot_0", float("nan"), "rotation that is not finite"),
    ("rot_2", float("inf"), "rotation that is not finite"),
    ("rot", 0.0, "zero rotation"),
    ("scale_1", float("inf"), "scale that is not finite"),
])
def test_splats_with_bad_rotations_or_scales_are_refused(splat_copy: Path, tmp_path: Path,
                                                         field: str, value: float,
                                                         words: str) -> None:
    """17. A NaN, infinite or zero quaternion, or an infinite scale, is refused at edit
    naming the frame and the splat (not written into the edited frame and the stage)."""
    import numpy as np

    from kinesync.io.ply import read_ply_header

    f = splat_copy.parent / "B_splat" / "splat_00007.ply"
    h = read_ply_header(f)
    v = h.element("vertex")
    assert v is not None
    rows = np.fromfile(f, dtype=v.row_dtype("<"), offset=h.size, count=v.count)
    for name in ([f"rot_{k}" for k in range(4)] if field == "rot" else [field]):
        rows[name][13] = value
    f.write_bytes(f.read_bytes()[: h.size] + rows.tobytes())
    rc, text = run("edit", str(splat_copy), "--out", str(tmp_path / "r"))
    assert rc == 2 and "splat_00007.ply" in text and "splat 13" in text and words in text, text
    assert not (tmp_path / "r").exists()


def test_a_frame_too_big_for_the_memory_is_refused_in_words(demo_session: Path,
                                                            tmp_path: Path,
                                                            monkeypatch) -> None:
    """5. A frame whose read needs more memory than the machine has is refused before the
    work, naming it and the sizes (not killed by the kernel without a word)."""
    from kinesync import pool

    monkeypatch.setattr(pool, "available_memory", lambda: 20_000)
    rc, text = run("edit", str(demo_session / "input" / "scene.toml"), "--out",
                   str(tmp_path / "r"))
    assert rc == 2 and "GiB of memory" in text and "frame_" in text, text
    assert not (tmp_path / "r").exists()


def _subprocess_limited(code: str, limit: int = 3 << 30) -> tuple[int, str]:
    """Run ``code`` in a Python of at most ``limit`` bytes of address space."""
    import subprocess
    import sys

    pre = ("import resource\n"
           f"resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n")
    p = subprocess.run([sys.executable, "-c", pre + code], capture_output=True, text=True,
                       timeout=120)
    return p.returncode, p.stdout + p.stderr


@pytest.mark.parametrize("name", ["report.json", "timeline.csv"])
def test_huge_result_files_are_refused_before_they_are_read(result: Path, tmp_path: Path,
                                                            name: str) -> None:
    """6. A 3 GiB report.json or timeline.csv (sparse: no disk) is refused from its size or
    its first line, in a process of 3 GiB of address space (the old reader read it whole:
    MemoryError)."""
    d = tmp_path / "r"
    shutil.copytree(result, d)
    with open(d / name, "r+b") as f:
        f.truncate(3 << 30)
    code = ("from kinesync.result_folder import read_result\n"
            "from kinesync.errors import InputError\n"
            f"try:\n    read_result({str(d)!r})\nexcept InputError as e:\n"
            "    print('refused:', e)\n")
    rc, out = _subprocess_limited(code)
    assert rc == 0 and "refused:" in out and "MemoryError" not in out, out


@pytest.mark.parametrize(("name", "edit", "words"), [
    ("not UTF-8", lambda d: (d / "timeline.csv").write_bytes(
        (d / "timeline.csv").read_bytes()[:200] + b"\xff\xfe,1,2\n"), "UTF-8"),
    ("field of 200 KiB", lambda d: (d / "timeline.csv").write_bytes(
        (d / "timeline.csv").read_bytes()[:200] + b"7," + b"1" * 200_000 + b"\n"), "longer"),
    ("root CSV not UTF-8", lambda d: (d / "A_root.csv").write_bytes(
        (d / "A_root.csv").read_bytes()[:100] + b"\n\xff\xfe,1,2,3,4\n"), "A_root.csv"),
    ("linked to a binary", lambda d: ((d / "timeline.csv").unlink(),
                                      (d / "timeline.csv").symlink_to(sys_binary())),
     "outside"),
    ("timeline linked out", lambda d: (shutil.move(d / "timeline.csv", d.parent / "t.csv"),
                                       (d / "timeline.csv").symlink_to(d.parent / "t.csv")),
     "outside"),
    ("report linked out", lambda d: (shutil.move(d / "report.json", d.parent / "r.json"),
                                     (d / "report.json").symlink_to(d.parent / "r.json")),
     "outside"),
    ("mesh timeline linked out", lambda d: (
        shutil.move(d / "B" / "timeline.json", d.parent / "tl.json"),
        (d / "B" / "timeline.json").symlink_to(d.parent / "tl.json")), "outside"),
])
def test_result_csv_and_links_are_exit_2(result: Path, tmp_path: Path, name: str, edit,
                                         words: str) -> None:
    """7. The result's CSVs and JSONs: bytes that are not UTF-8, a field over 128 KiB, a
    link to a binary or any link out of the folder are exit 2 in view and export (never a
    traceback, never followed)."""
    d = tmp_path / "r"
    shutil.copytree(result, d)
    edit(d)
    rc, text = run("view", str(d), "--export", str(tmp_path / "x.html"))
    assert rc == 2 and words in text, text
    if name != "root CSV not UTF-8":  # the stage does not read the root CSVs
        rc, text = run("export", str(d), "--usd", str(tmp_path / "x.usdc"))
        assert rc == 2 and words in text, text


def sys_binary() -> str:
    import sys

    return os.path.realpath(sys.executable)


def test_evaluate_never_follows_a_report_out_of_the_folder(demo: Path, tmp_path: Path) -> None:
    """7. ``evaluate`` refuses a report.json that is a link out of the result folder."""
    res = demo / "result"
    shutil.move(res / "report.json", tmp_path / "r.json")
    (res / "report.json").symlink_to(tmp_path / "r.json")
    rc, text = run("evaluate", str(demo / "input" / "scene.toml"), "--out", str(res))
    assert rc == 2 and "outside" in text, text
    (res / "report.json").unlink()
    shutil.move(tmp_path / "r.json", res / "report.json")


def test_recursive_mesh_glob_as_documented(demo_session: Path, tmp_path: Path) -> None:
    """16. ``mesh = "B/**/*.ply"`` (documented) composes at edit as in the studio, and a
    link under B to a folder outside it (to /) is not walked."""
    from kinesync.io.meshseq import bounded_glob
    from kinesync.studio.session import Session

    src = demo_session / "input"
    root = tmp_path / "in"
    (root / "B" / "take").mkdir(parents=True)
    for f in sorted((src / "B_mesh").glob("*.ply")):
        shutil.copy(f, root / "B" / "take" / f.name)
    shutil.copy(src / "B.bvh", root / "B.bvh")
    shutil.copy(src / "A.bvh", root / "A.bvh")
    for w in src.glob("*.wav"):           # the demo's sounds go with its scene
        shutil.copy(w, root / w.name)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    shutil.copy(src / "B_mesh" / "frame_00000.ply", outside / "frame_99999.ply")
    (root / "B" / "up").symlink_to("/")
    (root / "B" / "other").symlink_to(outside)
    (root / "B" / "again").symlink_to(root / "B" / "take")   # inside: walked once
    text = (src / "scene.toml").read_text().replace("B_mesh/frame_%05d.ply", "B/**/*.ply")
    (root / "scene.toml").write_text(text[: text.index("[evaluation]")])
    hits = bounded_glob("B/**/*.ply", root, limit=10_000)
    assert hits and not [h for h in hits if "99999" in h or h.startswith("B/up")]
    assert run("edit", str(root / "scene.toml"), "--out", str(tmp_path / "r"),
               "--no-report")[0] == 0
    assert Session(root / "scene.toml").error is None
    bad = text.replace("B/**/*.ply", "C/**/*.ply")
    (root / "scene.toml").write_text(bad[: bad.index("[evaluation]")])
    rc, out = run("edit", str(root / "scene.toml"), "--out", str(tmp_path / "r2"))
    assert rc == 2 and "performers[2].mesh" in out
    assert Session(root / "scene.toml").error is not None   # refused alike in the studio


# ----------------------------------------------------------------- 8: reads only what it wrote

@pytest.mark.parametrize("how", ["other files", "no digests"])
def test_viewer_never_reads_files_a_tampered_timeline_names(result: Path, tmp_path: Path,
                                                            how: str) -> None:
    """8. ``B/timeline.json`` whose before.sources name other .ply files (same names,
    another folder, other bytes), or that records no digests: the live viewer (no token)
    serves none of them (400) and ``view --export`` embeds none (a warning says so)."""
    import urllib.error
    import urllib.request

    from kinesync.viewer import start_server
    from kinesync.viewer.server import read_export

    d = tmp_path / "r"
    shutil.copytree(result, d)
    doc = json.loads((d / "B" / "timeline.json").read_text())
    secret = tmp_path / "secret"
    secret.mkdir()
    srcs = list(doc["before"]["sources"])
    for k, src in enumerate(srcs):  # valid meshes of other bytes: the next frame's
        (secret / Path(src).name).write_bytes(Path(srcs[(k + 1) % len(srcs)]).read_bytes())
        doc["before"]["sources"][k] = str(secret / Path(src).name)
    if how == "no digests":
        del doc["before"]["digests"]
    (d / "B" / "timeline.json").write_text(json.dumps(doc))
    s = doc["before"]["output"][10]["source_frame"]
    url, stop = start_server(d, port=0)
    try:
        for mode in ("before", "source"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(f"{url}api/mesh/B/{mode}/{s}", timeout=30)
            assert e.value.code == 400, mode
        with urllib.request.urlopen(f"{url}api/mesh/B/after/{doc['output'][10]['source_frame']}",
                                    timeout=30) as r:
            assert r.status == 200   # the folder's own frames are served
    finally:
        stop()
    out = tmp_path / "x.html"
    rc, text = run("view", str(d), "--export", str(out))
    assert rc == 0, text
    page = read_export(out)
    b = next(p for p in page["performers"] if p["name"] == "B")
    shown_after = set(b["mesh"]["inline"]["after"])
    assert all(k in shown_after or k in b["mesh"]["before_from_after"]
               for k in b["mesh"]["inline"]["before"]), "a before frame read from outside"
    own = {o["source_frame"] for o in doc["output"]}
    if {o["source_frame"] for o in doc["before"]["output"]} - own:  # frames only the inputs hold
        assert any("left out of the export" in w for w in page["warnings"])


def test_viewer_serves_the_recorded_input_frames(result: Path) -> None:
    """8. The untampered result: its before frames (the inputs, by their digests) are
    served."""
    import urllib.request

    from kinesync.viewer import start_server

    doc = json.loads((result / "B" / "timeline.json").read_text())
    assert len(doc["before"]["digests"]) == len(doc["before"]["sources"])
    s = doc["before"]["output"][10]["source_frame"]
    url, stop = start_server(result, port=0)
    try:
        with urllib.request.urlopen(f"{url}api/mesh/B/before/{s}", timeout=30) as r:
            assert r.status == 200 and len(r.read()) > 1000
    finally:
        stop()


# ----------------------------------------------------------------- 10-14: the studio

@pytest.fixture
def studio3(tiny_inputs: Path):
    """A started studio on the tiny scene: (raw client, session, scene path)."""
    from kinesync.studio import start_server

    from .test_hardened import _Raw

    url, stop, session = start_server(tiny_inputs)
    try:
        yield _Raw(url), session, tiny_inputs
    finally:
        stop()


def test_deep_json_is_400(studio3) -> None:
    """10. JSON nested 600 deep (within what json reads) is 400, never a 500 from a
    RecursionError when it is copied or walked."""
    c, _, _ = studio3
    deep = b'{"scene": ' + b"[" * 600 + b"]" * 600 + b"}"
    for path in ("/api/scene", "/api/relation"):
        code, body = c.call("PUT" if path == "/api/scene" else "POST", path, deep)
        assert code == 400 and "nested" in body["error"], (path, code, body)
    assert c.call("GET", "/api/scene")[0] == 200


def test_history_holds_accepted_scenes_only_and_is_bounded(studio3) -> None:
    """11. A refused scene (NaN) never enters the history, so undo and redo never land on
    it (no 500); refused PUTs do not grow it, and accepted ones grow it only to its
    bound."""
    from kinesync.studio import session as studio_session

    c, session, _ = studio3
    s1 = json.loads(json.dumps(session.data))
    s1["relations"][0]["offset"] = [0.7, 0.0, 0.0]
    assert c.call("PUT", "/api/scene", json.dumps(s1).encode())[0] == 200
    bad = b'{"scene": ' + json.dumps(s1).replace("0.7", "NaN").encode() + b"}"
    for _ in range(30):
        assert c.call("PUT", "/api/scene", bad)[0] == 400
    assert c.call("GET", "/api/history")[1] == {"pos": 1, "length": 2}
    for step in ("undo", "redo", "undo", "undo", "redo", "redo", "redo"):
        code, body = c.call("POST", f"/api/{step}")
        assert code == 200 and body["error"] is None, (step, body)
    assert session.data["relations"][0]["offset"] == [0.7, 0.0, 0.0]
    for k in range(studio_session.HISTORY_STEPS + 40):
        s1["relations"][0]["offset"] = [0.5 + k * 1e-3, 0.0, 0.0]
        session.put(json.loads(json.dumps(s1)))
    assert len(session.history) == studio_session.HISTORY_STEPS
    assert session.hpos == len(session.history) - 1


def _big_scene(session, n: int = 16_000) -> dict:
    """The held scene with ``n`` keyframes a performer and a relation each: about 1 MB of
    JSON (refused at the end: the takes are shorter)."""
    d = json.loads(json.dumps(session.data))
    for p in d["performers"]:
        p["keyframes"] = list(range(n))
    d["relations"] = [{"keyframe": k, "offset": [1.0, 0.0, 0.0]} for k in range(2, n + 1)]
    return d


def test_a_large_put_is_validated_in_linear_time_without_the_lock(studio3,
                                                                  monkeypatch) -> None:
    """12. A PUT of about 1 MB is validated in seconds (the tomlkit round trip took
    minutes), and while a scene is validated the studio answers other requests (the
    session's lock is not held)."""
    import threading
    import time

    from kinesync.studio import session as studio_session

    c, session, _ = studio3
    big = json.dumps(_big_scene(session)).encode()
    assert 0.8e6 < len(big) < 4e6
    t0 = time.monotonic()
    code, _body = c.call("PUT", "/api/scene", big)
    assert code == 400 and time.monotonic() - t0 < 20
    real = studio_session.parse_scene
    started = threading.Event()

    def slow(*a, **k):
        started.set()
        time.sleep(3)
        return real(*a, **k)

    monkeypatch.setattr(studio_session, "parse_scene", slow)
    t = threading.Thread(target=c.call, args=("PUT", "/api/scene",
                                              json.dumps(session.data).encode()))
    t.start()
    assert started.wait(10)
    t0 = time.monotonic()
    assert c.call("GET", "/api/scene")[0] == 200
    assert c.call("GET", "/api/history")[0] == 200
    assert time.monotonic() - t0 < 2, "a request waited for the validation's lock"
    t.join(30)


def test_trickling_connections_starve_no_request(studio3) -> None:
    """13. 200 local connections that trickle their request heads hold no worker: a
    normal request is answered at once."""
    import http.client
    import socket
    import time

    c, _, _ = studio3
    slow = []
    try:
        for _ in range(200):
            s = socket.create_connection(("127.0.0.1", c.port))
            s.sendall(b"GET /api/scene HTTP/1.1\r\n")
            slow.append(s)
        time.sleep(0.5)
        for s in slow[:50]:
            s.sendall(b"X-Slow: 1\r\n")
        t0 = time.monotonic()
        conn = http.client.HTTPConnection("127.0.0.1", c.port, timeout=10)
        conn.request("GET", "/api/scene", headers={"Host": c.hostport,
                                                    "X-Kinesync-Token": c.token})
        r = conn.getresponse()
        assert r.status == 200 and json.loads(r.read())["scene"]
        assert time.monotonic() - t0 < 3
    finally:
        for s in slow:
            s.close()


def test_splat_route_on_a_fifo_frame_answers_at_once(splat_result: Path, tmp_path: Path) -> None:
    """13. /api/splat of a frame that became a FIFO is refused at once (400), the request
    thread not left waiting for a writer."""
    import time
    import urllib.error
    import urllib.request

    from kinesync.viewer import start_server

    d = tmp_path / "r"
    shutil.copytree(splat_result, d)
    tl = json.loads((d / "B" / "timeline.json").read_text())
    f = d / "B" / tl["frames"][0]["file"]
    url, stop = start_server(d, port=0)   # it reads the folder at start: then the FIFO
    try:
        f.unlink()
        os.mkfifo(f)
        t0 = time.monotonic()
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"{url}api/splat/B/after/{tl['frames'][0]['source_frame']}",
                                   timeout=20)
        assert e.value.code == 400 and b"FIFO" in e.value.read()
        assert time.monotonic() - t0 < 5
    finally:
        stop()


def test_unsaved_state_survives_a_reload_and_ctrl_c_says_what_it_drops(tiny_inputs: Path,
                                                                       monkeypatch) -> None:
    """14. After a PUT the scene reads "not saved" (a reloaded page says so), after Save
    "saved"; Ctrl-C ends the studio with 130 and says whether edits are dropped."""
    from kinesync.studio import server
    from kinesync.studio.session import Session

    s = Session(tiny_inputs)
    assert s.scene_json()["saved"] is True
    d = json.loads(json.dumps(s.data))
    d["relations"][0]["offset"] = [0.6, 0.0, 0.0]
    s.put(d)
    assert s.scene_json()["saved"] is False
    s.save()
    assert s.scene_json()["saved"] is True
    page = (Path(server.__file__).parent / "static" / "studio.js").read_text()
    assert "dirty = sj.saved === false" in page

    def edit_then_interrupt() -> None:
        started = server._started[-1]
        d2 = json.loads(json.dumps(started.data))
        d2["relations"][0]["offset"] = [0.65, 0.0, 0.0]
        started.put(d2)
        raise KeyboardInterrupt

    real_start = server.start_server
    server._started = []

    def start(*a, **k):
        url, stop, sess = real_start(*a, **k)
        server._started.append(sess)
        return url, stop, sess

    monkeypatch.setattr(server, "start_server", start)
    monkeypatch.setattr(server, "_block", edit_then_interrupt)
    rc, text = run("studio", str(tiny_inputs), "--no-browser")
    assert rc == 130 and "dropped" in text and "Save" in text, text
    monkeypatch.setattr(server, "_block", lambda: (_ for _ in ()).throw(KeyboardInterrupt))
    rc, text = run("studio", str(tiny_inputs), "--no-browser")
    assert rc == 130 and "holds every edit" in text, text


# ----------------------------------------------------------------- 19: the smaller ones

def test_new_names_the_flag_not_a_scene_key(demo_session: Path, tmp_path: Path) -> None:
    """19. ``new --names "A B" X``, ``--units 0`` and ``--up z`` on Y-up takes name the
    flag (not ``performers[1].name`` or the units)."""
    a, b = demo_session / "input" / "A.bvh", demo_session / "input" / "B.bvh"
    out = str(tmp_path / "s.toml")
    for extra, flag in ((["--names", "A B", "X"], "--names"), (["--units", "0"], "--units"),
                        (["--names", "A", "A"], "--names")):
        rc, text = run("new", str(a), str(b), "--out", out, *extra)
        assert rc == 2 and flag in text and "performers[" not in text, text
    rc, text = run("new", str(a), str(b), "--out", out, "--up", "z")
    assert rc == 2 and "--up" in text and "stands along y" in text, text
    assert not (tmp_path / "s.toml").exists()


def test_a_fifo_or_folder_named_bvh_is_said_as_it_is(tiny_inputs: Path, tmp_path: Path) -> None:
    """19. A FIFO or a folder named ``x.bvh`` given to ``new`` is called what it is (at
    once, never waited on), not "not found"."""
    b = tiny_inputs.parent / "b.bvh"
    fifo = tmp_path / "f.bvh"
    os.mkfifo(fifo)
    (tmp_path / "d.bvh").mkdir()
    for take, words in ((fifo, "FIFO"), (tmp_path / "d.bvh", "folder")):
        rc, text = run("new", str(take), str(b), "--out", str(tmp_path / "s.toml"))
        assert rc == 2 and words in text and "not found" not in text, text


def test_a_one_frame_take_blames_no_trim_first(tiny_inputs: Path, tmp_path: Path) -> None:
    """19. A take of one frame is said so; ``trim_first`` (unset) is not blamed."""
    from ..inputs import tiny_bvh

    (tiny_inputs.parent / "b.bvh").write_text(tiny_bvh(n=1))
    rc, text = run("edit", str(tiny_inputs), "--out", str(tmp_path / "r"))
    assert rc == 2 and "1 frame" in text and "trim_first" not in text, text


def test_compressed_archive_hint_says_tar(tmp_path: Path) -> None:
    """19. A ``.tar.xz`` of frames gets the hint to untar it (``unxz`` would leave a .tar)."""
    from kinesync.io.mesh import mesh_format

    with pytest.raises(InputError, match="tar -xf frames.tar.xz"):
        mesh_format(tmp_path / "frames.tar.xz")
    with pytest.raises(InputError, match="unxz"):
        mesh_format(tmp_path / "frame.ply.xz")


def test_kernels_never_say_warm_beside_not_compiled(tmp_path: Path, monkeypatch) -> None:
    """19. ``kinesync kernels`` says cold in its backend line whenever it says that not
    every kernel is compiled (a build record whose files changed since)."""
    from kinesync.io import kernel
    from kinesync.tools import kernels

    cache = tmp_path / "cache"
    (cache / "io").mkdir(parents=True)
    (cache / "io" / "k.nbc").write_bytes(b"data")
    record = cache / "kinesync-kernels.json"
    monkeypatch.setattr(kernel, "CACHE_DIR", cache)
    monkeypatch.setattr(kernel, "WARM_RECORD", record)
    record.write_text(json.dumps({"digest": "d", "numba": "x", "built": "now",
                                  "compile_s": 1.0, "kernels": {"k": ["(int64,)"]},
                                  "files": kernels.cache_files()}))
    (cache / "io" / "k.nbc").write_bytes(b"changed")
    rc, text = run("kernels")
    assert "not every kernel is compiled" in text
    assert "(warm)" not in text and "cold" in text, text
    rc, text = run("--version")
    assert "(warm)" not in text, text


def test_ctrl_c_after_the_command_exits_130(monkeypatch) -> None:
    """19. A Ctrl-C that reaches the console script after the command's own handling (or
    while the interpreter shuts down) is 130, never a death by the signal (-2)."""
    import signal

    import kinesync_cli
    from kinesync import cli

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "main", interrupted)
    old = signal.getsignal(signal.SIGINT)
    try:
        assert kinesync_cli.main() == 130
        assert signal.getsignal(signal.SIGINT) is kinesync_cli._exit_interrupted
    finally:
        signal.signal(signal.SIGINT, old)


def test_usd_onto_a_link_quotes_no_usd_internals(result: Path, tmp_path: Path) -> None:
    """19. ``export --usd`` onto a link (to a text file) is refused before USD runs: no
    USD message quoted, the file unchanged."""
    victim = tmp_path / "notes.txt"
    victim.write_text("notes")
    link = tmp_path / "s.usdc"
    link.symlink_to(victim)
    rc, text = run("export", str(result), "--usd", str(link), "--force")
    assert rc == 2 and "symbolic link" in text and "Tf" not in text and "pxr" not in text
    assert victim.read_text() == "notes"


def test_usd_refuses_a_tampered_splat_frame(splat_result: Path, tmp_path: Path) -> None:
    """17. A rewritten splat frame changed afterwards to hold a NaN rotation is refused by
    ``export --usd`` naming the frame and the splat (not written into the stage)."""
    import numpy as np

    from kinesync.io.ply import read_ply_header

    d = tmp_path / "r"
    shutil.copytree(splat_result, d)
    tl = json.loads((d / "B" / "timeline.json").read_text())
    f = d / "B" / tl["frames"][3]["file"]
    h = read_ply_header(f)
    v = h.element("vertex")
    assert v is not None
    rows = np.fromfile(f, dtype=v.row_dtype("<"), offset=h.size, count=v.count)
    rows["rot_1"][5] = float("nan")
    f.write_bytes(f.read_bytes()[: h.size] + rows.tobytes())
    rc, text = run("export", str(d), "--usd", str(tmp_path / "s.usdc"))
    assert rc == 2 and f.name in text and "splat 5" in text, text
    assert not (tmp_path / "s.usdc").exists()
