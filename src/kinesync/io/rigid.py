"""The rigid move of one mesh frame, shared by the OBJ and PLY rewriters: argument checks
and the turn p' = R p + offset (R = :func:`kinesync.geometry.yaw_matrix`, about axis ``up``).

R's row and column ``up`` are exactly the unit vector, so the ``up`` component of a point
takes no part in the turn: it keeps its text (or, with an offset on that axis, gets the
exact decimal sum of :mod:`kinesync.io.decimal_text`); the two turned components are
computed in float64, elementwise (no BLAS: the result does not depend on the machine).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from kinesync.io import decimal_text as dtext

__all__ = ["MIN_DIGITS", "Offset", "carried_digits", "check_offset", "check_turn", "turn_axes",
           "turn_pair", "turned_texts"]

Offset = Sequence[float]
Spans = tuple[np.ndarray, np.ndarray, dtext.Texts]  # old starts, old lengths, new texts


def check_offset(offset: Offset) -> tuple[float, float, float]:
    """The offset as three finite floats; ValueError otherwise."""
    try:
        o = tuple(float(c) for c in offset)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"offset must be three numbers, got {offset!r}") from exc
    if len(o) != 3 or not all(np.isfinite(o)):
        raise ValueError(f"offset must be three finite numbers, got {offset!r}")
    return o


def check_turn(yaw: float, up: int) -> tuple[float, int]:
    """``(yaw, up)`` checked: yaw a finite number of radians, up the axis 0, 1 or 2."""
    try:
        y = float(yaw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"yaw must be a number (radians), got {yaw!r}") from exc
    if not np.isfinite(y):
        raise ValueError(f"yaw must be finite, got {yaw!r}")
    if isinstance(up, bool) or not isinstance(up, int | np.integer) or not 0 <= int(up) <= 2:
        raise ValueError(f"up must be the axis index 0, 1 or 2, got {up!r}")
    return y, int(up)


def turn_axes(up: int) -> tuple[int, int]:
    """The two axes a turn about ``up`` mixes (the cyclic pair after it, as yaw_matrix)."""
    return (up + 1) % 3, (up + 2) % 3


def turn_pair(
    r: np.ndarray, up: int, pa: np.ndarray, pb: np.ndarray, oa: float = 0.0, ob: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Components ``a, b`` (see :func:`turn_axes`) of ``R p + o`` in float64 from the
    float64 components ``pa, pb``."""
    a, b = turn_axes(up)
    with np.errstate(invalid="ignore", over="ignore"):  # inf/nan coordinates stay so
        na = r[a, a] * pa + r[a, b] * pb
        nb = r[b, a] * pa + r[b, b] * pb
        if oa != 0.0:
            na += oa
        if ob != 0.0:
            nb += ob
    return na, nb


#: Fewest significant digits a turned number is written with: a frame of integer
#: coordinates ("v 1 2 3", 1 digit each) keeps a turn's sub-unit part; it is what C's
#: ``%g`` writes, and no fewer than a capture's writer gives (the samba's 6).
MIN_DIGITS = 6


def carried_digits(digits: int) -> int:
    """The significant digits the turned numbers of a frame are written with: its own
    (``digits``, the most any of its numbers has), at least :data:`MIN_DIGITS`."""
    return max(int(digits), MIN_DIGITS)


def turned_texts(
    buf: np.ndarray,
    ts: np.ndarray,
    tl: np.ndarray,
    r: np.ndarray,
    up: int,
    o: tuple[float, float, float],
    on_bad: Callable[[np.ndarray, np.ndarray, np.ndarray], None],
    digits: int = 0,
) -> list[Spans]:
    """Rewritten tokens of the (n, 3) number spans ``ts``/``tl`` turned by ``r`` about
    ``up`` and moved by ``o``: components a, b as the float64 result rounded to ``digits``
    significant digits (the input's: :func:`kinesync.io.float_text.digit_texts`; 0, or
    where that does not take a value: its shortest repr), component ``up`` by the exact
    decimal sum (kept as it is when ``o[up]`` is 0). ``on_bad(bad, starts, lens)`` raises
    for tokens that are not numbers."""
    a, b = turn_axes(up)
    groups: list[Spans] = []
    if ts.shape[0] == 0:
        return groups
    ps = np.ascontiguousarray(ts[:, [a, b]]).ravel()
    pl = np.ascontiguousarray(tl[:, [a, b]]).ravel()
    value, bad = dtext.parse_floats(buf, ps, pl)
    on_bad(bad, ps, pl)
    val = value.reshape(-1, 2)
    na, nb = turn_pair(r, up, val[:, 0], val[:, 1], o[a], o[b])
    vals = np.stack((na, nb), axis=1)
    if digits > 0:
        from kinesync.io.float_text import digit_texts

        groups.append((ps, pl, digit_texts(vals, digits)))
    else:
        groups.append((ps, pl, dtext.float_texts(vals)))
    if o[up] != 0.0:
        us = np.ascontiguousarray(ts[:, up])
        ul = np.ascontiguousarray(tl[:, up])
        texts, bad = dtext.moved_texts(buf, us, ul, np.full(us.size, o[up]))
        on_bad(bad, us, ul)
        groups.append((us, ul, texts))
    return groups


def splice_groups(buf: np.ndarray, size: int, groups: list[Spans], start: int = 0,
                  ) -> np.ndarray:
    """``buf[start:size]`` with the spans of every group (absolute positions, all inside
    that range) replaced by that group's new texts."""
    if not groups:
        return np.asarray(buf[start:size])
    starts = np.concatenate([g[0] for g in groups]) - start
    lens = np.concatenate([g[1] for g in groups])
    texts = dtext.concat_texts([g[2] for g in groups])
    return dtext.splice(buf[start:], size - start, starts, lens, texts)
