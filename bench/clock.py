"""Timing the benches share."""

from __future__ import annotations

import time
from collections.abc import Callable


def best(fn: Callable[[], object], repeat: int = 5) -> float:
    """The shortest wall time (s) of ``repeat`` calls of ``fn``: noise only adds time."""
    shortest = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        shortest = min(shortest, time.perf_counter() - t)
    return shortest
