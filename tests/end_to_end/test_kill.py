"""A real ``kinesync edit`` / ``kinesync batch`` killed mid-write: SIGKILL leaves
no process behind (no worker reparented to PID 1 holding the caller's pipes: batch's scene
workers are processes, edit's frame workers threads) and the next run removes the staging
folder it left; SIGTERM cleans up as Ctrl-C does and exits 143."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

KINESYNC = shutil.which("kinesync", path=str(Path(sys.executable).parent)) or "kinesync"


@pytest.fixture(scope="module")
def slow_scene(demo_scene: Path, tmp_path_factory) -> tuple[Path, Path]:
    """The demo with B's 3D video as 123 OBJ frames of 3 MB (hard links to one file, so
    the rewrite takes a while) and the same scene without meshes (a quick later run)."""
    folder = tmp_path_factory.mktemp("slow")
    for name in ("A.bvh", "B.bvh", "B_together.bvh", "A.wav", "B.wav"):
        (folder / name).symlink_to(demo_scene.parent / name)
    rng = np.random.default_rng(0)
    v = rng.uniform(-20.0, 20.0, (100_000, 3))
    one = folder / "one.obj"
    with open(one, "w") as fh:
        np.savetxt(fh, v, fmt="v %.6f %.6f %.6f")
    frames = folder / "B_obj"
    frames.mkdir()
    for k in range(len(list((demo_scene.parent / "B_mesh").glob("*.ply")))):
        (frames / f"frame_{k:05d}.obj").hardlink_to(one)
    text = demo_scene.read_text()
    assert 'mesh = "B_mesh/frame_%05d.ply"' in text
    meshes = folder / "s1.toml"
    meshes.write_text(text.replace("B_mesh/frame_%05d.ply", "B_obj/frame_%05d.obj"))
    (folder / "s2.toml").write_text(meshes.read_text())
    quick = tmp_path_factory.mktemp("quick")
    for name in ("A.bvh", "B.bvh", "B_together.bvh", "A.wav", "B.wav"):
        (quick / name).symlink_to(demo_scene.parent / name)
    bvh_only = quick / "s1.toml"
    bvh_only.write_text(text.replace('mesh = "B_mesh/frame_%05d.ply"\n', ""))
    (quick / "s2.toml").write_text(bvh_only.read_text())
    return meshes, bvh_only


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([KINESYNC, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _mid_write(proc: subprocess.Popen, pattern: str, *, workers: int = 0,
               timeout: float = 120.0) -> list[int]:
    """Wait until the run has written a mesh frame matching ``pattern`` (a glob from the
    staging folders' parent) while at least ``workers`` worker processes run; return the
    process ids of all its descendants."""
    main = psutil.Process(proc.pid)
    root, glob = pattern.split("|")
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "the run ended before it could be killed mid-write"
        if list(Path(root).glob(glob)):
            kids = main.children(recursive=True)
            busy = [k for k in kids if "multiprocessing" in " ".join(k.cmdline())]
            if len(busy) >= workers:
                return [k.pid for k in kids]
        time.sleep(0.002)
    raise AssertionError("the run never reached the mesh rewrite")


def _edit_mid_write(scene: Path, out: Path) -> tuple[subprocess.Popen, list[int]]:
    """``kinesync edit scene --out out`` with two frame workers, caught while it writes a
    mesh frame: the process and the ids of its descendants (killed if never caught)."""
    proc = _start("edit", str(scene), "--out", str(out), "--no-report", "--jobs", "2")
    try:
        return proc, _mid_write(proc, f"{out.parent}|.{out.name}.partial-*/B/frame_*.obj")
    except BaseException:
        proc.kill()
        raise


def _all_gone(pids: list[int], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        alive = []
        for p in pids:
            try:
                if psutil.Process(p).status() != psutil.STATUS_ZOMBIE:
                    alive.append(p)
            except psutil.NoSuchProcess:
                pass
        if not alive:
            return True
        time.sleep(0.05)
    return False


def _staging(out: Path) -> list[Path]:
    return list(out.parent.glob(f".{out.name}.*"))


def test_sigkill_edit_leaves_nothing_running_and_next_run_cleans(slow_scene, tmp_path):
    meshes, bvh_only = slow_scene
    out = tmp_path / "result"
    proc, kids = _edit_mid_write(meshes, out)
    try:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)  # the caller's pipes reach end-of-file
        assert proc.returncode == -signal.SIGKILL
        assert _all_gone(kids), "processes outlived the killed kinesync"
    finally:
        proc.kill()
    assert not out.exists()
    assert _staging(out), "SIGKILL cannot clean up: its staging folder is left"
    done = subprocess.run([KINESYNC, "edit", str(bvh_only), "--out", str(out), "--no-report"],
                          capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    assert (out / "report.json").is_file()
    assert _staging(out) == [], "the later run left the stale staging folder"


def test_sigterm_edit_cleans_up_like_ctrl_c(slow_scene, tmp_path):
    meshes, _ = slow_scene
    out = tmp_path / "result"
    proc, kids = _edit_mid_write(meshes, out)
    try:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 143, err.decode()
        assert b"terminated" in err and b"Traceback" not in err
        assert _all_gone(kids)
    finally:
        proc.kill()
    assert not out.exists()
    assert _staging(out) == []


def test_sigkill_batch_workers_die_and_next_batch_cleans(slow_scene, tmp_path):
    """batch --jobs 2 runs each scene in a worker process: killing kinesync kills them."""
    meshes, bvh_only = slow_scene
    out = tmp_path / "batch"
    scenes = [str(meshes), str(meshes.with_name("s2.toml"))]
    proc = _start("batch", *scenes, "--out", str(out), "--no-report", "--jobs", "2")
    try:
        kids = _mid_write(proc, f"{out}|.s?.partial-*/B/frame_*.obj", workers=2)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        assert _all_gone(kids), "batch workers outlived the killed kinesync"
    finally:
        proc.kill()
    assert list(out.glob(".s?.partial-*"))
    quick = [str(bvh_only), str(bvh_only.with_name("s2.toml"))]
    done = subprocess.run([KINESYNC, "batch", *quick, "--out", str(out), "--no-report",
                           "--jobs", "2"], capture_output=True, timeout=180)
    assert done.returncode == 0, done.stderr.decode()
    assert (out / "s1" / "report.json").is_file() and (out / "s2" / "report.json").is_file()
    assert list(out.glob(".*partial*")) == [], "the later batch left stale staging folders"
