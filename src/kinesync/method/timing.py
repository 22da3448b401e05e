"""Keyframe timing (spec §2.3.2, Table 1, eq. 1-3) and the retiming it implies: when every
source frame plays (:func:`frame_times`, with the optional rate ramp at keyframes).

Durations come from frame *intervals*: ``t_P[k] = S_P[k] / x_P`` (eq. 1). The common
duration of a segment is chosen by a policy over the performers that are free to change
speed; a performer that is airborne in the segment is *locked* to its own duration
(eq. 3), because gravity in flight is what a viewer reads.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..options import POLICIES, Policy


@dataclass(frozen=True)
class Timing:
    """The composed timing of every performer.

    ``durations`` (n-1,) are the common inner-segment durations t_k in seconds;
    ``rates`` (P, n) the playback rate of each performer per segment (inner segments,
    then the tail, which keeps the source rate); ``keyframe_times`` (P, n) the output
    time of each keyframe per performer (equal across performers unless rates were
    rounded); ``airborne`` (P, n-1) the airborne flag per performer and inner segment.
    """

    durations: np.ndarray
    rates: np.ndarray
    keyframe_times: np.ndarray
    airborne: np.ndarray
    source_durations: np.ndarray

    @property
    def speed(self) -> np.ndarray:
        """(P, n) new rate over source rate per segment."""
        return self.rates / self.rates[:, -1:]


def source_durations(keyframes: np.ndarray, fps: np.ndarray) -> np.ndarray:
    """eq. 1: t_P[k] = S_P[k] / x_P for keyframes (P, n) and source rates (P,) -> (P, n-1)."""
    k = np.asarray(keyframes, dtype=float)
    return np.diff(k, axis=1) / np.asarray(fps, dtype=float)[:, None]


def paper_duration(t: np.ndarray) -> float:
    """Minimiser of eq. 2 generalised to any number of performers:
    ``argmin_t sum_P |t_P - t| / t_P`` is the weighted median of the t_P with weights
    1/t_P. For two performers it is the shorter duration (spec: the slope between them is
    1/t_A - 1/t_B > 0), so the slower performer is sped up."""
    t = np.sort(np.asarray(t, dtype=float))
    w = 1.0 / t
    cum = np.cumsum(w)
    # first point where the cumulative weight reaches half the total (ties -> shorter)
    return float(t[np.searchsorted(cum, 0.5 * cum[-1] - 1e-12 * cum[-1])])


def geometric_duration(t: np.ndarray) -> float:
    """``geometric`` policy: t_k = (prod t_P)^(1/P), which splits the change in speed."""
    return float(np.exp(np.mean(np.log(np.asarray(t, dtype=float)))))


def common_durations(
    t: np.ndarray,
    airborne: np.ndarray,
    policy: Policy = "paper",
    names: tuple[str, ...] | None = None,
    rtol: float = 1e-9,
) -> np.ndarray:
    """Table 1: the common duration t_k of every inner segment from durations t (P, n-1)
    and airborne flags (P, n-1).

    - nobody airborne, or everybody airborne: the policy over all performers (eq. 2);
    - some airborne: their own duration (eq. 3); two airborne performers whose durations
      differ cannot both keep theirs, which is an InputError naming them.
    """
    if policy not in POLICIES:
        raise InputError(f"unknown timing policy {policy!r}", where="timing.policy",
                         hint=f"use one of {', '.join(POLICIES)}")
    choose = paper_duration if policy == "paper" else geometric_duration
    P, K = t.shape
    out = np.empty(K)
    for k in range(K):  # one iteration per segment, not per frame
        locked = np.flatnonzero(airborne[:, k])
        if len(locked) == 0 or len(locked) == P:
            out[k] = choose(t[:, k])
            continue
        lt = t[locked, k]
        if np.ptp(lt) > rtol * lt.max():
            who = [names[i] if names else str(i) for i in locked]
            raise InputError(
                f"segment {k + 1}: performers {', '.join(who)} are airborne with different "
                f"durations ({', '.join(f'{x:.3f}s' for x in lt)}); both cannot keep their "
                "speed",
                where=f"keyframes (segment {k + 1})",
                hint="move a keyframe so the flights match, or raise timing.airborne_height",
            )
        out[k] = lt[0]
    return out


def bound_speed(durations: np.ndarray, t: np.ndarray, max_change: float | None,
                names: tuple[str, ...] | None = None) -> np.ndarray:
    """Beyond the paper: keep every performer's speed factor s_P = t_P / t_k within
    ``1 ± max_change`` by moving t_k into the intersection of the intervals
    [t_P / (1 + b), t_P / (1 - b)] (the nearest point to the policy's choice). A segment
    whose intervals do not meet, or whose airborne-locked duration lies outside them, cannot
    be timed within the bound: InputError naming the segment and the durations."""
    if max_change is None:
        return durations
    b = float(max_change)
    lo = (t / (1.0 + b)).max(axis=0)
    hi = (t / (1.0 - b)).min(axis=0) if b < 1.0 else np.full(t.shape[1], np.inf)
    bad = np.flatnonzero(lo > hi * (1 + 1e-12))
    if bad.size:
        k = int(bad[0])
        who = ", ".join(f"{names[i] if names else i} {t[i, k]:.3f}s" for i in range(len(t)))
        raise InputError(
            f"segment {k + 1}: no common duration keeps every speed within ±{b:.0%} "
            f"(source durations {who})",
            where="timing.max_speed_change",
            hint="raise the bound, or move a keyframe so the segments are closer in length")
    return np.clip(durations, lo, hi)


def segment_rates(
    keyframes: np.ndarray, fps: np.ndarray, durations: np.ndarray, round_rates: bool = False
) -> np.ndarray:
    """x̂_P[k] = S_P[k] / t_k per inner segment, then the tail keeps the source rate.

    ``round_rates`` rounds inner rates to integer fps as the paper's player did (Table 2);
    the keyframes of different performers then no longer meet exactly in time."""
    s = np.diff(np.asarray(keyframes, dtype=float), axis=1)
    rates = s / durations[None, :]
    if round_rates:
        rates = np.maximum(np.round(rates), 1.0)
    return np.concatenate([rates, np.asarray(fps, dtype=float)[:, None]], axis=1)


def keyframe_times(keyframes: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Output time of every keyframe per performer: T_1 = 0, T_{k+1} = T_k + S_P[k]/x̂_P[k]."""
    s = np.diff(np.asarray(keyframes, dtype=float), axis=1)
    return np.concatenate([np.zeros((s.shape[0], 1)), np.cumsum(s / rates[:, :-1], axis=1)],
                          axis=1)


def compose_timing(
    keyframes: np.ndarray,
    fps: np.ndarray,
    airborne: np.ndarray,
    policy: Policy = "paper",
    round_rates: bool = False,
    names: tuple[str, ...] | None = None,
    max_speed_change: float | None = None,
) -> Timing:
    """Table 1 end to end for keyframes (P, n), source rates (P,), airborne (P, n-1);
    ``max_speed_change`` bounds every speed factor (beyond the paper, off by default)."""
    t = source_durations(keyframes, fps)
    d = common_durations(t, airborne, policy, names)
    if max_speed_change is not None:
        locked = airborne.any(axis=0) & ~airborne.all(axis=0)
        bounded = bound_speed(d, t, max_speed_change, names)
        moved = locked & ~np.isclose(bounded, d, rtol=1e-12, atol=0.0)
        if moved.any():
            k = int(np.flatnonzero(moved)[0])
            raise InputError(
                f"segment {k + 1}: an airborne performer keeps its duration {d[k]:.3f}s, "
                f"which puts another's speed beyond ±{max_speed_change:.0%}",
                where="timing.max_speed_change",
                hint="raise the bound, or move a keyframe of the grounded performer")
        d = bounded
    rates = segment_rates(keyframes, fps, d, round_rates)
    return Timing(durations=d, rates=rates, keyframe_times=keyframe_times(keyframes, rates),
                  airborne=np.asarray(airborne, dtype=bool), source_durations=t)


# ------------------------------------------------------------------------------------------
# events of any pair (beyond the paper): Table 1 per segment where the events agree, then
# one output time per event


@dataclass(frozen=True)
class PerformerTiming:
    """One performer's composed timing over its knots (its events in source order,
    :mod:`kinesync.method.events`): ``knots`` (m,) source frames, ``events`` (m,) their event
    indices, ``times`` (m,) the output time of each, ``rates`` (m,) the playback rate of the
    segment that starts at each knot (the last: the tail, at the source rate ``fps``; before
    the first knot the take also plays at ``fps``), ``airborne`` (m-1,) and
    ``source_durations`` (m-1,) of eq. 1 per segment, ``asked`` (m-1,) the duration
    Table 1 chose for the segment (``times`` differ from it only where events cannot all
    hold: :attr:`EventTiming.residual_s`)."""

    knots: np.ndarray
    events: np.ndarray
    times: np.ndarray
    rates: np.ndarray
    airborne: np.ndarray
    source_durations: np.ndarray
    asked: np.ndarray
    fps: float

    @property
    def speed(self) -> np.ndarray:
        """(m,) new rate over source rate per segment (the tail's is 1)."""
        return self.rates / self.fps

    @property
    def start_s(self) -> float:
        """Output time of source frame 0 (frames before the first knot play at ``fps``)."""
        return float(self.times[0] - self.knots[0] / self.fps)


@dataclass(frozen=True)
class EventTiming:
    """The composed timing of a scene of events: ``event_times`` (E,) the one output time
    of each event (every performer in it plays its frame then, unless rates are rounded),
    ``performers`` one :class:`PerformerTiming` each, ``residual_s`` (E,) the largest
    difference, over the segments that end or start at the event, between the duration
    Table 1 asked and the one the events allow (0 unless events disagree: a least-squares
    compromise). The output clock starts with the first performer's frame 0."""

    event_times: np.ndarray
    performers: tuple[PerformerTiming, ...]
    residual_s: np.ndarray

    # the paper's arrays, for shared keyframes (every performer in every event, in one order)

    def _shared(self, field: str) -> np.ndarray:
        ev = [tuple(pt.events.tolist()) for pt in self.performers]
        if len(set(ev)) != 1:
            raise ValueError(f"timing.{field} is the shared keyframes' table; with events "
                             "of some performers, read timing.performers[i]")
        return np.stack([getattr(pt, field) for pt in self.performers])

    @property
    def keyframe_times(self) -> np.ndarray:
        """(P, n) the output time of every keyframe per performer (shared keyframes)."""
        return self._shared("times")

    @property
    def rates(self) -> np.ndarray:
        """(P, n) the rate per segment (inner, then the tail), shared keyframes."""
        return self._shared("rates")

    @property
    def speed(self) -> np.ndarray:
        """(P, n) new rate over source rate per segment, shared keyframes."""
        return self._shared("speed")

    @property
    def airborne(self) -> np.ndarray:
        """(P, n-1) the airborne flag per performer and inner segment, shared keyframes."""
        return self._shared("airborne")

    @property
    def durations(self) -> np.ndarray:
        """(n-1,) the common duration t_k of every inner segment, shared keyframes."""
        return self._shared("asked")[0]


def _locked_potentials(n: int, a: np.ndarray, b: np.ndarray, d: np.ndarray,
                       rtol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, int | None]:
    """Union-find with potentials over the locked equations T_b - T_a = d: the component
    (n,) of every event and its offset from the component's root, T_e = X_comp + pot_e;
    the index of the first locked equation that contradicts the others, or None."""
    parent = np.arange(n)
    pot = np.zeros(n)

    def find(x: int) -> int:
        path = []
        while parent[x] != x:
            path.append(x)
            x = int(parent[x])
        for y in reversed(path):       # compress: pot relative to the root
            q = int(parent[y])
            if q != x:
                pot[y] += pot[q]
            parent[y] = x
        return x

    bad = None
    for j in range(len(a)):            # one step per locked segment group, not per frame
        ea, eb = int(a[j]), int(b[j])
        ra, rb = find(ea), find(eb)
        if ra == rb:
            if abs(pot[eb] - pot[ea] - d[j]) > rtol * max(1.0, abs(d[j])) and bad is None:
                bad = j
            continue
        parent[rb] = ra
        pot[rb] = pot[ea] + d[j] - pot[eb]
    roots = np.array([find(e) for e in range(n)])
    return roots, pot, bad


def solve_event_times(n_events: int, a: np.ndarray, b: np.ndarray, d: np.ndarray,
                      locked: np.ndarray, weight: np.ndarray
                      ) -> tuple[np.ndarray, int | None]:
    """Output times T (E,) of the events from segment equations ``T_b - T_a = d``: the
    ``locked`` ones (a flight: eq. 3) hold exactly, the others in weighted least squares
    (``weight``, relative: 1/d² per performer) where they cannot all hold, which is only
    when they close a cycle; a tree of equations holds exactly. One sparse solve of the
    equations' graph Laplacian (O(events)); T of event 0's group is 0. Returns T and the
    index of a locked equation that contradicts the other locked ones (else None)."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    d = np.asarray(d, dtype=float)
    lk = np.asarray(locked, dtype=bool)
    comp, pot, bad = _locked_potentials(n_events, a[lk], b[lk], d[lk])
    roots, cidx = np.unique(comp, return_inverse=True)
    nc = len(roots)
    free = ~lk
    ca, cb = cidx[a[free]], cidx[b[free]]
    rhs_e = d[free] - pot[b[free]] + pot[a[free]]       # X_cb - X_ca = rhs_e
    w = np.asarray(weight, dtype=float)[free]
    x = np.zeros(nc)
    inner = ca != cb
    if nc > 1:
        import scipy.sparse as sp
        from scipy.sparse.linalg import spsolve

        ca, cb, rhs_e, w = ca[inner], cb[inner], rhs_e[inner], w[inner]
        lap = sp.coo_matrix((np.concatenate([w, w, -w, -w]),
                             (np.concatenate([ca, cb, ca, cb]),
                              np.concatenate([ca, cb, cb, ca]))), shape=(nc, nc)).tocsr()
        g = np.zeros(nc)
        np.add.at(g, cb, w * rhs_e)
        np.add.at(g, ca, -w * rhs_e)
        fix = int(cidx[0])
        keep = np.flatnonzero(np.arange(nc) != fix)
        sol = spsolve(lap[keep][:, keep].tocsc(), g[keep])
        x[keep] = np.atleast_1d(sol)
        x -= x[fix]
    return x[cidx] + pot, bad


def compose_event_timing(
    knots: Sequence[tuple[np.ndarray, np.ndarray]],
    fps: np.ndarray,
    airborne: Sequence[np.ndarray],
    n_events: int,
    policy: Policy = "paper",
    round_rates: bool = False,
    names: tuple[str, ...] | None = None,
    max_speed_change: float | None = None,
    event_names: Sequence[str] | None = None,
) -> EventTiming:
    """Table 1 for events of any pair. ``knots`` per performer: (source frames (m,), event
    indices (m,)) in source order; ``airborne`` per performer (m-1,) per segment.

    1. Segments that join the same two events (a shared segment) are timed together by
       Table 1 among the performers in them (eq. 2's policy, flights locked by eq. 3,
       ``max_speed_change`` as :func:`bound_speed`): one asked duration per shared segment.
    2. One output time per event from those durations (:func:`solve_event_times`): exact
       where they form a tree (always, for shared keyframes: the paper's timeline), a
       least-squares compromise where a cycle of events asks for more, locked segments
       exact; :attr:`EventTiming.residual_s` says how much per event.
    3. Each performer's rate per segment from those times (rounded to integer fps with
       ``round_rates``, its knot times then follow its rounded rates from its first knot).
       Before its first knot and after its last it plays at its own rate; the output clock
       starts at the earliest frame 0.
    """
    from ..errors import InputError

    ev_name = (lambda e: event_names[e]) if event_names else (lambda e: f"event {e + 1}")
    who = (lambda p: names[p]) if names else str
    fps = np.asarray(fps, dtype=float)
    # 1. shared segments: (event a, event b) -> [(performer, segment index)]
    shared: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for p, (frames, ev) in enumerate(knots):
        for j in range(len(frames) - 1):
            shared.setdefault((int(ev[j]), int(ev[j + 1])), []).append((p, j))
    keys = list(shared)
    a = np.array([k[0] for k in keys], dtype=np.int64)
    b = np.array([k[1] for k in keys], dtype=np.int64)
    d = np.zeros(len(keys))
    locked = np.zeros(len(keys), dtype=bool)
    weight = np.zeros(len(keys))
    for g, key in enumerate(keys):          # one step per shared segment
        members = shared[key]
        t = np.array([[(knots[p][0][j + 1] - knots[p][0][j]) / fps[p]] for p, j in members])
        air = np.array([[bool(airborne[p][j])] for p, j in members])
        sub = tuple(who(p) for p, _ in members)
        try:
            dk = common_durations(t, air, policy, sub)
            if max_speed_change is not None:
                bounded = bound_speed(dk, t, max_speed_change, sub)
                if air.any() and not air.all() and not np.isclose(bounded[0], dk[0],
                                                                  rtol=1e-12, atol=0.0):
                    raise InputError(
                        f"an airborne performer keeps its duration {dk[0]:.3f}s, which puts "
                        f"another's speed beyond ±{max_speed_change:.0%}",
                        where="timing.max_speed_change",
                        hint="raise the bound, or move a keyframe of the grounded performer")
                dk = bounded
        except InputError as e:
            span = f"from {ev_name(key[0])} to {ev_name(key[1])}"
            raise InputError(f"the segment {span}: {e.message.split(': ', 1)[-1]}",
                             where=e.where, hint=e.hint) from None
        d[g] = float(dk[0])
        locked[g] = bool(air.any())
        weight[g] = len(members) / d[g] ** 2
    # 2. one time per event
    T, bad = solve_event_times(n_events, a, b, d, locked, weight)
    if bad is not None:
        g = int(np.flatnonzero(locked)[bad])
        raise InputError(
            f"flights cannot all keep their speed: the segment from {ev_name(int(a[g]))} to "
            f"{ev_name(int(b[g]))} is airborne ({d[g]:.3f} s) and other airborne segments ask "
            "another time between those events", where="events",
            hint="move an event so the flights agree, or raise timing.airborne_height")
    got = T[b] - T[a]
    got = np.where(np.abs(got - d) <= 1e-12 * np.maximum(d, 1.0), d, got)
    res_e = np.zeros(n_events)
    np.maximum.at(res_e, a, np.abs(got - d))
    np.maximum.at(res_e, b, np.abs(got - d))
    # 3. per performer
    out = []
    for p, (frames, ev) in enumerate(knots):
        frames = np.asarray(frames, dtype=np.int64)
        ev = np.asarray(ev, dtype=np.int64)
        s = np.diff(frames).astype(float)
        dur = T[ev[1:]] - T[ev[:-1]]
        if np.any(dur <= 0):
            j = int(np.flatnonzero(dur <= 0)[0])
            raise InputError(
                f"{who(p)} cannot play from {ev_name(int(ev[j]))} to {ev_name(int(ev[j + 1]))}: "
                "the other events leave that segment no time", where="events",
                hint="the events ask for contradicting durations; check their frames")
        asked = np.array([d[keys.index((int(x), int(y)))] for x, y in zip(ev[:-1], ev[1:],
                                                                          strict=True)])
        # where the events agree (a tree of them: always with shared keyframes) the time
        # between two knots is Table 1's duration itself, not its round trip through T
        dur = np.where(np.abs(dur - asked) <= 1e-12 * np.maximum(asked, 1.0), asked, dur)
        rates = s / dur
        if max_speed_change is not None and rates.size:
            off = np.abs(rates / fps[p] - 1.0) > max_speed_change * (1 + 1e-9)
            if off.any():
                j = int(np.flatnonzero(off)[0])
                raise InputError(
                    f"{who(p)} plays at {rates[j] / fps[p]:.2f}x from {ev_name(int(ev[j]))} to "
                    f"{ev_name(int(ev[j + 1]))}, beyond ±{max_speed_change:.0%}: the events "
                    "disagree on that time", where="timing.max_speed_change",
                    hint="raise the bound, or move an event")
        if round_rates:
            rates = np.maximum(np.round(rates), 1.0)
        rates = np.append(rates, fps[p])
        times = T[ev[0]] + np.concatenate([[0.0], np.cumsum(s / rates[:-1])])
        out.append(PerformerTiming(knots=frames, events=ev, times=times, rates=rates,
                                   airborne=np.asarray(airborne[p], dtype=bool),
                                   source_durations=s / fps[p], asked=asked,
                                   fps=float(fps[p])))
    start = min(pt.start_s for pt in out)
    out = [dataclasses.replace(pt, times=pt.times - start) for pt in out]
    return EventTiming(event_times=T - start, performers=tuple(out), residual_s=res_e)


def scene_segments(event_times: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The start times (S,) of the scene's segments on the output clock: 0, then every
    distinct event time (events at one instant, within ``tol`` seconds, start one segment);
    segment s runs to the next start, the last to the end. With shared keyframes these are
    the keyframe times (keyframe 1 at 0): the paper's segments, the last the tail."""
    t = np.sort(np.asarray(event_times, dtype=float))
    keep = np.concatenate([[True], np.diff(t) > tol]) if t.size else np.zeros(0, bool)
    t = t[keep]
    if not t.size or t[0] > tol:
        t = np.concatenate([[0.0], t])
    return t


# ------------------------------------------------------------------------------------------
# retiming: when every source frame plays under the composed timing


def source_frame_times(keyframes: np.ndarray, rates: np.ndarray, key_times: np.ndarray,
                       n_frames: int) -> np.ndarray:
    """Output time of every source frame: frame i of segment k plays at
    T_k + (i - K_k) / x̂[k]; the tail (from the last keyframe) at its own rate."""
    k = np.asarray(keyframes)
    i = np.arange(n_frames)
    seg = np.clip(np.searchsorted(k, i, side="right") - 1, 0, len(k) - 1)
    return key_times[seg] + (i - k[seg]) / rates[seg]


def original_frame_times(n_frames: int, fps: float) -> np.ndarray:
    """Unedited timing: frame i plays at i / fps."""
    return np.arange(n_frames) / fps


def frame_times(keyframes: np.ndarray, rates: np.ndarray, key_times: np.ndarray,
                n_frames: int, ramp_s: float = 0.0) -> np.ndarray:
    """Output time of every source frame of one performer: constant rates per segment
    (the paper), or with the rate ramp at keyframes when ``ramp_s`` > 0 (beyond the paper,
    :func:`ramped_frame_times`). Frames before the first keyframe (a performer whose first
    event is later than its frame 0) play at the source rate, ``rates[-1]``."""
    k = np.asarray(keyframes, dtype=np.int64)
    x = np.asarray(rates, dtype=float)
    T = np.asarray(key_times, dtype=float)
    if len(k) and k[0] > 0:
        # a performer whose first event comes after its frame 0 plays up to it at its own
        # rate (the tail's): a knot at frame 0 with that rate, as early as that makes it
        k, x, T = np.r_[0, k], np.r_[x[-1], x], np.r_[T[0] - k[0] / x[-1], T]
    if ramp_s > 0:
        return ramped_frame_times(k, x, T, n_frames, ramp_s)
    return source_frame_times(k, x, T, n_frames)


# ------------------------------------------------------------------------------------------
# rate ramps across keyframes (beyond the paper)
#
# Smooth playback-rate ramps across keyframes (an option beyond the paper).
#
# The paper (spec "Keyframe timing") plays segment k at a constant rate x̂_k, so the rate
# jumps from x̂_{k-1} to x̂_k at keyframe k, which a viewer sees as an acceleration spike.
# :func:`ramped_frame_times` spreads that change over about ``ramp_s`` seconds of output time
# on each side of every inner keyframe while every keyframe still plays at exactly its
# scheduled time, so the keyframes of different performers still meet.
#
# Formula (steps j = source frame j -> j+1, nominal durations d_k = 1/x̂_k):
#
# 1. Half-width in output time at inner keyframe k (between segments k-1 and k, S_k steps
#    each, the tail counting its steps to the last frame):
#    ``h_k = min(ramp_s, S_{k-1} / (3 x̂_{k-1}), S_k / (3 x̂_k))``, i.e. ``w⁻ = h_k x̂_{k-1}``
#    frames before and ``w⁺ = h_k x̂_k`` frames after the keyframe, so a window never takes
#    more than a third of either segment and windows never overlap; ``h_k = 0`` (a plain
#    jump) where either side would be under one frame.
# 2. Blend: a step whose midpoint is u = j + ½ − K_k frames from the keyframe, v = u/w⁻
#    (u < 0) or u/w⁺ (u > 0), gets ``dt_j = d_{k-1} + (d_k − d_{k-1}) s((v+1)/2)`` with the
#    C1 smoothstep ``s(x) = 3x² − 2x³``; the window is symmetric in output time, so the rate
#    is C1 in time, and it is exactly halfway at the keyframe.
# 3. Per-segment correction: inner segment k is rescaled as ``dt_j ← dt_j exp(a_k g_j)`` with
#    ``g_j = s(min(u_L/w⁺_k, 1)) s(min(u_R/w⁻_{k+1}, 1))`` (u_L, u_R: distance of the step
#    midpoint to the segment's first and last keyframe; a side without ramp gives factor 1):
#    g is 0 at the keyframes, 1 on the plateau between the windows and C1, and a_k (Newton
#    on a convex, increasing function, one scalar per segment) makes the segment last exactly
#    ``key_times[k+1] − key_times[k]``. The factor is positive, so steps stay positive.
#    The tail is not corrected: after its ramp-in it keeps its own rate. (A keyframe without
#    ramp, e.g. frame 0, has g = 1 next to it: there the corrected plateau rate applies.)
#
# Frame times are ``source_frame_times + delta`` with delta a running sum of
# ``dt_j − dt⁰_j`` restarted at 0 at every keyframe, so keyframes play at key_times[k]
# bit for bit and ``ramp_s = 0`` (or no window wide enough) returns source_frame_times exactly.

_NEWTON_ITERS = 60


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _half_widths(k: np.ndarray, x: np.ndarray, n_frames: int, ramp_s: float) -> np.ndarray:
    """h (n,) half-width in seconds of the window at each keyframe (h[0] = 0: no ramp at the
    first keyframe)."""
    n = len(k)
    steps = np.append(np.diff(k), n_frames - 1 - k[-1]).astype(float)  # S_0..S_{n-2}, tail
    h = np.zeros(n)
    if n < 2:
        return h
    third = steps / (3.0 * x)  # a third of each segment, in seconds
    h[1:] = np.minimum(ramp_s, np.minimum(third[:-1], third[1:]))
    h[1:] = np.maximum(h[1:], 0.0)
    # a window under one frame on either side is no ramp at all
    tiny = (h[1:] * x[:-1] < 1.0) | (h[1:] * x[1:] < 1.0)
    h[1:][tiny] = 0.0
    return h


def _solve_scale(dt: np.ndarray, g: np.ndarray, target: float) -> float:
    """a with sum(dt exp(a g)) = target; F(a) = log sum(dt e^{a g}) - log target is convex
    and increasing, so Newton converges monotonically after its first step."""
    a = 0.0
    log_t = np.log(target)
    for _ in range(_NEWTON_ITERS):
        w = dt * np.exp(a * g)
        s = w.sum()
        f = np.log(s) - log_t
        fp = (w * g).sum() / s
        if fp <= 0.0:
            break
        step = f / fp
        a -= step
        if abs(step) <= 1e-15 * max(1.0, abs(a)):
            break
    return a


def ramped_frame_times(keyframes: np.ndarray, rates: np.ndarray, key_times: np.ndarray,
                       n_frames: int, ramp_s: float) -> np.ndarray:
    """Output time of every source frame (N,) like timeline.source_frame_times, but with the
    playback rate changing smoothly over about ``ramp_s`` seconds (of output time) on each
    side of every inner keyframe instead of jumping, while every keyframe still plays exactly
    at key_times[k] (so keyframes of different performers still meet) and frame times stay
    strictly increasing. ramp_s = 0 gives exactly source_frame_times. The tail (last keyframe
    to the end) keeps its rate after its ramp-in; frame 0 starts at time 0.

    ``keyframes`` (n,) increasing frame indices, ``rates`` (n,) x̂ per segment (inner
    segments, then the tail), ``key_times`` (n,) output time of each keyframe.

    Step j (frame j -> j+1) nominally lasts d_k = 1/x̂_k. At inner keyframe K_k the window
    half-width in seconds is h_k = min(ramp_s, S_{k-1}/(3 x̂_{k-1}), S_k/(3 x̂_k)) (0 if
    under one frame on either side), i.e. w⁻ = h_k x̂_{k-1} frames before and
    w⁺ = h_k x̂_k after; a step at u = j + ½ − K_k frames gets
    dt_j = d_{k-1} + (d_k − d_{k-1}) s((v+1)/2), v = u/w^∓, s(x) = 3x² − 2x³. Each inner
    segment is then rescaled, dt_j ← dt_j exp(a_k g_j), with g the C1 plateau weight that
    is 0 at both keyframes and 1 between the windows, a_k chosen so the segment lasts
    exactly key_times[k+1] − key_times[k]. Times are source_frame_times plus the running
    sum of the step changes, restarted at every keyframe (keyframes exact bit for bit).
    """
    k = np.asarray(keyframes, dtype=np.int64)
    x = np.asarray(rates, dtype=float)
    T = np.asarray(key_times, dtype=float)
    base = source_frame_times(k, x, T, n_frames)
    if ramp_s <= 0.0 or len(k) < 2 or n_frames < 3:
        return base
    h = _half_widths(k, x, n_frames, ramp_s)
    if not np.any(h > 0.0):
        return base

    n = len(k)
    d = 1.0 / x
    dt0 = np.diff(base)  # nominal steps (the last of a segment absorbs any rounding)
    dt = dt0.copy()
    mid = np.arange(n_frames - 1) + 0.5  # step midpoints in frames
    # segment ends in steps: inner segment k covers steps k[k]..k[k+1]-1, the tail to N-2
    ends = np.append(k[1:], n_frames - 1)
    w_minus = h * np.concatenate([[0.0], x[:-1]])  # frames before keyframe (in seg k-1)
    w_plus = h * x  # frames after keyframe (in seg k)

    # 2. blend across each inner keyframe (windows never overlap)
    for q in range(1, n):
        if h[q] <= 0.0:
            continue
        lo = max(int(np.floor(k[q] - w_minus[q])), 0)
        hi = min(int(np.ceil(k[q] + w_plus[q])), n_frames - 1)
        u = mid[lo:hi] - k[q]
        v = np.where(u < 0.0, u / w_minus[q], u / w_plus[q])
        inside = np.abs(v) < 1.0
        blend = d[q - 1] + (d[q] - d[q - 1]) * _smoothstep(0.5 * (v + 1.0))
        seg = np.where(u < 0.0, q - 1, q)
        # replace the nominal step by the blend, keeping dt0's own rounding of the step
        dt[lo:hi] = np.where(inside, dt0[lo:hi] + (blend - d[seg]), dt[lo:hi])

    # 3. per-segment correction of the inner segments; build delta
    delta = np.zeros(n_frames)
    for q in range(n):
        a, b = int(k[q]), int(ends[q])
        if b <= a:
            continue
        left = h[q] > 0.0
        right = q + 1 < n and h[q + 1] > 0.0
        if not (left or right):
            continue
        seg_dt = dt[a:b]
        if q + 1 < n:  # inner segment: restore its exact duration
            g = np.ones(b - a)
            if left:
                g *= _smoothstep((mid[a:b] - k[q]) / w_plus[q])
            if right:
                g *= _smoothstep((k[q + 1] - mid[a:b]) / w_minus[q + 1])
            target = float(T[q + 1] - T[q])
            scale = _solve_scale(seg_dt, g, target)
            seg_dt = seg_dt * np.exp(scale * g)
        change = np.cumsum(seg_dt - dt0[a:b])
        if q + 1 < n:
            delta[a + 1:b] = change[:-1]  # frame b is the next keyframe: delta stays 0
        else:
            delta[a + 1:b + 1] = change  # the tail runs to the last frame
    return base + delta


def max_rate_jump(frame_times: np.ndarray) -> float:
    """Largest change of the playback rate 1/dt between consecutive steps (fps)."""
    t = np.asarray(frame_times, dtype=float)
    if len(t) < 3:
        return 0.0
    r = 1.0 / np.diff(t)
    return float(np.max(np.abs(np.diff(r))))
