"""Wavefront OBJ frames: fast vertex reading and a lossless translate (spec, step 6 "Apply to
the 3D video").

A translated frame differs from its source only in the first three numbers of each ``v``
line; every other byte (comments, groups, materials, ``vt``/``vn``/``vp``, faces of any arity,
vertex colours or ``w`` after x y z, whitespace, LF/CRLF/mixed line endings, a missing final
newline) is copied unchanged. A zero offset component leaves that coordinate's text as it is.

Numbers are rewritten in **exact decimal arithmetic**: the new text is the exact decimal sum
of the source text and ``repr(offset)`` (the shortest decimal that is that float64), written
as the shortest positional decimal. So no rounding happens at all; a reader gets the
correctly rounded value of the true sum (at most 0.5 ulp from ``float(old) + offset``, never
worse than float64 addition), and translating back by ``-offset`` gives the source values
exactly. Tokens outside the vectorised decimal range (more than 18 integer or fractional
digits, ``nan``/``inf``) fall back to ``repr(float(old) + offset)``, also exact for the
float64 sum. Everything is done with numpy over the whole file; Python loops run only over
rare irregular lines (indented ``v`` lines, lines longer than the scan window).

A **turn** (``yaw`` != 0, radians, about axis ``up``: p' = R p + offset with R =
:func:`kinesync.geometry.yaw_matrix`) also turns ``vn`` normals (n' = R n). R leaves the ``up``
component unchanged exactly, so that number keeps its text (or, with an offset on that axis,
gets the exact decimal sum as above); the two turned numbers of each ``v``/``vn`` line cannot
be exact decimals and are written as the shortest repr of their float64 value (see
:func:`_float_texts`). ``yaw == 0`` runs the plain translate, byte for byte.

The helpers prefixed ``_`` are shared with :mod:`kinesync.io.ply` (ASCII PLY).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from decimal import Decimal, InvalidOperation, localcontext
from pathlib import Path

import numpy as np

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io.files import atomic_copy as _atomic_copy
from kinesync.io.files import atomic_write as _atomic_write
from kinesync.io.files import open_input as _open_input
from kinesync.io.files import read_bytes as _read_bytes

__all__ = ["read_obj_vertices", "translate_obj", "obj_has_vertices"]

_WS_TABLE = np.zeros(256, dtype=bool)
_WS_TABLE[:33] = True  # token separators: space and the control bytes (tab, CR, LF, ...)
_MAX_WINDOW = 256  # longest token parsed vectorised; longer ones go through float()
_P10 = np.array([10**k for k in range(19)], dtype=np.int64)
_F10 = np.array([10.0**k for k in range(23)])
_E18 = 10**18
_BIG = np.int64(_E18)
_CH_0, _CH_DOT, _CH_MINUS, _CH_PLUS = ord("0"), ord("."), ord("-"), ord("+")
_TOKEN_RE = re.compile(rb"[^\x00-\x20]+")

Offset = Sequence[float]


# ---------------------------------------------------------------- generic byte helpers

_PAD = _MAX_WINDOW + 8  # spaces appended to every buffer so that column scans never clip


def _padded(data: bytes) -> np.ndarray:
    """The file bytes as uint8 followed by ``_PAD`` spaces (the real size is len(data))."""
    buf = np.full(len(data) + _PAD, 32, dtype=np.uint8)
    buf[: len(data)] = np.frombuffer(data, dtype=np.uint8)
    return buf


def _line_bounds(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (index of the ``\\n`` or the file length) of every line of ``arr``."""
    nl = np.flatnonzero(arr == 10)
    starts = np.concatenate(([0], nl + 1))
    ends = np.concatenate((nl, [arr.size]))
    if starts[-1] == arr.size:  # file ends with a newline: no final empty line
        starts, ends = starts[:-1], ends[:-1]
    return starts.astype(np.int64), ends.astype(np.int64)


def _line_tokens(
    buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, cols: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Byte spans of the whitespace-separated tokens number ``cols`` (0-based) of each byte
    range ``[starts, ends)`` (lines, sorted, disjoint, not crossing a newline).

    ``buf`` is padded (see :func:`_padded`). Returns ``(tok_start, tok_len)``, each
    ``(n, len(cols))``; ``tok_len`` is 0 where a line has too few tokens. Vectorised: one
    whitespace mask over the region the lines span, token starts/ends with ``flatnonzero``,
    each line's first token with ``searchsorted``.
    """
    n = starts.size
    k = len(cols)
    if n == 0:
        return np.zeros((0, k), np.int64), np.zeros((0, k), np.int64)
    lo = int(starts[0])
    hi = int(ends[-1]) + 1  # include the byte after the last line (newline or padding)
    ws = np.empty(hi - lo + 1, dtype=bool)
    ws[0] = True  # the region is bracketed by whitespace so starts and ends pair up
    np.less_equal(buf[lo:hi], 32, out=ws[1:])  # space and control bytes separate tokens
    ws[-1] = True
    edge = ws[1:] != ws[:-1]
    flips = np.flatnonzero(edge)  # alternating: token start, token end, ...
    tok_s = flips[0::2] + lo
    tok_e = flips[1::2] + lo
    if tok_s.size == 0:
        return np.zeros((n, k), np.int64), np.zeros((n, k), np.int64)
    first = np.searchsorted(tok_s, starts)
    cols_a = np.asarray(cols, dtype=np.int64)
    idx = first[:, None] + cols_a[None, :]
    inside = idx < tok_s.size
    idx = np.minimum(idx, tok_s.size - 1)
    ts = tok_s[idx]
    ok = inside & (ts < ends[:, None])
    tl = np.where(ok, tok_e[idx] - ts, 0)
    return np.where(ok, ts, 0), tl


class _Numbers:
    """Vectorised parse of decimal tokens (``[+-]digits[.digits][(e|E)[+-]digits]``).

    ``value``: float64, equal to ``float(token)`` (Clinger's fast path: an integer mantissa
    below 2**53 times or over an exact power of ten is correctly rounded; other tokens are
    parsed with ``float``). ``fixed`` (only with ``want_fixed``): tokens that are exact as a
    floor-normalised pair ``ipart + frac * 1e-18`` (int64 each; |value| < 1e18, at most 18
    fractional digits). ``bad``: tokens that are not numbers at all.
    """

    def __init__(
        self, buf: np.ndarray, tstart: np.ndarray, tlen: np.ndarray, want_fixed: bool = True
    ) -> None:
        tstart = np.asarray(tstart, dtype=np.int64).ravel()
        tlen = np.asarray(tlen, dtype=np.int64).ravel()
        n = tstart.size
        self.value = np.zeros(n)
        self.fixed = np.zeros(n, dtype=bool)
        self.ipart = np.zeros(n, dtype=np.int64)
        self.frac = np.zeros(n, dtype=np.int64)
        self.bad = np.zeros(n, dtype=bool)
        if n == 0:
            return
        width = min(max(int(tlen.max()), 1), _MAX_WINDOW)
        mant = np.zeros(n, dtype=np.int64)
        nd = np.zeros(n, dtype=np.int16)
        nfrac = np.zeros(n, dtype=np.int16)
        dot = np.zeros(n, dtype=bool)
        inexp = np.zeros(n, dtype=bool)
        any_exp = False
        just_e = np.zeros(n, dtype=bool)
        expo = np.zeros(n, dtype=np.int32)
        ned = np.zeros(n, dtype=np.int16)
        eneg = np.zeros(n, dtype=bool)
        bad = (tlen == 0) | (tlen > width)
        neg = np.zeros(n, dtype=bool)
        for c in range(width):
            ch = buf[tstart + c]
            act = tlen > c
            d = ch - np.uint8(_CH_0)
            isd = d < 10
            if c == 0:
                neg = act & (ch == _CH_MINUS)
                act = act & ~(neg | (ch == _CH_PLUS))
            m_d = act & isd
            if any_exp:
                m_d &= ~inexp
            mant *= m_d.view(np.uint8) * np.uint8(9) + np.uint8(1)
            mant += d * m_d
            nd += m_d
            nfrac += m_d & dot
            isdot = act & (ch == _CH_DOT)
            ise = act & ((ch | 32) == ord("e"))
            if any_exp:
                isdot &= ~inexp
                ise &= ~inexp
                esign = act & just_e & ((ch == _CH_PLUS) | (ch == _CH_MINUS))
                eneg |= esign & (ch == _CH_MINUS)
                e_d = act & isd & inexp
                expo *= e_d.view(np.uint8) * np.uint8(9) + np.uint8(1)
                expo += d * e_d
                ned += e_d
                bad |= act & ~(m_d | isdot | ise | esign | e_d)
            else:
                bad |= act & ~(m_d | isdot | ise)
            bad |= isdot & dot
            dot |= isdot
            if ise.any():
                bad |= ise & (nd == 0)
                any_exp = True
                inexp |= ise
            just_e = ise
        bad |= nd == 0
        scale = nfrac.astype(np.int64)
        if any_exp:
            bad |= inexp & ((ned == 0) | (ned > 4))
            scale -= np.where(eneg, -expo, expo)
        mant_ok = ~bad & (nd <= 18)
        # float value: Clinger's fast path where exact, Python float elsewhere
        fast = mant_ok & (mant < 2**53) & (np.abs(scale) <= 22)
        mf = mant.astype(np.float64)
        if any_exp:
            sc = np.clip(scale, -22, 22)
            val = np.where(sc >= 0, mf / _F10[np.maximum(sc, 0)], mf * _F10[np.maximum(-sc, 0)])
        else:
            val = mf / _F10[np.minimum(scale, 22)]
        self.value = np.where(neg, -val, val)
        slow = np.flatnonzero(~fast)
        if slow.size:
            data = buf.tobytes()
            for i in slow.tolist():
                tok = data[tstart[i] : tstart[i] + tlen[i]]
                try:
                    self.value[i] = float(tok)
                    bad[i] = False
                except ValueError:
                    bad[i] = True
                    self.value[i] = np.nan
        self.bad = bad
        if not want_fixed:
            return
        # fixed-point pair for exact decimal addition
        up = np.clip(-scale, 0, 18)
        pos = np.clip(scale, 0, 18)
        fx = mant_ok & (scale >= -18) & (scale <= 18)
        if any_exp:
            fx &= mant < _BIG // _P10[up]
            mant = mant * _P10[up]
        ip_mag = mant // _P10[pos]
        fr_mag = (mant - ip_mag * _P10[pos]) * _P10[18 - pos]
        # floor-normalise negatives: -(a + f) = (-a - 1) + (1 - f)
        borrow = neg & (fr_mag > 0)
        self.ipart = np.where(neg, -ip_mag - borrow, ip_mag)
        self.frac = np.where(borrow, _BIG - fr_mag, fr_mag)
        self.fixed = fx & ~bad


def _offset_limbs(o: float) -> tuple[int, int, int] | None:
    """``repr(o)`` as an exact fixed-point triple ``(I, F, G)``: o = I + F e-18 + G e-36,
    0 <= F, G < 1e18; None when it needs more than 36 fractional digits or is too large."""
    with localcontext() as ctx:
        ctx.prec = 120
        try:
            d = Decimal(repr(float(o)))
        except (InvalidOperation, ValueError):
            return None
        if not d.is_finite():
            return None
        i = int(d.to_integral_value(rounding="ROUND_FLOOR"))
        x = (d - i).scaleb(36)
        if x != x.to_integral_value() or abs(i) >= _E18 // 4:
            return None
    f, g = divmod(int(x), _E18)
    return i, f, g


def _limb_digits(x: np.ndarray, ndig: int) -> list[np.ndarray]:
    """Decimal digits (most significant first, uint8) of integers 0 <= x < 10**ndig <= 1e15
    given as float64 (exact): floor division by 10 is exact there."""
    out: list[np.ndarray] = [np.empty(0, np.uint8)] * ndig
    for k in range(ndig - 1, -1, -1):
        q = np.floor(x / 10.0)
        out[k] = (x - 10.0 * q).astype(np.uint8)
        x = q
    return out


def _split9(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """0 <= v < 1e18 (int64) as two float64 limbs of nine digits (hi, lo)."""
    hi = v // 1_000_000_000
    lo = v - hi * 1_000_000_000
    return hi.astype(np.float64), lo.astype(np.float64)


def _format_fixed(
    ipart: np.ndarray, frac: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shortest positional decimals of ``ipart + frac e-18 + g e-36`` (floor-normalised:
    0 <= frac, g < 1e18). Returns the concatenated text (uint8) and each number's length."""
    n = ipart.size
    negv = ipart < 0
    has_g = bool(g.any())
    tail = (frac > 0) | (g > 0)
    borrow = negv & tail
    # |v| = im + fm e-18 + gm e-36; for v < 0 with a fraction: (-I-1) + (1e36 - X) e-36
    im = np.where(negv, -ipart - borrow, ipart)
    if has_g:
        gpos = g > 0
        gm = np.where(borrow & gpos, _BIG - g, g)
        fm = np.where(borrow, _BIG - frac - gpos, frac)
    else:
        gm = g
        fm = np.where(borrow, _BIG - frac, frac)
    # fraction digits, most significant first
    fhi, flo = _split9(fm)
    fdig = _limb_digits(fhi, 9)
    if has_g or flo.any():  # digits 10-18 (skipped when all zero: short offsets)
        fdig += _limb_digits(flo, 9)
    if has_g:
        ghi, glo = _split9(gm)
        fdig += [*_limb_digits(ghi, 9), *_limb_digits(glo, 9)]
    nfrac = np.zeros(n, dtype=np.uint8)
    for k, dk in enumerate(fdig):  # position of the last non-zero digit
        np.copyto(nfrac, np.uint8(k + 1), where=dk != 0)
    max_frac = int(nfrac.max()) if n else 0
    # integer digits
    imax = int(im.max()) if n else 0
    max_int = max(len(str(imax)), 1)
    if imax < 10**15:
        idig = _limb_digits(im.astype(np.float64), max_int)
    else:
        hi, lo = _split9(im)
        idig = [*_limb_digits(hi, max_int - 9), *_limb_digits(lo, 9)]
    nint = np.ones(n, dtype=np.int64)
    for k in range(1, max_int):
        nint += im >= _P10[k]
    width = 1 + max_int + 1 + max_frac
    tm = np.empty((width, n), dtype=np.uint8)  # transposed: one row per character position
    for k, dk in enumerate(idig):
        np.add(dk, _CH_0, out=tm[1 + k])
    tm[max_int + 1] = _CH_DOT
    for k in range(max_frac):
        np.add(fdig[k], _CH_0, out=tm[max_int + 2 + k])
    negv &= (im > 0) | tail  # no "-0"
    first = max_int + 1 - nint - negv  # first character of each number
    tm[max_int - nint[negv], np.flatnonzero(negv)] = _CH_MINUS
    last = max_int + 1 + np.where(nfrac > 0, nfrac.astype(np.int64) + 1, 0)
    lens = last - first
    rows = np.ascontiguousarray(tm.T).ravel()
    out_start = np.concatenate(([0], np.cumsum(lens)[:-1]))
    total = int(lens.sum())
    itype = np.int32 if rows.size < 2**31 - 1 else np.int64
    idx = np.repeat((np.arange(n, dtype=np.int64) * width + first - out_start).astype(itype), lens)
    idx += np.arange(total, dtype=itype)
    return np.take(rows, idx), lens


def _gather_texts(
    lens: np.ndarray, sources: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> np.ndarray:
    """Concatenate texts from several groups into one order.

    ``sources``: (positions in the final order, group text, group lengths)."""
    total = int(lens.sum())
    out = np.empty(total, dtype=np.uint8)
    out_start = np.concatenate(([0], np.cumsum(lens)[:-1]))
    for where, text, glen in sources:
        if where.size == 0:
            continue
        gstart = np.concatenate(([0], np.cumsum(glen)[:-1]))
        dst = np.repeat(out_start[where] - gstart, glen) + np.arange(int(glen.sum()))
        out[dst] = text
    return out


def _moved_tokens(
    buf: np.ndarray, tstart: np.ndarray, tlen: np.ndarray, offs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, _Numbers]:
    """New text of tokens (1-D, file order) each moved by its own ``offs`` value (the few
    distinct offsets of the axes). Returns (concatenated text, lengths, parsed numbers)."""
    nums = _Numbers(buf, tstart, tlen)
    n = tstart.size
    oi = np.zeros(n, dtype=np.int64)
    of = np.zeros(n, dtype=np.int64)
    og = np.zeros(n, dtype=np.int64)
    use = nums.fixed.copy()
    for o in np.unique(offs).tolist():
        m = offs == o
        limbs = _offset_limbs(o)
        if limbs is None:
            use &= ~m
        else:
            oi[m], of[m], og[m] = limbs
    lens = np.zeros(n, dtype=np.int64)
    groups = []
    if use.all():
        f = nums.frac + of
        carry = f >= _BIG
        f -= carry * _BIG
        text, lens = _format_fixed(nums.ipart + oi + carry, f, og)
        return text, lens, nums
    sel = np.flatnonzero(use)
    if sel.size:
        f = nums.frac[sel] + of[sel]
        carry = f >= _BIG
        f -= carry * _BIG
        text, glen = _format_fixed(nums.ipart[sel] + oi[sel] + carry, f, og[sel])
        lens[sel] = glen
        groups.append((sel, text, glen))
    rest = np.flatnonzero(~use)
    texts = [
        repr(v + o).encode()
        for v, o in zip(nums.value[rest].tolist(), offs[rest].tolist(), strict=True)
    ]
    glen = np.fromiter(map(len, texts), dtype=np.int64, count=len(texts))
    lens[rest] = glen
    groups.append((rest, np.frombuffer(b"".join(texts), dtype=np.uint8), glen))
    return _gather_texts(lens, groups), lens, nums


def _splice(
    buf: np.ndarray,
    size: int,
    old_start: np.ndarray,
    old_len: np.ndarray,
    new_text: np.ndarray,
    new_len: np.ndarray,
) -> tuple[memoryview, np.ndarray, memoryview]:
    """``buf[:size]`` with its sorted, disjoint byte spans replaced by the new texts, as
    three parts: the untouched bytes before the first span, the rewritten middle, and the
    untouched bytes after the last span (only the middle is rebuilt)."""
    if old_start.size == 0:
        whole = memoryview(buf[:size])
        return whole, np.zeros(0, np.uint8), whole[size:]
    lo = int(old_start[0])
    hi = int(old_start[-1] + old_len[-1])
    s = old_start.size
    pattern = np.zeros(2 * s - 1, dtype=bool)
    pattern[1::2] = True  # runs: token, gap, token, ..., token (True = original bytes)
    src_runs = np.empty(2 * s - 1, dtype=np.int64)
    src_runs[0::2] = old_len
    src_runs[1::2] = old_start[1:] - (old_start[:-1] + old_len[:-1])
    out_runs = src_runs.copy()
    out_runs[0::2] = new_len
    keep = np.repeat(pattern, src_runs)
    is_old = np.repeat(pattern, out_runs)
    mid = np.empty(int(out_runs.sum()), dtype=np.uint8)
    mid[is_old] = buf[lo:hi][keep]
    mid[~is_old] = new_text
    view = memoryview(buf)
    return view[:lo], mid, view[hi:size]


def _check_offset(offset: Offset) -> tuple[float, float, float]:
    try:
        o = tuple(float(c) for c in offset)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"offset must be three numbers, got {offset!r}") from exc
    if len(o) != 3 or not all(np.isfinite(o)):
        raise ValueError(f"offset must be three finite numbers, got {offset!r}")
    return o  # type: ignore[return-value]


def _line_number(buf: np.ndarray, pos: int) -> int:
    return int(np.count_nonzero(buf[:pos] == 10)) + 1


def _check_turn(yaw: float, up: int) -> tuple[float, int]:
    try:
        y = float(yaw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"yaw must be a number (radians), got {yaw!r}") from exc
    if not np.isfinite(y):
        raise ValueError(f"yaw must be finite, got {yaw!r}")
    if isinstance(up, bool) or not isinstance(up, int | np.integer) or not 0 <= int(up) <= 2:
        raise ValueError(f"up must be the axis index 0, 1 or 2, got {up!r}")
    return y, int(up)


def _turn_axes(up: int) -> tuple[int, int]:
    """The two axes a turn about ``up`` mixes (the cyclic pair after it, as yaw_matrix)."""
    return (up + 1) % 3, (up + 2) % 3


def _turn_pair(
    r: np.ndarray, up: int, pa: np.ndarray, pb: np.ndarray, oa: float = 0.0, ob: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Components ``a, b`` (see :func:`_turn_axes`) of ``R p + o`` in float64, from the
    float64 components ``pa, pb`` (R's row and column ``up`` are exactly the unit vector, so
    the ``up`` component takes no part). Elementwise, no BLAS: the result does not depend
    on the machine."""
    a, b = _turn_axes(up)
    na = r[a, a] * pa + r[a, b] * pb
    nb = r[b, a] * pa + r[b, b] * pb
    if oa != 0.0:
        na += oa
    if ob != 0.0:
        nb += ob
    return na, nb


_FLOAT_TEXT = 32  # the longest float64 repr is 24 characters ("-2.2250738585072014e-308")


def _float_texts(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Text of float64 values as the shortest repr (concatenated uint8, lengths).

    Choice: the shortest string that reads back as exactly this float64 (Python's ``repr``;
    numpy's float-to-bytes cast runs the same Dragon4 "unique" algorithm in C, identical
    output, no Python loop). Unlike a fixed ``%.9g`` it loses nothing of the float64 result
    (a reader gets the very value computed, so turning back by -yaw is accurate to float64
    rounding, not to 9 digits), and it is never longer than 17 significant digits."""
    s = np.ascontiguousarray(values, dtype=np.float64).ravel().astype(f"S{_FLOAT_TEXT}")
    u = s.view(np.uint8).reshape(-1, _FLOAT_TEXT)
    keep = u != 0
    return u[keep], keep.sum(axis=1, dtype=np.int64)


Group = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # old start/len, text, new len


def _splice_groups(
    buf: np.ndarray, size: int, groups: list[Group]
) -> tuple[memoryview, np.ndarray, memoryview]:
    """:func:`_splice` of several groups of disjoint rewritten tokens (any order)."""
    groups = [g for g in groups if g[0].size]
    if not groups:
        return _splice(buf, size, np.zeros(0, np.int64), np.zeros(0, np.int64), buf[:0], buf[:0])
    starts = np.concatenate([g[0] for g in groups])
    olen = np.concatenate([g[1] for g in groups])
    nlen = np.concatenate([g[3] for g in groups])
    order = np.argsort(starts, kind="stable")
    pos = np.empty_like(order)
    pos[order] = np.arange(order.size)
    sources, k = [], 0
    for s0, _, text, glen in groups:
        sources.append((pos[k : k + s0.size], text, glen))
        k += s0.size
    lens = nlen[order]
    text = _gather_texts(lens, sources)
    return _splice(buf, size, starts[order], olen[order], text, lens)


def _turned_text_groups(
    buf: np.ndarray,
    ts: np.ndarray,
    tl: np.ndarray,
    r: np.ndarray,
    up: int,
    o: tuple[float, float, float],
    on_bad,
) -> list[Group]:
    """Rewritten tokens of the (n, 3) number spans ``ts``/``tl`` turned by ``r`` about
    ``up`` and moved by ``o``: components a, b as the shortest repr of the float64 result,
    component ``up`` by the exact decimal sum (kept as it is when ``o[up]`` is 0).
    ``on_bad(nums, starts, lens)`` raises for tokens that are not numbers."""
    a, b = _turn_axes(up)
    groups: list[Group] = []
    if ts.shape[0] == 0:
        return groups
    ps = np.ascontiguousarray(ts[:, [a, b]]).ravel()
    pl = np.ascontiguousarray(tl[:, [a, b]]).ravel()
    nums = _Numbers(buf, ps, pl, want_fixed=False)
    on_bad(nums, ps, pl)
    val = nums.value.reshape(-1, 2)
    na, nb = _turn_pair(r, up, val[:, 0], val[:, 1], o[a], o[b])
    text, lens = _float_texts(np.stack((na, nb), axis=1))
    groups.append((ps, pl, text, lens))
    if o[up] != 0.0:
        us = np.ascontiguousarray(ts[:, up])
        ul = np.ascontiguousarray(tl[:, up])
        text, lens, nums = _moved_tokens(buf, us, ul, np.full(us.size, o[up]))
        on_bad(nums, us, ul)
        groups.append((us, ul, text, lens))
    return groups


# ---------------------------------------------------------------- OBJ


def _is_text(head: bytes) -> bool:
    return b"\x00" not in head


def _keyword_spans(
    buf: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    path: Path,
    keyword: bytes = b"v",
    what: str = "vertex line with fewer than three coordinates",
) -> tuple[np.ndarray, np.ndarray]:
    """Spans ``(start, len)``, each (n, 3), of the first three numbers of every line whose
    first token is ``keyword``, in file order (``starts``/``ends``: all line bounds)."""
    if starts.size == 0:
        return np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64)
    k = len(keyword)
    first = buf[starts]
    is_kw = first == keyword[0]
    for i in range(1, k):
        is_kw &= buf[starts + i] == keyword[i]
    is_kw &= _WS_TABLE[buf[starts + k]]  # keyword alone: short line, below
    vstart = starts[is_kw] + k
    vend = ends[is_kw]
    # indented lines (rare): find their first token by hand
    ind = np.flatnonzero((first == 32) | (first == 9))
    if ind.size:
        data = buf[: int(ends[-1])].tobytes()
        extra_s, extra_e = [], []
        for i in ind.tolist():
            m = _TOKEN_RE.search(data, int(starts[i]), int(ends[i]))
            if m and m.group() == keyword:
                extra_s.append(m.end())
                extra_e.append(int(ends[i]))
        if extra_s:
            vstart = np.concatenate((vstart, np.array(extra_s, np.int64)))
            vend = np.concatenate((vend, np.array(extra_e, np.int64)))
            order = np.argsort(vstart, kind="stable")
            vstart, vend = vstart[order], vend[order]
    tstart, tlen = _line_tokens(buf, vstart, vend, (0, 1, 2))
    short = np.flatnonzero((tlen == 0).any(axis=1))
    if short.size:
        line = _line_number(buf, int(vstart[short[0]]))
        raise InputError(what, file=path, where=f"line {line}")
    return tstart, tlen


def _obj_lines(buf: np.ndarray, size: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not _is_text(buf[: min(size, 65536)].tobytes()):
        raise InputError("not an OBJ file (binary data)", file=path)
    return _line_bounds(buf[:size])


def _vertex_spans(buf: np.ndarray, size: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Spans ``(start, len)``, each (V, 3), of x y z of every ``v`` line, in file order."""
    starts, ends = _obj_lines(buf, size, path)
    return _keyword_spans(buf, starts, ends, path)


def _raise_bad(
    buf: np.ndarray,
    nums: _Numbers,
    tstart: np.ndarray,
    tlen: np.ndarray,
    path: Path,
    what: str = "vertex coordinate",
) -> None:
    if nums.bad.any():
        k = int(np.flatnonzero(nums.bad)[0])
        pos = int(tstart.ravel()[k])
        tok = buf[pos : pos + int(tlen.ravel()[k])].tobytes().decode("latin-1")
        raise InputError(
            f"{what} {tok!r} is not a number",
            file=path,
            where=f"line {_line_number(buf, pos)}",
        )


def read_obj_vertices(path: Path) -> np.ndarray:
    """Vertex positions (V, 3) float64 of an OBJ file: the first three numbers of every
    ``v`` line, in file order (values equal ``float(text)``). Faces are not parsed.

    Raises InputError (naming the file) for a missing/unreadable file, binary data or a
    malformed vertex line. An OBJ without vertices gives a (0, 3) array."""
    path = Path(path)
    data = _read_bytes(path)
    buf = _padded(data)
    tstart, tlen = _vertex_spans(buf, len(data), path)
    nums = _Numbers(buf, tstart, tlen, want_fixed=False)
    _raise_bad(buf, nums, tstart, tlen, path)
    return nums.value.reshape(-1, 3)


def obj_has_vertices(path: Path, chunk_bytes: int = 1 << 16) -> bool:
    """Cheap check: does the OBJ contain a ``v`` line? Reads the file in chunks until one
    is found (normally within the first chunk). Raises InputError for binary data or an
    unreadable file."""
    pat = re.compile(rb"(?m)^[ \t]*v[ \t]")
    fh = _open_input(path)
    with fh:
        tail = b""
        first = True
        while True:
            try:
                chunk = fh.read(chunk_bytes)
            except OSError as exc:
                raise InputError(f"cannot read the frame ({exc.strerror or exc})",
                                 file=path) from exc
            if first and not _is_text(chunk[:65536]):
                raise InputError("not an OBJ file (binary data)", file=path)
            first = False
            if not chunk:
                return False
            buf = tail + chunk
            if pat.search(buf):
                return True
            cut = buf.rfind(b"\n")
            tail = buf[cut:] if cut >= 0 else buf[-4096:]


def translate_obj(src: Path, dst: Path, offset: Offset, yaw: float = 0.0, up: int = 1) -> None:
    """Write ``src`` moved by ``offset`` (file units) to ``dst``, atomically (spec, step 6
    "Apply to the 3D video").

    Only the first three numbers of ``v`` lines change (exact decimal sum, see the module
    docstring); a coordinate whose offset is 0 keeps its text; all other bytes are copied. A
    zero offset copies the file unchanged. Raises InputError (naming ``src``) for unreadable
    or malformed input and OutputError when ``dst`` cannot be written.

    ``yaw`` (radians) != 0: first turn about axis ``up`` through the file's origin, p' =
    yaw_matrix(yaw, up) @ p + offset, and turn the ``vn`` normals by the same matrix (module
    docstring); ``yaw == 0`` is the plain translate above, byte for byte."""
    yaw, up = _check_turn(yaw, up)
    if yaw != 0.0:
        _turn_obj(Path(src), Path(dst), _check_offset(offset), yaw, up)
        return
    src, dst = Path(src), Path(dst)
    o = _check_offset(offset)
    if o == (0.0, 0.0, 0.0):
        if not src.is_file():
            _read_bytes(src)  # raises the right InputError
        _atomic_copy(src, dst)
        return
    data = _read_bytes(src)
    buf = _padded(data)
    tstart, tlen = _vertex_spans(buf, len(data), src)
    axes = [a for a in range(3) if o[a] != 0.0]
    if tstart.shape[0] == 0:
        _atomic_write(dst, data)
        return
    ts = tstart[:, axes].ravel()  # file order: line-major, axis-minor
    tl = tlen[:, axes].ravel()
    offs = np.tile(np.array([o[a] for a in axes]), tstart.shape[0])
    text, lens, nums = _moved_tokens(buf, ts, tl, offs)
    _raise_bad(buf, nums, ts, tl, src)
    _atomic_write(dst, *_splice(buf, len(data), ts, tl, text, lens))


def _turn_obj(src: Path, dst: Path, o: tuple[float, float, float], yaw: float, up: int) -> None:
    data = _read_bytes(src)
    buf = _padded(data)
    starts, ends = _obj_lines(buf, len(data), src)
    r = yaw_matrix(yaw, up)
    vs, vl = _keyword_spans(buf, starts, ends, src)
    ns, nl = _keyword_spans(
        buf, starts, ends, src, b"vn", "normal line with fewer than three components"
    )

    def bad_v(nums: _Numbers, ts: np.ndarray, tl: np.ndarray) -> None:
        _raise_bad(buf, nums, ts, tl, src)

    def bad_n(nums: _Numbers, ts: np.ndarray, tl: np.ndarray) -> None:
        _raise_bad(buf, nums, ts, tl, src, "normal component")

    groups = _turned_text_groups(buf, vs, vl, r, up, o, bad_v)
    groups += _turned_text_groups(buf, ns, nl, r, up, (0.0, 0.0, 0.0), bad_n)
    _atomic_write(dst, *_splice_groups(buf, len(data), groups))
