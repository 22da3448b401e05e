"""Result -> the machine-readable summary (``report.json``): every number the terminal
tables, the HTML report and the viewer show comes from here."""

from __future__ import annotations

import json
import math
from typing import Any, Literal, cast

import numpy as np

from . import contract, layout
from ._version import __version__
from .geometry import UP_AXES
from .result import Result


def _runs(flags: np.ndarray, first: int, last: int) -> list[list[int]]:
    """[[start, end], ...] (inclusive source frames) of the runs of ``flags`` that lie in
    frames first..last, clipped to them."""
    from .method.contacts import flight_runs

    seg = flags[first: last + 1]
    return [[int(a) + first, int(b) + first] for a, b in flight_runs(seg)]


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in v]


#: A speed factor (new rate / source rate) outside 1 ± this is flagged: a performer played
#: 1.5× faster or at half speed no longer moves like a person (the benchmark's simulated
#: tempo changes stay within ±20 %). ``[timing] max_speed_change`` bounds it.
WARN_SPEED_CHANGE = 0.5


def warnings(result: Result) -> list[dict[str, Any]]:
    """What the user must know about this result, each as ``{"code", "performer",
    "message", "hint", ...}``: ``turn_bound`` (the fitted turn held at
    ``[placement] max_turn_deg``), ``turn_loose`` (the turn's uncertainty moves the
    performer visibly, ``orientation.VISIBLE_M``), ``speed`` (a speed factor outside
    1 ± :data:`WARN_SPEED_CHANGE`), led by the takes' plausibility (``units``, ``up``,
    ``floor``: :mod:`kinesync.plausibility`). Nothing else: a warning that is always there
    is read by nobody."""
    from . import plausibility
    from .method.orientation import VISIBLE_M

    # first what the takes say about the scene file (wrong units or up axis, module
    # plausibility): with those wrong every other number is too
    out: list[dict[str, Any]] = plausibility.warnings(result)
    specs = {s.name: s for s in result.scene.performers}
    for name, o in result.orientation.items():
        yaw, free = o.yaw_deg, o.fitted_yaw_deg
        if o.bound_hit:
            place = specs[name].place.yaw_deg
            out.append({
                "code": "turn_bound", "performer": name,
                "fitted_yaw_deg": free, "yaw_deg": yaw, "max_turn_deg": o.max_turn_deg,
                "message": f"the relations ask for a turn of {name} by {free:+.1f}°, beyond "
                           f"[placement] max_turn_deg = {o.max_turn_deg:g}; it was turned "
                           f"{yaw:+.1f}° (the bound)",
                "hint": f"if {name} faces another way in its capture, set its place.yaw_deg "
                        f"to about {place + free:.0f} so only a small turn is left to fit; if "
                        "not, the keyframes or relations disagree (check them), or keep the "
                        "placed orientation with [placement] orient = false"})
        elif not o.well_determined:
            out.append({
                "code": "turn_loose", "performer": name,
                "uncertainty_deg": o.uncertainty_deg, "uncertainty_m": o.uncertainty_m,
                "message": f"the turn of {name} ({yaw:+.1f}° ± {o.uncertainty_deg:.1f}°) "
                           "is loosely determined by the keyframes: its uncertainty moves "
                           f"{name} by up to {o.uncertainty_m * 100:.0f} cm (warned from "
                           f"{VISIBLE_M * 100:.0f} cm)",
                "hint": "add keyframes farther apart in space, or, if the take was not "
                        f"turned, set [placement] orient = false (and {name}'s place.yaw_deg)"})
    tm = result.timing
    b = WARN_SPEED_CHANGE
    # the source durations of every shared segment (the same two events), to say which
    # bound on the speed a segment can be timed with at all
    spans: dict[tuple[int, int], list[float]] = {}
    for pt in tm.performers:
        for j in range(len(pt.knots) - 1):
            spans.setdefault((int(pt.events[j]), int(pt.events[j + 1])), []).append(
                float(pt.source_durations[j]))
    for i, p in enumerate(result.performers):
        pt = tm.performers[i]
        speed = pt.speed[:-1]
        bad = np.flatnonzero(np.abs(speed - 1.0) > b)
        if bad.size:
            segs = [own_segment_name(result, i, int(k)) for k in bad]
            xs = ", ".join(f"{speed[k]:.2f}×" for k in bad)
            # Table 1 can keep every speed within ±m of 1 only for m >= (r - 1) / (r + 1),
            # r the ratio of the longest to the shortest source duration of the segment
            worst = max((spans[(int(pt.events[k]), int(pt.events[k + 1]))] for k in bad),
                        key=lambda d: max(d) / min(d))
            r = max(worst) / min(worst)
            need = (r - 1) / (r + 1)
            if need <= b:
                hint = (f"bound it with [timing] max_speed_change = {b:g} (the other "
                        "performers then change speed too), or move keyframes so the "
                        "segments last about as long")
            else:
                hint = ("move keyframes so the segments last about as long: one take "
                        f"spends {min(worst):.2f} s on it and another {max(worst):.2f} s "
                        f"(×{r:.1f}), which no [timing] max_speed_change under "
                        f"{math.ceil(need * 100) / 100:g} can time")
            out.append({
                "code": "speed", "performer": p.name,
                "segments": [int(k) + 1 for k in bad],
                "speeds": [float(speed[k]) for k in bad], "threshold": b,
                "needed_bound": float(need),
                "message": f"{p.name} plays at {xs} its captured speed "
                           f"{'in ' if result.scene.shared_keyframes else ''}"
                           f"{_and(segs)} (outside 1 ± {b:g}): viewers notice",
                "hint": hint})
    out.extend(overlap_warnings(result))
    from .sound import warnings as sound_warnings

    out.extend(sound_warnings(result))   # sound_stretch, sound_length, music_length
    return out


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def own_segment_name(result: Result, i: int, j: int) -> str:
    """How a person names segment j (0-based) between performer i's knots: "segment k" with
    shared keyframes (the paper's), else "from <event> to <event>"."""
    events = result.scene.all_events
    ev = result.timing.performers[i].events
    if result.scene.shared_keyframes and all(events[int(e)].keyframe is not None
                                             for e in ev[j: j + 2]):
        return f"segment {j + 1}"
    return f"from {events[int(ev[j])].title} to {events[int(ev[j + 1])].title}"


def _overlap_words(a: str, b: str, parts: str) -> str:
    """``"arm|torso"`` of performers a and b in words: "A's arm into B's torso"."""
    pa, pb = parts.split("|")
    if pa == pb:
        return f"their {pa}s" if pa != "body" else "their bodies"
    if pb == "torso" or (pb == "body" and pa != "torso"):
        return f"{a}'s {pa} into {b}'s {pb}"
    if pa in ("torso", "body"):
        return f"{b}'s {pb} into {a}'s {pa}"
    return f"{a}'s {pa} and {b}'s {pb}"


def _parts_said(a: str, b: str, parts: dict[str, float], warn: float) -> list[str]:
    """The part pairs deeper than ``warn``, deepest first, each with its own depth."""
    deep = sorted(((d, k) for k, d in parts.items() if d > warn), key=lambda x: (-x[0], x[1]))
    said = [f"{_overlap_words(a, b, k)} by {d * 100:.0f} cm" for d, k in deep[:3]]
    return said + ([f"{len(deep) - 3} more"] if len(deep) > 3 else [])


def overlap_warnings(result: Result) -> list[dict[str, Any]]:
    """``overlap``: two performers' bodies (method/clearance.py capsules) overlap deeper than
    ``[clearance] warn_depth`` in the composition: where (segments, output frames), which
    parts with their own depths (``parts_depth_m``: A's arm into B's torso, their torsos),
    and the keyframes whose relations put the bodies there (``keyframes``: those whose own
    relation overlaps them, else the keyframes around the overlap), with why the path's
    clearance left it (a relation wins over it, limbs may touch, a planted foot is not slid,
    the tail moves rigidly)."""
    from .method.clearance import output_runs

    c = result.clearance
    if not c:
        return []
    warn = result.scene.clearance.warn_depth
    apart = c.get("apart") or {}
    on = bool(result.scene.path_params.clearance)
    moments = _moments(result)
    starts = [name for name, _ in moments or []]
    out: list[dict[str, Any]] = []

    def named(ks: list[int]) -> str:     # the moments at segment starts ks (1-based)
        names = [starts[k - 1] if 0 < k <= len(starts) else f"keyframe {k}" for k in ks]
        if names and all(n.startswith("keyframe ") for n in names):
            nums = [n.split(" ", 1)[1] for n in names]
            return f"keyframe{'s' if len(nums) > 1 else ''} {_and(nums)}"
        return _and(names) if names else ""

    for key, pair in c["after"]["pairs"].items():
        if pair["max_depth_m"] <= warn:
            continue
        d = np.array([np.nan if x is None else x for x in pair["distance_m"]])
        frames = output_runs(np.nan_to_num(-d, nan=0.0) > warn, c["after"].get("stride", 1),
                             c["after"].get("frames"))
        seg_rows = [s for s in pair["segments"] if s["max_depth_m"] > warn]
        segs = [s["index"] for s in seg_rows]
        a, b = pair["between"]
        parts: dict[str, float] = {}
        for s in seg_rows:
            for k, v in (s.get("parts_depth_m") or {}).items():
                parts[k] = max(parts.get(k, 0.0), v)
        if not parts:    # a report without parts: the deepest overlap, torso or not
            parts = {("torso|torso" if pair["torso_max_depth_m"] > warn else "limb|limb"):
                     pair["max_depth_m"]}
        torso = any("torso" in k.split("|") or "body" in k.split("|")
                    for k, v in parts.items() if v > warn)
        said = _parts_said(a, b, parts, warn) or [f"by up to {pair['max_depth_m'] * 100:.0f} cm"]
        # the scene's segments (a pair lists those where it came near; an older report
        # lists every one)
        n_keys = int(c["after"].get("n_segments") or len(pair["segments"]))
        around = sorted({k for s in segs for k in (s, s + 1) if k <= n_keys})
        key_rows = {kr["index"]: kr for kr in pair.get("keyframes") or []}
        if not key_rows:   # an older report: the relations' depth the pull saw
            key_rows = {k + 1: {"index": k + 1, "max_depth_m": x, "parts_depth_m": {}}
                        for k, x in enumerate((apart.get("keyframe_depth_m") or {})
                                              .get(key, []))}
        deep = [k for k in around if k in key_rows and key_rows[k]["max_depth_m"] > warn]
        shown = ", ".join(f"{f0}-{f1}" if f1 > f0 else f"{f0}" for f0, f1 in frames[:6])
        more = f" and {len(frames) - 6} more" if len(frames) > 6 else ""
        msg = (f"{a} and {b} overlap: {', '.join(said)}, in segment"
               f"{'s' if len(segs) > 1 else ''} {', '.join(map(str, segs))}, output frame"
               f"{'' if len(frames) == 1 and frames[0][0] == frames[0][1] else 's'} "
               f"{shown}{more} (warned from {warn * 100:g} cm)")
        if deep:
            why = []
            for k in deep:
                kp = _parts_said(a, b, key_rows[k].get("parts_depth_m") or {}, warn)
                why.append(f"{named([k])} ({', '.join(kp)})" if kp else named([k]))
            msg += (f"; the relation{'s' if len(deep) > 1 else ''} at {', '.join(why)} "
                    f"put{'' if len(deep) > 1 else 's'} them there, and a relation wins "
                    "over the clearance")
            keys = deep
        else:
            keys = _own_moments(around, segs, n_keys, moments, a, b)
            msg += (f"; between {named(keys)}, whose relations bring them there"
                    if len(keys) > 1 else f"; around {named(keys)}, whose relations bring "
                    "them there" if keys else "")
            pinned = sum((apart.get("pinned_frames") or {}).get(n, 0) for n in (a, b))
            if on and torso and pinned:
                msg += ("; where a foot planted at a keyframe holds both, the clearance "
                        "does not slide it")
            elif on and torso and n_keys in segs:
                msg += "; after the last keyframe the takes move rigidly (not pulled)"
        if torso and on and deep:
            hint = (f"move the relation's offset apart at {named(deep)}, or add a keyframe "
                    "where they stand apart")
        elif torso and on:
            hint = (f"add a keyframe between {named(keys)} where they stand apart"
                    if len(keys) > 1 else "add a keyframe where they stand apart")
        elif torso:
            hint = "set [path] clearance = true to keep bodies out of each other's torso"
        else:
            hint = ("limbs may touch; if this is not meant, add a keyframe with a relation "
                    "that keeps them apart, or raise [clearance] warn_depth")
        out.append({"code": "overlap", "performer": a, "between": [a, b],
                    "max_depth_m": pair["max_depth_m"],
                    "torso_max_depth_m": pair["torso_max_depth_m"],
                    "parts_depth_m": {k: v for k, v in parts.items() if v > warn},
                    "segments": segs, "output_frames": frames, "keyframes": keys,
                    "threshold_m": warn, "message": msg, "hint": hint})
    return out


def moment_names(result: Result) -> list[str]:
    """How a person names the start of each of the scene's segments (the clearance report's
    "keyframes"): "keyframe k" with shared keyframes, else the events at that instant
    ("the start" before the first)."""
    return [name for name, _ in _moments(result) or []]


def _moments(result: Result) -> list[tuple[str, frozenset[str] | None]] | None:
    """Per start of the scene's segments, its name (:func:`moment_names`) and the
    performers its events hold (None: the start, which holds everyone); None for a report
    of a scene made elsewhere."""
    from .method.timing import scene_segments as starts_of

    events = getattr(result.scene, "all_events", None)
    tm = getattr(getattr(result, "timing", None), "event_times", None)
    if events is None or tm is None:        # a report of a scene made elsewhere
        return None
    out: list[tuple[str, frozenset[str] | None]] = []
    for t in starts_of(tm):
        at = [e for e, x in enumerate(tm) if abs(float(x) - float(t)) <= 1e-9]
        who = frozenset(n for e in at for n in events[e].names)
        if at and all(events[e].keyframe is not None for e in at):
            out.append((f"keyframe {events[at[0]].keyframe}", who))
        elif at:
            out.append((" and ".join(events[e].title for e in at), who))
        else:
            out.append(("the start", None))
    return out


def _own_moments(around: list[int], segs: list[int], n_keys: int,
                 moments: list[tuple[str, frozenset[str] | None]] | None, a: str, b: str
                 ) -> list[int]:
    """The segment starts (1-based) around an overlap of ``a`` and ``b`` in ``segs`` whose
    relations can bring them there: those of ``around`` whose events hold one of the two
    (in a crowd the scene's segments are cut by everyone's events), and where none of
    them is before (after) the overlap, their own last moment before it (first after)."""
    if not moments or not segs:
        return around

    def holds(k: int) -> bool:
        who = moments[k - 1][1] if 0 < k <= len(moments) else None
        return who is None or a in who or b in who

    keys = [k for k in around if holds(k)]
    if not any(k <= min(segs) for k in keys):
        prev = [k for k in range(min(segs), 0, -1) if holds(k)][:1]
        keys = prev + keys
    if not any(k > max(segs) for k in keys):
        keys += [k for k in range(max(segs) + 1, n_keys + 1) if holds(k)][:1]
    return keys


def scene_segments(result: Result) -> list[contract.Segment]:
    """The scene's segments on the output clock (``timing.scene_segments``: between
    consecutive event times, a head before the first where someone plays, the tail after
    the last), each with every performer that plays in it: its source frames there, rate,
    speed, whether it is airborne, and the contact-hold figures of its path. With shared
    keyframes these are the paper's segments (Table 2)."""
    from .method.timing import scene_segments as starts_of
    from .timeline import source_frames_at

    tm = result.timing
    starts = starts_of(tm.event_times)
    end = max(p.after.duration for p in result.performers)
    bounds = np.append(starts, max(end, starts[-1]))
    out: list[contract.Segment] = []
    n_seg = len(starts)
    for s_i in range(n_seg):
        t0, t1 = float(bounds[s_i]), float(bounds[s_i + 1])
        last = s_i == n_seg - 1
        head = s_i == 0 and (tm.event_times.size == 0 or t0 < float(tm.event_times.min()) - 1e-9)
        per: dict[str, contract.SegmentPerformer] = {}
        for i, p in enumerate(result.performers):
            pt = tm.performers[i]
            ft = p.after.frame_times
            if ft[-1] <= t0 + 1e-9 and not (last and ft[-1] >= t0 - 1e-9 and ft[0] <= t0):
                continue                          # has ended before the segment
            if ft[0] >= t1 - 1e-9 and not last:
                continue                          # starts after it
            f0 = _frame_at(pt, tm, ft, t0, source_frames_at, first=True)
            f1 = (p.take.n_frames - 1 if last
                  else _frame_at(pt, tm, ft, t1, source_frames_at, first=False))
            if f1 < f0 or (f1 == f0 and not last):
                continue
            j = int(np.searchsorted(pt.knots, f0, side="right")) - 1   # own segment, -1 head
            inner = 0 <= j < len(pt.knots) - 1
            fps = float(pt.rates[j]) if j >= 0 else pt.fps
            entry: contract.SegmentPerformer = {
                "fps": fps, "source_fps": pt.fps, "speed": fps / pt.fps,
                "airborne": bool(pt.airborne[j]) if inner else bool(p.flight[f0: f1 + 1].any()),
                "frames": [f0, f1],
                # which frames made it airborne (runs of flight frames inside the segment)
                "flight_frames": _runs(p.flight, f0, f1),
                "source_duration_s": (f1 - f0) / pt.fps,
                "own_segment": j + 1,    # 0: before its first event; len(knots): its tail
            }
            if p.planted is not None and inner:
                # contact-aware path: with a foot planted on every step the segment cannot
                # reach its keyframe without sliding; the slide is then spread evenly
                steps = p.planted[f0: f1]
                move = p.after.displacement[f1] - p.after.displacement[f0]
                entry["planted_share"] = float(steps.mean()) if steps.size else 0.0
                entry["unavoidable_slide_cm"] = (
                    float(np.linalg.norm(move) * 100.0) if steps.size and steps.all() else 0.0)
            per[p.name] = entry
        if last:
            duration = max((v["frames"][1] - v["frames"][0]) / v["fps"] for v in per.values()
                           ) if per else 0.0
        else:
            duration = t1 - t0
        kind: Literal["head", "inner", "tail"] = "tail" if last else "head" if head else "inner"
        out.append({"index": s_i + 1, "kind": kind,
                    "start_s": t0, "end_s": t0 + duration if last else t1,
                    "duration_s": duration, "performers": per})
    return out


def _frame_at(pt: Any, tm: Any, ft: np.ndarray, t: float, frames_at: Any,
              first: bool) -> int:
    """The source frame a performer shows at a segment bound ``t``: its knot's frame when
    one of its events falls there (exact, also with rounded rates), else the nearest
    frame of its own clock (its first or last frame outside its take)."""
    at = np.flatnonzero(np.abs(tm.event_times[pt.events] - t) <= 1e-9)
    if at.size:
        return int(pt.knots[at[0]])
    if t <= ft[0]:
        return 0
    if t >= ft[-1]:
        return len(ft) - 1
    return int(np.round(frames_at(ft, np.array([t]))[0]))


def _own_timing(result: Result, i: int) -> contract.OwnTiming:
    """Performer i's timing between its own events: when it starts on the output clock,
    its events (1-based) and its segments between them (frames, rate, speed, airborne,
    the duration Table 1 asked and the one it got)."""
    pt = result.timing.performers[i]
    segs: list[contract.OwnSegment] = []
    for j in range(len(pt.knots) - 1):
        segs.append({"from_event": int(pt.events[j]) + 1, "to_event": int(pt.events[j + 1]) + 1,
                     "frames": [int(pt.knots[j]), int(pt.knots[j + 1])],
                     "fps": float(pt.rates[j]), "speed": float(pt.speed[j]),
                     "airborne": bool(pt.airborne[j]),
                     "asked_duration_s": float(pt.asked[j]),
                     "duration_s": float(pt.times[j + 1] - pt.times[j])})
    p = result.performers[i]
    return {"start_s": float(p.after.frame_times[0]), "end_s": float(p.after.frame_times[-1]),
            "events": [int(e) + 1 for e in pt.events], "segments": segs}


def scene_events(result: Result) -> list[contract.Event]:
    """Every event of the scene: its output time, each performer's frame there (its own
    output time, edited and source roots, speed before and after it) and its relations
    (given, the root offset each asks, and for a contact the joints' distance before and
    after, cm); the relation and timing residuals of the event."""
    from .metrics import joint_world

    tm = result.timing
    idx = {p.name: i for i, p in enumerate(result.performers)}
    rel = result.metrics.get("relation_residual") if result.metrics else None
    by_event: dict[int, list[int]] = {}
    for n, r in enumerate(result.relations):
        by_event.setdefault(r.event, []).append(n)
    out = []
    for e, ev in enumerate(result.scene.all_events):
        per: dict[str, contract.EventPerformer] = {}
        for name, f in ev.at:
            i = idx[name]
            pt, p = tm.performers[i], result.performers[i]
            j = int(np.flatnonzero(pt.events == e)[0])
            per[name] = {"frame": int(f), "time_s": float(pt.times[j]),
                         "root": _vec(p.edited_root[f]), "source_root": _vec(p.take.root[f]),
                         "speed_before": float(pt.speed[j - 1]) if j > 0 else 1.0,
                         "speed_after": float(pt.speed[j])}
        rels: list[contract.Relation] = []
        for n in by_event.get(e, []):
            r = result.relations[n]
            given: contract.Relation = {"between": list(r.relation.between),
                                        "kind": r.relation.kind, "offset": _vec(r.offset)}
            if r.relation.contact is not None:
                # where the two joints are at the event, in each view (world axes, metres):
                # what the viewer marks
                pa, pb = (result.performers[idx[x]] for x in r.relation.between)
                fa, fb = ev.frame(pa.name), ev.frame(pb.name)
                contact: contract.Contact = {
                    "joints": list(r.relation.contact), "gap_m": r.relation.gap,
                    "points": {w: [_vec(joint_world(pa, w, r.relation.contact[0], fa)),
                                   _vec(joint_world(pb, w, r.relation.contact[1], fb))]
                               for w in ("before", "after")}}
                if rel:
                    contact["distance_cm"] = {
                        w: rel[w]["joint_distance_cm"][n] for w in ("before", "after")}
                given["contact"] = contact
            if r.relation.distance is not None:
                given["distance_m"] = r.relation.distance
            if r.relation.offset is not None:
                given["given_offset"] = list(r.relation.offset)
            if rel:
                given["residual_cm"] = {w: rel[w]["position_cm"][n] for w in ("before", "after")}
            rels.append(given)
        entry: contract.Event = {"index": e + 1, "title": ev.title, "label": ev.label,
                                 "keyframe": ev.keyframe, "where": ev.where,
                                 "time_s": float(tm.event_times[e]), "performers": per,
                                 "relations": rels,
                                 "timing_residual_ms": float(tm.residual_s[e] * 1000.0)}
        if result.relation_residual is not None:
            entry["relation_residual_cm"] = float(result.relation_residual[e] * 100.0)
        out.append(entry)
    return out


def report_dict(result: Result) -> contract.Summary:
    """The machine-readable result (``report.json``)."""
    sc = result.scene
    up_name: Literal["y", "z"] = "z" if sc.up == UP_AXES["z"] else "y"
    names = result.names
    from .plausibility import heights as standing_heights

    segments = scene_segments(result)
    events = scene_events(result)
    heights = standing_heights(result)
    performers: list[contract.Performer] = []
    for p in result.performers:
        t = p.take
        files: contract.PerformerFiles = {"root_csv": layout.root_csv(t.name)}
        if t.skeleton is not None:
            files["bvh"], files["bvh_before"] = layout.bvh(t.name), layout.bvh_before(t.name)
        if t.mesh_paths:
            files["mesh_dir"] = layout.mesh_dir(t.name)
        spec = next(s for s in sc.performers if s.name == t.name)
        performers.append({
            "name": t.name, "kind": cast(contract.Kind, t.kind), "label": t.label,
            "source_fps": t.fps,
            "frames": t.n_frames, "trim_first": spec.trim_first,
            "source": {"bvh": str(spec.bvh.resolve()) if spec.bvh else None,
                       "mesh": spec.mesh},
            "metres_per_unit": t.metres_per_unit,
            "placement": {"yaw_deg": t.placement.yaw_deg,
                          "translate": list(t.placement.translate)},
            "floor_m": p.floor, "feet": list(t.foot_names),
            "height_m": heights[t.name],
            "airborne_frames": int(p.flight.sum()),
            "flights": _runs(p.flight, 0, t.n_frames - 1),
            # both feet above the airborne height, but for less than min_flight_s
            "ignored_lifts": ([] if p.lifted is None
                              else _runs(p.lifted & ~p.flight, 0, t.n_frames - 1)),
            "duration_s": {"before": p.before.duration, "after": p.after.duration},
            "timing": _own_timing(result, len(performers)),
            "files": files,
        })
    from .sound import report_section

    sound = report_section(result)
    out: contract.Summary = {
        "kinesync": __version__,
        "scene": str(sc.path.resolve()),
        "preset": sc.preset,
        "up": up_name,
        "output_fps": sc.output_fps,
        "parameters": {
            "timing": {"policy": sc.timing.policy,
                       "airborne_height": sc.timing.airborne_height,
                       "round_rates": sc.timing.round_rates,
                       "ramp_s": sc.timing.ramp_s,
                       "max_speed_change": sc.timing.max_speed_change,
                       "min_flight_s": sc.timing.min_flight_s},
            "path": {"gamma": sc.path_params.gamma, "alpha": sc.path_params.alpha,
                     "v_k": sc.path_params.v_k, "hold": sc.path_params.hold,
                     "clearance": sc.path_params.clearance},
            "clearance": {"radii": {k: sc.clearance.radius(k)
                                    for k in sorted(sc.clearance.radii)},
                          "warn_depth": sc.clearance.warn_depth,
                          "contact": sc.clearance.contact},
            "floor": sc.floor,
            "placement": {"orient": sc.orient, "vary": sc.vary,
                          "max_turn_rate_deg_s": sc.max_turn_rate},
        },
        "performers": performers,
        "names": list(names),
        "l": _vec(result.translations[0]),
        "translations": {p.name: _vec(v) for p, v in zip(result.performers,
                                                         result.translations, strict=True)},
        "orientation": {n: cast(contract.Orientation, o.as_dict())
                        for n, o in result.orientation.items()},
        # open records: each code adds its own keys (a speed, the segments, a pair's depth)
        "warnings": cast(list[contract.Warning], warnings(result)),
        "segments": segments,
        "events": events,
        "metrics": result.metrics,
        "clearance": cast(contract.Clearance | None, result.clearance),  # the measure's
    }
    if sound is not None:   # only a scene with sound has the section
        out["sound"] = cast(contract.Sound, sound)
    return out


def json_default(o: Any) -> Any:
    """numpy values as plain JSON (``json.dumps(..., default=json_default)``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def plain_report(result: Result) -> contract.Summary:
    """:func:`report_dict` as plain JSON values (:func:`plain`: what its JSON text would
    read back as); :attr:`kinesync.result.Result.summary` holds it."""
    return cast(contract.Summary, plain(report_dict(result)))


def _plain_key(k: Any) -> str:
    """A mapping key that is not a str as ``json.dumps`` writes it (``true``, ``null``,
    ``1.5``; the same refusals)."""
    return cast(str, next(iter(json.loads(json.dumps({k: 0}, allow_nan=False)))))


def plain(o: Any) -> Any:
    """``json.loads(json.dumps(o, allow_nan=False, default=json_default))`` without the
    text: dicts with their keys as JSON writes them, tuples and arrays as lists, numpy
    and other int and float kinds as int and float, a value not finite refused
    (ValueError) as ``allow_nan=False`` refuses it. A fifth of a crowd's studio compose
    went into that text and back."""
    t = type(o)
    if t is str or t is int or t is bool or o is None:
        return o
    if t is float:
        if not math.isfinite(o):
            raise ValueError(f"Out of range float values are not JSON compliant: {o!r}")
        return o
    if t is dict:
        return {(k if type(k) is str else _plain_key(k)): plain(v) for k, v in o.items()}
    if t is list or t is tuple:
        return [plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return plain(o.tolist())
    if isinstance(o, np.generic):
        return plain(o.item())
    if isinstance(o, int):                            # an IntEnum, say (bool: above)
        return int(o)
    if isinstance(o, float):
        return plain(float(o))
    if isinstance(o, str):
        return str(o)
    if isinstance(o, dict):
        return plain(dict(o))
    if isinstance(o, list | tuple):
        return [plain(v) for v in o]
    raise TypeError(f"not JSON serialisable: {type(o)}")
