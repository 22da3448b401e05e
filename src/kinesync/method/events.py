"""Events of any pair (beyond the paper: spec "Keyframe selection", generalised; Kim et al.,
"Synchronized multi-character motion editing", SIGGRAPH 2009).

The paper's keyframes are shared: keyframe k of every performer is one moment. An *event*
is a moment of some of the performers: each names its own source frame, and the relations
of the event hold between them then. The shared keyframes are the special case of events
that name every performer (keyframe 1, the takes' first frames, is an event without a
relation: it only starts them together).

A performer's events, ordered by its source frames, are its *knots*: the ends of its
timing segments (Table 1, eq. 1-3) and of its path segments (eq. 8-13). This module holds
the graph arithmetic over events and performers, on plain indices: each performer's knots,
the order the knots impose on the events (which must be acyclic: an event before another
in one take cannot come after it in another), and the groups of performers that meet.
Nothing here knows about files or scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: One event as this module sees it: performer index -> source frame.
At = dict[int, int]


@dataclass(frozen=True)
class Knots:
    """One performer's events in source order: ``frames`` (m,) strictly increasing source
    frames and ``events`` (m,) the index of each in the scene's event list."""

    frames: np.ndarray
    events: np.ndarray

    def __len__(self) -> int:
        return len(self.frames)


class EventError(ValueError):
    """Events that cannot be composed; ``events`` and ``performers`` name what clashes
    (indices), for the caller's message."""

    def __init__(self, message: str, events: Sequence[int] = (),
                 performers: Sequence[int] = ()) -> None:
        super().__init__(message)
        self.events = tuple(events)
        self.performers = tuple(performers)


def performer_knots(events: Sequence[At], n_performers: int) -> list[Knots]:
    """The knots of every performer from the events (performer -> frame each): its events
    sorted by source frame. A performer at one frame in two events is an EventError (one
    moment of a take is one event: write its relations together)."""
    out = []
    for p in range(n_performers):
        pairs = sorted((at[p], e) for e, at in enumerate(events) if p in at)
        frames = np.array([f for f, _ in pairs], dtype=np.int64)
        ev = np.array([e for _, e in pairs], dtype=np.int64)
        same = np.flatnonzero(np.diff(frames) == 0)
        if same.size:
            j = int(same[0])
            raise EventError(f"is at frame {int(frames[j])} in two events",
                             events=(int(ev[j]), int(ev[j + 1])), performers=(p,))
        out.append(Knots(frames, ev))
    return out


def event_order(knots: Sequence[Knots], n_events: int) -> np.ndarray:
    """A topological order (E,) of the events under "comes before in some take" (each
    performer's consecutive knots); an EventError naming two events of a cycle and the
    performers whose takes order them both ways when there is none (Kahn's algorithm)."""
    succ: list[set[int]] = [set() for _ in range(n_events)]
    via: dict[tuple[int, int], int] = {}
    for p, k in enumerate(knots):
        for a, b in zip(k.events[:-1].tolist(), k.events[1:].tolist(), strict=True):
            succ[a].add(b)
            via.setdefault((a, b), p)
    indeg = np.zeros(n_events, dtype=np.int64)
    for s in succ:
        for b in s:
            indeg[b] += 1
    from collections import deque

    ready = deque(e for e in range(n_events) if indeg[e] == 0)
    order: list[int] = []
    while ready:
        e = ready.popleft()
        order.append(e)
        for b in sorted(succ[e]):
            indeg[b] -= 1
            if indeg[b] == 0:
                ready.append(b)
    if len(order) < n_events:
        stuck = set(range(n_events)) - set(order)
        # a cycle: follow successors inside the stuck set until an event repeats
        e = min(stuck)
        seen: list[int] = []
        while e not in seen:
            seen.append(e)
            e = min(b for b in succ[e] if b in stuck)
        cyc = seen[seen.index(e):]
        a, b = cyc[0], cyc[1 % len(cyc)]
        back = next((x, y) for x, y in zip(cyc, cyc[1:] + cyc[:1], strict=True)
                    if (x, y) != (a, b))
        raise EventError("come in opposite orders in different takes",
                         events=(a, b), performers=(via[(a, b)], via[back]))
    return np.array(order, dtype=np.int64)


def groups(events: Sequence[At], n_performers: int) -> list[list[int]]:
    """The groups of performers that meet, directly or through others (connected
    components of "in one event"), each sorted, in order of their first performer."""
    parent = list(range(n_performers))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for at in events:
        ps = list(at)
        for q in ps[1:]:
            parent[find(q)] = find(ps[0])
    out: dict[int, list[int]] = {}
    for p in range(n_performers):
        out.setdefault(find(p), []).append(p)
    return sorted(out.values(), key=lambda g: g[0])


def pair_components(n: int, edges: Sequence[tuple[int, int]]) -> list[list[int]]:
    """Connected components of ``n`` nodes under ``edges`` (the relations of one event
    between its performers, as local indices)."""
    return groups([{a: 0, b: 0} for a, b in edges] + [{i: 0} for i in range(n)], n)
