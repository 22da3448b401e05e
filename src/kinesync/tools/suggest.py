"""Keyframe suggestions: candidate keyframe pairs from the motion itself.

Spec "Keyframe selection (§2.3.1)" and "Beyond the paper" ("Keyframe suggestions"). The
paper picks keyframes by hand; ``kinesync suggest scene.toml`` proposes candidates. Each
take is read *alone* (a separate capture has no partner to measure against):

1. :func:`events` finds moments where a performer's own motion marks an interaction:

   - ``hand_stop``: a hand's speed falls to ``max(SLOW_HAND, peak / 4)`` after a fast move
     (a reach that stops: handshake, catch, touch), or has its minimum between two moves;
     score = speed drop over 1 m/s; ``hand_start``: the last still frame of a hold of at
     least ``MIN_HOLD_S`` before the next move (letting go);
   - ``reach``: a hand is furthest out from the body (horizontal hand-root distance has a
     local maximum); score = its prominence over 0.2 m;
   - ``takeoff`` / ``landing``: the last ground frame before a flight and the first after
     it (the airborne test of spec §2.3.2, both feet above ``airborne_height`` over the
     estimated floor), so the flight lies inside the segment between them;
   - ``root_stop`` / ``root_start``: the root's horizontal speed falls below / rises above
     ``STOP_SPEED`` around a move of at least ``MIN_MOVE_S``;
   - ``root_slow``: a local minimum of the root's horizontal speed (a hesitation in a dance).

2. :func:`match` pairs A's events with B's by a monotone alignment (dynamic programming,
   as in dynamic time warping but each event used at most once): the similarity of a pair
   is ``sqrt(score_a score_b) · kind affinity · exp(-½ (Δ/σ)²)`` with Δ the difference of
   *normalised* time (time over take duration, so a take played faster or slower lines up)
   in seconds of the mean duration. The alignment maximising the total similarity keeps
   order; of its pairs the ``n_max`` most similar are kept that are at least ``MIN_GAP_S``
   apart (and from the first and last frame) in both takes, so both keyframe lists are
   strictly increasing.

3. :func:`suggest` returns the pairs, the keyframe lists (frame 0 first) and the current
   relative root vectors B − A at those frames; :func:`snippet` writes them as TOML to
   paste into the scene (``keyframes = [...]`` per performer and ``[[relations]]``
   placeholders whose offset is the current relation, to be edited to the intended one).

4. :func:`starter` completes a *bare* scene (performers with only their take and units,
   :func:`is_bare`; ``kinesync new`` makes one from two files with
   :func:`new_scene_tables`): the pairs as keyframes and the relations they imply
   (:func:`implied_offsets`: the captured relations moved rigidly to a plausible spacing,
   so no turn is left to fit), each commented with why, every other table kept.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomlkit

from ..errors import InputError
from ..geometry import ground_axes

#: Smoothing of joint tracks before differentiating (Gaussian sigma, seconds).
SMOOTH_S = 0.04
#: A hand move is a speed peak of at least this (m/s); it stops where the speed falls to
#: ``max(SLOW_HAND, peak / 4)`` and leaves at the last such frame before the next move.
FAST_HAND = 0.6
SLOW_HAND = 0.15
#: A still hand for at least this long (seconds) also gives its departure (hand_start).
MIN_HOLD_S = 0.3
#: Root speed (m/s) below which the performer is standing (root_stop / root_start).
STOP_SPEED = 0.15
#: Shortest move (seconds above STOP_SPEED with a peak of at least 2·STOP_SPEED).
MIN_MOVE_S = 0.3
#: Smallest spacing of two suggested keyframes (and from frame 0 / the last frame), seconds.
MIN_GAP_S = 0.3
#: Width of the timing kernel of :func:`match`, seconds.
SIGMA_S = 0.4
#: Relative weight of each event kind (interaction evidence).
KIND_WEIGHT = {"hand_stop": 1.0, "hand_start": 0.8, "reach": 0.8, "takeoff": 1.0,
               "landing": 1.0, "root_stop": 0.8, "root_start": 0.6, "root_slow": 0.5}
_GROUP = {"hand_stop": "hand", "hand_start": "hand", "reach": "hand", "takeoff": "flight",
          "landing": "flight", "root_stop": "root", "root_start": "root", "root_slow": "root"}


@dataclass(frozen=True)
class Event:
    """One candidate moment of one take: source ``frame``, ``time_s`` = frame / fps,
    ``kind`` (see the module docstring), ``reason`` (words for a person, with the joint),
    ``score`` in [0, 1] (how marked the moment is, kind weight included)."""

    frame: int
    time_s: float
    kind: str
    reason: str
    score: float
    joint: str | None = None     # the hand of a hand event (a contact's joint)


@dataclass(frozen=True)
class Suggestion:
    """Suggested keyframes of two performers (spec §2.3.1, "Beyond the paper").

    ``pairs`` the matched events (keyframes 2..n), ``keyframes`` per performer name
    (frame 0 first, strictly increasing, equal counts), ``offsets`` (n-1, 3) the current
    root(B) − root(A) at keyframes 2..n (metres, world axes, vertical set to 0),
    ``similarity`` per pair, and every event found per performer."""

    names: tuple[str, str]
    fps: tuple[float, float]
    pairs: list[tuple[Event, Event]]
    keyframes: dict[str, list[int]]
    offsets: np.ndarray
    similarity: list[float]
    events: dict[str, list[Event]] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------
# events of one take


def _smooth(x: np.ndarray, fps: float, sigma_s: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    s = sigma_s * fps
    return gaussian_filter1d(x, s, axis=0, mode="nearest") if s > 0.3 else x


def _speed(x: np.ndarray, fps: float) -> np.ndarray:
    """|dx/dt| along axis 0 of (N, ..., D) positions (central differences), (N, ...)."""
    return np.linalg.norm(np.gradient(x, axis=0), axis=-1) * fps


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) of every run of True in a (N,) bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _hand_events(pos: np.ndarray, names: tuple[str, ...], hands: list[int], up: int,
                 fps: float) -> list[Event]:
    from scipy.signal import find_peaks

    out: list[Event] = []
    g = ground_axes(up)
    p = _smooth(pos[:, [0, *hands]], fps, SMOOTH_S)                 # (N, 1 + H, 3)
    speed = _speed(p[:, 1:], fps)                                     # (N, H)
    reach = np.linalg.norm(p[:, 1:, g] - p[:, :1, g], axis=-1)       # (N, H) hand out
    n = len(speed)
    dist = max(1, int(round(MIN_GAP_S * fps)))
    hold = max(1, int(round(MIN_HOLD_S * fps)))
    for h, j in enumerate(hands):
        name = names[j]
        v = speed[:, h]
        fast, _ = find_peaks(v, height=FAST_HAND, prominence=0.3, distance=dist)
        bounds = np.concatenate([fast, [n]])
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            peak = float(v[a])
            seg = v[a:b]
            thr = max(SLOW_HAND, 0.25 * peak)
            slow = np.flatnonzero(seg <= thr)
            if slow.size == 0:
                f = a + int(np.argmin(seg))
                if v[f] > 0.5 * peak or (b < n and v[b] - v[f] < 0.3):
                    continue
                f0, f1 = f, f
            else:
                f0, f1 = a + int(slow[0]), a + int(slow[-1])
            sc = min(1.0, (peak - float(v[f0])) / 1.0)
            out.append(Event(int(f0), f0 / fps, "hand_stop",
                             f"{name} stops after a {peak:.1f} m/s move",
                             KIND_WEIGHT["hand_stop"] * sc, joint=name))
            if b < n and f1 - f0 >= hold:
                sc = min(1.0, (float(v[b]) - float(v[f1])) / 1.0)
                out.append(Event(int(f1), f1 / fps, "hand_start",
                                 f"{name} leaves after {(f1 - f0) / fps:.2f} s still",
                                 KIND_WEIGHT["hand_start"] * sc, joint=name))
        maxs, pr = find_peaks(reach[:, h], prominence=0.05, distance=dist)
        for f, prom in zip(maxs, pr["prominences"], strict=True):
            sc = KIND_WEIGHT["reach"] * min(1.0, float(prom) / 0.2)
            out.append(Event(int(f), f / fps, "reach",
                             f"{name} reaches out ({reach[f, h]:.2f} m from the root)", sc,
                             joint=name))
    return out


def _root_events(root: np.ndarray, up: int, fps: float) -> list[Event]:
    from scipy.signal import find_peaks

    out: list[Event] = []
    g = ground_axes(up)
    v = _speed(_smooth(root[:, g], fps, 0.1), fps)                    # (N,) horizontal
    starts, ends = _runs(v > STOP_SPEED)
    n = len(v)
    for s, e in zip(starts, ends, strict=True):
        peak = float(v[s:e].max())
        if e - s < MIN_MOVE_S * fps or peak < 2 * STOP_SPEED:
            continue
        sc = min(1.0, peak / 1.0)
        if s > 0:
            out.append(Event(int(s), s / fps, "root_start",
                             f"starts to move (to {peak:.2f} m/s)",
                             KIND_WEIGHT["root_start"] * sc))
        if e < n:
            out.append(Event(int(e), e / fps, "root_stop",
                             f"stops after moving at {peak:.2f} m/s",
                             KIND_WEIGHT["root_stop"] * sc))
    mins, pr = find_peaks(-v, prominence=0.1, distance=max(1, int(round(MIN_GAP_S * fps))))
    for f, prom in zip(mins, pr["prominences"], strict=True):
        if v[f] <= STOP_SPEED:
            continue                     # standing still is covered by root_stop
        out.append(Event(int(f), f / fps, "root_slow",
                         f"slows down to {v[f]:.2f} m/s",
                         KIND_WEIGHT["root_slow"] * min(1.0, float(prom) / 0.5)))
    return out


def _flight_events(bottom: np.ndarray, floor: float, height: float,
                   fps: float) -> list[Event]:
    from ..method.contacts import airborne_frames

    starts, ends = _runs(airborne_frames(bottom, floor, height))
    out: list[Event] = []
    for s, e in zip(starts, ends, strict=True):
        dur = (e - s) / fps
        if s > 0:       # the last ground frame: the flight lies in the segment after it
            out.append(Event(int(s - 1), (s - 1) / fps, "takeoff",
                             f"takeoff (last ground frame before a flight of {dur:.2f} s)",
                             KIND_WEIGHT["takeoff"]))
        if e < len(bottom):   # the first ground frame: the flight lies in the segment before
            out.append(Event(int(e), e / fps, "landing",
                             f"landing (first ground frame after a flight of {dur:.2f} s)",
                             KIND_WEIGHT["landing"]))
    return out


def events(take: Any, *, airborne_height: float = 0.10) -> list[Event]:
    """Candidate interaction moments of one take, found from that take alone (spec
    "Keyframe selection", "Beyond the paper"), sorted by frame.

    ``take`` is a :class:`kinesync.take.Take` (or anything with ``root`` (N, 3), ``bottom``
    (N,), ``fps``, ``up``, optional ``skeleton`` with ``positions`` and ``node_names``, and
    ``floor``). Hands are found by name (:func:`kinesync.joints.hand_nodes`); a take
    without a skeleton or without hand joints gives root and flight events only. Speeds and
    distances are rigid-motion invariant, so the skeleton's file axes need no placement."""
    from ..joints import hand_nodes
    from ..method.contacts import estimate_floor

    fps = float(take.fps)
    up = int(take.up)
    out = _root_events(np.asarray(take.root, dtype=float), up, fps)
    sk = getattr(take, "skeleton", None)
    if sk is not None:
        hands = hand_nodes(tuple(sk.node_names))
        if hands:
            out += _hand_events(np.asarray(sk.positions, dtype=float), tuple(sk.node_names),
                                hands, up, fps)
    bottom = getattr(take, "bottom", None)
    if bottom is not None:
        b = np.asarray(bottom, dtype=float)
        floor = take.floor if getattr(take, "floor", None) is not None else estimate_floor(b)
        out += _flight_events(b, float(floor), airborne_height, fps)
    return sorted(out, key=lambda e: (e.frame, -e.score))


# ------------------------------------------------------------------------------------------
# matching


def _affinity(kinds_a: list[str], kinds_b: list[str]) -> np.ndarray:
    ka = np.array(kinds_a, dtype=object)[:, None]
    kb = np.array(kinds_b, dtype=object)[None, :]
    ga = np.array([_GROUP[k] for k in kinds_a], dtype=object)[:, None]
    gb = np.array([_GROUP[k] for k in kinds_b], dtype=object)[None, :]
    aff = np.where(ka == kb, 1.0, np.where(ga == gb, 0.6, 0.3))
    both = (ga == "flight") & (gb == "flight")
    return np.where(both & (ka != kb), 0.0, aff).astype(float)   # takeoff never with landing


def similarity(events_a: list[Event], events_b: list[Event], dur_a: float, dur_b: float,
               *, sigma_s: float = SIGMA_S, normalise: bool = True) -> np.ndarray:
    """(Na, Nb) similarity of every pair (module docstring, step 2); ``normalise=False``
    compares the events' times themselves (takes of very different lengths)."""
    if not events_a or not events_b:
        return np.zeros((len(events_a), len(events_b)))
    ta = np.array([e.time_s for e in events_a])
    tb = np.array([e.time_s for e in events_b])
    if normalise:
        d = (ta[:, None] / max(dur_a, 1e-9) - tb[None, :] / max(dur_b, 1e-9)) \
            * 0.5 * (dur_a + dur_b)
    else:
        d = ta[:, None] - tb[None, :]
    sa = np.array([e.score for e in events_a])
    sb = np.array([e.score for e in events_b])
    s = np.sqrt(np.outer(sa, sb)) * _affinity([e.kind for e in events_a],
                                              [e.kind for e in events_b])
    s = s * np.exp(-0.5 * (d / sigma_s) ** 2)
    return np.where(np.abs(d) <= 3 * sigma_s, s, 0.0)


def _align(s: np.ndarray) -> list[tuple[int, int]]:
    """Monotone one-to-one alignment maximising the summed similarity (each row a numpy
    step: D[i, j] = running max over j of max(D[i-1, j], D[i-1, j-1] + s[i, j]))."""
    na, nb = s.shape
    d = np.zeros((na + 1, nb + 1))
    for i in range(1, na + 1):
        c = np.maximum(d[i - 1, 1:], d[i - 1, :-1] + s[i - 1])
        d[i, 1:] = np.maximum.accumulate(np.maximum(c, 0.0))
    pairs: list[tuple[int, int]] = []
    i, j = na, nb
    while i > 0 and j > 0:
        if d[i, j] == d[i, j - 1]:
            j -= 1
        elif d[i, j] == d[i - 1, j]:
            i -= 1
        else:
            pairs.append((i - 1, j - 1))
            i -= 1
            j -= 1
    return pairs[::-1]


def match(events_a: list[Event], events_b: list[Event], fps_a: float, fps_b: float,
          n_max: int = 12, *, n_frames: tuple[int, int] | None = None,
          min_gap_s: float = MIN_GAP_S, sigma_s: float = SIGMA_S,
          ) -> list[tuple[Event, Event]]:
    """Match A's events with B's in order (module docstring, step 2): at most ``n_max``
    pairs, sorted by time, frames strictly increasing in both takes, consecutive pairs at
    least ``min_gap_s`` apart in both and at least ``min_gap_s`` from frame 0 (and from the
    last frame when ``n_frames`` is given). Durations are ``n_frames`` (or the last event)
    over the rate. Takes whose lengths differ by more than :data:`LENGTH_RATIO` are not
    stretched onto each other: their events are compared by time itself, and only within
    the span they share (what :func:`shared_span` says)."""
    if not events_a or not events_b or n_max <= 0:
        return []
    ea = sorted(events_a, key=lambda e: e.frame)
    eb = sorted(events_b, key=lambda e: e.frame)
    if n_frames is None:
        n_frames = (ea[-1].frame + 1, eb[-1].frame + 1)
    dur_a, dur_b = (n_frames[0] - 1) / fps_a, (n_frames[1] - 1) / fps_b
    shared = shared_span(dur_a, dur_b)
    if shared is not None:              # lengths far apart: the span both takes have
        ea = [e for e in ea if e.time_s <= shared - min_gap_s]
        eb = [e for e in eb if e.time_s <= shared - min_gap_s]
        n_frames = (min(n_frames[0], int(shared * fps_a) + 1),
                    min(n_frames[1], int(shared * fps_b) + 1))
        if not ea or not eb:
            return []
    s = similarity(ea, eb, dur_a, dur_b, sigma_s=sigma_s, normalise=shared is None)
    aligned = [(i, j) for i, j in _align(s) if s[i, j] > 0]
    gap_a, gap_b = min_gap_s * fps_a, min_gap_s * fps_b
    taken: list[tuple[int, int]] = []
    for i, j in sorted(aligned, key=lambda p: -s[p]):
        if len(taken) >= n_max:
            break
        fa, fb = ea[i].frame, eb[j].frame
        if fa < gap_a or fb < gap_b or fa > n_frames[0] - 1 - gap_a \
                or fb > n_frames[1] - 1 - gap_b:
            continue
        if all(abs(fa - ea[p].frame) >= gap_a and abs(fb - eb[q].frame) >= gap_b
               for p, q in taken):
            if shared is not None and not _steady([(ea[p].time_s, eb[q].time_s)
                                                   for p, q in taken]
                                                  + [(ea[i].time_s, eb[j].time_s)]):
                continue        # takes of unrelated lengths play at their own tempo
            taken.append((i, j))
    taken.sort()
    return [(ea[i], eb[j]) for i, j in taken]


def _steady(times: list[tuple[float, float]], most: float = 1.3) -> bool:
    """Do keyframe times (A's, B's) of two takes keep every segment between them (from the
    first frames) within a duration ratio of ``most``?"""
    t = np.array(sorted([(0.0, 0.0), *times]))
    d = np.diff(t, axis=0)
    return bool(np.all(d > 0) and np.all(np.maximum(d[:, 0], d[:, 1])
                                         <= most * np.minimum(d[:, 0], d[:, 1])))


#: Takes whose durations differ by more than this factor are matched in the span they
#: share (their times compared as they are), not stretched onto each other.
LENGTH_RATIO = 1.3


def shared_span(dur_a: float, dur_b: float) -> float | None:
    """The seconds two takes of very different lengths share (the shorter's duration),
    or None when their lengths are within :data:`LENGTH_RATIO` of each other."""
    lo, hi = sorted((dur_a, dur_b))
    return lo if hi > LENGTH_RATIO * max(lo, 1e-9) else None


# ------------------------------------------------------------------------------------------
# scene level


def suggest(scene: Any, takes: list[Any] | None = None, n_max: int = 12) -> Suggestion:
    """Suggested keyframes for the two performers of ``scene`` (a
    :class:`kinesync.scene.Scene`); ``takes`` the already loaded takes (else loaded with
    :func:`kinesync.take.load_take`). Spec "Keyframe selection", "Beyond the paper"."""
    if len(scene.performers) != 2:
        raise InputError(
            f"suggest works on two performers, the scene has {len(scene.performers)}",
            file=scene.path, where="performers",
            hint="make a scene with the two performers to match, then copy the keyframes")
    if takes is None:
        from ..take import load_take

        takes = [load_take(p, scene.up, scene.base_dir) for p in scene.performers]
    return suggest_pair(takes[0], takes[1], scene.timing.airborne_height, n_max)


def suggest_pair(ta: Any, tb: Any, airborne_height: float = 0.10, n_max: int = 12
                 ) -> Suggestion:
    """:func:`suggest` for two loaded takes (:class:`kinesync.take.Take`)."""
    ev_a = events(ta, airborne_height=airborne_height)
    ev_b = events(tb, airborne_height=airborne_height)
    pairs = match(ev_a, ev_b, ta.fps, tb.fps, n_max, n_frames=(ta.n_frames, tb.n_frames))
    ka = [0] + [a.frame for a, _ in pairs]
    kb = [0] + [b.frame for _, b in pairs]
    off = np.asarray(tb.root)[kb[1:]] - np.asarray(ta.root)[ka[1:]]
    off = off.reshape(-1, 3).copy()
    off[:, ta.up] = 0.0
    dur = ((ta.n_frames - 1) / ta.fps, (tb.n_frames - 1) / tb.fps)
    sim = similarity([a for a, _ in pairs], [b for _, b in pairs], *dur,
                     normalise=shared_span(*dur) is None)
    return Suggestion(names=(ta.name, tb.name), fps=(ta.fps, tb.fps), pairs=pairs,
                      keyframes={ta.name: ka, tb.name: kb}, offsets=off,
                      similarity=[float(x) for x in np.diag(sim)],
                      events={ta.name: ev_a, tb.name: ev_b})


def table(sug: Suggestion, width: int | None = None) -> str:
    """The suggestions as a plain-text table: keyframe, then frame, time and reason per
    performer. With ``width`` (a terminal's columns) the reasons wrap under their column,
    each performer's on a line of its own, so that no line is wider."""
    import re
    import textwrap

    a, b = sug.names
    wa, wb = max(9, len(a) + 6), max(9, len(b) + 6)   # "<name> frame" columns
    head = (f"{'key':>3}  {a + ' frame':>{wa}} {'time':>7}  {b + ' frame':>{wb}} {'time':>7}  "
            f"{'match':>5}  ")
    lines = [head + "reasons",
             f"{1:>3}  {0:>{wa}} {0.0:>6.2f}s  {0:>{wb}} {0.0:>6.2f}s  {'':>5}  first frame"]
    room = None if width is None else max(16, width - len(head))
    for k, ((ea, eb), s) in enumerate(zip(sug.pairs, sug.similarity, strict=True), 2):
        row = (f"{k:>3}  {ea.frame:>{wa}} {ea.time_s:>6.2f}s  {eb.frame:>{wb}} "
               f"{eb.time_s:>6.2f}s  {s:>5.2f}  ")
        why = f"{a}: {ea.reason}; {b}: {eb.reason}"
        if room is None or len(why) <= room:
            lines.append(row + why)
            continue
        parts = [f"{a}: {ea.reason};", f"{b}: {eb.reason}"]
        # a number keeps its unit on its line (a no-break space while wrapping)
        wrapped = [w.replace("\xa0", " ") for part in parts for w in textwrap.wrap(
            re.sub(r"(\d) (?=[a-z%°/]+\b)", "\\1\xa0", part), room, subsequent_indent="  ")]
        lines.append(row + wrapped[0])
        lines += [" " * len(head) + w for w in wrapped[1:]]
    return "\n".join(lines)


def snippet(sug: Suggestion, scene: Any) -> str:
    """TOML to paste into ``scene``: a ``[[performers]]`` stub per performer with its
    ``keyframes`` (copy the line into the scene's performer table) and a ``[[relations]]``
    table per keyframe 2..n whose offset is the performers' *current* relative root vector
    there (edit it to the intended relation). Parses as TOML on its own."""
    a, b = sug.names
    out = [f"# kinesync suggest {Path(scene.path).name}: candidate keyframes (spec "
           "\"Keyframe selection\"); check each in the viewer before use.",
           "# Copy each keyframes line into the performer's table of the scene and replace",
           "# the scene's [[relations]] with the ones below, edited to the intended relation.",
           ""]
    for (name, fps), idx in zip(zip(sug.names, sug.fps, strict=True), (0, 1), strict=True):
        out += ["[[performers]]", f"name = {_q(name)}",
                f"keyframes = [{', '.join(str(k) for k in sug.keyframes[name])}]"]
        for k, pair in enumerate(sug.pairs, 2):
            e = pair[idx]
            out.append(f"# keyframe {k}: frame {e.frame}, {e.time_s:.3f} s at {fps:g} fps: "
                       f"{e.reason}")
        out.append("")
    for k, ((ea, eb), o) in enumerate(zip(sug.pairs, sug.offsets, strict=True), 2):
        out += ["[[relations]]", f"keyframe = {k}",
                f"between = [{_q(a)}, {_q(b)}]",
                f"offset = [{o[0]:.4f}, {o[1]:.4f}, {o[2]:.4f}]   # current {b} - {a} at "
                f"frames {ea.frame} / {eb.frame}: edit to the intended relation", ""]
    if not sug.pairs:
        out.append("# no matching events found: pick keyframes by hand")
    return "\n".join(out)


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


# --- keyframe suggestions against the protocol's true interaction moments ---------------

def _nearest_error(true: np.ndarray, got: np.ndarray) -> np.ndarray:
    """|true_i - nearest got| for every true frame (vectorised), (len(true),)."""
    if got.size == 0:
        return np.full(true.shape, np.inf)
    return np.abs(true[:, None] - got[None, :]).min(axis=1).astype(float)


def suggestion_error(scene_path: str | Path, n_max: int = 12) -> dict:
    """Median absolute frame error of the suggestions for a benchmark scene written by
    :func:`kinesync.tools.benchmark.simulate_separate` (``benchmark.json`` beside it).

    Returns ``{"A": {"frames", "ms"}, "B": {...}, "even": {"A": ..., "B": ...}, "n_true",
    "n_suggested", "fps"}``: for every true keyframe but frame 0, the nearest suggested frame
    of that performer (frame 0 excluded from the suggestions too); "even" is the baseline
    of as many evenly spaced frames."""
    scene_path = Path(scene_path)
    from ..scene import load_scene

    rec = json.loads((scene_path.parent / "benchmark.json").read_text())
    sc = load_scene(scene_path)
    sug = suggest(sc, n_max=n_max)
    fps = float(rec["fps"])
    n_frames = {"A": rec["frames"]["together"], "B": rec["frames"]["B_separate"]}
    out: dict = {"fps": fps, "n_true": len(rec["keyframes"]["A"]) - 1,
                 "n_suggested": len(sug.pairs), "even": {}}
    for name in ("A", "B"):
        true = np.asarray(rec["keyframes"][name][1:])
        got = np.asarray(sug.keyframes[name][1:])
        even = np.linspace(0, n_frames[name] - 1, len(got) + 2)[1:-1]
        for key, frames in ((name, got), ("even", even)):
            med = float(np.median(_nearest_error(true, frames)))
            d = {"frames": med, "ms": 1000.0 * med / fps}
            if key == "even":
                out["even"][name] = d
            else:
                out[name] = d
    return out


# --- a starter scene from the takes alone (``kinesync suggest`` on a bare scene, ``new``) --

#: Horizontal distance (m) kept between performers whose relation the takes do not imply
#: (they overlap as captured, or stand farther apart than two people interacting).
APART_M = (0.6, 3.0)
#: Distance used where the takes overlap as captured (m).
SPACING_M = 1.0
#: Takes whose roots are closer than this (m, the median over the matched moments) as
#: captured stand on one spot: each was captured alone, where the studio's origin is, and
#: the bodies would go through each other; a couple danced closer than two people who
#: meet, but not this close.
OVERLAP_M = 0.3
#: Two hands that hold each other: their wrist joints about this far apart (m; CMU salsa
#: partners holding hands: 8-12 cm in the together capture).
HAND_GAP_M = 0.10
#: Hands within this (m) as the takes are placed, with the roots at least
#: :data:`ROOTS_APART_M` apart, already meet: the takes were captured in one world (a couple
#: that danced together), and the contact keeps their captured distance as its gap.
CAPTURED_CONTACT_M = 0.30
ROOTS_APART_M = 0.25
#: A starter whose composition would play a performer faster or slower than 1 ± this says
#: which segment.
WARN_SPEED = 0.30
_HAND_KINDS = ("hand_stop", "hand_start", "reach")


def is_bare(data: dict[str, Any]) -> bool:
    """A scene's tables (as from TOML) whose performers lack keyframes, or that has no
    relations and no events: what :func:`starter` completes."""
    perf = data.get("performers")
    if not isinstance(perf, list) or not perf:
        return False
    lacking = any(isinstance(p, dict) and "keyframes" not in p for p in perf)
    if data.get("events"):
        return False
    return lacking or not data.get("relations")


def _provisional(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with keyframes [0, 1] per performer and relations from the first to every
    other, so that the scene reader checks everything else (files, units, fps, names) as
    ``kinesync edit`` would."""
    import copy

    d = copy.deepcopy(data)
    names = []
    for p in d.get("performers", []):
        if isinstance(p, dict):
            p["keyframes"] = [0, 1]
            names.append(p.get("name"))
    d["relations"] = [{"keyframe": 2, "between": [names[0], n], "offset": [1.0, 0.0, 0.0]}
                      for n in names[1:]]
    return d


@dataclass(frozen=True)
class Starter:
    """A starter scene: its ``text`` (TOML), the suggestion of each pair of consecutive
    performers (``pairs``), each performer's standing height (m), and ``notes``: what a
    person must know before composing it (takes of very different lengths, a speed change
    beyond ±:data:`WARN_SPEED`, heights that disagree), each a (message, what to do)."""

    text: str
    pairs: list[Suggestion]
    heights: dict[str, float]
    notes: list[tuple[str, str]]


def _joint(take: Any, joint: str, frame: int) -> np.ndarray:
    """The world position of a joint of a loaded take at a frame (as it is placed)."""
    from ..compose import joint_positions

    return joint_positions(take, take, take.placement, joint, np.array([frame]))[0]


def implied_relations(take_a: Any, take_b: Any, pairs: list[tuple[Event, Event]]
                      ) -> tuple[list[dict[str, Any]], str]:
    """The relation each matched pair implies, and what moved B.

    A pair of hand events (a reach, a hand that stops or leaves, in both takes) is a
    **contact** of the two hands where they already meet as the takes are placed (within
    :data:`CAPTURED_CONTACT_M`, the roots apart: captured together), its gap their distance
    along the roots' line, so the couple stays as it danced; and where the takes overlap as
    placed (each captured alone on the studio's spot: roots within :data:`OVERLAP_M`), a
    reach that meets a reach, the hands held (:data:`HAND_GAP_M`, wrists apart). Hands
    apart in takes placed apart (walking up to each other) are no contact. Every other
    pair is the **offset**
    B − A as captured at its frames, moved by the mean move the contacts ask of B's root
    (one rigid move: no turn left to fit); without contacts the captured spacing is kept
    up to :data:`APART_M` (:data:`SPACING_M` where the takes overlap as captured, and then
    no keyframe closer than the lower bound of :data:`APART_M`). Each relation is a dict:
    ``kind``,
    ``joints`` and ``gap`` (contact) or ``offset`` (offset), and ``why``."""
    from ..geometry import horizontal
    from ..method import relations as rl

    up = int(take_a.up)
    g = ground_axes(up)
    cur = np.array([horizontal(np.asarray(take_b.root[eb.frame]) - take_a.root[ea.frame], up)
                    for ea, eb in pairs]).reshape(-1, 3)
    overlap = len(cur) > 0 and float(np.median(np.linalg.norm(cur, axis=1))) < OVERLAP_M
    rows: list[dict[str, Any]] = []
    moves = []
    for k, (ea, eb) in enumerate(pairs):
        if not (ea.kind in _HAND_KINDS and eb.kind in _HAND_KINDS and ea.joint and eb.joint
                and take_a.skeleton is not None and take_b.skeleton is not None):
            rows.append({"kind": "offset"})
            continue
        ra, rb = take_a.root[ea.frame], take_b.root[eb.frame]
        ja, jb = _joint(take_a, ea.joint, ea.frame), _joint(take_b, eb.joint, eb.frame)
        a, b = horizontal(ja - ra, up), horizontal(jb - rb, up)
        roots = horizontal(rb - ra, up)
        apart = float(np.linalg.norm(horizontal(jb - ja, up)))
        u = rl.unit(roots)
        if u is not None and np.linalg.norm(roots) >= ROOTS_APART_M and \
                apart <= CAPTURED_CONTACT_M:
            gap = float(np.clip(horizontal(jb - ja, up) @ u, 0.0, CAPTURED_CONTACT_M))
            why = (f"{ea.joint} and {eb.joint} meet as captured ({apart * 100:.0f} cm apart): "
                   "kept")
        elif not overlap:        # placed apart and the hands apart: no contact here
            rows.append({"kind": "offset"})
            continue
        else:
            gap = HAND_GAP_M
            why = (f"{ea.joint} reaches as {eb.joint} does: they hold, wrists "
                   f"{HAND_GAP_M * 100:.0f} cm apart")
        fallback = u if u is not None else np.eye(3)[g[0]]
        off = rl.contact_offset(a, b, gap, fallback)
        assert off is not None
        moves.append(off - cur[k])
        rows.append({"kind": "contact", "joints": (ea.joint, eb.joint),
                     "gap": round(gap, 3), "why": why, "offset_m": off})
    mean = cur.mean(axis=0) if len(cur) else np.zeros(3)
    dist = float(np.linalg.norm(mean))
    if moves:
        delta = np.mean(moves, axis=0)
        d = float(np.linalg.norm(delta))
        moved = ("as captured: the hands meet where they did" if d < 0.05 else
                 f"B moved {d:.2f} m so that the hands meet where they reach for each other")
        off = cur + delta
    else:
        u = mean / dist if dist > 1e-3 else np.eye(3)[g[0]]
        if overlap:
            target = SPACING_M
            moved = (f"B moved {SPACING_M:g} m from A: {dist:.2f} m apart as captured, they "
                     "would overlap")
        elif dist > APART_M[1]:
            target = APART_M[1]
            moved = f"B brought to {APART_M[1]:g} m from A ({dist:.2f} m apart as captured)"
        else:
            target = dist
            moved = f"as captured ({dist:.2f} m apart on average)"
        off = cur + (u * target - mean)
        extra = 0.0
        if overlap:              # B was placed by us: no keyframe where torsos would meet
            for _ in range(3):
                short = APART_M[0] - float(np.linalg.norm(off, axis=1).min())
                if short <= 1e-3:
                    break
                extra += short
                off = cur + (u * (target + extra) - mean)
        if extra:
            moved += (f", then {extra:.2f} m farther so no keyframe is closer than "
                      f"{APART_M[0]:g} m")
    for k, row in enumerate(rows):
        if row["kind"] == "offset":
            row["offset"] = [round(float(x), 4) for x in off[k]]
            row["why"] = f"{float(np.linalg.norm(off[k])):.2f} m apart"
    return rows, moved


def _relation_table(row: dict[str, Any], a: str, b: str, **head: Any) -> dict[str, Any]:
    """A relation row of :func:`implied_relations` as a scene table (its comment on its
    value): ``contact = { A = .., B = .. }`` and ``gap``, or ``offset``."""
    out = dict(head)
    from .scene_file import inline

    if row["kind"] == "contact":
        c = inline({a: row["joints"][0], b: row["joints"][1]})
        c.comment(row["why"])
        out["contact"] = c
        out["gap"] = row["gap"]
    else:
        o = tomlkit.item(row["offset"])
        o.comment(f"{b} - {a}: {row['why']}")
        out["offset"] = o
    return out


def _pair_frames(ta: Any, tb: Any, sug: Suggestion) -> list[tuple[Event, Event]]:
    """The suggestion's pairs, or, where nothing matched, the end of the span both takes
    have (their last frames, or the shorter's end in the longer)."""
    if sug.pairs:
        return list(sug.pairs)
    da, db = (ta.n_frames - 1) / ta.fps, (tb.n_frames - 1) / tb.fps
    end = min(da, db)
    la, lb = min(ta.n_frames - 1, int(round(end * ta.fps))), min(tb.n_frames - 1,
                                                                 int(round(end * tb.fps)))
    return [(Event(la, la / ta.fps, "end", "end of the span both takes have", 0.0),
             Event(lb, lb / tb.fps, "end", "end of the span both takes have", 0.0))]


def _length_note(ta: Any, tb: Any) -> tuple[str, str] | None:
    da, db = (ta.n_frames - 1) / ta.fps, (tb.n_frames - 1) / tb.fps
    span = shared_span(da, db)
    if span is None:
        return None
    long_, short = (ta, tb) if da > db else (tb, ta)
    return (f"{ta.name} lasts {da:.1f} s and {tb.name} {db:.1f} s: the keyframes lie in the "
            f"{span:.1f} s both have, and after them {long_.name} plays on alone at its own "
            "speed",
            f"to pair later moments of {long_.name} with {short.name}'s, pick the keyframes "
            "by hand (kinesync studio)")


def _heights(takes: list[Any]) -> dict[str, float]:
    from ..method.contacts import estimate_floor
    from ..plausibility import standing_height

    return {t.name: standing_height(t, float(estimate_floor(t.bottom)))[0] for t in takes}


def _speed_notes(text: str, scene_path: Path, takes: list[Any]) -> list[tuple[str, str]]:
    """The segments of the starter scene (its text) whose composition would play a
    performer beyond 1 ± :data:`WARN_SPEED` (its timing step: Table 1 over its events)."""
    import dataclasses
    import tomllib

    from ..compose import airborne_test, event_knots
    from ..method.timing import compose_event_timing
    from ..scene import parse_scene

    sc = parse_scene(tomllib.loads(text), scene_path)
    knots = event_knots(sc, takes)
    placed = [dataclasses.replace(t, keyframes=k.frames, event_of=k.events)
              for t, k in zip(takes, knots, strict=True)]
    _, _, airborne, _ = airborne_test(sc, placed)
    events = sc.all_events
    tm = compose_event_timing([(k.frames, k.events) for k in knots],
                              np.array([t.fps for t in takes]), airborne, len(events),
                              sc.timing.policy, sc.timing.round_rates, sc.names, None,
                              [e.title for e in events])
    out = []
    for t, pt in zip(takes, tm.performers, strict=True):
        for j in range(len(pt.knots) - 1):
            x = float(pt.speed[j])
            if abs(x - 1.0) > WARN_SPEED:
                a, b = (events[int(e)] for e in pt.events[j: j + 2])
                where = (f"in segment {j + 1}" if a.keyframe is not None
                         and b.keyframe is not None else f"from {a.title} to {b.title}")
                out.append((f"{t.name} plays at {x:.2f}× its captured speed {where} "
                            f"(frames {pt.knots[j]}-{pt.knots[j + 1]})",
                            "move a keyframe so the segments last about as long, or bound "
                            "the speed with [timing] max_speed_change"))
    return out


def starter(data: dict[str, Any], scene_path: str | Path, *, out_dir: str | Path | None = None,
            n_max: int = 12) -> Starter:
    """A complete starter scene for the performers of ``data`` (a scene's tables whose
    performers need only their take: ``bvh`` and/or ``mesh``, ``units``, a mesh's ``fps``)
    read from ``scene_path``. Two performers get shared keyframes: the suggested keyframe
    pairs (:func:`suggest`) and the relation each implies (:func:`implied_relations`: a
    contact where hands reach for each other, else the captured offset), each commented
    with why; three or more get ``[[events]]`` between each performer and the next, found
    the same way. Every other table is kept; paths are rewritten relative to ``out_dir``
    (where the starter is written). ``kinesync edit`` composes it as it stands."""
    import textwrap

    from ..scene import check_files, parse_scene
    from ..take import load_take
    from .scene_file import scene_document, scene_text

    scene_path = Path(scene_path)
    prov = parse_scene(_provisional(data), scene_path)
    check_files(prov)
    takes = [load_take(p, prov.up, prov.base_dir) for p in prov.performers]
    names = [t.name for t in takes]
    h = prov.timing.airborne_height
    sugs = [suggest_pair(ta, tb, h, n_max) for ta, tb in zip(takes[:-1], takes[1:],
                                                             strict=True)]
    notes = [n for n in (_length_note(ta, tb) for ta, tb in zip(takes[:-1], takes[1:],
                                                                strict=True)) if n]
    performers = []
    base = scene_path.parent
    out = Path(out_dir) if out_dir is not None else None
    relations: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    moved_all = []
    used: dict[str, set[int]] = {n: set() for n in names}
    keys: dict[str, list[int]] = {}
    for ta, tb, sug in zip(takes[:-1], takes[1:], sugs, strict=True):
        pairs = [(ea, eb) for ea, eb in _pair_frames(ta, tb, sug)
                 if ea.frame not in used[ta.name] and eb.frame not in used[tb.name]]
        if not pairs:          # one moment each pair has, at frames no other event took
            (ea, eb), = _pair_frames(ta, tb, dataclasses.replace(sug, pairs=[]))
            fa = max(f for f in range(ea.frame + 1) if f not in used[ta.name])
            fb = max(f for f in range(eb.frame + 1) if f not in used[tb.name])
            pairs = [(dataclasses.replace(ea, frame=fa, time_s=fa / ta.fps),
                      dataclasses.replace(eb, frame=fb, time_s=fb / tb.fps))]
        rows, moved = implied_relations(ta, tb, pairs)
        moved_all.append(f"{tb.name}: {moved}" if len(takes) > 2 else moved)
        for (ea, eb), row in zip(pairs, rows, strict=True):
            used[ta.name].add(ea.frame)
            used[tb.name].add(eb.frame)
            why = (f"{ta.name} frame {ea.frame} ({ea.time_s:.2f} s): {ea.reason}; "
                   f"{tb.name} frame {eb.frame} ({eb.time_s:.2f} s): {eb.reason}")
            if len(takes) == 2:
                k = tomlkit.item(len(relations) + 2)
                k.comment(why)
                relations.append(_relation_table(row, ta.name, tb.name, keyframe=k,
                                                 between=[ta.name, tb.name]))
            else:
                from .scene_file import inline

                at = inline({ta.name: ea.frame, tb.name: eb.frame})
                at.comment(why)
                events.append(_relation_table(row, ta.name, tb.name, at=at))
        if len(takes) == 2:
            keys = {ta.name: [0] + [ea.frame for ea, _ in pairs],
                    tb.name: [0] + [eb.frame for _, eb in pairs]}
    for p in data["performers"]:
        row_ = {k: v for k, v in p.items() if k != "keyframes"}
        for field_name in ("bvh", "mesh", "audio"):
            if isinstance(row_.get(field_name), str):
                row_[field_name] = _rebase(row_[field_name], base, out)
        if keys:
            row_["keyframes"] = keys[row_["name"]]
        order = [f for f in ("name", "bvh", "mesh", "fps", "units", "root", "keyframes")
                 if f in row_]
        performers.append({f: row_[f] for f in order + [f for f in row_ if f not in order]})
    sc = dict(data.get("scene") or {})
    tables = {k: v for k, v in data.items()
              if k not in ("scene", "performers", "relations", "events", "timing",
                           "placement", "path", "evaluation")}
    found = sum(len(x.pairs) for x in sugs)
    who = " and ".join(names) if len(names) == 2 else ", ".join(names)
    n_contacts = sum(1 for r in relations + events if "contact" in r)
    head = textwrap.wrap(
        f"kinesync suggest: a starter scene for {who}, from their takes alone. "
        + (f"{found} moment{'s' if found != 1 else ''} both takes of a pair mark alike "
           "(the comment on each says which), "
           if found else "No matching moments were found: the ends of the span the takes "
           "share pair up, ")
        + (f"{n_contacts} of them hands that reach for each other (a contact), "
           if n_contacts else "")
        + ("each with the relation it implies: " if found else "with ")
        + "; ".join(moved_all) + ". "
        + ("Each performer meets the next in the list ([[events]]): change `at` to who "
           "meets whom. " if len(takes) > 2 else "")
        + "Look at it (kinesync edit, then kinesync view) and edit keyframes and relations "
        "to the interaction you mean.", 86)
    heights = _heights(takes)
    doc = scene_document(performers, relations, events=events, up=sc.get("up", "y"),
                         output_fps=sc.get("output_fps"), preset=sc.get("preset"),
                         floor=sc.get("floor"), timing=data.get("timing"),
                         music=(_rebase(sc["music"], base, out)
                                if isinstance(sc.get("music"), str) else None),
                         placement=data.get("placement"), path=data.get("path"),
                         evaluation=data.get("evaluation"), comment="\n".join(head))
    for name, table_ in tables.items():
        doc.add(name, table_)
    text = scene_text(doc)
    notes += _speed_notes(text, scene_path, takes)
    from ..plausibility import height_note

    units = {p.name: p.metres_per_unit for p in prov.performers}
    hn = height_note(heights, units)
    if hn:
        msg, hint = hn.split(": check", 1)
        notes.append((msg, "check" + hint))
    return Starter(text=text, pairs=sugs, heights=heights, notes=notes)


def _rebase(p: str, base: Path, out_dir: Path | None) -> str:
    """A scene path (relative to ``base``) relative to ``out_dir`` (kept when None or
    absolute)."""
    import os

    if out_dir is None or Path(p).is_absolute():
        return p
    return _relative(Path(os.path.abspath(base / p)), out_dir)


def _relative(p: Path, out_dir: Path) -> str:
    """``p`` relative to ``out_dir`` where they share a folder below the root, else
    absolute (a scene's paths start at its folder)."""
    import os

    a, d = os.path.abspath(p), os.path.abspath(out_dir)
    if os.path.commonpath([a, d]) == os.path.abspath(os.sep):
        return Path(a).as_posix()
    return os.path.relpath(a, d).replace(os.sep, "/")


def new_scene_tables(paths: list[Path], out_dir: Path, *, names: list[str] | None = None,
                     units: list[str] | None = None, fps: float | None = None,
                     up: str | None = None, least: int = 2) -> dict[str, Any]:
    """The tables of a bare scene (no keyframes, no relations) for the ``least`` (two) or
    more takes at ``paths``
    (a ``.bvh`` file; a folder or pattern of mesh frames, which needs ``fps``), to be
    written in ``out_dir``: performers named ``names`` (A, B, ...), their units given or
    guessed from the standing height (:func:`kinesync.plausibility.likely_unit`), the up
    axis given or the one a skeleton is tallest along."""
    from ..plausibility import axis_extents, likely_unit

    if len(paths) < least:
        raise InputError(f"give {'two' if least == 2 else least} or more takes, got "
                         f"{len(paths)}", where="takes",
                         hint="kinesync new A.bvh B.bvh --out scene.toml")
    from .. import limits
    from ..scene import name_problem
    from ..units import metres_per_unit

    if len(paths) > 26 and not names:
        raise InputError(f"{len(paths)} takes: name them with --names", where="--names")
    names = list(names) if names else [chr(ord("A") + i) for i in range(len(paths))]
    if len(names) != len(paths):
        raise InputError(f"--names gives {len(names)} names for {len(paths)} takes",
                         where="--names")
    for n in names:   # the flag named, not the scene key it would become
        problem = name_problem(n)
        if problem:
            raise InputError(f"{n!r}: {problem}", where="--names",
                             hint="the names name the output files")
    if len(set(names)) != len(names):
        dup = next(n for i, n in enumerate(names) if n in names[:i])
        raise InputError(f"two takes are named {dup!r}", where="--names",
                         hint="give every performer its own name")
    if units and len(units) not in (1, len(paths)):
        raise InputError(f"--units gives {len(units)} units for {len(paths)} takes",
                         where="--units", hint="one unit for all, or one per take")
    for u in units or ():
        try:
            mpu = metres_per_unit(_unit_value(u))
        except ValueError as e:
            raise InputError(str(e), where="--units") from None
        if not limits.MIN_METRES_PER_UNIT <= mpu <= limits.MAX_METRES_PER_UNIT:
            raise InputError(f"{u}: {mpu:g} metres per unit is not plausible", where="--units",
                             hint=f"give {limits.MIN_METRES_PER_UNIT:g} to "
                                  f"{limits.MAX_METRES_PER_UNIT:g} metres per unit, or a "
                                  "unit name")
    performers: list[dict[str, Any]] = []
    guessed_up = None
    for i, (p, name) in enumerate(zip(paths, names, strict=True)):
        given = (units[i] if len(units) > 1 else units[0]) if units else None
        rel = _relative(p, out_dir)
        row: dict[str, Any] = {"name": name}
        if p.name.lower().endswith((".bvh", ".bvh.gz")):
            from ..io.bvh import read_bvh
            from ..io.files import check_input

            check_input(p, "BVH", "bvh")   # missing, a folder, a FIFO: said as it is
            row["bvh"] = rel
            height = None
            if given is None or up is not None or guessed_up is None:
                ext = axis_extents(read_bvh(p, metres_per_unit=1.0).positions)
                tallest = "z" if ext[2] > ext[1] else "y"
                if up is None and guessed_up is None:
                    guessed_up = tallest
                axis = {"y": 1, "z": 2}
                if up is not None and up != tallest and \
                        ext[axis[tallest]] > 2.0 * ext[axis[up]]:
                    # a Y-up take with --up z: the axis is wrong, not the units
                    raise InputError(
                        f"the skeleton stands along {tallest} ({ext[axis[tallest]]:.4g} file "
                        f"units tall), not along {up} ({ext[axis[up]]:.4g})", file=p,
                        where="--up", hint=f"leave --up out, or give --up {tallest}")
                height = float(ext[{"y": 1, "z": 2}[up or guessed_up or "y"]])
        else:
            from ..io import meshseq

            pattern = rel
            if Path(p).is_dir():
                pattern = rel.rstrip("/") + "/"
            frames = meshseq.resolve_sequence(pattern, out_dir)
            if fps is None:
                raise InputError("a 3D video needs its frame rate", file=p,
                                 where="--fps", hint="give --fps, e.g. --fps 30")
            row["mesh"] = pattern
            row["fps"] = fps
            height = None
            if given is None:
                from ..meshjobs import read_track

                track = read_track(frames[:1])
                ax = {"y": 1, "z": 2}[up or guessed_up or "y"]
                height = float((track.bbox_max - track.bbox_min)[0, ax])
        if given is None:
            assert height is not None
            unit = likely_unit(height, 1.0)
            if unit is None:
                raise InputError(
                    f"cannot guess the units: the take is {height:.4g} file units tall",
                    file=p, where=f"take {i + 1}",
                    hint="give --units (m, cm, mm, inch, ft, cmu or metres per unit)")
            row["units"] = unit
        else:
            row["units"] = _unit_value(given)
        performers.append(row)
    return {"scene": {"up": up or guessed_up or "y"}, "performers": performers}


def _unit_value(text: str) -> str | float:
    """A --units value as the scene holds it: a unit name, or a number of metres."""
    try:
        return float(text)
    except ValueError:
        return text
