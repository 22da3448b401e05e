"""One parallel map for every stage that fans out (mesh root tracks, the mesh rewrite, the
sidecar scan, frame digests, the scenes of a batch).

:func:`map_jobs` runs ``fn`` on each item and returns the results in item order, on one of

- a Dask ``distributed.Client``: batches of items as cluster tasks (:mod:`kinesync.cluster`);
- any ``concurrent.futures.Executor`` (not shut down here);
- local threads (the default: for work that releases the GIL, as the numba kernels, file
  I/O and the hashes do) or worker processes (``processes=True``, :func:`kinesync.pool.
  process_pool`: they die with this process), as many as ``size(jobs)`` allows (default:
  ``jobs``, None: one per core; at most one per item);
- this process, one item after another (``jobs=1``, or a single item or worker).

At most ``2 x workers`` items are in flight, so a stream of frames holds a few in memory.
A failure starts no further item and is raised once the items before it have ended: the
first failure in item order, as one process going through the items would raise it
(``on_error`` may turn a failure into that item's result instead; on a cluster the first
task to fail; an item ended by the run's stop, :class:`~kinesync.run.Stopped`, is passed
over for the failure that set it). Ctrl-C, or SIGTERM raised as KeyboardInterrupt by the
CLI, ends the map at once: the threads finish the item they run, the worker processes are
killed. Where it runs, the workers and the stop event come from one :class:`~kinesync.run.
Run`, made once per edit; the rest are the map's own arguments.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import queue
import threading
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from .run import Run, Stopped

__all__ = ["is_cluster", "map_jobs"]

T = TypeVar("T")
R = TypeVar("R")


def is_cluster(executor: object) -> bool:
    """Whether ``executor`` is a Dask ``distributed.Client`` (checked without importing
    distributed)."""
    from .cluster import is_client

    return executor is not None and is_client(executor)


def map_jobs(fn: Callable[[T], R], items: Iterable[T], run: Run | None = None, *,
             processes: bool = False, size: Callable[[int | None], int] | None = None,
             progress: Callable[[int], None] | None = None,
             on_done: Callable[[int, R], None] | None = None,
             on_error: Callable[[T, Exception], R] | None = None,
             what: str = "items", batch: int | None = None,
             writes: Callable[[T], Path] | None = None) -> list[R]:
    """``[fn(x) for x in items]`` in parallel (see the module for where it runs).

    ``run`` (:class:`~kinesync.run.Run`, None: ``Run()``): its ``executor`` (a Dask client
    or any executor) or else ``jobs`` local workers (None: one per core; 1: in this
    process), and its ``stop``, set when the map ends early (a failure, Ctrl-C), before it
    waits for the threads to finish their items (a long item may poll it, raising
    :class:`~kinesync.run.Stopped`: an item that ends so is not the failure, the one that
    set the stop is raised). Per map: ``processes``: worker processes instead of threads;
    ``size(jobs)``: how many local workers fit (e.g. :func:`kinesync.pool.frame_pool_size`
    of the frames: the memory bound), called only when more than one is requested;
    ``progress(k)``: the number of items done so far; ``on_done(i, result)``: each result as
    it comes (completion order); ``on_error(item, exc)``: a failed item's result (or raise:
    the default raises ``exc``); ``what``: what the items are, in messages and task names;
    ``batch``: items per cluster task (default :func:`kinesync.cluster.batch_size`);
    ``writes(item)``: the file an item writes atomically, for a cluster run to remove the
    temporary files that a worker killed mid-write left (its batch was rerun elsewhere).
    Items and ``fn`` must pickle for processes and a cluster."""
    run = Run() if run is None else run
    jobs, executor, stop = run.jobs, run.executor, run.stop
    items = list(items)
    if not items:
        return []
    if is_cluster(executor):
        from . import cluster

        out = cluster.map_frames(executor, fn, items, progress=progress, on_done=on_done,
                                 on_error=on_error, batch=batch, what=what)
        if writes is not None:
            cluster.remove_partial_writes([writes(x) for x in items])
        return out
    if executor is not None:
        width = int(getattr(executor, "_max_workers", 0) or jobs or os.cpu_count() or 1)
        return _stream(executor, fn, items, 2 * width, progress, on_done, on_error, stop)
    n = 1 if jobs == 1 else min(size(jobs) if size is not None else
                                (int(jobs) if jobs else os.cpu_count() or 1), len(items))
    if n <= 1:
        return _serial(fn, items, progress, on_done, on_error)
    if processes:
        from .pool import process_pool

        pool: cf.Executor = process_pool(n)
    else:
        pool = cf.ThreadPoolExecutor(max_workers=n, thread_name_prefix=f"kinesync-{what}")
    try:
        out = _stream(pool, fn, items, max(2, 2 * n), progress, on_done, on_error, stop)
    except BaseException:
        if processes:  # a worker mid-item is not waited for: its output is staged
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
            pool.shutdown(wait=False, cancel_futures=True)
        else:
            pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return out


def _serial(fn: Callable[[T], R], items: Sequence[T], progress: Callable[[int], None] | None,
            on_done: Callable[[int, R], None] | None,
            on_error: Callable[[T, Exception], R] | None) -> list[R]:
    out: list[R] = []
    for k, x in enumerate(items):
        try:
            r = fn(x)
        except Stopped:
            raise
        except Exception as exc:
            if on_error is None:
                raise
            r = on_error(x, exc)
        out.append(r)
        if on_done:
            on_done(k, r)
        if progress:
            progress(k + 1)
    return out


def _stream(ex: Any, fn: Callable[[T], R], items: Sequence[T], window: int,
            progress: Callable[[int], None] | None, on_done: Callable[[int, R], None] | None,
            on_error: Callable[[T, Exception], R] | None,
            stop: threading.Event | None = None) -> list[R]:
    """Submit ``items`` to ``ex`` with at most ``window`` in flight; results in item order.
    ``concurrent.futures`` futures are collected as they end (each one's done callback puts
    it on a queue: one lock operation an item), others (a Dask-like executor's) in
    submission order."""
    out: list[Any] = [None] * len(items)
    todo = iter(enumerate(items))
    pending: dict[Any, int] = {}
    order: deque = deque()
    ended: queue.SimpleQueue = queue.SimpleQueue()
    finished = [False] * len(items)
    failed: dict[int, Exception] = {}
    low = 0  # every item before it has ended
    done = 0

    def fill() -> None:
        while len(pending) < window and not failed:
            nxt = next(todo, None)
            if nxt is None:
                return
            fut = ex.submit(fn, nxt[1])
            pending[fut] = nxt[0]
            if isinstance(fut, cf.Future):
                fut.add_done_callback(ended.put)
            else:
                order.append(fut)

    try:
        fill()
        while pending:
            fut = order.popleft() if order else ended.get()
            i = pending.pop(fut)
            finished[i] = True
            try:
                try:
                    r = fut.result()
                except Stopped:
                    raise
                except Exception as exc:
                    if on_error is None:
                        raise
                    r = on_error(items[i], exc)
            except Exception as exc:
                failed[i] = exc
            else:
                out[i] = r
                done += 1
                if on_done:
                    on_done(i, r)
                if progress:
                    progress(done)
            while low < len(items) and finished[low]:
                bad = failed.get(low)
                if bad is not None and not isinstance(bad, Stopped):
                    raise bad
                low += 1   # an item stopped for a failure elsewhere: that one is raised
            fill()
        if failed:   # every failure a stop: the first
            raise failed[min(failed)]
    except BaseException:
        if stop is not None:
            stop.set()
        for fut in pending:
            fut.cancel()
        raise
    return out
