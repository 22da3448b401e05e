"""Local workers of the one parallel map (:func:`kinesync.parallel.map_jobs`): processes
that die with their parent, and how many workers (threads or processes) the machine's memory
allows.

- :func:`process_pool`: a ``ProcessPoolExecutor`` whose workers end when the process that
  made them ends, even by SIGKILL (a watchdog thread in each worker that exits when that
  process is gone or ``os.getppid()`` changes; on Linux also
  ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` for the parent), so a killed ``kinesync`` never
  leaves workers holding the caller's pipes open. Workers ignore SIGINT: the parent
  handles Ctrl-C (cancels, removes its staging folder).
- :func:`pool_size`: how many workers fit, from the largest frame and the memory available
  (a pure function); :func:`frame_pool_size` applies it to frame files (the ``size`` of
  the mesh maps of :mod:`kinesync.meshjobs`); :func:`available_memory` reads that memory.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

__all__ = ["MEM_PER_FRAME_BYTE", "WORKER_BASE_BYTES", "available_memory", "frame_pool_size",
           "pool_size", "process_alive", "process_pool"]

# Peak memory of one frame job (read or rewrite) per byte of its frame, measured with the
# numba mesh I/O (docs/decisions/worker-memory.md), rounded up; "obj_turned": an OBJ turned
# about the up axis (yaw != 0). A worker process adds WORKER_BASE_BYTES (its interpreter
# and libraries); a thread adds nothing.
MEM_PER_FRAME_BYTE = {"obj": 3.0, "obj_turned": 3.0, "ply_ascii": 4.0, "ply": 3.0}
WORKER_BASE_BYTES = 120 * 2**20
MEMORY_SHARE = 0.8  # leave a fifth of the available memory to everything else
_PR_SET_PDEATHSIG = 1
_WATCH_S = 0.5


def _die_with_parent(owner: int) -> None:
    """Worker initializer: end this process when its parent or ``owner`` (the process that
    made the pool) ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the watchdog stays
            pass
    ppid = os.getppid()
    if ppid == 1 or not process_alive(owner):
        os._exit(1)  # the parent died before prctl took effect
    threading.Thread(target=_watchdog, args=(ppid, owner), daemon=True,
                     name="kinesync-parent-watchdog").start()


def process_alive(pid: int) -> bool:
    """Whether ``pid`` runs; a zombie (ended, not yet reaped by its parent, which may be
    waiting for our end of its pipes) counts as ended."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2] not in "ZX"
    except FileNotFoundError:
        return False
    except (OSError, ValueError, IndexError):
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watchdog(parent: int, owner: int) -> None:
    while True:
        time.sleep(_WATCH_S)
        if os.getppid() != parent or not process_alive(owner):
            os._exit(1)


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A process pool of ``workers`` whose workers die with this process (see the module).

    On Linux the workers fork from multiprocessing's forkserver (started once, with numpy
    and kinesync's mesh I/O imported, so a worker starts in milliseconds, and without
    copying this possibly threaded process). Each worker's watchdog exits when this
    process is gone; the forkserver, which lives while a worker does, then ends too.
    Elsewhere the workers are spawned by this process."""
    if sys.platform.startswith("linux"):
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["kinesync.io.meshseq"])
    else:  # pragma: no cover - macOS, Windows
        ctx = mp.get_context("spawn")
    return cf.ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=ctx,
                                  initializer=_die_with_parent, initargs=(os.getpid(),))


def _meminfo_available(text: str) -> int | None:
    for line in text.splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024
    return None


def _cgroup_free() -> int | None:
    """Room left under this process's cgroup v2 memory limit (None: no limit known)."""
    try:
        rel = Path("/proc/self/cgroup").read_text().strip().split("::", 1)[1]
        base = Path("/sys/fs/cgroup") / rel.lstrip("/")
        limit = (base / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((base / "memory.current").read_text()))
    except (OSError, IndexError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes this process may still use: ``MemAvailable`` of /proc/meminfo (else
    ``os.sysconf`` free pages), capped by a cgroup v2 limit; None when unknown."""
    avail: int | None = None
    try:
        avail = _meminfo_available(Path("/proc/meminfo").read_text())
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    cg = _cgroup_free()
    if cg is not None:
        avail = cg if avail is None else min(avail, cg)
    return avail


def pool_size(frame_bytes: int, per_byte: float, *, tasks: int, cpus: int,
              requested: int | None = None, mem_available: int | None = None,
              base_bytes: int = WORKER_BASE_BYTES, share: float = MEMORY_SHARE) -> int:
    """Number of parallel workers for ``tasks`` frames whose largest file is
    ``frame_bytes``: the requested number (None: ``cpus``), at most one per task, and at
    most as many as fit ``share`` of ``mem_available`` when each needs
    ``base_bytes + per_byte * frame_bytes``; never below 1 (one worker at a time is the
    least a run can do). ``mem_available`` None: no memory bound."""
    n = min(int(requested) if requested else max(1, cpus), max(1, tasks))
    if mem_available is not None:
        need = base_bytes + per_byte * max(0, frame_bytes)
        n = min(n, int(share * mem_available // need))
    return max(1, n)


def _largest(paths: Iterable[Path], turned: bool,
             frame_kind: Callable[[Path], str] | None) -> tuple[int, Path | None, float]:
    """The largest of the frames (bytes, by ``os.stat``), its path and its memory need per
    byte (:data:`MEM_PER_FRAME_BYTE` of its kind: ``frame_kind(path)``, default by
    extension with a PLY taken as ASCII, the costlier; ``turned``: an OBJ is turned)."""
    biggest, where = -1, None
    for p in paths:
        try:
            size = os.stat(p).st_size
        except OSError:
            continue
        if size > biggest:
            biggest, where = size, Path(p)
    kind = where.suffix.lower().lstrip(".") if where is not None else "obj"
    if kind == "ply":
        kind = frame_kind(where) if frame_kind is not None and where is not None \
            else "ply_ascii"
    if kind == "obj" and turned:
        kind = "obj_turned"
    return max(biggest, 0), where, MEM_PER_FRAME_BYTE.get(kind, max(MEM_PER_FRAME_BYTE.values()))


def frame_pool_size(paths: Iterable[Path], *, requested: int | None = None,
                    turned: bool = False, base_bytes: int = 0,
                    frame_kind: Callable[[Path], str] | None = None) -> int:
    """:func:`pool_size` for these frames on this machine (the largest frame and its kind,
    :func:`_largest`; ``turned``: some frames are turned (yaw != 0), ``os.cpu_count()``,
    :func:`available_memory`); ``base_bytes`` 0 for threads."""
    paths = list(paths)
    if not paths:
        return 1
    biggest, _where, per = _largest(paths, turned, frame_kind)
    return pool_size(biggest, per, tasks=len(paths), cpus=os.cpu_count() or 1,
                     requested=requested, mem_available=available_memory(),
                     base_bytes=base_bytes)


def check_memory(paths: Iterable[Path], *, turned: bool = False,
                 frame_kind: Callable[[Path], str] | None = None) -> None:
    """InputError naming the largest frame when one worker reading or rewriting it needs
    more memory than this machine has available (:func:`available_memory`): refused with
    the sizes in words before the work starts, instead of a run the kernel's out-of-memory
    killer ends without a word."""
    from .errors import InputError

    avail = available_memory()
    if avail is None:
        return
    biggest, where, per = _largest(list(paths), turned, frame_kind)
    need = per * biggest
    if where is not None and need > avail:
        gib = 2.0 ** 30
        raise InputError(
            f"this frame is {biggest / gib:.2f} GiB; reading or rewriting it takes about "
            f"{need / gib:.2f} GiB of memory, and {avail / gib:.2f} GiB are available",
            file=where, hint="free memory, run on a machine with more, or split the frame")
