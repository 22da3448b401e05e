"""3D Gaussian splat frames: what a turn does to each Gaussian, and a splat's root.

A frame in the layout of the 3D Gaussian splatting code (Kerbl et al. 2023) is a binary PLY
whose ``vertex`` element holds per Gaussian ``x y z``, ``nx ny nz``, ``f_dc_0..2`` (the
degree-0 SH colour), ``f_rest_0..K-1`` (degrees 1..d, ``K = 3((d+1)^2 - 1)``: 9, 24 or 45,
stored channel-major: ``f_rest_0..K/3-1`` red, then green, then blue), ``opacity`` (a
logit), ``scale_0..2`` (log scales) and ``rot_0..3`` (a quaternion, w first, not
necessarily of unit norm).

A turn ``R`` of the frame (step 6, "Apply to the 3D video": p' = R p + o) turns each
Gaussian's orientation and view-dependent colour with it:

- ``rot`` becomes ``q_R ⊗ q`` (Hamilton product, w first): the covariance
  ``R_q S S^T R_q^T`` becomes ``R (R_q S S^T R_q^T) R^T``; ``|q|`` is kept as stored;
- the SH coefficients of degree ``l`` (each colour channel) become ``D_l(R) c``, the real
  Wigner-D matrix of ``R`` in the real SH basis of the 3DGS code (:func:`sh_basis`), so that
  the colour seen along ``R d`` after the turn is the colour seen along ``d`` before;
- ``f_dc``, ``scale`` and ``opacity`` are unchanged.

:func:`sh_rotation` computes ``D_l(R)`` exactly (to float64 rounding) from the basis itself:
for directions ``d_k`` spanning the degree's space, ``Y_l(R d_k) D_l = Y_l(d_k)`` has the
one solution ``D_l`` (over 64 fixed directions, by the basis' pseudo-inverse at them). It
needs no library and no angle convention: the matrix is in the very basis the renderer
evaluates.

The root of a splat performer is the opacity-weighted centroid (weights
``sigmoid(opacity)``); its lowest point (the floor and airborne tests, spec §2.3.2) is taken
over the splats at least :data:`OPAQUE` opaque, so that nearly transparent "floaters" decide
neither (:func:`splat_stats`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache

import numpy as np

__all__ = [
    "OPAQUE",
    "SH_C0",
    "is_splat",
    "quat_multiply",
    "quat_of_matrix",
    "sh_basis",
    "sh_degree",
    "sh_rotation",
    "sigmoid",
    "splat_names",
    "splat_stats",
    "sh_turn_matrix",
    "turn_splat_columns",
]

#: Splats less opaque than this (``sigmoid(opacity)``) are ignored by the floor and airborne
#: tests (they still weigh, by their opacity, in the root).
OPAQUE = 0.1

#: The degree-0 SH constant of the 3DGS code: colour = SH_C0 * f_dc + 0.5.
SH_C0 = 0.28209479177387814
_C1 = 0.4886025119029199
_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005,
       -1.0925484305920792, 0.5462742152960396)
_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
       -0.4570457994644658, 1.445305721320277, -0.5900435899266435)

ROT = tuple(f"rot_{i}" for i in range(4))
_REQUIRED = ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2") + ROT
_REST_COUNTS = {0: 0, 9: 1, 24: 2, 45: 3}


def sh_degree(names: Sequence[str]) -> int | None:
    """The SH degree of a splat frame from its ``f_rest_*`` property names (0 without
    any), or None when they are not ``f_rest_0..K-1`` with K of a degree 1..3."""
    rest = [n for n in names if n.startswith("f_rest_")]
    if rest != [f"f_rest_{i}" for i in range(len(rest))]:
        return None
    return _REST_COUNTS.get(len(rest))


def is_splat(names: Sequence[str]) -> bool:
    """Do these vertex property names make a 3D Gaussian splat frame (the 3DGS layout:
    positions, ``f_dc_0..2``, ``opacity``, ``scale_0..2``, ``rot_0..3`` and ``f_rest_*`` of
    degree 0..3)?"""
    have = set(names)
    return all(n in have for n in _REQUIRED) and sh_degree(list(names)) is not None


def splat_names(names: Sequence[str]) -> tuple[str, ...]:
    """The properties a turn of a splat frame rewrites besides positions and normals:
    ``rot_0..3`` and every ``f_rest_*``."""
    return ROT + tuple(n for n in names if n.startswith("f_rest_"))


def sigmoid(x: np.ndarray) -> np.ndarray:
    """The opacity of a splat from its stored logit (float64)."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x, np.float64)))


def sh_basis(dirs: np.ndarray, degree: int) -> np.ndarray:
    """The real SH basis of the 3DGS code (``eval_sh``) at unit directions ``dirs`` (..., 3):
    (..., (degree+1)^2), index ``l^2 + l + m``."""
    d = np.asarray(dirs, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = [np.full(x.shape, SH_C0)]
    if degree >= 1:
        out += [-_C1 * y, _C1 * z, -_C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out += [_C2[0] * x * y, _C2[1] * y * z, _C2[2] * (2 * zz - xx - yy), _C2[3] * x * z,
                _C2[4] * (xx - yy)]
    if degree >= 3:
        out += [_C3[0] * y * (3 * xx - yy), _C3[1] * x * y * z,
                _C3[2] * y * (4 * zz - xx - yy), _C3[3] * z * (2 * zz - 3 * xx - 3 * yy),
                _C3[4] * x * (4 * zz - xx - yy), _C3[5] * z * (xx - yy),
                _C3[6] * x * (xx - 3 * yy)]
    return np.stack(out, axis=-1)


@lru_cache(maxsize=1)
def _directions() -> np.ndarray:
    """64 fixed unit directions (a Fibonacci sphere): they span every degree up to 3."""
    k = np.arange(64) + 0.5
    z = 1.0 - 2.0 * k / 64
    phi = np.pi * (1.0 + 5.0**0.5) * k
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


@lru_cache(maxsize=4)
def _basis_inverse(degree: int) -> np.ndarray:
    """The pseudo-inverse (2l+1, 64) of ``Y_l`` at the fixed directions, l = ``degree``."""
    lo, hi = degree * degree, (degree + 1) ** 2
    return np.linalg.pinv(sh_basis(_directions(), degree)[:, lo:hi])


def sh_rotation(r: np.ndarray, degree: int) -> np.ndarray:
    """The real Wigner-D matrix ``D_l(R)`` (2l+1, 2l+1) of the rotation ``r`` (3, 3) for
    degree ``l = degree``, in the basis of :func:`sh_basis`: coefficients ``c`` of degree l
    become ``D_l c``, and ``f'(R d) = f(d)`` for the function ``f`` they describe.

    ``Y_l(R d) D_l = Y_l(d)`` for every d, so (d = R^T e) ``Y_l(e_k) D_l = Y_l(R^T e_k)``
    at the fixed directions e_k: ``D_l = Y_l(e_k)^+ Y_l(R^T e_k)``, the pseudo-inverse
    computed once a degree (exact to float64 rounding: the 64 directions span the degree)."""
    r = np.asarray(r, np.float64)
    lo, hi = degree * degree, (degree + 1) ** 2
    turned = sh_basis(_directions() @ r, degree)[:, lo:hi]   # Y_l(R^T e_k)
    return _basis_inverse(degree) @ turned


def quat_of_matrix(r: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z), w >= 0, of the rotation matrix ``r`` (3, 3)."""
    m = np.asarray(r, np.float64)
    t = np.trace(m)
    cand = np.array([1.0 + t, 1.0 + m[0, 0] - m[1, 1] - m[2, 2],
                     1.0 - m[0, 0] + m[1, 1] - m[2, 2], 1.0 - m[0, 0] - m[1, 1] + m[2, 2]])
    k = int(np.argmax(cand))
    s = 2.0 * np.sqrt(cand[k])
    if k == 0:
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        q = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
    else:
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    out = np.array(q)
    return out if out[0] >= 0 else -out


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of w-first quaternions (broadcast over leading axes)."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    pw, px, py, pz = (p[..., i] for i in range(4))
    qw, qx, qy, qz = (q[..., i] for i in range(4))
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def turn_splat_columns(get: Callable[[str], np.ndarray], names: Sequence[str],
                       r: np.ndarray) -> dict[str, np.ndarray]:
    """The new ``rot_0..3`` and ``f_rest_*`` columns (each in its own dtype) of a splat
    frame turned by ``r`` (3, 3); ``get(name)`` gives the old column, ``names`` the vertex
    element's property names (module docstring)."""
    out: dict[str, np.ndarray] = {}
    q_r = quat_of_matrix(r)
    cols = [get(n) for n in ROT]
    q = np.stack([c.astype(np.float64) for c in cols], axis=-1)
    turned = quat_multiply(q_r, q)
    for i, n in enumerate(ROT):
        out[n] = turned[:, i].astype(cols[i].dtype)
    degree = sh_degree(list(names)) or 0
    per = (degree + 1) ** 2 - 1   # coefficients per channel
    for l in range(1, degree + 1):
        d = sh_rotation(r, l)
        lo, hi = l * l - 1, (l + 1) ** 2 - 1
        for c in range(3):
            rest = [f"f_rest_{c * per + k}" for k in range(lo, hi)]
            old = [get(n) for n in rest]
            block = np.stack([o.astype(np.float64) for o in old], axis=-1) @ d.T
            for j, n in enumerate(rest):
                out[n] = block[:, j].astype(old[j].dtype)
    return out


def sh_turn_matrix(r: np.ndarray, degree: int) -> np.ndarray:
    """The SH turn of one colour channel for a compiled row kernel (``io/ply.py``): a
    ((d+1)^2 - 1, 8) matrix whose rows ``l^2 - 1 + k`` (k < 2l+1) hold column k of
    :func:`sh_rotation` of degree l, zero padded to 8 (one row of zeros for degree 0)."""
    per = (degree + 1) ** 2 - 1
    dt = np.zeros((max(per, 1), 8))
    for l in range(1, degree + 1):
        a, b = l * l - 1, (l + 1) ** 2 - 1
        dt[a:b, : b - a] = sh_rotation(r, l).T
    return dt


def splat_stats(xyz: np.ndarray, opacity_logit: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A splat frame's root statistics: the opacity-weighted centroid (weights
    ``sigmoid(opacity)``), and the bounding box of the splats at least :data:`OPAQUE` opaque
    (of all splats when none is). ``xyz`` (V, 3), ``opacity_logit`` (V,)."""
    w = sigmoid(opacity_logit)
    pt = np.ascontiguousarray(np.asarray(xyz, np.float64).T)  # (3, V): reductions along rows
    total = w.sum()
    centroid = (pt @ w) / total if total > 0 else pt.mean(axis=1)
    keep = w >= OPAQUE
    box = pt[:, keep] if keep.any() and not keep.all() else pt
    return centroid, box.min(axis=1), box.max(axis=1)
