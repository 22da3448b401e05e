"""Mesh frames as tasks on a Dask ``distributed`` cluster (``kinesync edit --cluster``).

The one parallel map (:func:`kinesync.parallel.map_jobs`: root tracks, the mesh rewrite, the
scenes of a batch) hands its items here when given a ``distributed.Client``: they go out in
batches (:func:`batch_size`, so each task is worth its overhead), each batch one task
running exactly the code of a local run, and the results come back in item order, so the
result is byte-identical to a local run.

Assumption: the client and every worker see the inputs and the output folder at the same
paths (a shared filesystem). :func:`check_shared` tests it before any work, naming the
worker and the path that fail. A lost worker's tasks are rerun by Dask on the others
(``distributed.scheduler.allowed-failures`` times); past that the run fails with
:class:`ClusterError` and, as every failure, leaves nothing in ``--out``.
"""

from __future__ import annotations

import math
import os
import re
import socket
import uuid
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from ._version import __version__
from .errors import KinesyncError

__all__ = ["ClusterError", "batch_size", "check_shared", "connect", "is_client", "map_frames",
           "remove_partial_writes", "run_frame_jobs"]

SHARED_FS_HINT = ("kinesync --cluster needs the inputs and --out on a filesystem that the "
                  "client and every worker mount at the same path; see docs/batch-and-cluster.md")


class ClusterError(KinesyncError):
    """The cluster cannot do the work: unreachable, no workers, a worker that cannot see a
    path, workers dying again and again."""


def is_client(obj: object) -> bool:
    """True for a ``distributed.Client`` (checked without importing distributed)."""
    return type(obj).__module__.split(".")[0] == "distributed" and hasattr(obj, "nthreads")


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ClusterError("--cluster needs Dask distributed: pip install 'kinesync[cluster]'"
                           ) from None
    return distributed


def connect(address: str, *, timeout: float = 10.0) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (``tcp://HOST:8786``) with at
    least one worker; ClusterError naming the address when it is not reachable in
    ``timeout`` seconds or has no worker."""
    distributed = _distributed()
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address} ({exc}); start one "
                           "with `dask scheduler` and workers with `dask worker ADDRESS`"
                           ) from None
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise ClusterError(f"the Dask scheduler at {address} has no worker ({exc}); start "
                           f"some with `dask worker {address}`") from None
    return client


def batch_size(n_items: int, n_threads: int, *, per_thread: int = 4, most: int = 64) -> int:
    """Frames per task: about ``per_thread`` tasks for every worker thread (so a slow or
    lost worker delays little), at most ``most`` frames, at least 1."""
    if n_items <= 0:
        return 1
    return max(1, min(most, math.ceil(n_items / max(1, per_thread * n_threads))))


def _threads(client: Any) -> int:
    n = sum(client.nthreads().values())
    if n == 0:
        raise ClusterError("the Dask cluster has no worker; start some with `dask worker`")
    return n


def _apply(fn: Callable[[Any], Any], items: list) -> list:
    return [fn(x) for x in items]


def map_frames(client: Any, fn: Callable[[Any], Any], items: Iterable[Any], *,
               progress: Callable[[int], None] | None = None,
               batch: int | None = None,
               on_done: Callable[[int, Any], None] | None = None,
               on_error: Callable[[Any, Exception], Any] | None = None,
               what: str = "frames") -> list:
    """``[fn(x) for x in items]`` as cluster tasks of ``batch`` items (default
    :func:`batch_size`); results in item order; ``progress(k)`` with the items done,
    ``on_done(i, result)`` with each result as its task ends. ``fn``'s own errors
    (InputError naming the frame, ...) are raised as they are, workers dying again and again
    as ClusterError naming the ``what`` of the task; the first failure cancels the tasks not
    yet run. ``on_error(item, exc)``: the result of each item of a failed task instead (or
    raise)."""
    distributed = _distributed()
    from distributed.scheduler import KilledWorker

    items = list(items)
    if not items:
        return []
    b = batch or batch_size(len(items), _threads(client))
    chunks = [items[i:i + b] for i in range(0, len(items), b)]
    token = uuid.uuid4().hex[:12]
    name = getattr(fn, "__name__", "frames").strip("_")
    futs = [client.submit(_apply, fn, c, pure=False, key=f"kinesync-{name}-{token}-{i}")
            for i, c in enumerate(chunks)]
    where = {f.key: i for i, f in enumerate(futs)}
    out: list = [None] * len(chunks)
    done = 0
    try:
        for fut in distributed.as_completed(futs, loop=client.loop):
            i = where[fut.key]
            try:
                try:
                    out[i] = fut.result()
                except KilledWorker as exc:
                    first, last = chunks[i][0], chunks[i][-1]
                    raise ClusterError(
                        f"the workers running {what} {_label(first)} .. {_label(last)} died "
                        "again and again (Dask's allowed failures); see the workers' logs "
                        "(memory limit? a crash?)") from exc
            except Exception as exc:
                if on_error is None:
                    raise
                out[i] = [on_error(x, exc) for x in chunks[i]]
            if on_done:
                for k, r in enumerate(out[i]):
                    on_done(i * b + k, r)
            done += len(chunks[i])
            if progress:
                progress(done)
    except BaseException:
        client.cancel(futs)
        raise
    return [r for chunk in out for r in chunk]


def _label(item: Any) -> str:
    if isinstance(item, tuple) and item:
        item = item[0]
    return str(getattr(item, "src", item))


_TMP = re.compile(r"\.(?P<name>.+)\.\d+\.[0-9a-f]{8}\.tmp\Z")  # io.files._tmp_name


def run_frame_jobs(client: Any, run_one: Callable[[Any], Any], jobs: Sequence[Any], *,
                   progress: Callable[[int], None] | None = None) -> None:
    """Run ``run_one(job)`` for :class:`~kinesync.meshjobs.FrameJob` items on the cluster
    (see :func:`map_frames`), then :func:`remove_partial_writes` of their outputs."""
    map_frames(client, run_one, jobs, progress=progress)
    remove_partial_writes([j.dst for j in jobs])


def remove_partial_writes(outputs: Iterable[str | Path]) -> None:
    """Remove the temporary files (``io.files``' atomic writes) that a worker killed
    mid-write left beside these output files (its batch was rerun elsewhere and wrote the
    file whole)."""
    by_dir: dict[Path, set[str]] = {}
    for d in outputs:
        by_dir.setdefault(Path(d).parent, set()).add(Path(d).name)
    for folder, names in by_dir.items():
        for entry in os.scandir(folder):
            m = _TMP.match(entry.name)
            if m and m.group("name") in names:
                Path(entry.path).unlink(missing_ok=True)


# ---------------------------------------------------------------- shared filesystem


def _probe(read: list[tuple[str, int]], write_dir: str | None, token: str) -> dict:
    """On a worker: which of ``read`` it cannot see as the client does, whether it can
    write into ``write_dir`` (leaves a probe file there for the client to find)."""
    problems: list[tuple[str, str]] = []
    for path, size in read:
        try:
            st = os.stat(path)
            with open(path, "rb") as fh:
                fh.read(1)
        except OSError as exc:
            problems.append((path, f"cannot read it ({exc.strerror or exc})"))
            continue
        if st.st_size != size:
            problems.append((path, f"sees a different file there ({st.st_size} bytes where "
                                   f"the client sees {size})"))
    probe = None
    if write_dir is not None:
        p = Path(write_dir) / f".kinesync-probe-{token}-{uuid.uuid4().hex[:8]}"
        try:
            p.write_text(token)
            probe = str(p)
        except OSError as exc:
            problems.append((write_dir, f"cannot write there ({exc.strerror or exc})"))
    return {"host": socket.gethostname(), "version": __version__,
            "problems": problems, "probe": probe}


def check_shared(client: Any, read: Iterable[str | Path], write_dir: str | Path | None, *,
                 timeout: float = 30.0) -> None:
    """Check on every worker, before any work, that it reads each path of ``read`` as the
    client does (same size) and writes into ``write_dir`` where the client sees the file;
    that it runs this kinesync version. ClusterError naming the worker and the path
    otherwise, or the workers that did not answer within ``timeout`` seconds (a hung
    mount), never a hang."""
    _distributed()
    read_list = []
    for p in read:
        p = Path(p).resolve()
        read_list.append((str(p), p.stat().st_size))
    wdir = None
    if write_dir is not None:
        wd = Path(write_dir).resolve()
        wd.mkdir(parents=True, exist_ok=True)
        wdir = str(wd)
    # the workers as the scheduler has them now (Client.nthreads asks it; scheduler_info
    # returns a cache that the client's periodic update may have just emptied of workers)
    workers = sorted(client.nthreads())
    if not workers:
        raise ClusterError("the Dask cluster has no worker; start some with `dask worker`")
    token = uuid.uuid4().hex[:12]
    futs = {w: client.submit(_probe, read_list, wdir, token, workers=[w],
                             allow_other_workers=False, pure=False,
                             key=f"kinesync-probe-{token}-{k}")
            for k, w in enumerate(workers)}
    _wait(list(futs.values()), timeout)
    probes: list[Path] = []
    try:
        late = [w for w, f in futs.items() if not f.done()]
        if late:
            client.cancel([futs[w] for w in late])
            raise ClusterError(f"cluster worker(s) {', '.join(late)} did not answer the "
                               f"filesystem check within {timeout:.0f} s (a hung mount?); "
                               + SHARED_FS_HINT)
        answers: dict[str, dict] = {}
        for w, f in futs.items():
            try:
                answers[w] = f.result()
            except Exception as exc:  # noqa: BLE001 - the worker could not run the check
                answers[w] = {"error": f"{type(exc).__name__}: {exc}"}
            if answers[w].get("probe"):
                probes.append(Path(answers[w]["probe"]))
        for w, r in answers.items():
            if "error" in r:
                raise ClusterError(f"cluster worker {w} could not run the filesystem check "
                                   f"({r['error']})")
            who = f"cluster worker {w} (host {r['host']})"
            if r["version"] != __version__:
                raise ClusterError(f"{who} runs kinesync {r['version']}, the client "
                                   f"{__version__}; install the same version "
                                   "on every worker")
            if r["problems"]:
                path, what = r["problems"][0]
                raise ClusterError(f"{who} {what}: {path}; " + SHARED_FS_HINT)
            if r["probe"] and not Path(r["probe"]).is_file():
                raise ClusterError(f"{who} writes {wdir} on another filesystem than the "
                                   "client's (the client cannot see its file); "
                                   + SHARED_FS_HINT)
    finally:
        for p in probes:
            p.unlink(missing_ok=True)


def _wait(futs: list, timeout: float) -> None:
    """Wait up to ``timeout`` seconds in all for the futures (errors are read later)."""
    import time

    end = time.monotonic() + timeout
    for f in futs:
        try:
            f.result(timeout=max(0.01, end - time.monotonic()))
        except Exception:  # noqa: BLE001,S110 - a timeout or the task's error: seen later
            pass


def check_scene(client: Any, sequences: Iterable[Sequence[Path]], out: str | Path | None, *,
                timeout: float = 30.0) -> None:
    """:func:`check_shared` for a scene's mesh work: every worker must read the first and
    the last frame of each mesh sequence (``sequences``: the frame files of each mesh
    performer, :func:`kinesync.take.mesh_sequences`) and write beside ``out`` (where the
    staging folder goes). Nothing to check for a scene without meshes (the client does it
    all)."""
    read: list[Path] = []
    for paths in sequences:
        paths = [Path(p) for p in paths]
        read += [paths[0], paths[-1]] if len(paths) > 1 else paths
    if not read:
        return
    parent = Path(out).resolve().parent if out is not None else None
    check_shared(client, read, parent, timeout=timeout)
