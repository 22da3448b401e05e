"""report.html from the report dictionary (``summary.report_dict``): tables only print
numbers found there; figures are embedded as base64 PNG data URIs (no network, opens from
disk)."""

from __future__ import annotations

import base64
from collections.abc import Mapping
from html import escape
from typing import Any

from .. import layout

CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1150px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
tr.total td { font-weight: bold; background: #fafafa; }
img { max-width: 100%; border: 1px solid #ddd; }
code { background: #f3f3f3; padding: 0 0.2em; }
.note { color: #555; font-size: 0.85em; }
.warn { background: #fff6dd; border: 1px solid #e6c200; padding: 0 1em; margin: 1em 0; }
details { margin: 0.3em 0; } summary { cursor: pointer; }
"""

#: Past this many performers the report is a crowd's: the tables of each performer fold
#: (``<details>``), the timing table is each performer's own, and the figures are the
#: crowd's (:mod:`kinesync.report.plots`).
CROWD = 10


def fold(summary: str, inner: str, open_: bool = False) -> str:
    """``inner`` behind a line that opens it (``summary`` is HTML)."""
    return f"<details{' open' if open_ else ''}><summary>{summary}</summary>{inner}</details>"


def own_timing_tables(rep: Mapping[str, Any]) -> str:
    """A crowd's timing: each performer's own segments between its events (frames, speed,
    airborne, the duration Table 1 asked and the one it got), one folded table each."""
    out = []
    for p in rep.get("performers", []):
        tm = p.get("timing") or {}
        rows = [[f"{sg['from_event']} → {sg['to_event']}",
                 f"{sg['frames'][0]}–{sg['frames'][1]}", fmt(sg["speed"], 3),
                 "✈" if sg["airborne"] else "", fmt(sg["asked_duration_s"], 3),
                 fmt(sg["duration_s"], 3)] for sg in tm.get("segments", [])]
        speeds = [sg["speed"] for sg in tm.get("segments", [])]
        head = (f"<b>{escape(p['name'])}</b>: {len(tm.get('events', []))} events, "
                f"{fmt(tm.get('start_s'), 2)}–{fmt(tm.get('end_s'), 2)} s"
                + (f", speed {fmt(min(speeds), 2)}–{fmt(max(speeds), 2)}×" if speeds else ""))
        out.append(fold(head, table(["events", "frames", "speed", "airborne", "asked s",
                                     "got s"], rows)))
    return "".join(out)


def fmt(x: Any, nd: int = 2) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else ""
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return escape(str(x))


def table(header: list[str], rows: list[list[str]], total: int = 0) -> str:
    """HTML table; the last ``total`` rows are shown in bold. Cells are already HTML."""
    h = "".join(f"<th>{c}</th>" for c in header)
    body = []
    for k, r in enumerate(rows):
        cls = ' class="total"' if k >= len(rows) - total else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>")
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def timing_table(rep: Mapping[str, Any]) -> str:
    """The paper's Table 2 over the scene's segments; a performer that does not play in a
    segment (it starts later, or has ended) shows "–"."""
    names = rep["names"]
    header = ["segment", "frames", "duration s"]
    for n in names:
        header += [f"{escape(n)} fps src → new", f"{escape(n)} speed", f"{escape(n)} notes"]
    rows = []
    for s in rep["segments"]:
        per = s["performers"]
        frames = " / ".join(f"{per[n]['frames'][0]}–{per[n]['frames'][1]}" if n in per else "–"
                            for n in names)
        kind = {"tail": " tail", "head": " head"}.get(s["kind"], "")
        row = [f"{s['index']}{kind}", frames, fmt(s["duration_s"], 3)]
        for n in names:
            p = per.get(n)
            if p is None:
                row += ["–", "–", "not playing"]
                continue
            flags = []
            if p["airborne"]:
                runs = ", ".join(f"{a}–{b}" for a, b in p.get("flight_frames", []))
                flags.append(f"✈ airborne (frames {runs})" if runs else "✈ airborne")
            if p.get("unavoidable_slide_cm"):
                flags.append(f"feet planted throughout: slide {fmt(p['unavoidable_slide_cm'], 1)}"
                             " cm spread evenly")
            row += [f"{fmt(p['source_fps'], 2)} → {fmt(p['fps'], 2)}", fmt(p["speed"], 3),
                    "; ".join(flags)]
        rows.append(row)
    return table(header, rows)


def events_table(rep: Mapping[str, Any]) -> str:
    """Every event: its output time, and each performer in it with its frame and its speed
    before and after the event."""
    rows = []
    for e in rep.get("events", []):
        who = "; ".join(f"{escape(n)} frame {v['frame']} ({fmt(v['speed_before'], 3)}× → "
                        f"{fmt(v['speed_after'], 3)}×)" for n, v in e["performers"].items())
        rels = "; ".join(_relation_text(r) for r in e.get("relations", [])) or "in time only"
        note = ""
        if e.get("timing_residual_ms", 0.0) > 0.5:
            note = f"timing compromise {fmt(e['timing_residual_ms'], 1)} ms"
        rows.append([str(e["index"]), escape(e.get("title") or ""), fmt(e["time_s"], 3), who,
                     rels, note])
    return table(["event", "", "time s", "performers: frame (speed before → after)",
                  "relations", "notes"], rows)


def _relation_text(r: dict) -> str:
    a, b = (escape(x) for x in r["between"])
    if r["kind"] == "contact":
        c = r["contact"]
        gap = f", {fmt(c['gap_m'] * 100, 1)} cm apart" if c.get("gap_m") else ""
        return f"{a}'s {escape(c['joints'][0])} meets {b}'s {escape(c['joints'][1])}{gap}"
    if r["kind"] == "distance":
        return f"{a} and {b} {fmt(r['distance_m'], 2)} m apart"
    off = ", ".join(fmt(x, 2) for x in r["offset"])
    return f"{b} at [{off}] m from {a}"


def contacts_table(rep: Mapping[str, Any]) -> str:
    """Every contact: its joints and their distance on the floor before and after, cm."""
    rows = []
    for e in rep.get("events", []):
        for r in e.get("relations", []):
            if r["kind"] != "contact":
                continue
            c = r["contact"]
            d = c.get("distance_cm", {})
            rows.append([str(e["index"]), f"{escape(r['between'][0])}.{escape(c['joints'][0])}",
                         f"{escape(r['between'][1])}.{escape(c['joints'][1])}",
                         fmt(c.get("gap_m", 0.0) * 100, 1), fmt(d.get("before"), 1),
                         fmt(d.get("after"), 2)])
    if not rows:
        return ""
    return table(["event", "joint", "joint", "gap cm", "distance cm before", "after"], rows)


def error_table(m: dict) -> str:
    rows = [[str(k + 1), fmt(b, 1), fmt(a, 1)]
            for k, (b, a) in enumerate(zip(m["before"], m["after"], strict=True))]
    rows.append(["sum", fmt(m["before_sum"], 1), fmt(m["after_sum"], 1)])
    rows.append(["mean", fmt(m["before_mean"], 1), fmt(m["after_mean"], 1)])
    rows.append(["after / before (sums)", "", fmt(m.get("ratio"), 3)])
    return table(["segment", "f_before (cm)", "f_after (cm)"], rows, total=3)


def skate_table(fs: dict) -> str:
    rows = []
    for name, v in fs.items():
        rows.append([escape(name), fmt(v["contact_steps"]),
                     fmt(v["mean_speed_cm_s"]["before"]), fmt(v["mean_speed_cm_s"]["after"]),
                     fmt(v["p95_speed_cm_s"]["before"]), fmt(v["p95_speed_cm_s"]["after"]),
                     fmt(v["skate_share"]["before"], 3), fmt(v["skate_share"]["after"], 3),
                     fmt(v["added_slide_cm"])])
    return table(["performer", "contact steps", "mean cm/s before", "mean cm/s after",
                  "p95 cm/s before", "p95 cm/s after", "skating share before",
                  "skating share after", "added slide cm"], rows)


def accel_table(ac: dict) -> str:
    rows = [[escape(n), fmt(v["rms_m_s2"], 3), fmt(v["max_m_s2"], 3),
             fmt(v["sign_flip_share"], 3), fmt(v["sign_flips"]), fmt(v["compared"])]
            for n, v in ac.items()]
    return table(["performer", "RMS Δa m/s²", "max |Δa| m/s²", "sign-flip share",
                  "sign flips", "components compared"], rows)


def speed_table(sc: dict) -> str:
    rows = [[escape(n), " ".join(fmt(x, 3) for x in v["per_segment"]), fmt(v["max"], 3),
             fmt(v["mean"], 3)] for n, v in sc.items()]
    return table(["performer", "|new/source − 1| per segment", "max", "mean"], rows)


def residual_table(kr: dict, names: list[str] | None = None) -> str:
    """One row per relation: its event, its pair, its kind, and how well it holds in time
    and on the floor, before and after."""
    b, a = kr["before"], kr["after"]
    pair = names is not None and len(names) >= 3
    kinds = kr.get("kind") or ["offset"] * len(kr["events"])
    kind = any(k != "offset" for k in kinds)
    rows = []
    for j, k in enumerate(kr["events"]):
        head = [str(k)]
        if pair:
            p, q = kr["between"][j]
            head.append(f"{escape(p)}–{escape(q)}")
        if kind:
            head.append(escape(kinds[j]))
        rows.append(head + [fmt(b["time_ms"][j], 1), fmt(a["time_ms"][j], 3),
                            fmt(b["position_cm"][j], 2), fmt(a["position_cm"][j], 4)])
    rows.append(["max"] + [""] * (pair + kind) + [
        fmt(b["max_time_ms"], 1), fmt(a["max_time_ms"], 3),
        fmt(b["max_position_cm"], 2), fmt(a["max_position_cm"], 4)])
    return table(["event"] + (["pair"] if pair else []) + (["kind"] if kind else []) + [
        "time mismatch ms before", "after", "root offset mismatch cm before", "after"],
        rows, total=1)


def sound_section(snd: dict) -> str:
    """The sound (report.json ``sound``, :mod:`kinesync.sound`): per performer its input and
    the stretch of each segment, the music, the mix and how its level was set."""
    parts = ["<h2>Sound</h2><p class='note'>Each performer's sound follows its frames (the "
             f"time map of the edit, the pitch kept: {escape(snd.get('method', ''))}). "
             "Stretch is the segment's output duration over its source duration; the "
             "sound's speed the inverse over its frames outside flights (warned beyond 1 ± "
             f"{fmt(snd.get('warn_stretch'), 2)}); min – max from one source frame to the "
             "next (the ramps at keyframes included).</p>"]
    for name, v in (snd.get("performers") or {}).items():
        rows = []
        for sg in v.get("segments", []):
            runs = ", ".join(f"{a}–{b}" for a, b in sg.get("flight_frames", []))
            rows.append([f"{sg['index']}{' tail' if sg.get('kind') == 'tail' else ''}",
                         f"{sg['frames'][0]}–{sg['frames'][1]}", fmt(sg["stretch"], 3),
                         fmt(sg.get("sound_speed"), 3),
                         f"{fmt(sg['speed_min'], 3)} – {fmt(sg['speed_max'], 3)}",
                         f"✈ frames {runs}: untouched" if runs else ""])
        cover = [f"{what} {fmt(v.get(k), 2)} s" for k, what in (
            ("silent_head_s", "silent at the start"), ("silent_tail_s", "silent at the end"),
            ("cut_head_s", "cut before the take"), ("cut_tail_s", "cut after the take"))
            if (v.get(k) or 0) > 1e-3]
        parts.append(f"<p><b>{escape(name)}</b>: <code>{escape(v.get('source', ''))}</code>, "
                     f"{fmt(v.get('sample_rate'))} Hz, {fmt(v.get('channels'))} channel(s), "
                     f"{fmt(v.get('duration_s'), 2)} s (take {fmt(v.get('take_duration_s'), 2)}"
                     f" s), offset {fmt(v.get('offset_s'), 3)} s, gain "
                     f"{fmt(v.get('gain_db'), 1)} dB{'; ' + ', '.join(cover) if cover else ''}"
                     ".</p>" + table(["segment", "frames", "stretch", "sound's speed",
                                      "speed min – max", "notes"], rows))
    m = snd.get("music")
    if m:
        parts.append(f"<p><b>Music</b>: <code>{escape(m.get('source', ''))}</code>, "
                     f"{fmt(m.get('duration_s'), 2)} s, played unchanged from 0 s under the "
                     f"composed scene ({fmt(m.get('scene_duration_s'), 2)} s).</p>")
    mix = snd.get("mix")
    if mix:
        files = ", ".join(f"<code>{escape(f)}</code>" for f in [
            mix.get("file"), mix.get("before"), mix.get("music"),
            *(mix.get("tracks") or {}).values()] if f)
        parts.append(f"<p>Files: {files}; {fmt(mix.get('sample_rate'))} Hz, "
                     f"{fmt(mix.get('bits'))}-bit. Levels: {escape(mix.get('levels', ''))}: "
                     f"gain {fmt(mix.get('gain_db'), 1)} dB.</p>")
    return "".join(parts)


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def render(rep: Mapping[str, Any], figures: list[tuple[str, str, bytes]]) -> str:
    """The whole page from the report dict and (title, file name, PNG bytes) figures."""
    m = rep.get("metrics", {}) or {}
    parts = [f"<h1>kinesync report</h1><p>scene <code>{escape(rep['scene'])}</code>, preset "
             f"<b>{escape(str(rep['preset']))}</b>, timing policy "
             f"<b>{escape(rep['parameters']['timing']['policy'])}</b>, output "
             f"{fmt(rep['output_fps'], 2)} fps, up axis {escape(rep['up'])}, "
             f"l (eq. 4) = [{', '.join(fmt(x, 3) for x in rep['l'])}] m.</p>"]
    if rep.get("warnings"):
        # a warning about a pair (an overlap) is the pair's, not its first performer's
        items = "".join(f"<li><b>{escape(', '.join(w.get('between') or [w['performer']]))}"
                        f"</b>: {escape(w['message'])}. "
                        f"<span class='note'>{escape(w['hint'])}.</span></li>"
                        for w in rep["warnings"])
        parts.append(f"<div class='warn'><h2>Warnings</h2><ul>{items}</ul></div>")
    kinds = ", ".join(f"{escape(p['name'])}: {escape(p.get('label', p.get('kind', '')))}, "
                      f"{fmt(p['source_fps'], 2)} fps, {fmt(p['frames'])} frames"
                      for p in rep.get("performers", []))
    crowd = len(rep.get("names", [])) > CROWD
    n_ev = len(rep.get("events", []))
    if crowd:
        near = (rep.get("clearance") or {}).get("after") or {}
        near_m = near.get("near_m")
        pairs = near.get("pairs", {})
        came = sum(1 for q in pairs.values() if q.get("min_distance_m") is not None
                   and near_m is not None and q["min_distance_m"] < near_m)
        parts.append(f"<p>A crowd of {len(rep['names'])} performers, {n_ev} events; "
                     f"{came} pairs came within {fmt(near_m, 2)} m of each other "
                     f"({len(pairs)} pairs measured, the others never came that near: "
                     "report.json, key clearance). Each performer's tables fold: click to "
                     "open.</p>" + fold(f"Performers ({len(rep['names'])})",
                                        f"<p>{kinds}.</p>"))
        parts.append("<h2>Timing of each performer</h2><p class='note'>Its own segments "
                     "between its events (the scene's segments, Table 2 over all "
                     "performers, are in report.json, key segments).</p>"
                     + own_timing_tables(rep))
        parts.append("<h2>Events</h2>" + fold(f"{n_ev} events", events_table(rep)))
    else:
        parts.append(f"<p>Performers — {kinds}.</p>")
        parts.append("<h2>Keyframe timing (paper Table 2)</h2>" + timing_table(rep))
        parts.append("<h2>Events</h2>" + events_table(rep))
    ct = contacts_table(rep)
    if ct:
        parts.append("<h2>Contacts</h2><p class='note'>The distance of each contact's two "
                     "joints on the floor (the vertical stays as captured); after the edit it "
                     "is the contact's gap.</p>" + ct)
    tm = rep["parameters"]["timing"]
    air = (f"A segment is airborne (✈, its speed kept, eq. 3) when both feet of the performer "
           f"stay more than {fmt(tm['airborne_height'], 2)} m above its floor for at least "
           f"{fmt(tm.get('min_flight_s', 0.0), 3)} s ([timing] airborne_height, min_flight_s); "
           "the source frames that did it are listed.")
    ignored = [f"{escape(p['name'])}: frames "
               + ", ".join(f"{a}–{b}" for a, b in p["ignored_lifts"])
               for p in rep["performers"] if p.get("ignored_lifts")]
    if ignored:
        air += (" Shorter lifts, taken for marker blips and not as flights: "
                + "; ".join(ignored) + ".")
    parts.append(f"<p class='note'>{air}</p>")
    if m.get("relative_error_cm"):
        parts.append("<h2>Relative position error (paper Table 3)</h2>"
                     "<p class='note'>Mean over each segment of the distance between the "
                     "composed relative root position and the together-captured one "
                     "(eq. 15–17), cm.</p>" + error_table(m["relative_error_cm"]))
    def folded(what: str, inner: str) -> str:   # a crowd's per-performer table folds
        return fold(what, inner) if crowd else inner

    if m.get("relation_residual"):
        n_rel = len(m["relation_residual"].get("events", []))
        parts.append("<h2>Relation residual</h2>"
                     + folded(f"{n_rel} relations",
                              residual_table(m["relation_residual"], rep.get("names"))))
    if m.get("foot_skate"):
        parts.append("<h2>Foot skate</h2><p class='note'>Contact: foot below the contact "
                     "height and slower than the contact speed before the edit; speeds of the "
                     "contact foot in output time; formulas in <code>kinesync.metrics</code>."
                     "</p>" + folded("per performer", skate_table(m["foot_skate"])))
    if m.get("acceleration_change"):
        parts.append("<h2>Root acceleration change (paper Fig. 6)</h2>"
                     + folded("per performer", accel_table(m["acceleration_change"])))
    if m.get("speed_change"):
        parts.append("<h2>Playback speed change</h2>"
                     + folded("per performer", speed_table(m["speed_change"])))
    if rep.get("sound"):
        parts.append(sound_section(rep["sound"]))
    from .plots import LOWPASS_TEXT

    for title, fname, png in figures:
        note = ""
        if fname.startswith("performer_"):
            note = ("Before (grey) is this performer at its original timing, turned as fitted "
                    "when the orientation fit turned it (the frame of the foot-skate and "
                    f"acceleration metrics); accelerations are {LOWPASS_TEXT}. ")
        elif fname == layout.CLEARANCE_PNG:
            note = ("The smallest distance between two performers' bodies (capsules on the "
                    "bones: docs/method.md, Clearance) at each output instant; below zero "
                    "they overlap. Per segment in report.json, key clearance. ")
        elif fname == layout.SCENE_PNG and crowd:
            note = ("Every performer's root path after the edit, its name at its start; "
                    "dots: where the relations of an event put two performers; red "
                    "crosses: overlaps deeper than warn_depth (the warnings). ")
        elif fname == layout.SCENE_PNG:
            note = ("Before (dashed) is the unedited composition: original timing and "
                    "placement, aligned by eq. 4, as in the viewer and the Table 3 error. ")
        parts.append(f"<h2>{escape(title)}</h2><p class='note'>{escape(note)}Also saved as "
                     f"<code>{escape(fname)}</code></p>"
                     f"<img alt='{escape(title)}' src='{data_uri(png)}'>")
    body = "\n".join(parts)
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<title>kinesync report</title><style>{CSS}</style></head><body>\n{body}\n"
            "</body></html>\n")
