"""Result -> the machine-readable summary (``report.json``): every number the terminal
tables, the HTML report and the viewer show comes from here."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._version import __version__
from .geometry import UP_AXES
from .result import Result


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in v]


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
            "name": t.name, "kind": t.kind, "source_fps": t.fps, "frames": t.n_frames,
            "source": {"bvh": str(spec.bvh.resolve()) if spec.bvh else None,
                       "mesh": spec.mesh},
            "metres_per_unit": t.metres_per_unit,
            "placement": {"yaw_deg": t.placement.yaw_deg,
                          "translate": list(t.placement.translate)},
            "floor_m": p.floor, "feet": list(t.foot_names),
            "airborne_frames": int(p.flight.sum()),
            "duration_s": {"before": p.before.duration, "after": p.after.duration},
            "files": files,
        })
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
                       "max_speed_change": sc.timing.max_speed_change},
            "path": {"gamma": sc.path_params.gamma, "alpha": sc.path_params.alpha,
                     "v_k": sc.path_params.v_k, "hold": sc.path_params.hold},
            "floor": sc.floor,
            "placement": {"orient": sc.orient, "vary": sc.vary,
                          "max_turn_rate_deg_s": sc.max_turn_rate},
        },
        "performers": performers,
        "names": list(names),
        "l": _vec(result.translations[0]),
        "translations": {p.name: _vec(v) for p, v in zip(result.performers,
                                                         result.translations, strict=True)},
        "orientation": result.orientation,
        "segments": segments,
        "keyframes": keyframes,
        "metrics": result.metrics,
    }
