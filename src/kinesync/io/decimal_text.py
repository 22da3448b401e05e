"""Numbers in text, exactly: the arithmetic behind the lossless OBJ and ASCII PLY rewrite.

Every function works on a whole file's bytes at once (a ``uint8`` array) and on the byte
spans ``(start, length)`` of the number tokens in it; the per-token work runs in numba
kernels compiled once and cached on disk (``cache=True``), so no Python runs per vertex.

- :func:`parse_floats`: token -> float64 equal to ``float(token)`` (Clinger's fast path:
  an integer mantissa below 2**53 times or over an exact power of ten is correctly rounded;
  the rare other tokens, ``nan``/``inf`` included, go through Python's ``float``).
- :func:`moved_texts`: the new text of each token moved by an offset: the **exact decimal
  sum** of the token's text and ``repr(offset)`` (the shortest decimal that is that
  float64), written as the shortest positional decimal (no exponent, no trailing zeros, no
  ``-0``). Integer-mantissa arithmetic: both numbers become decimal digit strings aligned at
  the decimal point and are added (or subtracted) digit by digit, so no rounding happens;
  translating back by ``-offset`` restores the source value exactly. Tokens whose exact sum
  needs more than :data:`MAX_DIGITS` digit positions (integer digits + 1 + fractional
  digits), or that are not plain decimals (``nan``, ``inf``), fall back to
  ``repr(float(token) + offset)``, exact for the float64 sum.
- :func:`float_texts`: shortest repr of float64 values (turned coordinates).
- :func:`splice`: the file with its number spans replaced by new texts.
"""

from __future__ import annotations

from collections.abc import Sequence
from decimal import Decimal, InvalidOperation

import numpy as np

from kinesync.io.float_text import join_rows, put_low
from kinesync.io.kernel import borrow, inline_kernel, kernel

__all__ = [
    "MANT_MAX",
    "MAX_DIGITS",
    "Texts",
    "concat_texts",
    "float_texts",
    "int_texts",
    "join_rows",
    "line_bounds",
    "line_tokens",
    "moved_texts",
    "parse_floats",
    "splice",
]

MAX_DIGITS = 64  # digits of an exact sum (integer + fraction) done by the kernel
_OK, _PYTHON, _BAD = 0, 1, 2  # token status from the kernels
P10 = np.array([10.0**k for k in range(23)])  # exact powers of ten (float64)

Texts = tuple[np.ndarray, np.ndarray, np.ndarray]  # (text bytes, start in text, length)

_jit = kernel  # numba, cached; recompiled when any kernel module changes (io/kernel.py)
# small helpers called per token with arrays: inlined in numba's IR (no reference counting
# of the arrays per call, which costs more than the work itself)
_inline = inline_kernel


# ---------------------------------------------------------------- tokens


@_jit
def _line_tokens_kernel(buf, starts, ends, cols, ts, tl):
    """Spans of the whitespace-separated tokens number ``cols`` (sorted) of each line."""
    buf, starts, ends, cols = borrow(buf), borrow(starts), borrow(ends), borrow(cols)
    ts, tl = borrow(ts), borrow(tl)
    k = cols.size
    last = cols[k - 1]
    for i in range(starts.size):
        p = starts[i]
        e = ends[i]
        col = 0
        j = 0
        while p < e and j < k:
            while p < e and buf[p] <= 32:
                p += 1
            if p >= e:
                break
            q = p
            while q < e and buf[q] > 32:
                q += 1
            if col == cols[j]:
                ts[i, j] = p
                tl[i, j] = q - p
                j += 1
            col += 1
            if col > last:
                break
            p = q


def line_tokens(
    buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, cols: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Byte spans ``(start, len)``, each ``(n, len(cols))``, of the whitespace-separated
    tokens number ``cols`` (0-based, distinct) of each byte range ``[starts, ends)``
    (bytes <= 32 separate tokens); ``len`` is 0 where a line has too few tokens."""
    n = starts.size
    k = len(cols)
    c = np.asarray(cols, np.int64)
    order = np.argsort(c, kind="stable")
    ts = np.zeros((n, k), np.int64)
    tl = np.zeros((n, k), np.int64)
    if n and k:
        _line_tokens_kernel(
            buf,
            np.ascontiguousarray(starts, np.int64),
            np.ascontiguousarray(ends, np.int64),
            np.ascontiguousarray(c[order]),
            ts,
            tl,
        )
    if np.any(order != np.arange(k)):
        inv = np.empty(k, np.int64)
        inv[order] = np.arange(k)
        ts, tl = ts[:, inv], tl[:, inv]
    return ts, tl


# ---------------------------------------------------------------- parsing


#: The largest integer mantissa the one-pass parse converts (2**53: every integer up to it
#: is a float64, so mantissa / 10**k is one correctly rounded division, Clinger's fast path).
MANT_MAX = 9007199254740992


@_inline
def scan_decimal(buf, p, size):
    """One pass over a plain decimal ``[+-]digits[.digits]`` starting at ``buf[p]``: its
    integer mantissa in int64 (every digit, leading zeros included, decimal point ignored)
    without a scratch array. Returns (negative, mantissa, digits, fractional digits, end,
    plain):
    ``end`` is where the scan stopped; ``plain`` is True when the token ends there (a byte
    <= 32 or ``size``), has 1 to 18 digits and no exponent: then the value is exactly
    +-mantissa * 10**-fractional digits. Otherwise the caller takes the general path."""
    neg = False
    q = p
    if q < size and (buf[q] == 45 or buf[q] == 43):  # - +
        neg = buf[q] == 45
        q += 1
    mant = 0
    d0 = q
    while q < size:
        c = int(buf[q]) - 48
        if c < 0 or c > 9:
            break
        mant = mant * 10 + c
        q += 1
    nd = q - d0
    nfrac = 0
    if q < size and buf[q] == 46:  # .
        q += 1
        f0 = q
        while q < size:
            c = int(buf[q]) - 48
            if c < 0 or c > 9:
                break
            mant = mant * 10 + c
            q += 1
        nfrac = q - f0
        nd += nfrac
    plain = 0 < nd <= 18 and (q == size or buf[q] <= 32)
    return neg, mant, nd, nfrac, q, plain


@_jit
def parse_token(buf, p, e, p10):
    """float(buf[p:e]) by Clinger's fast path: (value, ok); ok False when the token is not
    a plain decimal or is outside the fast path (then Python's float decides). Plain
    tokens of at most 18 digits without exponent take one pass (:func:`scan_decimal`)."""
    if p < e:
        neg, mant, _, nfrac, q, plain = scan_decimal(buf, p, e)
        if q == e and plain and mant <= MANT_MAX:
            v = mant / p10[nfrac]
            return (-v if neg else v), True
    return parse_general(buf, p, e, p10)


@_jit
def parse_general(buf, p, e, p10):
    """float(buf[p:e]) by Clinger's fast path, any plain decimal with exponent: (value,
    ok) as :func:`parse_token`."""
    if p >= e:
        return 0.0, False
    neg = False
    c = buf[p]
    if c == 45 or c == 43:  # - +
        neg = c == 45
        p += 1
    mant = np.uint64(0)
    sig = 0  # significant digits in mant
    nd = 0  # mantissa digits seen
    nfrac = 0
    dot = False
    while p < e:
        c = buf[p]
        if 48 <= c <= 57:
            nd += 1
            if dot:
                nfrac += 1
            if sig > 0 or c != 48:
                sig += 1
                if sig <= 19:
                    mant = mant * np.uint64(10) + np.uint64(c - 48)
            p += 1
        elif c == 46 and not dot:
            dot = True
            p += 1
        else:
            break
    expo = 0
    if p < e and (buf[p] | 32) == 101:  # e or E
        p += 1
        eneg = False
        if p < e and (buf[p] == 45 or buf[p] == 43):
            eneg = buf[p] == 45
            p += 1
        ned = 0
        while p < e and 48 <= buf[p] <= 57:
            if ned < 6:
                expo = expo * 10 + (buf[p] - 48)
            ned += 1
            p += 1
        if ned == 0 or ned > 5:
            return 0.0, False
        if eneg:
            expo = -expo
    if p != e or nd == 0:
        return 0.0, False
    scale = nfrac - expo
    if sig > 19 or mant >= np.uint64(1) << np.uint64(53) or scale > 22 or scale < -22:
        return 0.0, False
    v = float(mant)
    if scale >= 0:
        v = v / p10[scale]
    else:
        v = v * p10[-scale]
    return (-v if neg else v), True


@_jit
def _parse_kernel(buf, ts, tl, p10, out, status):
    buf, ts, tl, p10, out = borrow(buf), borrow(ts), borrow(tl), borrow(p10), borrow(out)
    status = borrow(status)
    for i in range(ts.size):
        v, ok = parse_token(buf, ts[i], ts[i] + tl[i], p10)
        out[i] = v
        status[i] = _OK if ok else _PYTHON


def _flat(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64).ravel()


def parse_floats(
    buf: np.ndarray, ts: np.ndarray, tl: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """float64 values (each equal to ``float(token)``) of the tokens at spans ``ts``/``tl``
    (any shape, flattened) and a bool mask of the tokens that are not numbers."""
    ts, tl = _flat(ts), _flat(tl)
    out = np.zeros(ts.size)
    status = np.zeros(ts.size, np.uint8)
    if ts.size:
        _parse_kernel(buf, ts, tl, P10, out, status)
    bad = np.zeros(ts.size, dtype=bool)
    slow = np.flatnonzero(status != _OK)
    if slow.size:
        for i in slow.tolist():
            tok = buf[ts[i] : ts[i] + tl[i]].tobytes()
            try:
                out[i] = float(tok)
            except ValueError:
                out[i] = np.nan
                bad[i] = True
    return out, bad


# ---------------------------------------------------------------- exact decimal sums


@_jit
def _digits_of(buf, p, e, scratch):
    """Parse a plain decimal token into ``scratch`` (its significant digits, most
    significant first, no leading zeros). Returns (status, negative, n digits, F): the
    value is +-int(digits) * 10**-F with F >= 0 (trailing zeros of a fraction dropped)."""
    maxd = scratch.size
    neg = False
    if p < e and (buf[p] == 45 or buf[p] == 43):
        neg = buf[p] == 45
        p += 1
    n = 0
    nfrac = 0
    nd = 0
    dot = False
    while p < e:
        c = buf[p]
        if 48 <= c <= 57:
            nd += 1
            if dot:
                nfrac += 1
            if n > 0 or c != 48:
                if n >= maxd:
                    return _PYTHON, neg, 0, 0
                scratch[n] = c - 48
                n += 1
            p += 1
        elif c == 46 and not dot:
            dot = True
            p += 1
        else:
            break
    expo = 0
    if p < e and (buf[p] | 32) == 101:
        p += 1
        eneg = False
        if p < e and (buf[p] == 45 or buf[p] == 43):
            eneg = buf[p] == 45
            p += 1
        ned = 0
        while p < e and 48 <= buf[p] <= 57:
            if ned < 6:
                expo = expo * 10 + (buf[p] - 48)
            ned += 1
            p += 1
        if ned == 0 or ned > 5:
            return _PYTHON, neg, 0, 0
        if eneg:
            expo = -expo
    if p != e or nd == 0:
        return _PYTHON, neg, 0, 0
    if n == 0:
        return _OK, neg, 0, 0
    f = nfrac - expo
    while f > 0 and scratch[n - 1] == 0:  # 1.500 -> 15 e-1
        n -= 1
        f -= 1
    if f < 0:  # 12e3 -> 12000
        if n - f > maxd:
            return _PYTHON, neg, 0, 0
        for k in range(-f):
            scratch[n + k] = 0
        n -= f
        f = 0
    if f > maxd or n > maxd:
        return _PYTHON, neg, 0, 0
    return _OK, neg, n, f


@_jit
def write_sum(buf, p, e, k, o_neg, o_dig, o_n, o_f, o_int, a, r, text, pos):
    """Write at ``text[pos:]`` the shortest positional decimal of the exact sum of the token
    ``buf[p:e]`` and offset ``k`` of the table (``o_neg``, digits ``o_dig``, ``o_n`` digits,
    ``o_f`` fractional, ``o_int`` the digits as an integer or -1). ``a``, ``r``: scratch.
    Returns (new pos, status). Tokens of :func:`scan_decimal`'s fast path with an offset of
    at most 17 digits whose aligned sum fits 18 digits take :func:`write_int_sum`."""
    if o_int[k] >= 0:
        neg, mant, nd, nf, q, plain = scan_decimal(buf, p, e)
        if plain and q == e:
            w = write_int_sum(neg, mant, nd, nf, o_neg[k], o_int[k], o_n[k], o_f[k], text, pos)
            if w >= 0:
                return w, _OK
    return write_sum_digits(buf, p, e, k, o_neg, o_dig, o_n, o_f, o_int, a, r, text, pos)


@_inline
def write_int_sum(neg, mant, nd, nf, bneg, bint, bn, bf, text, pos):
    """Write at ``text[pos:]`` the shortest positional decimal (no exponent, no trailing
    zeros, no ``-0``) of the exact sum of +-``mant`` * 10**-``nf`` (``nd`` digits) and the
    offset +-``bint`` * 10**-``bf`` (``bn`` digits), both aligned at the decimal point in
    int64. Returns the new position, or -1 (nothing written) when an aligned operand would
    need more than 18 digits (then the digit-array path decides)."""
    ff = nf if nf > bf else bf
    if nd + ff - nf > 18 or bn + ff - bf > 18:
        return -1
    av = mant * I10[ff - nf]
    bv = bint * I10[ff - bf]
    sv = (-av if neg else av) + (-bv if bneg else bv)
    rneg = sv < 0
    u = np.uint64(-sv if rneg else sv)
    ten = np.uint64(10)
    while ff > 0:  # trailing zeros of the fraction
        t = u // ten
        if t * ten != u:
            break
        u = t
        ff -= 1
    if u == 0:
        text[pos] = 48
        return pos + 1
    nds = 1
    while nds < 20 and u >= U10[nds]:
        nds += 1
    if rneg:
        text[pos] = 45
        pos += 1
    if nds <= ff:  # |sum| < 1: "0." and the fraction's leading zeros
        text[pos] = 48
        text[pos + 1] = 46
        pos += 2
        for _ in range(ff - nds):
            text[pos] = 48
            pos += 1
        put_low(u, nds, text, pos + nds)
        return pos + nds
    if ff == 0:
        put_low(u, nds, text, pos + nds)
        return pos + nds
    end = pos + nds + 1  # the fraction first, backwards: no division by a variable
    u = put_low(u, ff, text, end)
    text[end - ff - 1] = 46
    put_low(u, nds - ff, text, end - ff - 1)
    return end


#: Powers of ten as uint64 (the digit count of a sum) and int64 (aligning a mantissa).
U10 = np.array([10**k for k in range(20)], dtype=np.uint64)
I10 = np.array([10**k for k in range(19)], dtype=np.int64)


@_jit
def write_sum_digits(buf, p, e, k, o_neg, o_dig, o_n, o_f, o_int, a, r, text, pos):
    """:func:`write_sum` by digit arrays (any token of up to :data:`MAX_DIGITS` digit
    positions): the general path, and the reference the int64 path is tested against."""
    buf, o_neg, o_dig, o_n = borrow(buf), borrow(o_neg), borrow(o_dig), borrow(o_n)
    o_f, o_int, a, r, text = borrow(o_f), borrow(o_int), borrow(a), borrow(r), borrow(text)
    st, neg, n, f = _digits_of(buf, p, e, a)
    if st != _OK:
        return pos, st
    bneg = o_neg[k]
    bn = o_n[k]
    bf = o_f[k]
    ff = max(f, bf)  # fractional digits of the sum
    ia = n - f  # integer digits (may be <= 0)
    ib = bn - bf
    ii = max(ia, ib, 0) + 1
    length = ii + ff
    maxd = o_dig.shape[1]
    if length > maxd:
        return pos, _PYTHON
    if length <= 18 and o_int[k] >= 0:
        # int64 fast path: |a|, |b| < 10**17 in units of 10**-ff
        av = 0
        for j in range(n):
            av = av * 10 + a[j]
        for _ in range(ff - f):
            av *= 10
        bv = o_int[k]
        for _ in range(ff - bf):
            bv *= 10
        sv = (-av if neg else av) + (-bv if bneg else bv)
        rneg = sv < 0
        sv = -sv if rneg else sv
        nz = 0
        while sv > 0:
            r[nz] = sv % 10
            sv //= 10
            nz += 1
        for j in range(nz, length):
            r[j] = 0
    else:
        sa = ff - f
        sb = ff - bf
        if neg == bneg:
            carry = 0
            for j in range(length):
                da = 0
                ja = j - sa
                if 0 <= ja < n:
                    da = a[n - 1 - ja]
                db = 0
                jb = j - sb
                if 0 <= jb < bn:
                    db = o_dig[k, bn - 1 - jb]
                sd = da + db + carry
                carry = 1 if sd >= 10 else 0
                r[j] = sd - 10 * carry
            rneg = neg
        else:
            cmp = 0  # compare |a| and |b| from the most significant digit
            for j in range(length - 1, -1, -1):
                da = 0
                ja = j - sa
                if 0 <= ja < n:
                    da = a[n - 1 - ja]
                db = 0
                jb = j - sb
                if 0 <= jb < bn:
                    db = o_dig[k, bn - 1 - jb]
                if da != db:
                    cmp = 1 if da > db else -1
                    break
            owe = 0
            for j in range(length):
                da = 0
                ja = j - sa
                if 0 <= ja < n:
                    da = a[n - 1 - ja]
                db = 0
                jb = j - sb
                if 0 <= jb < bn:
                    db = o_dig[k, bn - 1 - jb]
                if cmp < 0:
                    da, db = db, da
                sd = da - db - owe
                owe = 1 if sd < 0 else 0
                r[j] = sd + 10 * owe
            rneg = neg if cmp >= 0 else bneg
    # shortest positional text of +-r * 10**-ff
    tz = 0
    while tz < ff and r[tz] == 0:
        tz += 1
    top = length - 1
    while top >= ff and r[top] == 0:
        top -= 1
    zero = top < ff and tz == ff
    if rneg and not zero:
        text[pos] = 45
        pos += 1
    if top < ff:
        text[pos] = 48
        pos += 1
    else:
        for j in range(top, ff - 1, -1):
            text[pos] = 48 + r[j]
            pos += 1
    if tz < ff:
        text[pos] = 46
        pos += 1
        for j in range(ff - 1, tz - 1, -1):
            text[pos] = 48 + r[j]
            pos += 1
    return pos, _OK


@_jit
def _moved_kernel(buf, ts, tl, oidx, o_neg, o_dig, o_n, o_f, o_int, text, tstart, tlen,
                  status):
    buf, ts, tl, oidx, o_neg = borrow(buf), borrow(ts), borrow(tl), borrow(oidx), borrow(o_neg)
    o_dig, o_n, o_f, o_int = borrow(o_dig), borrow(o_n), borrow(o_f), borrow(o_int)
    text, tstart, tlen, status = borrow(text), borrow(tstart), borrow(tlen), borrow(status)
    maxd = o_dig.shape[1]
    a = np.zeros(maxd, np.uint8)
    r = np.zeros(maxd + 2, np.uint8)
    pos = 0
    for i in range(ts.size):
        tstart[i] = pos
        q, st = write_sum(buf, ts[i], ts[i] + tl[i], oidx[i], o_neg, o_dig, o_n, o_f, o_int,
                          a, r, text, pos)
        status[i] = st
        tlen[i] = q - pos
        pos = q
    return pos


def _offset_digits(o: float) -> tuple[bool, list[int], int] | None:
    """``repr(o)`` as (negative, digits, F): +-int(digits) * 10**-F; None if not finite."""
    try:
        d = Decimal(repr(float(o)))
    except (InvalidOperation, ValueError):
        return None
    if not d.is_finite():
        return None
    sign, digits, exp = d.as_tuple()
    ds = list(digits)
    while len(ds) > 1 and ds[0] == 0:
        ds.pop(0)
    if ds == [0]:
        ds = []
    f = -int(exp)
    while f > 0 and ds and ds[-1] == 0:
        ds.pop()
        f -= 1
    if f < 0:
        ds += [0] * (-f)
        f = 0
    if not ds:
        f = 0
    return bool(sign), ds, f


def offset_table(offsets: np.ndarray) -> tuple[np.ndarray, ...]:
    """The distinct offsets as the digit table of :func:`write_sum`: (negative, digits,
    number of digits, fractional digits, digits as an int64 or -1, unusable)."""
    k = len(offsets)
    o_neg = np.zeros(k, dtype=np.bool_)
    o_dig = np.zeros((k, MAX_DIGITS), np.uint8)
    o_n = np.zeros(k, np.int64)
    o_f = np.zeros(k, np.int64)
    o_int = np.full(k, -1, np.int64)
    unusable = np.zeros(k, dtype=bool)
    for j, o in enumerate(np.asarray(offsets, np.float64).tolist()):
        od = _offset_digits(o)
        if od is None or len(od[1]) > MAX_DIGITS or od[2] > MAX_DIGITS:
            unusable[j] = True
            continue
        o_neg[j], ds, o_f[j] = od[0], od[1], od[2]
        o_n[j] = len(ds)
        o_dig[j, : len(ds)] = ds
        if len(ds) <= 17:
            o_int[j] = int("".join(map(str, ds)) or "0")
    return o_neg, o_dig, o_n, o_f, o_int, unusable


def moved_texts(
    buf: np.ndarray, ts: np.ndarray, tl: np.ndarray, offs: np.ndarray
) -> tuple[Texts, np.ndarray]:
    """New text of the tokens at ``ts``/``tl`` (1-D, file order), each moved by its own
    value of ``offs`` (a few distinct offsets, one per axis): the exact decimal sum, or for
    tokens outside the exact range the shortest repr of ``float(token) + offset``.

    Returns ``((text, start, length), bad)``; ``bad`` marks the tokens that are not numbers
    (their new text is empty)."""
    ts, tl = _flat(ts), _flat(tl)
    offs = np.ascontiguousarray(offs, dtype=np.float64).ravel()
    n = ts.size
    tstart = np.zeros(n, np.int64)
    tlen = np.zeros(n, np.int64)
    status = np.zeros(n, np.uint8)
    bad = np.zeros(n, dtype=bool)
    if n == 0:
        return (np.zeros(0, np.uint8), tstart, tlen), bad
    uniq, oidx = np.unique(offs, return_inverse=True)
    o_neg, o_dig, o_n, o_f, o_int, unusable = offset_table(uniq)
    oidx = oidx.astype(np.int64).ravel()
    text = np.empty(n * (MAX_DIGITS + 3), np.uint8)  # untouched pages cost nothing
    if not unusable.any():
        end = _moved_kernel(buf, ts, tl, oidx, o_neg, o_dig, o_n, o_f, o_int, text, tstart,
                            tlen, status)
    else:
        status[:] = _PYTHON
        sel = np.flatnonzero(~unusable[oidx])
        s_start = np.zeros(sel.size, np.int64)
        s_len = np.zeros(sel.size, np.int64)
        s_stat = np.zeros(sel.size, np.uint8)
        end = _moved_kernel(buf, ts[sel], tl[sel], oidx[sel], o_neg, o_dig, o_n, o_f, o_int,
                            text, s_start, s_len, s_stat)
        tstart[sel], tlen[sel], status[sel] = s_start, s_len, s_stat
    slow = np.flatnonzero(status != _OK)
    if slow.size:
        value, sbad = parse_floats(buf, ts[slow], tl[slow])
        bad[slow] = sbad
        extra = []
        pos = end
        for i, v, b in zip(slow.tolist(), value.tolist(), sbad.tolist(), strict=True):
            t = b"" if b else repr(v + float(offs[i])).encode()
            extra.append(t)
            tstart[i] = pos
            tlen[i] = len(t)
            pos += len(t)
        blob = np.frombuffer(b"".join(extra), np.uint8)
        text = np.concatenate((text[:end], blob))
        end += blob.size
    return (text[:end], tstart, tlen), bad


# ---------------------------------------------------------------- float texts

def float_texts(values: np.ndarray) -> Texts:
    """Text of float64 values as the shortest repr: ``(text, start, length)``.

    Choice: the shortest string that reads back as exactly this float64 (Python's ``repr``,
    byte for byte, by the compiled :func:`kinesync.io.float_text.shortest_texts`). Unlike a
    fixed ``%.9g`` it loses nothing of the float64 result (a reader gets the very value
    computed, so turning back by -yaw is accurate to float64 rounding, not to 9 digits),
    and it is never longer than 17 significant digits."""
    from kinesync.io.float_text import shortest_texts

    return shortest_texts(values)


# ---------------------------------------------------------------- splice


@_jit
def _splice_kernel(buf, size, order, old_s, old_l, text, t_s, t_l, out):
    buf, order, old_s, old_l = borrow(buf), borrow(order), borrow(old_s), borrow(old_l)
    text, t_s, t_l, out = borrow(text), borrow(t_s), borrow(t_l), borrow(out)
    p = 0  # read position in buf
    q = 0  # write position in out
    for m in range(order.size):
        i = order[m]
        s = old_s[i]
        g = s - p
        if g < 64:
            for j in range(g):
                out[q + j] = buf[p + j]
        else:
            out[q : q + g] = buf[p:s]
        q += g
        ln = t_l[i]
        b = t_s[i]
        for j in range(ln):
            out[q + j] = text[b + j]
        q += ln
        p = s + old_l[i]
    g = size - p
    out[q : q + g] = buf[p:size]
    return q + g


def splice(
    buf: np.ndarray, size: int, old_start: np.ndarray, old_len: np.ndarray, texts: Texts
) -> np.ndarray:
    """``buf[:size]`` with its disjoint byte spans (any order) replaced by ``texts``."""
    old_start, old_len = _flat(old_start), _flat(old_len)
    text, t_s, t_l = texts
    if old_start.size == 0:
        return np.asarray(buf[:size])
    if old_start.size > 1 and np.any(old_start[1:] < old_start[:-1]):
        order = np.argsort(old_start, kind="stable")
    else:
        order = np.arange(old_start.size)
    total = size + int(t_l.sum()) - int(old_len.sum())
    out = np.empty(total, np.uint8)
    _splice_kernel(buf, size, order, old_start, old_len, text, _flat(t_s), _flat(t_l), out)
    return out


def concat_texts(parts: Sequence[Texts]) -> Texts:
    """Several ``(text, start, length)`` groups as one (starts shifted)."""
    texts, starts, lens = [], [], []
    base = 0
    for text, s, ln in parts:
        texts.append(text)
        starts.append(_flat(s) + base)
        lens.append(_flat(ln))
        base += text.size
    if not texts:
        e = np.zeros(0, np.int64)
        return np.zeros(0, np.uint8), e, e
    return np.concatenate(texts), np.concatenate(starts), np.concatenate(lens)


def line_bounds(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (index of the ``\\n`` or the length) of every line of ``arr``."""
    nl = np.flatnonzero(arr == 10)
    starts = np.concatenate(([0], nl + 1))
    ends = np.concatenate((nl, [arr.size]))
    if starts[-1] == arr.size:  # ends with a newline: no final empty line
        starts, ends = starts[:-1], ends[:-1]
    return starts.astype(np.int64), ends.astype(np.int64)


def int_texts(values: np.ndarray) -> Texts:
    """Decimal text of integers: ``(text, start, length)``."""
    s = np.ascontiguousarray(values, dtype=np.int64).ravel().astype("S21")
    u = s.view(np.uint8).reshape(-1, 21)
    keep = u != 0
    lens = keep.sum(axis=1, dtype=np.int64)
    starts = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
    return u[keep], starts, lens
