"""Naturalness metrics of a composition (spec §2.5 "naturalness"), pure functions of a Result.

Every function reads only the :class:`~kinesync.result.Result` (source roots and feet, the
``before`` and ``after`` edits, the timing) and returns plain JSON-ready dicts (floats,
lists, ``None`` for "not defined"), so :func:`kinesync.evaluate.measure` puts
them into ``report.json``. Everything is vectorised numpy. Notation: source frame i of a
performer plays at output time ``t(i)`` (``Edit.frame_times``) with ground-plane
displacement ``D(i)`` (``Edit.displacement``); ``|v|_h`` is the length of v on the ground
plane (the up component dropped). "before" is the unedited composition (original timing,
eq. 4's constant translation), "after" the edited one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .result import PerformerResult, Result

from .geometry import ground_axes
from .method.contacts import CONTACT_HEIGHT, CONTACT_SPEED, contact_steps

#: A contact foot moving faster than this (m/s) in output time skates.
SKATE_SPEED = 0.05
#: Acceleration components below this (m/s²) before *and* after are not compared for sign.
ACCEL_MIN = 0.05


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _hnorm(v: np.ndarray, up: int) -> np.ndarray:
    """Length on the ground plane of vectors (..., 3)."""
    return np.linalg.norm(v[..., ground_axes(up)], axis=-1)


def _mean_cm(speed_m_s: np.ndarray) -> float | None:
    return float(np.mean(speed_m_s) * 100.0) if speed_m_s.size else None


def _stats(speed_m_s: np.ndarray) -> dict[str, float | None]:
    if speed_m_s.size == 0:
        return {"mean": None, "p95": None}
    return {"mean": _mean_cm(speed_m_s),
            "p95": float(np.percentile(speed_m_s, 95.0) * 100.0)}


def _foot_speeds(feet: np.ndarray, edit: Any, up: int) -> np.ndarray:
    """(N-1, F) horizontal foot speed in output time, m/s: the foot moves with the root,
    ``p'(i) = p(i) + D(i)``, and step i lasts ``t(i+1) - t(i)``."""
    moved = feet + edit.displacement[:, None, :]
    dt = np.diff(edit.frame_times)
    return _hnorm(np.diff(moved, axis=0), up) / dt[:, None]


def _performer_skate(p: PerformerResult) -> dict[str, Any]:
    t = p.take
    up = t.up
    feet = t.feet
    assert feet is not None, "foot skate needs feet"
    contact = contact_steps(feet, t.fps, p.floor, up)
    before = _foot_speeds(feet, p.unedited, up)
    after = _foot_speeds(feet, p.after, up)
    slide = _hnorm(np.diff(p.after.displacement - p.unedited.displacement, axis=0), up)  # (N-1,)
    n_contact = int(contact.sum())
    out: dict[str, Any] = {
        "feet": list(t.foot_names),
        "contact_steps": n_contact,
        "steps": int(contact.size),
        "mean_speed_cm_s": {}, "p95_speed_cm_s": {}, "skate_share": {},
        "added_slide_cm": float((slide[:, None] * contact).sum() * 100.0),
        "per_foot": {},
    }
    for which, v in (("before", before), ("after", after)):
        s = _stats(v[contact])
        out["mean_speed_cm_s"][which] = s["mean"]
        out["p95_speed_cm_s"][which] = s["p95"]
        out["skate_share"][which] = (float((v[contact] > SKATE_SPEED).mean())
                                     if n_contact else None)
    for f, name in enumerate(t.foot_names):
        c = contact[:, f]
        out["per_foot"][name] = {
            "contact_steps": int(c.sum()),
            "mean_speed_cm_s": {"before": _mean_cm(before[c, f]),   # the mean alone
                                "after": _mean_cm(after[c, f])},       # (no p95 here)
            "added_slide_cm": float(slide[c].sum() * 100.0),
        }
    out["thresholds"] = {"contact_height_m": CONTACT_HEIGHT, "contact_speed_m_s": CONTACT_SPEED,
                         "skate_speed_m_s": SKATE_SPEED}
    return out


def foot_skate(result: Result) -> dict[str, Any]:
    """Foot skate per performer with feet (skeleton performers), before and after the edit.

    A foot f is **in contact** over the source step i -> i+1 when it is *low and slow before
    the edit*: ``h_f(i) < h_c`` and ``h_f(i+1) < h_c`` with ``h_f = p_f[up] - floor`` (the
    performer's floor, ``PerformerResult.floor``) and ``|p_f(i+1) - p_f(i)|_h · x_P < v_c``
    (x_P the source rate); h_c = 5 cm (:data:`CONTACT_HEIGHT`), v_c = 0.2 m/s
    (:data:`CONTACT_SPEED`). The foot moves rigidly with the root, so after an edit
    ``p'_f(i) = p_f(i) + D(i)`` and its speed in output time is

        ``v_f(i) = |p'_f(i+1) - p'_f(i)|_h / (t(i+1) - t(i))``   (m/s; reported in cm/s).

    Reported per performer, over all contact steps of all feet: ``mean_speed_cm_s`` and
    ``p95_speed_cm_s`` (mean and 95th percentile of v_f) before and after; ``skate_share``,
    the share of contact steps with ``v_f > v_s``, v_s = 5 cm/s (:data:`SKATE_SPEED`);
    ``added_slide_cm``, the slide the edit adds: ``Σ_f Σ_{contact steps} |ΔD_after(i) −
    ΔD_before(i)|_h`` with ``ΔD(i) = D(i+1) − D(i)`` (ΔD_before = 0: eq. 4 is a constant),
    i.e. how far the root edit dragged planted feet; plus the same per foot.

    Thresholds follow the usual rule of the field (footskate: Kovar, Schreiner and Gleicher
    2002): a foot within a few centimetres of the floor counts as on the ground and its
    horizontal motion then is skating; motion-synthesis evaluations gate the foot speed by
    height (e.g. a ``2 − 2^{h/H}`` weight, Zhang et al. 2018; a 5 cm height gate in the
    diffusion-model literature — not re-checked against those papers here). We take a 5 cm
    height, add a speed test (v_c) so that a foot lifting or pushing off is not "in
    contact", and use a rate-free skate speed v_s = 5 cm/s, well above the drift of a
    planted mocap foot. These choices are ours.
    """
    return {p.name: _performer_skate(p) for p in result.performers
            if p.take.feet is not None and p.take.feet.shape[1] > 0}


def accelerations(root: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(N, 3) acceleration of a track sampled at increasing ``times`` (non-uniform second
    divided difference, ``a(i) = 2 [(x(i+1) − x(i))/(t(i+1) − t(i)) − (x(i) − x(i−1))/(t(i) −
    t(i−1))] / (t(i+1) − t(i−1))``); NaN at the first and last frame."""
    a = np.full(root.shape, np.nan)
    if len(times) < 3:
        return a
    dt = np.diff(times)
    v = np.diff(root, axis=0) / dt[:, None]
    a[1:-1] = 2.0 * np.diff(v, axis=0) / (times[2:] - times[:-2])[:, None]
    return a


def acceleration_change(result: Result) -> dict[str, Any]:
    """Change of the root's acceleration per performer (paper Fig. 6: the edit must keep the
    forces a viewer reads).

    With ``C'(i) = C(i) + D(i)`` at output times t(i) for ``before`` and ``after``, the
    acceleration a(i) is the second divided difference in output time (m/s²,
    :func:`accelerations`, interior frames), horizontal components only. Reported:

    - ``rms_m_s2 = sqrt(mean_i |a_after(i) − a_before(i)|_h²)`` (retiming a segment by a speed
      factor s alone scales a by s², so this includes the effect of the new rates);
    - ``sign_flip_share`` per horizontal axis and overall: with the thresholded sign
      ``s(a) = sign(a)`` if ``|a| ≥ a_min`` else 0 (a_min = 0.05 m/s², :data:`ACCEL_MIN`:
      a component that small carries no sign), among the (frame, component) pairs with
      ``s(a_before) ≠ 0`` or ``s(a_after) ≠ 0`` (pairs near zero in both are ignored), the
      share with ``s(a_before) · s(a_after) = −1`` (the force reversed).
    """
    out: dict[str, Any] = {}
    for p in result.performers:
        up = p.take.up
        g = ground_axes(up)
        ab = accelerations(p.take.root + p.unedited.displacement,
                           p.unedited.frame_times)[1:-1][:, g]
        aa = accelerations(p.take.root + p.after.displacement, p.after.frame_times)[1:-1][:, g]
        d = aa - ab
        rms = float(np.sqrt(np.mean(np.sum(d * d, axis=1)))) if len(d) else float("nan")
        sb = np.where(np.abs(ab) >= ACCEL_MIN, np.sign(ab), 0.0)
        sa = np.where(np.abs(aa) >= ACCEL_MIN, np.sign(aa), 0.0)
        considered = (sb != 0) | (sa != 0)
        flip = sb * sa < 0
        per_axis = {}
        for j, axis in enumerate(g):
            n = int(considered[:, j].sum())
            per_axis["xyz"[axis]] = float(flip[:, j].sum() / n) if n else None
        n_all = int(considered.sum())
        out[p.name] = {
            "rms_m_s2": _num(rms),
            "max_m_s2": _num(float(np.max(np.linalg.norm(d, axis=1)))) if len(d) else None,
            "sign_flip_share": float(flip.sum() / n_all) if n_all else None,
            "sign_flip_share_axis": per_axis,
            "sign_flips": int(flip.sum()),
            "compared": n_all,
            "threshold_m_s2": ACCEL_MIN,
        }
    return out


def speed_change(result: Result) -> dict[str, Any]:
    """Playback-speed change per performer and segment between its events: ``|x̂_P[k] / x_P
    − 1|`` (new rate over source rate, ``result.timing.performers[i].speed``), for every
    segment including the tail (which keeps its rate, so 0); with its maximum and mean."""
    out: dict[str, Any] = {}
    for i, p in enumerate(result.performers):
        c = np.abs(np.asarray(result.timing.performers[i].speed, dtype=float) - 1.0)
        out[p.name] = {"per_segment": [float(x) for x in c], "max": float(c.max()),
                       "mean": float(c.mean())}
    return out


def joint_world(p: PerformerResult, which: str, joint: str, frame: int) -> np.ndarray:
    """World position (3,) of ``joint`` of performer ``p`` at source ``frame`` in the
    composition ``which`` ("before" or "after"): the Edit's rigid transform of the frame
    (``"root"``: the root plus its displacement)."""
    from .geometry import yaw_matrix
    from .joints import ROOT, joint_index

    e = getattr(p, which)
    if joint == ROOT or p.take.skeleton is None:
        return p.take.root[frame] + e.displacement[frame]
    sk = p.take.skeleton
    x = sk.positions[frame, joint_index(sk.node_names, joint, p.name)]
    return yaw_matrix(float(e.yaw[frame]), p.take.up) @ x + e.shift[frame]


def relation_residual(result: Result) -> dict[str, Any]:
    """How well every relation holds (offsets, contacts, distances: each as the root
    offset L it asks, ``result.relations``), per relation in event order.

    - time: ``|T_Q(e) − T_P(e)|`` in ms, the output times at which the two performers play
      their frames of the event (after: 0 unless rates are rounded; before: the frames'
      original times);
    - position: ``|(C'_Q(f_Q) − C'_P(f_P)) − L|_h`` in cm, ``C' = C + D`` the edited (after)
      or unedited (before, eq. 4 only) root: 0 after the edit up to solver round-off (and
      the least-squares residual of inconsistent relations);
    - contacts also ``joint_distance_cm``: the ground-plane distance of the two joints
      (the contact's gap when it holds).

    ``events`` (1-based), ``between`` and ``kind`` say which relation each entry is; ``max``
    over them."""
    idx = {p.name: i for i, p in enumerate(result.performers)}
    up = result.scene.up
    events = result.scene.all_events
    rels = list(result.relations)
    out: dict[str, Any] = {"events": [r.event + 1 for r in rels],
                           "between": [list(r.relation.between) for r in rels],
                           "kind": [r.relation.kind for r in rels]}
    for which in ("before", "after"):
        t_ms: list[float] = []
        pos: list[float] = []
        joint: list[float | None] = []
        for r in rels:
            ev = events[r.event]
            a, b = r.relation.between
            pp, pq = result.performers[idx[a]], result.performers[idx[b]]
            fp, fq = ev.frame(a), ev.frame(b)
            ep, eq = getattr(pp, which), getattr(pq, which)
            d = (pq.take.root[fq] + eq.displacement[fq]) - (pp.take.root[fp]
                                                           + ep.displacement[fp])
            pos.append(float(_hnorm((d - r.offset)[None], up)[0]) * 100.0)
            t_ms.append(abs(float(eq.frame_times[fq] - ep.frame_times[fp])) * 1000.0)
            if r.relation.contact is not None:
                ja = joint_world(pp, which, r.relation.contact[0], fp)
                jb = joint_world(pq, which, r.relation.contact[1], fq)
                joint.append(float(_hnorm((jb - ja)[None], up)[0]) * 100.0)
            else:
                joint.append(None)
        out[which] = {"time_ms": t_ms, "position_cm": pos, "joint_distance_cm": joint,
                      "max_time_ms": max(t_ms, default=0.0),
                      "max_position_cm": max(pos, default=0.0)}
    return out


def all_metrics(result: Result) -> dict[str, Any]:
    """All naturalness metrics: ``{"foot_skate", "acceleration_change", "speed_change",
    "relation_residual"}``."""
    return {"foot_skate": foot_skate(result),
            "acceleration_change": acceleration_change(result),
            "speed_change": speed_change(result),
            "relation_residual": relation_residual(result)}
