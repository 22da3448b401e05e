"""Result -> the machine-readable summary (``report.json``): every number the terminal
tables, the HTML report and the viewer show comes from here."""

from __future__ import annotations

from typing import Any

import numpy as np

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
    for i, p in enumerate(result.performers):
        speed = tm.rates[i, :-1] / p.take.fps
        bad = np.flatnonzero(np.abs(speed - 1.0) > b)
        if bad.size:
            segs = ", ".join(str(int(k) + 1) for k in bad)
            xs = ", ".join(f"{speed[k]:.2f}×" for k in bad)
            out.append({
                "code": "speed", "performer": p.name,
                "segments": [int(k) + 1 for k in bad],
                "speeds": [float(speed[k]) for k in bad], "threshold": b,
                "message": f"{p.name} plays at {xs} its captured speed in segment"
                           f"{'s' if bad.size > 1 else ''} {segs} (outside 1 ± {b:g}): "
                           "viewers notice",
                "hint": f"bound it with [timing] max_speed_change = {b:g} (the other "
                        "performers then change speed too), or move keyframes so the "
                        "segments last about as long"})
    out.extend(overlap_warnings(result))
    from .sound import warnings as sound_warnings

    out.extend(sound_warnings(result))   # sound_stretch, sound_length, music_length
    return out


def overlap_warnings(result: Result) -> list[dict[str, Any]]:
    """``overlap``: two performers' bodies (method/clearance.py capsules) overlap deeper than
    ``[clearance] warn_depth`` in the composition: where (segments, output frames), how
    deep, whether torsos are involved and whether a relation holds them there (the relation
    wins over ``[path] clearance``)."""
    from .method.clearance import output_runs

    c = result.clearance
    if not c:
        return []
    warn = result.scene.clearance.warn_depth
    apart = c.get("apart") or {}
    out: list[dict[str, Any]] = []
    for key, pair in c["after"]["pairs"].items():
        if pair["max_depth_m"] <= warn:
            continue
        d = np.array([np.nan if x is None else x for x in pair["distance_m"]])
        frames = output_runs(np.nan_to_num(-d, nan=0.0) > warn, c["after"].get("stride", 1),
                             c["after"].get("frames"))
        segs = [s["index"] for s in pair["segments"] if s["max_depth_m"] > warn]
        a, b = pair["between"]
        torso = pair["torso_max_depth_m"] > warn
        keys = [k + 1 for k, x in enumerate((apart.get("keyframe_depth_m") or {}).get(key, []))
                if x > warn]
        shown = ", ".join(f"{f0}-{f1}" if f1 > f0 else f"{f0}" for f0, f1 in frames[:6])
        more = f" and {len(frames) - 6} more" if len(frames) > 6 else ""
        msg = (f"{a} and {b} overlap by up to {pair['max_depth_m'] * 100:.0f} cm"
               f"{' (torso into torso)' if torso else ' (limbs)'} in segment"
               f"{'s' if len(segs) > 1 else ''} {', '.join(map(str, segs))}, output frame"
               f"{'' if len(frames) == 1 and frames[0][0] == frames[0][1] else 's'} "
               f"{shown}{more} (warned from {warn * 100:g} cm)")
        if keys:
            msg += (f"; the relations at keyframe{'s' if len(keys) > 1 else ''} "
                    f"{', '.join(map(str, keys))} put their torsos into each other, and a "
                    "relation wins over the clearance")
        if torso and result.scene.path_params.clearance:
            hint = ("move the relation's offset apart at the keyframes named, or add a "
                    "keyframe where they stand apart")
        elif torso:
            hint = "set [path] clearance = true to keep torsos apart between keyframes"
        else:
            hint = ("limbs may touch; if this is not meant, add a keyframe with a relation "
                    "that keeps them apart, or raise [clearance] warn_depth")
        out.append({"code": "overlap", "performer": a, "between": [a, b],
                    "max_depth_m": pair["max_depth_m"],
                    "torso_max_depth_m": pair["torso_max_depth_m"], "segments": segs,
                    "output_frames": frames, "keyframes": keys, "threshold_m": warn,
                    "message": msg, "hint": hint})
    return out


def report_dict(result: Result) -> dict[str, Any]:
    """The machine-readable result (``report.json``)."""
    sc = result.scene
    tm = result.timing
    up_name = {v: k for k, v in UP_AXES.items()}[sc.up]
    names = result.names
    n_key = result.placed.shape[1]
    segments = []
    for k in range(n_key):
        is_tail = k == n_key - 1
        per: dict[str, Any] = {}
        for i, p in enumerate(result.performers):
            kf = p.take.keyframes
            end = p.take.n_frames - 1 if is_tail else int(kf[k + 1])
            per[p.name] = {
                "fps": float(tm.rates[i, k]),
                "source_fps": float(p.take.fps),
                "speed": float(tm.rates[i, k] / p.take.fps),
                "airborne": bool(p.flight[kf[k]: end + 1].any()) if is_tail
                else bool(tm.airborne[i, k]),
                "frames": [int(kf[k]), end],
                # which frames made it airborne (runs of flight frames inside the segment)
                "flight_frames": _runs(p.flight, int(kf[k]), end),
                "source_duration_s": (end - int(kf[k])) / p.take.fps,
            }
            if p.planted is not None and not is_tail:
                # contact-aware path: with a foot planted on every step the segment cannot
                # reach its keyframe without sliding; the slide is then spread evenly
                steps = p.planted[kf[k]: end]
                move = p.after.displacement[end] - p.after.displacement[kf[k]]
                per[p.name]["planted_share"] = float(steps.mean()) if steps.size else 0.0
                per[p.name]["unavoidable_slide_cm"] = (
                    float(np.linalg.norm(move) * 100.0) if steps.size and steps.all() else 0.0)
        if is_tail:
            duration = max((v["frames"][1] - v["frames"][0]) / v["fps"] for v in per.values())
        else:
            duration = float(tm.durations[k])
        segments.append({"index": k + 1, "kind": "tail" if is_tail else "inner",
                         "duration_s": duration, "performers": per})
    keyframes = []
    rels: dict[int, list] = {}
    for r in sc.relations:
        rels.setdefault(r.keyframe, []).append(r)
    for k in range(n_key):
        per = {}
        for i, p in enumerate(result.performers):
            f = int(p.take.keyframes[k])
            per[p.name] = {"frame": f, "time_s": float(tm.keyframe_times[i, k]),
                           "root": _vec(p.edited_root[f]),
                           "source_root": _vec(p.take.root[f])}
        entry: dict[str, Any] = {"index": k + 1, "time_s": float(tm.keyframe_times[0, k]),
                                 "performers": per}
        if k + 1 in rels:
            given = [{"between": list(r.between), "offset": list(r.offset)}
                     for r in rels[k + 1]]
            entry["relation"] = given[0]
            entry["relations"] = given
            if result.relation_residual is not None:
                entry["relation_residual_cm"] = float(result.relation_residual[k] * 100.0)
        keyframes.append(entry)
    performers = []
    for p in result.performers:
        t = p.take
        files = {"root_csv": f"{t.name}_root.csv"}
        if t.skeleton is not None:
            files.update(bvh=f"{t.name}.bvh", bvh_before=f"{t.name}_before.bvh")
        if t.mesh_paths:
            files["mesh_dir"] = t.name
        spec = next(s for s in sc.performers if s.name == t.name)
        performers.append({
            "name": t.name, "kind": t.kind, "label": t.label, "source_fps": t.fps,
            "frames": t.n_frames, "trim_first": spec.trim_first,
            "source": {"bvh": str(spec.bvh.resolve()) if spec.bvh else None,
                       "mesh": spec.mesh},
            "metres_per_unit": t.metres_per_unit,
            "placement": {"yaw_deg": t.placement.yaw_deg,
                          "translate": list(t.placement.translate)},
            "floor_m": p.floor, "feet": list(t.foot_names),
            "airborne_frames": int(p.flight.sum()),
            "flights": _runs(p.flight, 0, t.n_frames - 1),
            # both feet above the airborne height, but for less than min_flight_s
            "ignored_lifts": ([] if p.lifted is None
                              else _runs(p.lifted & ~p.flight, 0, t.n_frames - 1)),
            "duration_s": {"before": p.before.duration, "after": p.after.duration},
            "files": files,
        })
    from .sound import report_section

    sound = report_section(result)   # only a scene with sound has the section
    return {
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
        "orientation": {n: o.as_dict() for n, o in result.orientation.items()},
        "warnings": warnings(result),
        "segments": segments,
        "keyframes": keyframes,
        "metrics": result.metrics,
        "clearance": result.clearance,
        **({"sound": sound} if sound is not None else {}),
    }
