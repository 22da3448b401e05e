"""How one edit's work fans out: :class:`Run`, made once per edit (:func:`kinesync.pipeline.
edit`) and handed to every stage that fans out (the take loads, the mesh root tracks, the
mesh rewrite, the result writer), which passes it to the one parallel map
(:func:`kinesync.parallel.map_jobs`) and reports through it.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Run", "Status", "Stopped", "Ticks"]

#: a line of text while the scene is loaded and composed
Status = Callable[[str], None]
#: (what, done, total) while files are written
Ticks = Callable[[str, int, int], None]


class Stopped(Exception):
    """Raised by work that polls :attr:`Run.stop` (:meth:`Run.check`) once it is set: the
    run ends early for a failure raised elsewhere, which is the one reported."""


@dataclass(frozen=True)
class Run:
    """One edit's way of running its parallel work.

    - ``jobs``: local workers for the mesh frames (None: one per core, fewer when the
      frames are too big for the memory; 1: in this process);
    - ``executor``: where the mesh frames are read and rewritten instead: a
      ``concurrent.futures.Executor`` (not shut down here) or a Dask ``distributed.Client``
      (:func:`kinesync.parallel.is_cluster` tells which); None: local threads;
    - ``status``: a line of text per step; ``ticks``: (what, done, total) while files are
      written;
    - ``stop``: set when a parallel map of the run ends early (a failure, Ctrl-C); long work
      polls it (:meth:`check`) and ends at its next step. A run is one edit's: once set it
      stays set;
    - ``loaded``: set by :func:`kinesync.compose.compose` once every take is read (or the
      load failed): work beside the edit that would only slow the loads down waits for it
      (:func:`kinesync.provenance.hash_ahead`).
    """

    jobs: int | None = None
    executor: Any = None
    status: Status | None = None
    ticks: Ticks | None = None
    stop: threading.Event = field(default_factory=threading.Event, compare=False,
                                  repr=False)
    loaded: threading.Event = field(default_factory=threading.Event, compare=False,
                                    repr=False)

    @property
    def on_cluster(self) -> bool:
        """Whether :attr:`executor` is a Dask ``distributed.Client``."""
        from .parallel import is_cluster

        return is_cluster(self.executor)

    def say(self, text: str) -> None:
        """Report a step (:attr:`status`)."""
        if self.status is not None:
            self.status(text)

    def tick(self, what: str, done: int, total: int) -> None:
        """Report files written (:attr:`ticks`)."""
        if self.ticks is not None:
            self.ticks(what, done, total)

    def check(self) -> None:
        """Raise :class:`Stopped` once :attr:`stop` is set."""
        if self.stop.is_set():
            raise Stopped

    def local(self, jobs: int | None = None) -> Run:
        """This run on local threads (``jobs``, None: this run's), its reports and its
        stop kept: for work that never goes to the executor (the take loads, the hashes)."""
        return dataclasses.replace(self, executor=None,
                                   jobs=self.jobs if jobs is None else jobs)
