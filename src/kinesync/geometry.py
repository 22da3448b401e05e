"""Geometry shared by every step: up axes and the ground plane (where all position edits
happen, spec "Terms: Up axis"), turns about the up axis, and the quaternion maths that BVH
rotation channels need (scalar-last quaternions, scipy's layout)."""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = ["UP_AXES", "box", "euler_from_quat", "ground_axes", "horizontal", "nearest_euler",
           "quat_from_euler", "quat_mul", "slerp", "up_index", "yaw_matrices", "yaw_matrix"]

UP_AXES = {"x": 0, "y": 1, "z": 2}


def box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The low and high corners (3,) of points (..., 3), as ``points.min(axis=...)`` and
    ``max`` over every axis but the last (NaN propagates; empty: ValueError). numpy reduces
    the leading axes of a (..., 3) array one element at a time, 15x slower than along a
    row, so the coordinates are made rows first (one copy)."""
    a = np.asarray(points)
    rows = np.ascontiguousarray(a.reshape(-1, a.shape[-1]).T)
    return rows.min(axis=1), rows.max(axis=1)


def up_index(up: str) -> int:
    """Index of the up axis ("y" -> 1, "z" -> 2); ValueError for anything else."""
    key = str(up).strip().lower().lstrip("+")
    if key not in ("y", "z"):
        raise ValueError(f"unknown up axis {up!r}; use \"y\" or \"z\"")
    return UP_AXES[key]


def ground_axes(up: int) -> list[int]:
    """The two horizontal (ground-plane) axes for up axis index ``up``, sorted."""
    return [a for a in range(3) if a != up]


def yaw_matrix(angle_rad: float, up: int) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about the up axis (right-handed, counter-clockwise
    seen from above)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    r = np.eye(3)
    # right-handed rotation about axis `up`: the cyclic pair (a, b) after it
    a, b = (up + 1) % 3, (up + 2) % 3
    r[a, a], r[a, b] = c, -s
    r[b, a], r[b, b] = s, c
    return r


def horizontal(v: np.ndarray, up: int) -> np.ndarray:
    """``v`` with its vertical component set to zero (edits act on the ground plane)."""
    out = np.array(v, dtype=float, copy=True)
    out[..., up] = 0.0
    return out


def _tait_bryan_twin(e: np.ndarray) -> np.ndarray:
    """The other Euler triple of the same rotation: (a + 180, 180 - b, c + 180)."""
    return np.stack([e[:, 0] + 180.0, 180.0 - e[:, 1], e[:, 2] + 180.0], axis=1)


def nearest_euler(e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Of the Euler triples equal to ``e`` (two branches, each angle + k*360), the one
    nearest ``ref`` (degrees, (M, 3)), so angles stay continuous with the source."""
    best = e + 360.0 * np.round((ref - e) / 360.0)
    best_d = np.abs(best - ref).sum(axis=1)
    twin = _tait_bryan_twin(e)
    twin = twin + 360.0 * np.round((ref - twin) / 360.0)
    pick = np.abs(twin - ref).sum(axis=1) < best_d
    return np.where(pick[:, None], twin, best)


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (M, 4) quaternions, scalar last (scipy's layout)."""
    pv, pw, qv, qw = p[:, :3], p[:, 3:], q[:, :3], q[:, 3:]
    return np.concatenate(
        [pw * qv + qw * pv + np.cross(pv, qv), pw * qw - (pv * qv).sum(axis=1, keepdims=True)],
        axis=1,
    )


def quat_from_euler(order: str, deg: np.ndarray) -> np.ndarray:
    """Quaternions of intrinsic Euler angles: order "ZYX" means R = Rz @ Ry @ Rx."""
    half = np.deg2rad(deg) / 2.0
    q = None
    for k, axis in enumerate(order):
        e = np.zeros((len(deg), 4))
        e[:, "XYZ".index(axis)] = np.sin(half[:, k])
        e[:, 3] = np.cos(half[:, k])
        q = e if q is None else quat_mul(q, e)
    assert q is not None
    return q


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-arc spherical interpolation of unit quaternions, fraction t (M,)."""
    d = (q0 * q1).sum(axis=1)
    q1 = np.where((d < 0)[:, None], -q1, q1)
    d = np.clip(np.abs(d), 0.0, 1.0)
    theta = np.arccos(d)
    s = np.sin(theta)
    small = s < 1e-9
    s = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / s)
    w1 = np.where(small, t, np.sin(t * theta) / s)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def euler_from_quat(q: np.ndarray, order: str, ref: np.ndarray) -> np.ndarray:
    """Euler angles (degrees, intrinsic ``order``) of ``q``, nearest to ``ref``."""
    from scipy.spatial.transform import Rotation  # scipy only where it is used

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock: the matrix is still exact
        e = Rotation.from_quat(q).as_euler(order, degrees=True)
    return nearest_euler(np.atleast_2d(e), ref)


def yaw_matrices(angle_rad: np.ndarray, up: int) -> np.ndarray:
    """(M, 3, 3) :func:`yaw_matrix` of each angle, built the same way."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    r = np.broadcast_to(np.eye(3), (len(angle_rad), 3, 3)).copy()
    a, b = (up + 1) % 3, (up + 2) % 3
    r[:, a, a], r[:, a, b] = c, -s
    r[:, b, a], r[:, b, b] = s, c
    return r
