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


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("jobs", [1, 2, None])
def test_results_come_in_item_order(jobs) -> None:
    def slow_first(x: int) -> int:
        time.sleep(0.02 if x == 0 else 0.0)  # the first item ends last
        return x * x

    seen: list[int] = []
    done: list[int] = []
    out = map_jobs(slow_first, range(7), jobs=jobs, progress=seen.append,
                   on_done=lambda i, r: done.append(i))
    assert out == [x * x for x in range(7)]
    assert seen == list(range(1, 8))
    assert sorted(done) == list(range(7))
    assert map_jobs(_square, [], jobs=jobs) == []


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

    assert map_jobs(who, range(8), jobs=5, size=size) == list(range(8))
    assert asked == [5] and 1 <= len(threads) <= 2
    asked.clear()
    map_jobs(who, range(3), jobs=1, size=size)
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
        map_jobs(fail_at_3, range(100), jobs=2)
    assert len(started) < 20  # streamed: never all 100 submitted
    started.clear()
    with pytest.raises(ValueError, match="item 3"):
        map_jobs(fail_at_3, range(100), jobs=1)
    assert started == [0, 1, 2, 3]


@pytest.mark.parametrize("jobs", [1, 2])
def test_on_error_turns_a_failure_into_its_result(jobs: int) -> None:
    out = map_jobs(int, ["1", "x", "3"], jobs=jobs,
                   on_error=lambda item, exc: f"{item}: {type(exc).__name__}")
    assert out == [1, "x: ValueError", 3]

    def reraise(item: str, exc: Exception) -> int:
        raise RuntimeError(f"bad item {item}") from exc

    with pytest.raises(RuntimeError, match="bad item x"):
        map_jobs(int, ["1", "x", "3"], jobs=jobs, on_error=reraise)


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
        assert map_jobs(track, range(30), executor=ex) == [-x for x in range(30)]
        assert Counting.submitted == 30 and peak <= 2
        assert ex.submit(abs, -4).result() == 4  # not shut down


def test_worker_processes() -> None:
    assert map_jobs(abs, [-3, 2, -1, 0], jobs=2, processes=True) == [3, 2, 1, 0]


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
        map_jobs(time.sleep, [0, 30, 30, 30], jobs=2, processes=True, progress=interrupt)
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
    assert map_jobs(_square, range(5), executor=_FakeExecutor(), progress=seen.append) == \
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
        map_jobs(item, [0, 1], jobs=2, stop=stop)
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
        map_jobs(item, range(50), jobs=jobs)
    assert max(started) < 10
