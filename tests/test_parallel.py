"""kinesync.parallel.map_jobs, the one parallel map: results in item order wherever the items
run (this process, threads, worker processes, an executor), at most two items a worker in
flight, the first failure raised and the rest cancelled, or each failure turned into its
item's result, and worker processes killed on Ctrl-C."""

from __future__ import annotations

import concurrent.futures as cf
import os
import threading
import time

import psutil
import pytest

from kinesync.parallel import map_jobs
from kinesync.run import Run, Stopped


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("jobs", [1, 2, None])
def test_results_come_in_item_order(jobs) -> None:
    def slow_first(x: int) -> int:
        time.sleep(0.02 if x == 0 else 0.0)  # the first item ends last
        return x * x

    seen: list[int] = []
    done: list[int] = []
    out = map_jobs(slow_first, range(7), Run(jobs=jobs), progress=seen.append,
                   on_done=lambda i, r: done.append(i))
    assert out == [x * x for x in range(7)]
    assert seen == list(range(1, 8))
    assert sorted(done) == list(range(7))
    assert map_jobs(_square, [], Run(jobs=jobs)) == []


def test_workers_are_sized_by_the_callback_and_the_items() -> None:
    asked: list[int | None] = []
    threads: set[str] = set()

    def size(n: int | None) -> int:
        asked.append(n)
        return 2

    def who(x: int) -> int:
        threads.add(threading.current_thread().name)
        time.sleep(0.01)
        return x

    assert map_jobs(who, range(8), Run(jobs=5), size=size) == list(range(8))
    assert asked == [5] and 1 <= len(threads) <= 2
    asked.clear()
    map_jobs(who, range(3), Run(jobs=1), size=size)
    assert asked == []  # one worker asked for: no sizing (and this thread)
    assert threading.current_thread().name in threads


def test_the_first_failure_is_raised_and_the_rest_cancelled() -> None:
    started: list[int] = []
    lock = threading.Lock()

    def fail_at_3(x: int) -> int:
        with lock:
            started.append(x)
        if x == 3:
            raise ValueError(f"item {x}")
        time.sleep(0.01)
        return x

    with pytest.raises(ValueError, match="item 3"):
        map_jobs(fail_at_3, range(100), Run(jobs=2))
    assert len(started) < 20  # streamed: never all 100 submitted
    started.clear()
    with pytest.raises(ValueError, match="item 3"):
        map_jobs(fail_at_3, range(100), Run(jobs=1))
    assert started == [0, 1, 2, 3]


@pytest.mark.parametrize("jobs", [1, 2])
def test_on_error_turns_a_failure_into_its_result(jobs: int) -> None:
    out = map_jobs(int, ["1", "x", "3"], Run(jobs=jobs),
                   on_error=lambda item, exc: f"{item}: {type(exc).__name__}")
    assert out == [1, "x: ValueError", 3]

    def reraise(item: str, exc: Exception) -> int:
        raise RuntimeError(f"bad item {item}") from exc

    with pytest.raises(RuntimeError, match="bad item x"):
        map_jobs(int, ["1", "x", "3"], Run(jobs=jobs), on_error=reraise)


def test_a_given_executor_streams_and_stays_open() -> None:
    live = peak = 0
    lock = threading.Lock()

    def track(x: int) -> int:
        nonlocal live, peak
        with lock:
            live += 1
            peak = max(peak, live)
        time.sleep(0.005)
        with lock:
            live -= 1
        return -x

    class Counting(cf.ThreadPoolExecutor):
        submitted = 0

        def submit(self, fn, /, *args, **kwargs):
            Counting.submitted += 1
            return super().submit(fn, *args, **kwargs)

    with Counting(max_workers=2) as ex:
        assert map_jobs(track, range(30), Run(executor=ex)) == [-x for x in range(30)]
        assert Counting.submitted == 30 and peak <= 2
        assert ex.submit(abs, -4).result() == 4  # not shut down


def test_worker_processes() -> None:
    assert map_jobs(abs, [-3, 2, -1, 0], Run(jobs=2), processes=True) == [3, 2, 1, 0]


def _sleepers() -> list[psutil.Process]:
    """This process's worker processes (not the forkserver they fork from)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "forkserver" not in " ".join(p.cmdline()) and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


def test_ctrl_c_kills_the_worker_processes() -> None:
    before = {p.pid for p in _sleepers()}

    def interrupt(done: int) -> None:
        raise KeyboardInterrupt

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        map_jobs(time.sleep, [0, 30, 30, 30], Run(jobs=2), processes=True, progress=interrupt)
    assert time.monotonic() - t0 < 20  # the 30 s sleeps were not waited for
    end = time.monotonic() + 10
    while {p.pid for p in _sleepers()} - before:
        assert time.monotonic() < end, "worker processes outlived the interrupt"
        time.sleep(0.05)


class _FakeFuture:
    """Not a concurrent.futures.Future: only result()/cancel(), like distributed.Future."""

    def __init__(self, fn, arg) -> None:
        self.fn, self.arg = fn, arg

    def result(self):
        return self.fn(self.arg)

    def cancel(self) -> bool:
        return True


class _FakeExecutor:
    def submit(self, fn, arg):
        return _FakeFuture(fn, arg)


def test_an_executor_of_other_futures_is_collected_in_order() -> None:
    seen: list[int] = []
    assert map_jobs(_square, range(5), Run(executor=_FakeExecutor()), progress=seen.append) == \
        [0, 1, 4, 9, 16]
    assert seen == [1, 2, 3, 4, 5]


def test_cpu_count_bounds_the_default(monkeypatch) -> None:
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    names: set[str] = set()
    map_jobs(lambda x: names.add(threading.current_thread().name), range(4))
    assert names == {threading.current_thread().name}  # one core: in this thread


def test_a_failure_sets_stop_before_the_running_items_are_waited_for() -> None:
    """``stop`` is set as the map ends early, so a long item that polls it ends at its next
    step instead of running to its end."""
    stop = threading.Event()
    steps: list[int] = []

    def item(x: int) -> int:
        if x == 0:
            time.sleep(0.05)
            raise ValueError("item 0")
        for k in range(400):  # 20 s unless stopped
            if stop.is_set():
                break
            steps.append(k)
            time.sleep(0.05)
        return x

    t0 = time.monotonic()
    with pytest.raises(ValueError, match="item 0"):
        map_jobs(item, [0, 1], Run(jobs=2, stop=stop))
    assert stop.is_set() and time.monotonic() - t0 < 5 and len(steps) < 100


@pytest.mark.parametrize("jobs", [1, 3])
def test_the_first_failure_in_item_order_is_the_one_raised(jobs: int) -> None:
    """Item 2 fails at once, item 1 later: item 1's error is raised, as a run in one
    process raises it; no item after the failure starts."""
    started: list[int] = []

    def item(x: int) -> int:
        started.append(x)
        if x == 1:
            time.sleep(0.2)
        if x in (1, 2):
            raise ValueError(f"item {x}")
        return x

    with pytest.raises(ValueError, match="item 1"):
        map_jobs(item, range(50), Run(jobs=jobs))
    assert max(started) < 10


def test_an_item_stopped_by_the_run_is_not_the_failure_raised() -> None:
    """Item 0 polls the run's stop and ends with Stopped once item 1 fails (its inner map
    set the stop): item 1's error is raised, not item 0's Stopped, and item 0 ended early."""
    run = Run(jobs=2)
    steps: list[int] = []

    def item(x: int) -> int:
        if x == 1:
            time.sleep(0.05)
            try:
                map_jobs(int, ["1", "x"], run)   # a map inside the item, on the same run
            finally:
                assert run.stop.is_set()
        for k in range(400):  # 20 s unless stopped
            run.check()
            steps.append(k)
            time.sleep(0.05)
        return x

    t0 = time.monotonic()
    with pytest.raises(ValueError, match="invalid literal"):
        map_jobs(item, [0, 1], run)
    assert time.monotonic() - t0 < 5 and len(steps) < 100


def test_a_map_of_only_stopped_items_raises_stopped() -> None:
    run = Run(jobs=2)
    run.stop.set()

    def item(x: int) -> int:
        run.check()
        return x

    with pytest.raises(Stopped):
        map_jobs(item, range(4), run, on_error=lambda x, exc: -1)  # Stopped is not on_error's


def test_run_local_keeps_reports_and_stop() -> None:
    said: list[str] = []
    run = Run(jobs=3, executor=cf.ThreadPoolExecutor(1), status=said.append)
    try:
        here = run.local()
        assert here.executor is None and here.jobs == 3 and here.stop is run.stop
        assert run.local(2).jobs == 2 and not here.on_cluster
        here.say("x")
        assert said == ["x"]
    finally:
        run.executor.shutdown()
