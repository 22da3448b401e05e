"""The evaluation step (spec §2.5): :func:`measure` gives every metric of a composition, the
naturalness metrics (:mod:`kinesync.metrics`) and, with an ``[evaluation]`` reference, the
relative error against a together-captured reference (eq. 15-17):

At each output instant τ, with a(τ), b(τ) the source frames of A and B shown,
``e(τ) = |(C̄_B(b) - C̄_A(a)) - (M_B(a) - M_A(a))|`` on the ground plane, and f(k) is the
mean of e over segment k. ``before`` is the unedited composition (original timing, A
translated by eq. 4's l); ``after`` the edited one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError
from .take import place
from .timeline import interp_frames, output_times, source_frames_at

if TYPE_CHECKING:
    from .result import Result
    from .scene import Scene


def segment_of(times: np.ndarray, key_times: np.ndarray) -> np.ndarray:
    """0-based segment of each output time for keyframe times (n,): inner segments
    0..n-2, the tail n-1."""
    return np.clip(np.searchsorted(key_times, times + 1e-9, side="right") - 1, 0,
                   len(key_times) - 1)


def relative_error(
    root_a: np.ndarray, root_b: np.ndarray, times_a: np.ndarray, times_b: np.ndarray,
    ref_rel: np.ndarray, key_times_a: np.ndarray, fps: float, up: int,
) -> np.ndarray:
    """eq. 15-17: mean of e(τ) per segment (metres), NaN for a segment with no sample.

    ``root_a``/``root_b`` (N, 3) edited roots per source frame, ``times_*`` their output
    times, ``ref_rel`` (N_A, 3) the reference M_B - M_A at A's frames, ``key_times_a`` (n,)
    A's keyframe times (which define the segments), ``fps`` the sampling rate of τ."""
    end = min(times_a[-1], times_b[-1])
    tau = output_times(end, fps)
    a = source_frames_at(times_a, tau)
    b = source_frames_at(times_b, tau)
    ca = interp_frames(root_a, a)
    cb = interp_frames(root_b, b)
    m = interp_frames(ref_rel, a)
    diff = (cb - ca) - m
    diff[:, up] = 0.0
    e = np.linalg.norm(diff, axis=1)
    both = np.isfinite(e)              # instants at which both play (one may start later)
    tau, e = tau[both], e[both]
    seg = segment_of(tau, key_times_a)
    n = len(key_times_a)
    sums = np.bincount(seg, weights=e, minlength=n)
    counts = np.bincount(seg, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def load_reference(result: Result) -> np.ndarray:
    """M_B - M_A (N_A, 3) from the scene's [evaluation] reference, placed as performer A is
    (the relation is a world vector, so A's initial yaw turns it too)."""
    from .io.bvh import read_bvh, trimmed

    scene = result.scene
    assert scene.reference is not None
    a_spec, b_spec = scene.performers[0], scene.performers[1]
    refs = {}
    for spec in (a_spec, b_spec):
        path = scene.reference[spec.name]
        ref = read_bvh(path, metres_per_unit=spec.metres_per_unit)
        # one clock: both references lose the frames A's trim_first drops
        if a_spec.trim_first and ref.n_frames > a_spec.trim_first + 1:
            ref = trimmed(ref, a_spec.trim_first)
        refs[spec.name] = ref
    ra, rb = refs[a_spec.name], refs[b_spec.name]
    n_a = result.performers[0].take.n_frames
    if ra.n_frames != n_a:
        raise InputError(f"the reference for {a_spec.name} has {ra.n_frames} frames but "
                         f"performer {a_spec.name} has {n_a}", file=ra.path,
                         where="evaluation.reference",
                         hint="A's frames are the reference's frames (spec §2.5): use the "
                              "same take")
    if rb.n_frames != ra.n_frames:
        raise InputError(f"the two reference takes have {ra.n_frames} and {rb.n_frames} "
                         "frames; a together capture has one clock", file=rb.path,
                         where="evaluation.reference")
    ta = result.performers[0].take
    if ta.skeleton is None or ra.node_names != ta.skeleton.node_names:
        raise InputError(f"the reference skeleton of {a_spec.name} differs from the "
                         "performer's", file=ra.path, where="evaluation.reference",
                         hint="the reference of A must be A's own take")
    ma = place(ra.root, a_spec.place, scene.up)
    mb = place(rb.root, a_spec.place, scene.up)
    return mb - ma


def reference_clearance(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The clearance per frame of the together capture (the scene's ``[evaluation]
    reference``, as captured: no placement) between its first two performers, with the
    scene's capsules (eq. 18, :mod:`kinesync.method.clearance`): of any capsules, and of
    the torsos alone (metres; negative: overlapping)."""
    from .io.bvh import read_bvh
    from .method import clearance as cl

    assert scene.reference is not None
    bodies = []
    for spec in scene.performers[:2]:
        t = read_bvh(scene.reference[spec.name], metres_per_unit=spec.metres_per_unit)
        n = t.n_frames
        bodies.append(cl.skeleton_bodies(t.positions, t.node_names, t.parents,
                                         np.zeros(n), np.zeros((n, 3)), scene.up,
                                         scene.clearance))
    return (cl.clearance(bodies[0], bodies[1])[0],
            cl.clearance(bodies[0], bodies[1], torso_only=True)[0])


def evaluate_reference(result: Result) -> dict[str, Any]:
    """``relative_error_cm``: f_before and f_after per segment and their mean, in cm."""
    ref_rel = load_reference(result)
    pa, pb = result.performers[0], result.performers[1]
    up = result.scene.up
    fps = result.scene.output_fps
    out: dict[str, Any] = {}
    ka = pa.take.keyframes
    key_times = {"after": result.timing.performers[0].times,
                 "before": pa.before.frame_times[ka]}
    for which in ("before", "after"):
        ea, eb = getattr(pa, which), getattr(pb, which)
        f = relative_error(pa.take.root + ea.displacement, pb.take.root + eb.displacement,
                           ea.frame_times, eb.frame_times, ref_rel, key_times[which], fps, up)
        cm = f * 100.0
        out[which] = [None if not np.isfinite(x) else float(x) for x in cm]
        out[f"{which}_mean"] = float(np.nanmean(cm))
        out[f"{which}_sum"] = float(np.nansum(cm))
    out["ratio"] = out["after_sum"] / out["before_sum"] if out["before_sum"] > 0 else None
    out["mean"] = {"before": out["before_mean"], "after": out["after_mean"]}
    return out


def measure(result: Result) -> dict[str, Any]:
    """Every metric of a result (what ``report.json`` → ``metrics`` holds): naturalness
    (foot skate, acceleration and speed change, keyframe residual) and, with an
    ``[evaluation]`` reference, ``relative_error_cm`` (eq. 15-17)."""
    from .metrics import all_metrics

    out = dict(all_metrics(result))
    if result.scene.reference is not None:
        out["relative_error_cm"] = evaluate_reference(result)
    return out
