"""kinesync.pool: the worker count from frame size and memory (hand-worked cases), workers
that die with their parent, and kinesync.result_writer's removal of stale staging folders."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from kinesync import pool
from kinesync import result_writer as output
from kinesync.pool import pool_size

MiB = 2**20


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        # need = 1000 + 2 * 1000 = 3000 bytes a worker; 0.8 * 10 000 = 8000 -> 2 fit
        ({"frame_bytes": 1000, "per_byte": 2.0, "cpus": 8, "mem_available": 10_000}, 2),
        # the same with 1 core: the cores bind
        ({"frame_bytes": 1000, "per_byte": 2.0, "cpus": 1, "mem_available": 10_000}, 1),
        # empty frames: only the base, 8000 // 1000 = 8, capped by 6 cores
        ({"frame_bytes": 0, "per_byte": 2.0, "cpus": 6, "mem_available": 10_000}, 6),
        # an explicit request is still bounded by memory (8000 // 3000 = 2)
        ({"frame_bytes": 1000, "per_byte": 2.0, "cpus": 2, "requested": 5,
          "mem_available": 10_000}, 2),
        # ... and by the number of tasks
        ({"frame_bytes": 1000, "per_byte": 2.0, "cpus": 8, "tasks": 1,
          "mem_available": 10_000}, 1),
        # not even one fits: still one (a run needs a worker), never 0
        ({"frame_bytes": 10**9, "per_byte": 24.0, "cpus": 8, "mem_available": 10_000}, 1),
        # memory unknown: cores only
        ({"frame_bytes": 10**9, "per_byte": 24.0, "cpus": 3, "mem_available": None}, 3),
        # the case, 316 MB OBJ frames at 24 bytes per byte (before numba), 16 cores,
        # 24 GiB:
        # need = 120 MiB + 24 * 316e6 = 7 709 829 120; 0.8 * 24 GiB = 20 615 843 020 -> 2
        ({"frame_bytes": 316_000_000, "per_byte": 24.0, "cpus": 16,
          "mem_available": 24 * 2**30, "base_bytes": 120 * MiB}, 2),
        # ... and at 4 bytes per byte: need = 1 389 829 120 -> 14
        ({"frame_bytes": 316_000_000, "per_byte": 4.0, "cpus": 16,
          "mem_available": 24 * 2**30, "base_bytes": 120 * MiB}, 14),
    ],
)
def test_pool_size_hand_worked(kw: dict, expected: int) -> None:
    kw = {"tasks": 100, "base_bytes": 1000, "share": 0.8, **kw}
    assert pool_size(**kw) == expected


def test_meminfo_parse() -> None:
    text = "MemTotal:       24576000 kB\nMemFree:  100 kB\nMemAvailable:   12000000 kB\n"
    assert pool._meminfo_available(text) == 12_000_000 * 1024
    assert pool._meminfo_available("MemTotal: 5 kB\n") is None
    avail = pool.available_memory()
    assert avail is None or avail > 0


def test_frame_pool_size_uses_largest_frame_and_memory(tmp_path: Path, monkeypatch) -> None:
    small, big = tmp_path / "a.obj", tmp_path / "b.obj"
    small.write_bytes(b"v 0 0 0\n")
    big.write_bytes(b"v 0 0 0\n" * 125_000)  # 1 000 000 bytes
    monkeypatch.setattr(pool.os, "cpu_count", lambda: 64)
    need = pool.MEM_PER_FRAME_BYTE["obj"] * 1_000_000  # threads: no base
    monkeypatch.setattr(pool, "available_memory", lambda: int(3.5 * need / pool.MEMORY_SHARE))
    assert pool.frame_pool_size([small, big] * 10) == 3
    monkeypatch.setattr(pool, "available_memory", lambda: None)
    assert pool.frame_pool_size([small, big] * 10) == 20  # one per task at most
    assert pool.frame_pool_size([small, big] * 10, requested=2) == 2
    turned = pool.MEM_PER_FRAME_BYTE["obj_turned"] * 1_000_000
    monkeypatch.setattr(pool, "available_memory", lambda: int(2.5 * turned / pool.MEMORY_SHARE))
    assert pool.frame_pool_size([small, big] * 10, turned=True) == 2


_ORPHAN = """
import os, sys, time
from kinesync.pool import process_pool
ex = process_pool(2)
futs = [ex.submit(time.sleep, 60) for _ in range(2)]
time.sleep(0.2)
while len(ex._processes) < 2:
    time.sleep(0.05)
print(" ".join(str(p) for p in ex._processes), flush=True)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    """Running (not a zombie); a process that ends between the two looks is gone."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _gone(pids: list[int], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_workers_die_with_a_killed_parent() -> None:
    proc = subprocess.Popen([sys.executable, "-c", _ORPHAN], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(p) for p in proc.stdout.readline().split()]  # type: ignore[union-attr]
        assert len(workers) == 2 and all(psutil.pid_exists(p) for p in workers)
        proc.kill()
        proc.wait(10)
        assert _gone(workers), "pool workers outlived their SIGKILLed parent"
    finally:
        proc.kill()


def test_process_alive_counts_a_zombie_as_ended() -> None:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    end = time.monotonic() + 30
    while psutil.Process(child.pid).status() != psutil.STATUS_ZOMBIE:  # ended, not reaped
        assert time.monotonic() < end
        time.sleep(0.02)
    assert not pool.process_alive(child.pid)
    child.wait()
    assert not pool.process_alive(child.pid)
    assert pool.process_alive(os.getpid())


def test_stale_staging_removed(tmp_path: Path) -> None:
    out = tmp_path / "result"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    tag = output._host_tag()
    stale = tmp_path / f".result.partial-{dead.pid}.{tag}.x1"
    stale_old = tmp_path / f".result.old-{dead.pid}.{tag}.x2"
    live = tmp_path / f".result.partial-{os.getpid()}.{tag}.x3"
    other_host = tmp_path / f".result.partial-{dead.pid}.00000000.x4"
    other_name = tmp_path / f".results.partial-{dead.pid}.{tag}.x5"
    foreign = tmp_path / ".result.partial-abc"
    for d in (stale, stale_old, live, other_host, other_name, foreign):
        (d / "B").mkdir(parents=True)
        (d / "B" / "frame.obj").write_text("v 0 0 0\n")
    assert sorted(output.remove_stale_staging(out)) == sorted([stale, stale_old])
    assert not stale.exists() and not stale_old.exists()
    assert all(d.is_dir() for d in (live, other_host, other_name, foreign))


def test_staging_name_records_the_owner(tmp_path: Path) -> None:
    prefix = output._stage_prefix(tmp_path / "r", "partial")
    assert prefix == f".r.partial-{os.getpid()}.{output._host_tag()}."
