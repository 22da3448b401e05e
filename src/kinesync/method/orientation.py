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

import math

import numpy as np

#: Below this RMS spread (m) of the keyframe roots the fitted turn is reported as loosely
#: determined: a 5° turn then moves them by less than about 4 cm, the size of a path drift.
MIN_SPREAD_M = 0.5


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
