"""What a relation asks of the roots (spec §2.3.3, beyond the paper: contacts and
distances; InterControl's joint-to-joint contact pairs).

Placement (eq. 4-7) moves roots, so every relation becomes the root offset
``L = root(q) - root(p)`` it implies at its event, on the ground plane:

- ``offset``: L as given;
- ``distance`` d: ``L = d · u`` with u the direction from p's root to q's as the scene
  places them (their ``place``, before any fitted turn);
- ``contact`` (joint j_p of p, joint j_q of q, ``gap`` g): the joints meet on the floor,
  g apart along the line between the roots: ``J_q − J_p = g · L/|L|``. With the joints'
  offsets from their roots a = J_p − R_p and b = J_q − R_q (ground plane, each in its
  performer's placed pose at its event frame) this is ``L − g·L/|L| = a − b =: c``, whose
  solution is ``L = c · (|c| + g) / |c|`` (L along c, ``|L| = |c| + g``). The vertical
  stays as captured: only the root moves on the floor.

Pure functions over ground-plane vectors (the vertical component zeroed by the caller).
"""

from __future__ import annotations

import numpy as np

#: Below this (m) a direction is not defined: two roots at one place, or a contact whose
#: joints sit at the same offset from their roots.
NO_DIRECTION_M = 1e-6


def unit(v: np.ndarray) -> np.ndarray | None:
    """v / |v|, or None where |v| is below :data:`NO_DIRECTION_M`."""
    n = float(np.linalg.norm(v))
    return None if n < NO_DIRECTION_M else np.asarray(v, dtype=float) / n


def distance_offset(distance: float, direction: np.ndarray) -> np.ndarray:
    """``L = d · u``: roots ``distance`` apart along unit ``direction``."""
    return float(distance) * np.asarray(direction, dtype=float)


def contact_offset(a: np.ndarray, b: np.ndarray, gap: float,
                   fallback: np.ndarray | None = None) -> np.ndarray | None:
    """The root offset L = root(q) − root(p) that makes joint q meet joint p on the floor,
    ``gap`` apart along the roots' line: ``L = c (|c| + g) / |c|``, c = a − b, with
    ``a`` = J_p − R_p and ``b`` = J_q − R_q the joints' ground-plane offsets from their
    roots. Where c has no direction (the joints at the same offset from their roots) the
    roots' line is ``fallback`` (a unit vector: the scene's placement), and L = g · it;
    None when a gap needs a direction and there is none."""
    c = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    u = unit(c)
    if u is None:
        if gap == 0.0:
            return c
        return None if fallback is None else float(gap) * np.asarray(fallback, dtype=float)
    return c + float(gap) * u


def joint_gap(jp: np.ndarray, jq: np.ndarray, rp: np.ndarray, rq: np.ndarray
              ) -> tuple[float, float]:
    """How a contact holds, on the ground plane: the distance of the joints and their
    separation along the roots' line (the contact's ``gap`` when it holds)."""
    d = np.asarray(jq, dtype=float) - np.asarray(jp, dtype=float)
    u = unit(np.asarray(rq, dtype=float) - np.asarray(rp, dtype=float))
    along = float(d @ u) if u is not None else 0.0
    return float(np.linalg.norm(d)), along
