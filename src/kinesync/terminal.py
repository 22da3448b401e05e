"""What the terminal prints of a composition that stays readable for a crowd: past
:data:`kinesync.report.html.CROWD` performers, Table 2 is one row per performer (its own
segments between its events, the most changed first), the heights and turns are one line
each, and warnings of one kind are one warning (:func:`grouped_warnings`, for any scene).
Every number folded here is in report.json and report.html; the lines say so.

Plain functions over report.json's dict (:func:`kinesync.cli.print_summary` prints them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rich.table import Table

__all__ = ["CROWD_ROWS", "GROUP_FROM", "crowd_lines", "crowd_timing_table", "grouped_warnings",
           "is_crowd"]

#: Rows of a crowd's Table 2: the performers whose speed changed most.
CROWD_ROWS = 12
#: Warnings of one kind (``code``) from this many on are one warning.
GROUP_FROM = 3
#: Performers a folded line names (the most telling first), then "and k more".
NAMED = 4


def is_crowd(report: Mapping[str, Any]) -> bool:
    """Whether the terminal folds ``report`` (more performers than report.html's crowd)."""
    from .report.html import CROWD

    return len(report.get("names", ())) > CROWD


def _own_segments(report: Mapping[str, Any], name: str) -> list[dict[str, Any]]:
    """The performer's segments between its own events (``performers[].timing``), else the
    scene's segments it plays in."""
    for p in report.get("performers", []):
        if p.get("name") == name and (p.get("timing") or {}).get("segments"):
            return list(p["timing"]["segments"])
    return [s["performers"][name] for s in report.get("segments", [])
            if name in s.get("performers", {})]


def _change(seg: Sequence[Mapping[str, Any]]) -> float:
    return max((abs(float(s["speed"]) - 1.0) for s in seg), default=0.0)


def crowd_timing_table(report: Mapping[str, Any], rows: int = CROWD_ROWS
                       ) -> tuple[Table, str | None]:
    """A crowd's Table 2: per performer its own segments' rates and speeds (between its
    events), the :data:`CROWD_ROWS` whose speed changed most, in scene order; and the line
    that says what the table leaves out (None when every performer is in it)."""
    names = list(report["names"])
    own = {n: _own_segments(report, n) for n in names}
    source = {p.get("name"): p.get("source_fps") for p in report.get("performers", [])}
    ranked = sorted(names, key=lambda n: -_change(own[n]))
    shown = set(ranked[:rows])
    t = Table(title="Keyframe timing (paper Table 2), each performer between its events"
              + (f": the {len(shown)} of {len(names)} changed most" if len(shown) < len(names)
                 else ""), title_justify="left")
    for c, just in (("performer", "left"), ("segments", "right"), ("fps", "right"),
                    ("× per segment", "left"), ("✈", "center")):
        t.add_column(c, justify=just, no_wrap=c != "× per segment")  # type: ignore[arg-type]
    for n in names:
        if n not in shown:
            continue
        seg = own[n]
        src = source.get(n)
        fps = [float(s["fps"]) for s in seg]
        rate = ((f"{src:.4g}→" if src else "") + f"{min(fps):.4g}"
                + (f"–{max(fps):.4g}" if f"{max(fps):.4g}" != f"{min(fps):.4g}" else "")
                if fps else "–")
        t.add_row(n, str(len(seg)), rate, " ".join(f"{float(s['speed']):.3f}" for s in seg),
                  str(sum(bool(s.get("airborne")) for s in seg) or ""))
    rest = [n for n in names if n not in shown]
    if not rest:
        return t, None
    speeds = [float(s["speed"]) for n in rest for s in own[n]]
    within = (f", speeds {min(speeds):.3f}–{max(speeds):.3f}×" if speeds else "")
    return t, (f"… and {len(rest)} more performers{within}; every performer's segments: "
               "report.json (performers[].timing), report.html")


def _listed(parts: Sequence[str], total: int) -> str:
    more = total - len(parts)
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def crowd_lines(report: Mapping[str, Any]) -> list[str]:
    """A crowd's standing heights and fitted turns, a line each (the per-performer lines of
    a small scene would be one per performer)."""
    out = []
    hs = {p["name"]: float(p["height_m"]) for p in report.get("performers", [])
          if isinstance(p.get("height_m"), int | float)}
    if hs:
        lo, hi = min(hs, key=hs.__getitem__), max(hs, key=hs.__getitem__)
        out.append(f"standing heights of {len(hs)} performers: {hs[lo]:.2f} m ({lo}) to "
                   f"{hs[hi]:.2f} m ({hi})")
    turns = {n: round(float(o["yaw_deg"]), 1) + 0.0
             for n, o in (report.get("orientation") or {}).items()}
    if turns:
        big = sorted(turns, key=lambda n: -abs(turns[n]))[:NAMED]
        out.append(f"orientation: {len(turns)} of {len(report['names'])} performers turned to "
                   f"fit the relations, {min(turns.values()):+.1f}° to "
                   f"{max(turns.values()):+.1f}° (the largest: "
                   + _listed([f"{n} {turns[n]:+.1f}°" for n in big], len(turns))
                   + "); each turn: report.json (orientation)")
    return out


def grouped_warnings(warnings: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The warnings with those of one kind (``code``), from :data:`GROUP_FROM` of them on,
    made one: it names how many, the most telling performers first, and says that each is
    in report.json; in the place of the kind's first warning. Others are kept as they are."""
    by_code: dict[str, list[Mapping[str, Any]]] = {}
    for w in warnings:
        if w.get("code"):
            by_code.setdefault(str(w["code"]), []).append(w)
    out: list[dict[str, Any]] = []
    done: set[str] = set()
    for w in warnings:
        code = str(w.get("code") or "")
        group = by_code.get(code, [])
        if len(group) < GROUP_FROM:
            out.append(dict(w))
        elif code not in done:
            done.add(code)
            out.append(_group(code, group))
    return out


def _who(w: Mapping[str, Any]) -> str:
    between = w.get("between")
    if isinstance(between, list | tuple) and len(between) == 2:
        return f"{between[0]}–{between[1]}"
    return str(w.get("performer") or "the scene")


def _group(code: str, group: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    n = len(group)
    tail = "; each one: report.json (warnings)"
    if code == "turn_loose":
        top = sorted(group, key=lambda w: -float(w.get("uncertainty_m") or 0.0))[:NAMED]
        named = [f"{_who(w)} ±{float(w.get('uncertainty_deg') or 0.0):.0f}° (up to "
                 f"{100 * float(w.get('uncertainty_m') or 0.0):.0f} cm)" for w in top]
        return {"code": code, "count": n,
                "message": f"the turns of {n} performers are loosely determined by their "
                           "keyframes: " + _listed(named, n),
                "hint": "add keyframes farther apart in space, or, if the takes were not "
                        "turned, set [placement] orient = false (and each one's "
                        "place.yaw_deg)" + tail}
    if code == "turn_bound":
        top = sorted(group, key=lambda w: -abs(float(w.get("fitted_yaw_deg") or 0.0)))[:NAMED]
        bound = group[0].get("max_turn_deg")
        limit = f" = {bound:g}" if isinstance(bound, int | float) else ""
        named = [f"{_who(w)} {float(w.get('fitted_yaw_deg') or 0.0):+.1f}°" for w in top]
        return {"code": code, "count": n,
                "message": f"the relations ask {n} performers for a turn beyond [placement] "
                           f"max_turn_deg{limit}: {_listed(named, n)}; each was turned to "
                           "the bound",
                "hint": "where a take faces another way in its capture, set its "
                        "place.yaw_deg (each warning gives a value); else the keyframes or "
                        "relations disagree, or keep the placed orientations with "
                        "[placement] orient = false" + tail}
    first = group[0]
    who = _listed([_who(w) for w in group[:NAMED]], n)
    return {"code": code, "count": n,
            "message": f"{n} warnings of one kind ({code}), for {who}; the first: "
                       f"{first.get('message', '')}",
            "hint": f"{first.get('hint', '')}{tail}"}
