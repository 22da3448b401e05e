"""float64 arrays to text, byte for byte as Python formats them, without Python per value.

- :func:`shortest_texts`: ``repr(x)`` (the shortest decimal that reads back as x);
- :func:`fixed_texts`: ``"%.{d}f" % x`` (the BVH writer's ``%.6f``);
- :func:`general_texts`: ``"%.{p}g" % x`` (the CSV writer's ``%.9g``).

numba kernels, exact: the decimal digits come from ``round_half_even(|x| * 10**k)``, computed
without error by an error-free product (Dekker's two-product: ``x * 10**k = hi + lo``
exactly, for 0 <= k <= 22 where 10**k is an exact float64), and a shortest candidate is
accepted only when it provably reads back as x (its distance to x, exact, against half the
spacing of float64 around x). Values outside the kernels' range (very large or tiny
magnitudes, nan, inf) are formatted by Python, so the output always equals Python's.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["fixed_rows", "fixed_texts", "general_texts", "join_rows", "shortest_texts",
           "write_shortest"]

_jit = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
# helpers called per value with arrays: inlined in numba's IR, so no reference counting of
# the arrays per call (atomic increments that cost more than the digits themselves)
_inline = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy",
                     inline="always")
_P10 = np.array([10.0**k for k in range(23)])
_I10 = np.array([10**k for k in range(19)], dtype=np.int64)
_HALF_ULP = np.array([math.ldexp(1.0, e - 54) for e in range(-1000, 1000)])  # 2**(ex-54)
_DIG2 = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), np.uint8).copy()
_SPLIT = 134217729.0  # 2**27 + 1
_TWO52 = 4503599627370496.0
_TWO62 = 4.611686018427388e18
Texts = tuple[np.ndarray, np.ndarray, np.ndarray]


@_jit
def _two_prod(a, b):
    """a * b = hi + lo exactly (Dekker; no overflow or underflow here)."""
    hi = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    lo = ((ah * bh - hi) + ah * bl + al * bh) + al * bl
    return hi, lo


@_inline
def _round_scaled(ax, k, p10):
    """round_half_even(ax * 10**k) for ax >= 0, 0 <= k <= 22, as int64 (-1 if too large),
    and the exact remainder N - ax * 10**k as an unevaluated sum (r_hi, r_lo)."""
    hi, lo = _two_prod(ax, p10[k])
    if hi >= _TWO62:
        return -1, 0.0, 0.0
    if hi < _TWO52:
        f = np.floor(hi)
        d = hi - f  # exact: ax * 10**k = f + d + lo
        n = np.int64(f)
        up = False
        if d > 0.5:
            up = True
        elif d == 0.5:
            if lo > 0.0:
                up = True
            elif lo == 0.0:
                up = (n & 1) == 1
        if up:
            return n + 1, 1.0 - d, -lo  # 1 - d exact (d >= 0.5)
        return n, -d, -lo
    # hi is an integer: N = hi + round(lo)
    n = np.int64(hi)
    fl = np.floor(lo)
    fr = lo - fl  # exact
    m = n + np.int64(fl)
    if fr > 0.5 or (fr == 0.5 and (m & 1) == 1):
        return m + 1, 1.0 - fr, 0.0
    return m, -fr, 0.0


@_jit
def _put_digits(n, out, q):
    """Decimal digits of n >= 0 at out[q:]; returns the new q."""
    if n == 0:
        out[q] = 48
        return q + 1
    nd = 0
    t = n
    while t > 0:
        t //= 10
        nd += 1
    for j in range(nd - 1, -1, -1):
        out[q + j] = 48 + n % 10
        n //= 10
    return q + nd


@_jit
def _fixed_kernel(values, dec, p10, i10, text, starts, lens, status):
    q = 0
    scale = i10[dec]
    for i in range(values.size):
        x = values[i]
        starts[i] = q
        if not np.isfinite(x):
            status[i] = 1
            lens[i] = 0
            continue
        neg = np.signbit(x)
        ax = -x if neg else x
        n, _, _ = _round_scaled(ax, dec, p10)
        if n < 0:
            status[i] = 1
            lens[i] = 0
            continue
        if neg:
            text[q] = 45
            q += 1
        q = _put_digits(n // scale, text, q)
        if dec > 0:
            text[q] = 46
            q += 1
            fr = n % scale
            for j in range(dec - 1, -1, -1):
                text[q + j] = 48 + fr % 10
                fr //= 10
            q += dec
        lens[i] = q - starts[i]
        status[i] = 0
    return q


@_jit
def _fixed_rows_kernel(values, dec, p10, out):
    """Rows of ``"%.{dec}f"`` values joined by spaces, one line per row, straight into
    ``out``; returns the bytes written, or -1 when a value is outside the kernel's range
    (then the caller formats the general way)."""
    n, k = values.shape
    dig = np.empty(40, np.uint8)
    q = 0
    for r in range(n):
        for c in range(k):
            x = values[r, c]
            if not np.isfinite(x):
                return -1
            neg = np.signbit(x)
            ax = -x if neg else x
            v, _, _ = _round_scaled(ax, dec, p10)
            if v < 0:
                return -1
            if c:
                out[q] = 32
                q += 1
            if neg:
                out[q] = 45
                q += 1
            m = 0
            for _ in range(dec):
                dig[m] = 48 + v % 10
                v //= 10
                m += 1
            if dec:
                dig[m] = 46
                m += 1
            while True:
                dig[m] = 48 + v % 10
                v //= 10
                m += 1
                if v == 0:
                    break
            for j in range(m - 1, -1, -1):
                out[q] = dig[j]
                q += 1
        out[q] = 10
        q += 1
    return q


def fixed_rows(values: np.ndarray, decimals: int) -> np.ndarray:
    """Text rows of a 2-D array, ``"%.{decimals}f"`` of each value joined by single
    spaces, each row ended by a newline: byte for byte ``(" ".join(["%.6f"] * k) + "\\n")
    * n % tuple(values.ravel())``, in one compiled pass."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError("fixed_rows takes a 2-D array")
    n, k = v.shape
    out = np.empty(n * k * 32 + n, np.uint8)
    end = _fixed_rows_kernel(v, decimals, _P10, out) if v.size else 0
    if end >= 0:
        return out[:end]
    return join_rows(fixed_texts(v, decimals), n, k)


@_inline
def _exponent(text, q, e):
    text[q] = 101  # e
    q += 1
    if e < 0:
        text[q] = 45
        e = -e
    else:
        text[q] = 43
    q += 1
    if e < 10:
        text[q] = 48
        q += 1
    return _put_digits(e, text, q)


@_jit
def _digits_out(n, nd, e10, text, q, repr_style, sci_low, sci_high):
    """Write the nd-digit integer n (no trailing zeros) as the number n * 10**(e10-nd+1):
    positional when sci_low <= e10 < sci_high, else d.ddd e+XX; ``repr_style`` adds '.0'
    to integers in positional form (Python's repr), ``%g`` does not."""
    dig = np.empty(20, np.uint8)
    for j in range(nd - 1, -1, -1):
        dig[j] = 48 + n % 10
        n //= 10
    if sci_low <= e10 < sci_high:
        if e10 < 0:
            text[q] = 48
            text[q + 1] = 46
            q += 2
            for _ in range(-e10 - 1):
                text[q] = 48
                q += 1
            for j in range(nd):
                text[q] = dig[j]
                q += 1
        else:
            for j in range(e10 + 1):
                text[q] = dig[j] if j < nd else 48
                q += 1
            if nd > e10 + 1:
                text[q] = 46
                q += 1
                for j in range(e10 + 1, nd):
                    text[q] = dig[j]
                    q += 1
            elif repr_style:
                text[q] = 46
                text[q + 1] = 48
                q += 2
    else:
        text[q] = dig[0]
        q += 1
        if nd > 1:
            text[q] = 46
            q += 1
            for j in range(1, nd):
                text[q] = dig[j]
                q += 1
        q = _exponent(text, q, e10)
    return q


@_jit
def _strip(n, nd):
    while nd > 1 and n % 10 == 0:
        n //= 10
        nd -= 1
    return n, nd


@_jit
def _general_kernel(values, prec, p10, i10, text, starts, lens, status):
    q = 0
    for i in range(values.size):
        x = values[i]
        starts[i] = q
        status[i] = 1
        lens[i] = 0
        if not np.isfinite(x):
            continue
        neg = np.signbit(x)
        ax = -x if neg else x
        if ax == 0.0:
            if neg:
                text[q] = 45
                q += 1
            text[q] = 48
            q += 1
            lens[i] = q - starts[i]
            status[i] = 0
            continue
        e10 = int(np.floor(np.log10(ax)))
        ok = False
        n = 0
        for _ in range(3):  # fix an off-by-one of log10
            k = prec - 1 - e10
            if k < 0 or k > 22:
                break
            n, _, _ = _round_scaled(ax, k, p10)
            if n < 0:
                break
            if n >= i10[prec]:
                e10 += 1
                continue
            if n < i10[prec - 1]:
                e10 -= 1
                continue
            ok = True
            break
        if not ok:
            q = starts[i]
            continue
        n, nd = _strip(n, prec)
        if neg:
            text[q] = 45
            q += 1
        q = _digits_out(n, nd, e10, text, q, False, -4, prec)
        lens[i] = q - starts[i]
        status[i] = 0
    return q


@_inline
def _reads_back(r_hi, r_lo, k, m, ex, p10):
    """Does the decimal N * 10**-k (N = ax * 10**k + r_hi + r_lo exactly, ax = m * 2**ex)
    read back as ax? True when its distance to ax is below half the float64 spacing at ax
    (an exact tie: when ax's last bit is even)."""
    if r_hi == 0.0 and r_lo == 0.0:
        return True
    below = r_hi < 0.0 or (r_hi == 0.0 and r_lo < 0.0)
    a_hi = -r_hi if below else r_hi
    a_lo = -r_lo if below else r_lo
    # half the spacing times 10**k: a power of two times 10**k (< 2**53, k <= 22), exact
    hh = _HALF_ULP[ex + 1000] * p10[k]
    sgn = (a_hi - hh) + a_lo
    if sgn < 0.0:
        return True
    if sgn > 0.0:
        return False
    mant = np.int64(math.ldexp(m, 53))
    return (mant & 1) == 0


@_inline
def _put8(u, text, q):
    """The 8 decimal digits of ``u < 10**8`` (uint64, leading zeros included) at
    ``text[q:q+8]``: split in halves and pairs first, so the divisions do not chain."""
    c4 = np.uint64(10000)
    c2 = np.uint64(100)
    hi = u // c4
    lo = u - hi * c4
    h1 = hi // c2
    h2 = hi - h1 * c2
    l1 = lo // c2
    l2 = lo - l1 * c2
    d = np.int64(h1) * 2
    text[q] = _DIG2[d]
    text[q + 1] = _DIG2[d + 1]
    d = np.int64(h2) * 2
    text[q + 2] = _DIG2[d]
    text[q + 3] = _DIG2[d + 1]
    d = np.int64(l1) * 2
    text[q + 4] = _DIG2[d]
    text[q + 5] = _DIG2[d + 1]
    d = np.int64(l2) * 2
    text[q + 6] = _DIG2[d]
    text[q + 7] = _DIG2[d + 1]


@_inline
def put_low(n, nd, text, end):
    """Write the ``nd`` lowest decimal digits of ``n >= 0`` (leading zeros included) so that
    they end just before ``text[end]``; returns ``n // 10**nd``. Eight digits at a time
    (:func:`_put8`), then pairs from a 00..99 table: a short chain of divisions by
    constants (unsigned, no floor corrections)."""
    u = np.uint64(n)
    q = end
    c8 = np.uint64(100000000)
    while nd >= 8:
        t = u // c8
        _put8(u - t * c8, text, q - 8)
        u = t
        q -= 8
        nd -= 8
    c2 = np.uint64(100)
    while nd >= 2:
        t = u // c2
        d = np.int64(u - t * c2) * 2
        text[q - 1] = _DIG2[d + 1]
        text[q - 2] = _DIG2[d]
        u = t
        q -= 2
        nd -= 2
    if nd > 0:
        t = u // np.uint64(10)
        text[q - 1] = 48 + np.int64(u - t * np.uint64(10))
        u = t
    return np.int64(u)


@_inline
def _repr_out(n, nd, e10, text, q):
    """Write the nd-digit integer n (no trailing zeros) as the number n * 10**(e10-nd+1) the
    way ``repr`` does: positional for -4 <= e10 < 16 (integers end in '.0'), else
    d.ddde+XX. Returns the new q."""
    if -4 <= e10 < 16:
        if e10 < 0:
            text[q] = 48
            text[q + 1] = 46
            q += 2
            for _ in range(-e10 - 1):
                text[q] = 48
                q += 1
            put_low(n, nd, text, q + nd)
            return q + nd
        if nd > e10 + 1:
            end = q + nd + 1
            nf = nd - e10 - 1
            n = put_low(n, nf, text, end)
            text[end - nf - 1] = 46
            put_low(n, e10 + 1, text, end - nf - 1)
            return end
        put_low(n, nd, text, q + nd)
        q += nd
        for _ in range(e10 + 1 - nd):
            text[q] = 48
            q += 1
        text[q] = 46
        text[q + 1] = 48
        return q + 2
    if nd > 1:
        end = q + nd + 1
        n = put_low(n, nd - 1, text, end)
        text[q] = 48 + n
        text[q + 1] = 46
        q = end
    else:
        text[q] = 48 + n
        q += 1
    return _exponent(text, q, e10)


@_inline
def write_shortest(x, text, q, p10, i10):
    """Write ``repr(x)`` at ``text[q:]`` (at most 24 bytes); returns the new q, or -1 (nothing
    written) for a value outside the kernel's range (not finite, a power of two, magnitude
    below 1e-6 or from 1e16 up): then Python formats it.

    The shortest decimal that reads back as x: the 17-digit rounding always does; fewer
    digits are tried from 16 down while the correctly rounded candidate reads back exactly
    (:func:`_reads_back`). Rounding to p digits gives the closest p-digit decimal, and the
    rounding interval of x is symmetric (not a power of two), so the first p that fails
    ends the search and the last success is repr's choice."""
    if not np.isfinite(x):
        return -1
    neg = np.signbit(x)
    ax = -x if neg else x
    if ax == 0.0:
        if neg:
            text[q] = 45
            q += 1
        text[q] = 48
        text[q + 1] = 46
        text[q + 2] = 48
        return q + 3
    m, ex = math.frexp(ax)
    if m == 0.5:  # a power of two: uneven spacing, let Python do it
        return -1
    e10 = ((ex - 1) * 78913) >> 18  # floor((ex - 1) * log10(2)): e10 or e10 - 1
    if e10 > 15 or e10 < -7:
        return -1
    if e10 == -7:
        e10 = -6
    n, r_hi, r_lo = _round_scaled(ax, 16 - e10, p10)
    if n >= i10[17]:
        if e10 == 15:
            return -1
        e10 += 1
        n, r_hi, r_lo = _round_scaled(ax, 16 - e10, p10)
    if n < i10[16] or n >= i10[17]:
        return -1  # below 1e-6 (or an unexpected estimate): Python decides
    best_n = n  # 17 digits always read back; find the fewest that do
    best_p = 17
    for prec in range(16, 0, -1):
        k = prec - 1 - e10
        if k < 0:
            break
        n, r_hi, r_lo = _round_scaled(ax, k, p10)
        if not _reads_back(r_hi, r_lo, k, m, ex, p10):
            break
        best_n = n
        best_p = prec
    e = e10
    nd = best_p
    if best_n == i10[best_p]:  # rounded up to 10**prec: one digit, one decade up
        e = e10 + 1
        nd = best_p + 1
    n, nd = _strip(best_n, nd)
    if neg:
        text[q] = 45
        q += 1
    return _repr_out(n, nd, e, text, q)


@_jit
def _shortest_kernel(values, p10, i10, text, starts, lens, status):
    q = 0
    for i in range(values.size):
        starts[i] = q
        w = write_shortest(values[i], text, q, p10, i10)
        if w < 0:
            status[i] = 1
            lens[i] = 0
        else:
            status[i] = 0
            lens[i] = w - q
            q = w
    return q


def _run(kernel, values: np.ndarray, arg, fallback) -> Texts:
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    n = v.size
    text = np.empty(n * 32, np.uint8)
    starts = np.zeros(n, np.int64)
    lens = np.zeros(n, np.int64)
    status = np.zeros(n, np.uint8)
    if arg is None:
        end = kernel(v, _P10, _I10, text, starts, lens, status) if n else 0
    else:
        end = kernel(v, arg, _P10, _I10, text, starts, lens, status) if n else 0
    slow = np.flatnonzero(status != 0)
    if slow.size:
        extra = [fallback(x).encode() for x in v[slow].tolist()]
        blob = np.frombuffer(b"".join(extra), np.uint8)
        glen = np.fromiter(map(len, extra), np.int64, len(extra))
        starts[slow] = end + np.concatenate(([0], np.cumsum(glen)[:-1]))
        lens[slow] = glen
        text = np.concatenate((text[:end], blob))
        end += blob.size
    return text[:end], starts, lens


def shortest_texts(values: np.ndarray) -> Texts:
    """``repr(float(x))`` of every value: ``(text bytes, start, length)``."""
    return _run(_shortest_kernel, values, None, repr)


def fixed_texts(values: np.ndarray, decimals: int) -> Texts:
    """``"%.{decimals}f" % x`` of every value (0 <= decimals <= 15)."""
    if not 0 <= decimals <= 15:
        raise ValueError("decimals must be 0..15")
    fmt = f"%.{decimals}f"
    return _run(_fixed_kernel, values, decimals, lambda x: fmt % x)


def general_texts(values: np.ndarray, precision: int) -> Texts:
    """``"%.{precision}g" % x`` of every value (1 <= precision <= 17)."""
    if not 1 <= precision <= 17:
        raise ValueError("precision must be 1..17")
    fmt = f"%.{precision}g"
    return _run(_general_kernel, values, precision, lambda x: fmt % x)


# ---------------------------------------------------------------- rows of tokens


@_jit
def _join_kernel(text, t_s, t_l, n, k, prefix, seps, eol, out):
    q = 0
    for i in range(n):
        for b in range(prefix.size):
            out[q] = prefix[b]
            q += 1
        for j in range(k):
            if j:
                out[q] = seps[j - 1]
                q += 1
            m = i * k + j
            ln = t_l[m]
            out[q : q + ln] = text[t_s[m] : t_s[m] + ln]
            q += ln
        for b in range(eol.size):
            out[q] = eol[b]
            q += 1
    return q


def join_rows(texts: Texts, n: int, k: int, prefix: bytes = b"", seps: bytes = b"",
              eol: bytes = b"\n") -> np.ndarray:
    """Text rows ``prefix tok sep tok ... eol`` of ``n`` rows of ``k`` tokens (row-major
    ``texts``); ``seps`` gives the k-1 separators (default: spaces)."""
    seps = seps or b" " * max(k - 1, 0)
    if len(seps) != max(k - 1, 0):
        raise ValueError(f"{k} tokens a row need {k - 1} separators, got {seps!r}")
    text, t_s, t_l = texts
    out = np.empty(int(t_l.sum()) + n * (len(prefix) + len(seps) + len(eol)), np.uint8)
    if n:
        pre = np.frombuffer(prefix or b" ", np.uint8)[: len(prefix)]
        _join_kernel(text, np.ascontiguousarray(t_s, np.int64).ravel(),
                     np.ascontiguousarray(t_l, np.int64).ravel(), n, k, pre,
                     np.frombuffer(seps or b" ", np.uint8), np.frombuffer(eol, np.uint8), out)
    return out
