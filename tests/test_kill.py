"""A real ``kinesync edit`` killed mid-write (issue 10): SIGKILL leaves no worker behind
(none reparented to PID 1 holding the caller's pipes) and the next run removes the staging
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
    """The demo with B's 3D video as 123 OBJ frames of 1 MB (hard links to one file, so
    the rewrite takes a while) and the same scene without meshes (a quick later run)."""
    folder = tmp_path_factory.mktemp("slow")
    for name in ("A.bvh", "B.bvh", "B_together.bvh"):
        (folder / name).symlink_to(demo_scene.parent / name)
    rng = np.random.default_rng(0)
    v = rng.uniform(-20.0, 20.0, (30_000, 3))
    one = folder / "one.obj"
    with open(one, "w") as fh:
        np.savetxt(fh, v, fmt="v %.6f %.6f %.6f")
    frames = folder / "B_obj"
    frames.mkdir()
    for k in range(len(list((demo_scene.parent / "B_mesh").glob("*.ply")))):
        (frames / f"frame_{k:05d}.obj").hardlink_to(one)
    text = demo_scene.read_text()
    assert 'mesh = "B_mesh/frame_%05d.ply"' in text
    meshes = folder / "scene.toml"
    meshes.write_text(text.replace("B_mesh/frame_%05d.ply", "B_obj/frame_%05d.obj"))
    bvh_only = folder / "scene_bvh.toml"
    bvh_only.write_text(text.replace('mesh = "B_mesh/frame_%05d.ply"\n', ""))
    return meshes, bvh_only


def _start(scene: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([KINESYNC, "edit", str(scene), "--out", str(out), "--no-report",
                             "--jobs", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _mid_write(proc: subprocess.Popen, out: Path, timeout: float = 120.0) -> list[int]:
    """Wait until the run has written a mesh frame into its staging folder while its pool
    workers run; return the process ids of all its descendants."""
    main = psutil.Process(proc.pid)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, "the run ended before it could be killed mid-write"
        staged = list(out.parent.glob(f".{out.name}.partial-*/B/frame_*.obj"))
        if staged:
            kids = main.children(recursive=True)
            workers = [k for k in kids if "multiprocessing" in " ".join(k.cmdline())]
            if workers:
                return [k.pid for k in kids]
        time.sleep(0.002)
    raise AssertionError("the run never reached the mesh rewrite")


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


def test_sigkill_leaves_no_worker_and_next_run_cleans(slow_scene, tmp_path: Path) -> None:
    meshes, bvh_only = slow_scene
    out = tmp_path / "result"
    proc = _start(meshes, out)
    try:
        kids = _mid_write(proc, out)
        proc.send_signal(signal.SIGKILL)
        # the caller's pipes reach end-of-file: no worker holds them open
        proc.communicate(timeout=20)
        assert proc.returncode == -signal.SIGKILL
        assert _all_gone(kids), "workers outlived the killed kinesync"
    finally:
        proc.kill()
    assert not out.exists()
    assert _staging(out), "SIGKILL cannot clean up: its staging folder is left"
    done = subprocess.run([KINESYNC, "edit", str(bvh_only), "--out", str(out), "--no-report"],
                          capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    assert (out / "report.json").is_file()
    assert _staging(out) == [], "the later run left the stale staging folder"


def test_sigterm_cleans_up_like_ctrl_c(slow_scene, tmp_path: Path) -> None:
    meshes, _ = slow_scene
    out = tmp_path / "result"
    proc = _start(meshes, out)
    try:
        kids = _mid_write(proc, out)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 143, err.decode()
        assert b"terminated" in err and b"Traceback" not in err
        assert _all_gone(kids)
    finally:
        proc.kill()
    assert not out.exists()
    assert _staging(out) == []
