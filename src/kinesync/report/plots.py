"""Report figures (paper Fig. 6 and the composed scene), matplotlib with the Agg backend.

Curves are drawn from the Result (roots, feet, edits); they carry no printed numbers. Long
takes are thinned to at most :data:`MAX_POINTS` points per line so a figure takes well under
a second.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..geometry import ground_axes
from ..metrics import CONTACT_HEIGHT, accelerations, contact_steps  # noqa: E402
from ..style import performer_colour

if TYPE_CHECKING:
    from ..result import PerformerResult, Result

MAX_POINTS = 1500
DPI = 90
_AXN = "xyz"
C_BEFORE = "#999999"
#: Lines that are no performer (feet, the bottom of a mesh): dark grey, one dash pattern
#: each, so that colour means a performer only (kinesync.style.PERFORMER_COLOURS).
C_PART = "#404040"
PART_STYLES = ("-", "--", "-.", ":")


def _thin(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def _margins(fig: plt.Figure, *, left: float = 0.75, right: float = 0.2, top: float = 0.75,
             bottom: float = 0.55, hspace: float = 0.32, wspace: float = 0.2) -> None:
    """Fixed margins in inches (left, right, top, bottom; the gaps between axes as
    matplotlib's fractions of an axis): what constrained layout would give the report's
    grids of plots, without its cost (about half of a performer figure's time; a crowd's
    report draws ten)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, top=1.0 - top / h,
                        bottom=bottom / h, hspace=hspace, wspace=wspace)


def _vertical_lines(ax: Any, xs: Any, **style: Any) -> None:
    """A vertical line across the axes at each ``xs`` (data), as one collection: ``axvline``
    makes an artist each (a crowd's clearance figure: events on each of a dozen plots).
    The lines leave the axes' limits alone (the curves set them)."""
    from matplotlib.collections import LineCollection

    x = np.asarray(xs, dtype=float).ravel()
    if not x.size:
        return
    seg = np.stack([np.column_stack([x, np.zeros_like(x)]),
                    np.column_stack([x, np.ones_like(x)])], axis=1)
    kw = {"colors": style.pop("color", "k"), "linewidths": style.pop("lw", 1.0),
          "linestyles": style.pop("ls", "-"), **style}
    ax.add_collection(LineCollection(list(seg), transform=ax.get_xaxis_transform(), **kw),
                      autolim=False)


def _png(fig: plt.Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    return buf.getvalue()



#: The report's acceleration plots: both tracks resampled every 1/RESAMPLE_HZ s of output
#: time, then low-pass filtered (raw second differences of 120 fps mocap are ±100-200 m/s²
#: of marker noise, in which before and after cannot be told apart).
LOWPASS_HZ = 4.0
RESAMPLE_HZ = 120.0
LOWPASS_TEXT = (f"low-pass filtered: 4th-order Butterworth at {LOWPASS_HZ:g} Hz, run forward "
                f"and backward (zero phase), on the root resampled at {RESAMPLE_HZ:g} Hz; "
                "the metrics use the raw values")


def lowpass_acceleration(root: np.ndarray, times: np.ndarray, cutoff_hz: float = LOWPASS_HZ,
                         rate: float = RESAMPLE_HZ) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration of a root track (N, 3) sampled at increasing ``times`` (output time,
    any spacing): resampled on a uniform grid at ``rate``, low-pass filtered (Butterworth,
    order 4, zero phase, scipy.signal) and differenced twice. Returns the grid (M,) and the
    acceleration (M, 3), NaN at both ends."""
    from scipy.signal import butter, filtfilt

    tu = np.arange(times[0], times[-1] + 0.5 / rate, 1.0 / rate)
    x = np.column_stack([np.interp(tu, times, root[:, j]) for j in range(root.shape[1])])
    b, a = butter(4, min(cutoff_hz / (0.5 * rate), 0.99))
    if len(tu) > 3 * max(len(a), len(b)):
        x = filtfilt(b, a, x, axis=0)
    return tu, accelerations(x, tu)


def performer_tracks(result: Result, i: int) -> dict:
    """What the per-performer figure draws: the root per source frame ``before`` and
    ``after`` with their output times. "Before" is the take at its original timing in the
    frame the naturalness metrics use: turned as fitted when the orientation fit turned it
    (a rigid turn changes no speed; without it the before of a turned performer lies
    elsewhere and looks mirrored)."""
    p = result.performers[i]
    t = p.take
    label = "before (original timing)"
    if p.baseline is not None:
        fit = result.orientation.get(t.name)
        yaw = fit.yaw_deg if fit is not None else 0.0
        label = f"before (original timing, turned {yaw:+.1f}° as fitted)"
    return {"before": t.root + p.unedited.displacement, "after": t.root + p.after.displacement,
            "before_times": p.unedited.frame_times, "after_times": p.after.frame_times,
            "before_label": label}


def performer_figure(result: Result, i: int) -> bytes:
    """Fig. 6 for performer i: path on the ground plane, what the edit moved the root by,
    low-pass filtered acceleration, foot height (with the airborne and contact thresholds)
    and contact-foot speed, each before and after the edit. Returns PNG bytes."""
    p: PerformerResult = result.performers[i]
    t = p.take
    up = t.up
    g = ground_axes(up)
    n = t.n_frames
    th = _thin(n)
    kf = t.keyframes
    tracks = performer_tracks(result, i)
    root_b, root_a = tracks["before"], tracks["after"]
    tb, ta = tracks["before_times"], tracks["after_times"]
    c_after = performer_colour(i)
    fig, axes = plt.subplots(3, 2, figsize=(12, 11))
    _margins(fig)
    fig.suptitle(f"performer {t.name} ({t.label}): {tracks['before_label']} in grey, "
                 "after the edit in colour")

    ax = axes[0, 0]
    ax.plot(root_b[th, g[0]], root_b[th, g[1]], color=C_BEFORE, lw=1.2, label="before")
    ax.plot(root_a[th, g[0]], root_a[th, g[1]], color=c_after, lw=1.2, label="after")
    ax.scatter(root_b[kf, g[0]], root_b[kf, g[1]], color=C_BEFORE, marker="o", s=18, zorder=3)
    ax.scatter(root_a[kf, g[0]], root_a[kf, g[1]], color=c_after, marker="o", s=22, zorder=3,
               label="keyframes")
    for k, f in enumerate(kf):
        ax.annotate(_event_number(t, k), (root_a[f, g[0]], root_a[f, g[1]]), fontsize=8,
                    xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXN[g[0]]} (m)")
    ax.set_ylabel(f"{_AXN[g[1]]} (m)")
    ax.set_title("root path on the ground plane")
    ax.legend(fontsize=8)

    ax = axes[0, 1]
    moved = root_a - root_b                  # per source frame: what the path edit added
    for j, style in zip(g, ("-", "--"), strict=True):
        ax.plot(ta[th], moved[th, j] * 100.0, color=c_after, ls=style, lw=1.2,
                label=f"{_AXN[j]}")
    ax.axhline(0, color="k", lw=0.5)
    _vertical_lines(ax, ta[kf], color=c_after, lw=0.5, alpha=0.5)
    ax.set_xlabel("output time (s)")
    ax.set_ylabel("cm")
    ax.set_title("what the edit moved the root by (after − before)")
    ax.legend(fontsize=8, ncol=2)

    tub, acc_b = lowpass_acceleration(root_b, tb)
    tua, acc_a = lowpass_acceleration(root_a, ta)
    for col, j in enumerate(g):
        ax = axes[1, col]
        ax.plot(tub, acc_b[:, j], color=C_BEFORE, lw=1.0, label="before")
        ax.plot(tua, acc_a[:, j], color=c_after, lw=1.0, label="after")
        ax.axhline(0, color="k", lw=0.5)
        _vertical_lines(ax, ta[kf], color=c_after, lw=0.5, alpha=0.5)
        ax.set_xlabel("output time (s)")
        ax.set_ylabel("m/s²")
        ax.set_title(f"root acceleration, {_AXN[j]} (low-pass {LOWPASS_HZ:g} Hz)")
        ax.legend(fontsize=8)

    ax_h, ax_v = axes[2, 0], axes[2, 1]
    air = result.scene.timing.airborne_height
    if t.feet is not None:
        h = t.feet[:, :, up] - p.floor
        for f, name in enumerate(t.foot_names):
            ax_h.plot(ta[th], h[th, f], lw=0.9, color=C_PART,
                      ls=PART_STYLES[f % len(PART_STYLES)], label=name)
        ax_h.axhline(air, color="r", lw=1, ls="--", label=f"airborne threshold ({air:g} m)")
        ax_h.axhline(CONTACT_HEIGHT, color="g", lw=0.8, ls=":", label="contact height")
        if p.flight.any():
            ax_h.fill_between(ta, 0, 1, where=p.flight, color="r", alpha=0.12,
                              transform=ax_h.get_xaxis_transform(), label="airborne frames")
        contact = contact_steps(t.feet, t.fps, p.floor, up)
        mid_b = 0.5 * (tb[1:] + tb[:-1])
        mid_a = 0.5 * (ta[1:] + ta[:-1])
        for edit, mid, color, label in ((p.unedited, mid_b, C_BEFORE, "before"),
                                        (p.after, mid_a, c_after, "after")):
            moved = t.feet + edit.displacement[:, None, :]
            v = np.linalg.norm(np.diff(moved, axis=0)[:, :, g], axis=-1)
            v = v / np.diff(edit.frame_times)[:, None] * 100.0
            v = np.where(contact, v, np.nan)
            tt = _thin(len(mid))
            for f in range(v.shape[1]):
                ax_v.plot(mid[tt], v[tt, f], ".", ms=2, color=color,
                          label=label if f == 0 else None)
        ax_v.set_xlabel("output time (s)")
        ax_v.set_ylabel("cm/s")
        ax_v.set_title("horizontal foot speed during contact")
        ax_v.legend(fontsize=8, markerscale=4)
    else:
        ax_h.plot(ta[th], t.bottom[th] - p.floor, lw=0.9, color=C_PART,
                  label="bottom of the mesh")
        ax_h.axhline(air, color="r", lw=1, ls="--", label=f"airborne threshold ({air:g} m)")
        ax_v.text(0.5, 0.5, "no feet (mesh performer)", ha="center", va="center",
                  transform=ax_v.transAxes)
        ax_v.set_axis_off()
    ax_h.set_xlabel("output time (s, after)")
    ax_h.set_ylabel("m above the floor")
    ax_h.set_title("foot height")
    ax_h.legend(fontsize=8)
    return _png(fig)


def scene_figure(result: Result) -> bytes:
    """The composed scene from above: every performer's root path before (thin, dashed) and
    after, keyframe positions, and the desired relation L_k drawn as an arrow from A's
    edited keyframe root. Returns PNG bytes."""

    if len(result.performers) > CROWD:
        return crowd_figure(result)
    up = result.scene.up
    g = ground_axes(up)
    fig, ax = plt.subplots(figsize=(9, 8), constrained_layout=True)
    for i, p in enumerate(result.performers):
        t = p.take
        c = performer_colour(i)
        th = _thin(t.n_frames)
        rb = t.root + p.before.displacement
        ra = p.edited_root
        ax.plot(rb[th, g[0]], rb[th, g[1]], color=c, lw=0.8, ls="--", alpha=0.6,
                label=f"{t.name} before")
        ax.plot(ra[th, g[0]], ra[th, g[1]], color=c, lw=1.5, label=f"{t.name} after")
        kf = t.keyframes
        ax.scatter(ra[kf, g[0]], ra[kf, g[1]], color=c, s=25, zorder=3)
        for k, f in enumerate(kf):
            ax.annotate(_event_number(t, k), (ra[f, g[0]], ra[f, g[1]]), fontsize=8, color=c,
                        xytext=(3, 3), textcoords="offset points")
    if len(result.performers) >= 2:
        events = result.scene.all_events
        for r in result.relations:
            pa = result.performers[r.p]
            src = pa.edited_root[events[r.event].frame(pa.name)]
            off = np.asarray(r.offset, dtype=float)
            ax.annotate("", xy=(src[g[0]] + off[g[0]], src[g[1]] + off[g[1]]),
                        xytext=(src[g[0]], src[g[1]]),
                        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.0})
        ax.plot([], [], color="k", lw=1, label="desired relations L_k")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXN[g[0]]} (m)")
    ax.set_ylabel(f"{_AXN[g[1]]} (m)")
    ax.set_title("composed scene from above (numbers: keyframes)")
    ax.legend(fontsize=8)
    return _png(fig)


#: Past this many performers the scene figure is a crowd's (:func:`crowd_figure`) and the
#: report draws the figures of some performers only (:func:`figure_performers`).
CROWD = 10
#: The most pairs the clearance figure draws (the deepest overlaps first).
CLEARANCE_PAIRS = 12


def crowd_figure(result: Result) -> bytes:
    """A crowd from above: every performer's root path after the edit (thin, in its
    colour, its name at its start), a dot where an event's relations put two performers
    (the midpoint of their roots) and a red cross at each overlap deeper than ``[clearance]
    warn_depth`` (the deepest instant of each segment of a pair that overlaps there).
    Returns PNG bytes."""
    up = result.scene.up
    g = ground_axes(up)
    fig, ax = plt.subplots(figsize=(11, 10), constrained_layout=True)
    for i, p in enumerate(result.performers):
        ra = p.edited_root[_thin(p.take.n_frames)]
        c = performer_colour(i)
        ax.plot(ra[:, g[0]], ra[:, g[1]], color=c, lw=0.9)
        ax.annotate(p.take.name, (ra[0, g[0]], ra[0, g[1]]), fontsize=6, color=c)
    events = result.scene.all_events
    meet = []
    for r in result.relations:
        pa, pb = result.performers[r.p], result.performers[r.q]
        ev = events[r.event]
        meet.append(0.5 * (pa.edited_root[ev.frame(pa.take.name)]
                           + pb.edited_root[ev.frame(pb.take.name)]))
    if meet:
        m = np.array(meet)
        ax.scatter(m[:, g[0]], m[:, g[1]], s=6, color="k", zorder=3,
                   label=f"{len(meet)} relations of events")
    measured: dict[str, Any] = result.clearance or {}
    warn = result.scene.clearance.warn_depth
    idx = {n: i for i, n in enumerate(result.names)}
    tl = result.timeline("after")
    cross = []
    for pair in (measured.get("after") or {}).get("pairs", {}).values():
        for sg in pair["segments"]:
            if sg["max_depth_m"] > warn and "min_frame" in sg:
                f = min(int(sg["min_frame"]), len(tl.times) - 1)
                ra, rb = (tl.roots[idx[n]][f] for n in pair["between"])
                if np.isfinite(ra).all() and np.isfinite(rb).all():
                    cross.append(0.5 * (ra + rb))
    if cross:
        x = np.array(cross)
        ax.scatter(x[:, g[0]], x[:, g[1]], marker="x", s=30, color="#d62728", zorder=4,
                   label=f"{len(cross)} overlaps deeper than {warn * 100:g} cm")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXN[g[0]]} (m)")
    ax.set_ylabel(f"{_AXN[g[1]]} (m)")
    ax.set_title(f"a crowd of {len(result.performers)} from above: paths after the edit")
    if meet or cross:
        ax.legend(fontsize=8, loc="upper right")
    return _png(fig)


def figure_performers(result: Result, warnings: Sequence[Mapping[str, Any]] | None = None
                      ) -> list[int]:
    """The performers whose own figure the report draws: every one, or for a crowd
    (:data:`CROWD`) the first :data:`CROWD` of those the warnings name, then the others in
    scene order."""
    n = len(result.performers)
    if n <= CROWD:
        return list(range(n))
    idx = {p.take.name: i for i, p in enumerate(result.performers)}
    first = []
    for w in warnings or []:
        for name in w.get("between") or [w.get("performer")]:
            if name in idx and idx[name] not in first:
                first.append(idx[name])
    rest = [i for i in range(n) if i not in first]
    return sorted((first + rest)[:CROWD])


def clearance_pairs(result: Result) -> list[str]:
    """The pairs the clearance figure draws: every pair that came near, or past
    :data:`CLEARANCE_PAIRS` the deepest overlaps (then the closest approaches)."""
    pairs = (result.clearance or {}).get("after", {}).get("pairs", {})
    if len(pairs) <= CLEARANCE_PAIRS:
        return list(pairs)
    order = sorted(pairs, key=lambda k: (-pairs[k]["max_depth_m"],
                                         pairs[k]["min_distance_m"]
                                         if pairs[k]["min_distance_m"] is not None
                                         else np.inf))
    keep = set(order[:CLEARANCE_PAIRS])
    return [k for k in pairs if k in keep]


def clearance_figure(result: Result) -> bytes | None:
    """Clearance over time per pair of performers (method/clearance.py): the smallest
    distance of their bodies (after; before dashed grey) and of their torsos, the overlap band
    below zero, the instants deeper than ``[clearance] warn_depth`` shaded, keyframes as
    vertical lines. None without a clearance measure."""
    c = result.clearance
    if not c or not c["after"]["pairs"]:
        return None
    pairs = [(k, c["after"]["pairs"][k]) for k in clearance_pairs(result)]
    warn = result.scene.clearance.warn_depth
    fig, axes = plt.subplots(len(pairs), 1, figsize=(10, 2.6 * len(pairs) + 0.6),
                             squeeze=False)
    _margins(fig, top=0.35, hspace=0.45)

    def arr(v: list) -> np.ndarray:
        return np.array([np.nan if x is None else x for x in v], dtype=float)

    for ax, (key, pair) in zip(axes[:, 0], pairs, strict=True):
        d = arr(pair["distance_m"])
        dt = arr(pair["torso_distance_m"])
        t = np.arange(len(d)) * c["after"].get("stride", 1) / c["after"]["fps"]
        th = _thin(len(d))
        before = c["before"]["pairs"].get(key)
        if before is not None:
            db = arr(before["distance_m"])
            tb = np.arange(len(db)) * c["before"].get("stride", 1) / c["before"]["fps"]
            ax.plot(tb[_thin(len(db))], db[_thin(len(db))], color=C_BEFORE, lw=0.8, ls="--",
                    label="bodies, before")
        ax.plot(t[th], d[th], color="k", lw=1.3, label="bodies, after")
        ax.plot(t[th], dt[th], color="#1f77b4", lw=1.0, label="torsos, after")
        ax.axhspan(min(-0.05, float(np.nanmin(d)) if np.isfinite(d).any() else 0.0) - 0.02,
                   0.0, color="#d62728", alpha=0.08, lw=0, label="overlap")
        deep = np.nan_to_num(-d, nan=0.0) > warn
        for a, b in _flag_spans(deep):
            ax.axvspan(t[a], t[b] + c["after"].get("stride", 1) / c["after"]["fps"],
                       color="#d62728", alpha=0.35, lw=0)
        ax.axhline(0.0, color="#d62728", lw=0.8)
        _vertical_lines(ax, _pair_event_times(result, pair["between"]), color="#888888",
                        lw=0.6, ls=":")
        ax.set_title(f"{pair['between'][0]} and {pair['between'][1]}: clearance (shaded: "
                     f"overlap deeper than {warn * 100:g} cm; dotted: their events)",
                     fontsize=9)
        ax.set_ylabel("clearance (m)")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("output time (s)")
    return _png(fig)


def _pair_event_times(result: Result, between: Sequence[str]) -> np.ndarray:
    """The output times of the events either performer of a pair plays (in a crowd, a
    pair's own few of the scene's many; with shared keyframes, every one)."""
    pair = set(between)
    times = np.asarray(result.timing.event_times, dtype=float)
    own = [k for k, e in enumerate(result.scene.all_events) if pair & set(e.names)]
    return times[own] if len(times) == len(result.scene.all_events) else times


def _event_number(take: Any, k: int) -> str:
    """The number (1-based, as in the report) of the event at knot ``k`` of a take."""
    ev = getattr(take, "event_of", None)
    return str(int(ev[k]) + 1 if ev is not None and k < len(ev) else k + 1)


def _flag_spans(flags: np.ndarray) -> list[list[int]]:
    from ..method.clearance import runs

    return runs(flags)
