"""Orientation from the keyframe relations (beyond the paper: its §3.4.1 says an algorithm
for the root's angle is needed; see the spec, "Beyond the paper").

A performer acting against an imagined partner faces and travels in directions of its
own. Before placement, a rigid turn about the vertical axis and a shift of the whole take
are fitted so that its keyframe roots land, in least squares over keyframes 2..n, where
the relations ask (the first performer's root plus the relation). A rigid turn of a whole
frame deforms no mesh. The fit is the 2-D orthogonal Procrustes problem; its closed form
is an ``atan2`` of the cross-covariance (Kabsch/Umeyama without scale).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The fitted turn is reported as loosely determined when its uncertainty moves the take's
#: farthest frame (from the keyframes' centroid) by this much (m) or more: visibly.
VISIBLE_M = 0.10


def fit_yaw_shift(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray]:
    """Angle θ (radians) and shift s (2,) minimising sum_k |R(θ) src_k + s - dst_k|² for
    ground-plane points src, dst (K, 2), R(θ) = [[cos, -sin], [sin, cos]]. With fewer than
    two points (or all src equal) the turn is undetermined and θ = 0."""
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    p, q = src - ms, dst - md
    num = float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
    den = float(np.sum(p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]))
    theta = 0.0 if len(src) < 2 or math.hypot(num, den) < 1e-12 else math.atan2(num, den)
    c, s = math.cos(theta), math.sin(theta)
    r = np.array([[c, -s], [s, c]])
    return theta, md - r @ ms


#: Prior toward the placed orientation: a Gaussian of σ_p = 30° on the turn. Its weight in
#: the least squares is μ = σ_n² / σ_p² (m²), σ_n² the keyframes' scatter about the best
#: rigid motion (empirical Bayes, from the free fit's residual): keyframes that agree with a
#: rigid motion give μ = 0 and the exact turn; scattered ones pull the turn toward the
#: placed orientation, unless they lie far apart (their own weight is about K·spread²).
PRIOR_TURN_RAD = math.radians(30.0)
#: Default bound on the fitted rigid turn (degrees, ``[placement] max_turn_deg``): the
#: benchmark's simulated turns are within ±20° and its fitted ones within ±40°.
MAX_TURN_DEG = 45.0


@dataclass(frozen=True)
class Orientation:
    """The fitted orientation of one performer (beyond the paper), as report.json shows it:
    the turn ``yaw_deg`` applied (within ``max_turn_deg``; ``fitted_yaw_deg`` the free fit,
    ``bound_hit`` when the bound cut it), the ground-plane ``shift_m``, how well the keyframes
    determine the turn (``uncertainty_deg``, times ``scene_size_m`` = ``uncertainty_m``;
    ``well_determined`` when that is below :data:`VISIBLE_M`), the fit's ``residual_m`` and
    the keyframes' ``spread_m``; with the slowly varying turn also ``keyframe_yaw_deg`` and
    ``max_turn_rate_deg_s``."""

    yaw_deg: float
    shift_m: tuple[float, float, float]
    fitted_yaw_deg: float
    max_turn_deg: float
    bound_hit: bool
    uncertainty_deg: float
    scene_size_m: float
    uncertainty_m: float
    residual_m: float
    spread_m: float
    well_determined: bool
    keyframe_yaw_deg: tuple[float, ...] | None = None
    max_turn_rate_deg_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (report.json → orientation.NAME); absent fields left out."""
        d = dataclasses.asdict(self)
        d["shift_m"] = list(self.shift_m)
        if self.keyframe_yaw_deg is None:
            del d["keyframe_yaw_deg"], d["max_turn_rate_deg_s"]
        else:
            d["keyframe_yaw_deg"] = list(self.keyframe_yaw_deg)
        return d


@dataclass(frozen=True)
class TurnFit:
    """A fitted rigid turn: ``theta`` (radians, within the bound) and ``shift`` (2,);
    ``theta_free`` the optimum without the bound (with the prior); ``bound_hit`` when the
    bound moved it; ``sigma`` (radians) the turn's standard uncertainty from the fit's
    residual (0 when the keyframes agree with a rigid motion exactly, or with fewer than
    two keyframes, when no turn is fitted)."""

    theta: float
    shift: np.ndarray
    theta_free: float
    bound_hit: bool
    sigma: float
    residual_m: float


def fit_turn(src: np.ndarray, dst: np.ndarray, prior: float = 0.0,
             max_turn: float | None = None, prior_turn: float | None = None) -> TurnFit:
    """Bounded Procrustes with a prior toward no turn: θ minimises
    ``Σ_k |R(θ) src_k + s − dst_k|² + 2·prior·(1 − cos θ)`` over |θ| ≤ ``max_turn``
    (radians) for ground-plane points (K, 2), s optimal for θ. The objective is
    ``const − 2 (num sin θ + (den + prior) cos θ)`` with the cross-covariance terms num, den
    of :func:`fit_yaw_shift`: one sinusoid, so the free optimum is
    ``atan2(num, den + prior)`` and the bounded one its clip to the bound. The uncertainty:
    σ_θ = σ_n / sqrt(hypot(num, den + prior)) (the objective's curvature at the optimum),
    σ_n² = residual / (2K − 3) (2K equations, 3 unknowns). With ``prior_turn`` (radians,
    :data:`PRIOR_TURN_RAD`) the prior's weight is set from the data: μ = σ_n² / σ_p² with
    σ_n² from the free fit (no prior, no bound), added to ``prior``."""
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    p, q = src - ms, dst - md
    k = len(src)
    num = float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
    den0 = float(np.sum(p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]))
    if prior_turn is not None and k >= 2:
        # the free optimum's residual: Σ|p|² + Σ|q|² − 2·hypot(num, den)
        res0 = max(float((p ** 2).sum() + (q ** 2).sum()) - 2.0 * math.hypot(num, den0), 0.0)
        prior = prior + res0 / (2 * k - 3) / prior_turn ** 2
    den = den0 + float(prior)
    mag = math.hypot(num, den)
    free = 0.0 if len(src) < 2 or mag < 1e-12 else math.atan2(num, den)
    theta = free if max_turn is None else min(max(free, -max_turn), max_turn)
    c, s = math.cos(theta), math.sin(theta)
    r = np.array([[c, -s], [s, c]])
    shift = md - r @ ms
    res = float(((p @ r.T - q) ** 2).sum())
    sigma = math.sqrt(res / (2 * k - 3)) / math.sqrt(mag) if k >= 2 and mag >= 1e-12 else 0.0
    return TurnFit(theta=theta, shift=shift, theta_free=free,
                   bound_hit=bool(max_turn is not None and abs(free) > max_turn),
                   sigma=sigma, residual_m=math.sqrt(res / max(k, 1)))


def yaw_plane(up: int) -> tuple[int, int]:
    """The axis pair (a, b) in which a positive yaw about ``up`` is the standard 2-D
    rotation (a right-handed turn about the up axis, as ``geometry.yaw_matrix``)."""
    return (up + 1) % 3, (up + 2) % 3


#: Default bound on the added angular speed of a slowly varying turn (deg/s). For scale:
#: walkers themselves do not notice a path curvature of about 2.6°/m (Steinicke et al.
#: 2010, "Estimation of detection thresholds for redirected walking techniques"), i.e.
#: about 3.6°/s at 1.4 m/s; a viewer watching a rendered performer is judged more lenient
#: here. 10°/s is our choice and has not been tested with viewers.
MAX_TURN_RATE_DEG_S = 10.0


def fit_varying_turn(src: np.ndarray, dst: np.ndarray, times: np.ndarray,
                     max_rate: float = math.radians(MAX_TURN_RATE_DEG_S),
                     smooth: float = 1.0, prior: float = 0.1) -> np.ndarray:
    """One added yaw per keyframe (n,) radians, beyond the rigid fit: the segment
    displacements src_{k+1} - src_k (keyframe roots, ground plane, (n, 2)) should point as
    dst_{k+1} - dst_k do, for the segments whose both ends have a relation (k >= 2; ``dst``
    row 0 is ignored). The angle ψ_k between them is asked of the segment's mean yaw
    ½(φ_k + φ_{k+1}), weighted by the displacement length (short moves say little about
    direction), with a ``smooth`` penalty on (φ_{k+1} - φ_k) and a small ``prior`` toward 0
    (the rigid fit); a tiny linear least-squares problem. The added angular speed
    |φ_{k+1} - φ_k| / (t_{k+1} - t_k) is then clipped to ``max_rate`` (rad/s), walking the
    keyframes outward from the best-supported one."""
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    n = len(src)
    if n < 3:
        return np.zeros(n)
    ds, dd = np.diff(src, axis=0)[1:], np.diff(dst, axis=0)[1:]      # segments 2..n-1
    cross = ds[:, 0] * dd[:, 1] - ds[:, 1] * dd[:, 0]
    dot = (ds * dd).sum(axis=1)
    psi = np.arctan2(cross, dot)
    w = np.minimum(np.linalg.norm(ds, axis=1), np.linalg.norm(dd, axis=1))
    rows, rhs = [], []
    for j, (p, wt) in enumerate(zip(psi, w, strict=True)):        # segment j+2: φ_{j+1}, φ_{j+2}
        r = np.zeros(n)
        r[j + 1] = r[j + 2] = 0.5 * math.sqrt(wt)
        rows.append(r)
        rhs.append(math.sqrt(wt) * p)
    scale = float(np.mean(w)) if len(w) else 1.0
    for k in range(n - 1):
        r = np.zeros(n)
        r[k], r[k + 1] = -math.sqrt(smooth * scale), math.sqrt(smooth * scale)
        rows.append(r)
        rhs.append(0.0)
    for k in range(n):
        r = np.zeros(n)
        r[k] = math.sqrt(prior * scale)
        rows.append(r)
        rhs.append(0.0)
    phi, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    # clip the added angular speed, outward from the keyframe of the best-supported segment
    dt = np.maximum(np.diff(np.asarray(times, dtype=float)), 1e-9)
    start = int(np.argmax(w)) + 1 if len(w) else 0
    for k in range(start, n - 1):
        step = np.clip(phi[k + 1] - phi[k], -max_rate * dt[k], max_rate * dt[k])
        phi[k + 1] = phi[k] + step
    for k in range(start, 0, -1):
        step = np.clip(phi[k - 1] - phi[k], -max_rate * dt[k - 1], max_rate * dt[k - 1])
        phi[k - 1] = phi[k] + step
    return phi


def turn_track(root: np.ndarray, keyframes: np.ndarray, phi: np.ndarray, up: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Apply a slowly varying turn: per-frame yaw φ(i) interpolated linearly between the
    keyframe angles (constant on the tail), and the root path whose every step is turned
    by the mean yaw of its two frames, starting from frame 0 (speeds are kept: a turned
    step has its length). Returns the new root (N, 3) and φ (N,)."""
    n_frames = root.shape[0]
    yaw = np.interp(np.arange(n_frames), keyframes, phi)
    a, b = yaw_plane(up)
    step = np.diff(root, axis=0)
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    c, s = np.cos(mid), np.sin(mid)
    turned = step.copy()
    turned[:, a] = c * step[:, a] - s * step[:, b]
    turned[:, b] = s * step[:, a] + c * step[:, b]
    out = np.empty_like(root)
    out[0] = root[0]
    out[1:] = root[0] + np.cumsum(turned, axis=0)
    out[:, up] = root[:, up]
    return out, yaw
