"""float64 arrays to text, byte for byte as Python formats them, without Python per value.

- :func:`shortest_texts`: ``repr(x)`` (the shortest decimal that reads back as x);
- :func:`fixed_texts`: ``"%.{d}f" % x`` (the BVH writer's ``%.6f``);
- :func:`general_texts`: ``"%.{p}g" % x`` (the CSV writer's ``%.9g``).

numba kernels, exact. ``%f`` and ``%g``: the decimal digits come from
``round_half_even(|x| * 10**k)``, computed without error by an error-free product (Dekker's
two-product: ``x * 10**k = hi + lo`` exactly, for 0 <= k <= 22 where 10**k is an exact
float64). ``repr``: Giulietti's Schubfach algorithm (R. Giulietti, "The Schubfach way to
render doubles", 2020; the algorithm of Java's ``Double.toString`` since JDK 19): integer
arithmetic on the binary significand against a 126-bit table of powers of ten gives the
shortest decimal of the rounding interval, the closest to x (ties to even), in one pass
without a search. Values outside the kernels' range (very large or tiny magnitudes, powers
of two, nan, inf) are formatted by Python, so the output always equals Python's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinesync.io.kernel import LITTLE_ENDIAN, borrow, inline_kernel, intrinsic, kernel, store8

__all__ = ["fixed_rows", "fixed_texts", "general_texts", "join_rows", "shortest_texts",
           "sig_digits", "span_digits", "digit_texts", "write_digits", "write_shortest"]

_jit = kernel  # numba, cached; recompiled when any kernel module changes (io/kernel.py)
# helpers called per value with arrays: inlined in numba's IR, so no reference counting of
# the arrays per call (atomic increments that cost more than the digits themselves)
_inline = inline_kernel
_P10 = np.array([10.0**k for k in range(23)])
_I10 = np.array([10**k for k in range(19)], dtype=np.int64)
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
    values, p10, i10, text = borrow(values), borrow(p10), borrow(i10), borrow(text)
    starts, lens, status = borrow(starts), borrow(lens), borrow(status)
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


@_inline
def _digits_right(x, width, dig2, out, end):
    """The ``width`` lowest decimal digits of ``x`` >= 0 (leading zeros included) in
    ``out`` up to ``end``, two at a time from ``dig2`` (the texts of 00 to 99), from the
    right."""
    e = end
    left = width
    while left >= 2:
        t = x % 100
        x //= 100
        e -= 2
        out[e] = dig2[2 * t]
        out[e + 1] = dig2[2 * t + 1]
        left -= 2
    if left:
        out[e - 1] = 48 + x % 10


@_jit
def _fixed_rows_kernel(values, decs, p10, i10, dig2, out):
    """Rows of ``"%.{decs[c]}f"`` values (column c) joined by spaces, one line per row,
    straight into ``out``; returns the bytes written, or -1 when a value is outside the
    kernel's range (then the caller formats the general way). The digits two at a time
    from ``dig2`` (the texts of 00 to 99), written from the right of their known width."""
    values, decs, p10, i10, dig2, out = borrow(values), borrow(decs), borrow(p10), \
        borrow(i10), borrow(dig2), borrow(out)
    n, k = values.shape
    q = 0
    for r in range(n):
        for c in range(k):
            dec = decs[c]
            scale = i10[dec]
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
            ip = v // scale
            fr = v - ip * scale
            nd = 1
            while nd < 19 and ip >= i10[nd]:
                nd += 1
            _digits_right(ip, nd, dig2, out, q + nd)
            q += nd
            if dec:
                out[q] = 46
                q += 1
                _digits_right(fr, dec, dig2, out, q + dec)
                q += dec
        out[q] = 10
        q += 1
    return q


def fixed_rows(values: np.ndarray, decimals: int | Sequence[int] | np.ndarray,
               buffer: np.ndarray | None = None) -> np.ndarray:
    """Text rows of a 2-D array, ``"%.{decimals}f"`` of each value (``decimals``: one for
    every column, or one per column) joined by single spaces, each row ended by a newline:
    byte for byte ``(" ".join(["%.6f"] * k) + "\\n") * n % tuple(values.ravel())``, in one
    compiled pass. ``buffer`` (uint8, C order): where the text goes when it holds the worst
    case, :func:`fixed_rows_bytes` (a writer of many blocks of rows reuses one; the text
    returned is a view of it)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError("fixed_rows takes a 2-D array")
    n, k = v.shape
    decs = np.broadcast_to(np.asarray(decimals, dtype=np.int64), (k,))
    if decs.size and not (0 <= int(decs.min()) and int(decs.max()) <= 15):
        raise ValueError("decimals must be 0..15")
    need = fixed_rows_bytes(n, k)
    out = (buffer[:need] if buffer is not None and buffer.dtype == np.uint8
           and buffer.flags.c_contiguous and buffer.size >= need
           else np.empty(need, np.uint8))
    end = (_fixed_rows_kernel(v, np.ascontiguousarray(decs), _P10, _I10, _DIG2, out)
           if v.size else 0)
    if end >= 0:
        return out[:end]
    if (decs == decs[0]).all():
        return join_rows(fixed_texts(v, int(decs[0])), n, k)
    # a value the kernel does not take (beyond 2**63 scaled) with decimals per column:
    # Python's % (rare: huge or non-finite values)
    fmts = [f"%.{d}f" for d in decs.tolist()]
    text = "".join(" ".join(f % x for f, x in zip(fmts, row, strict=True)) + "\n"
                   for row in v.tolist())
    return np.frombuffer(text.encode("ascii"), np.uint8)


def fixed_rows_bytes(n: int, k: int) -> int:
    """The most bytes :func:`fixed_rows` writes for ``n`` rows of ``k`` values."""
    return n * k * 32 + n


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


@_inline
def _strip(n, nd):
    """(n, nd) without the trailing zeros of the nd-digit n >= 0 (at least one digit kept);
    unsigned, so each step is one multiply-shift by the constant."""
    u = np.uint64(n)
    ten = np.uint64(10)
    while nd > 1:
        t = u // ten
        if t * ten != u:
            break
        u = t
        nd -= 1
    return np.int64(u), nd


@_jit
def _general_kernel(values, prec, p10, i10, text, starts, lens, status):
    values, p10, i10, text = borrow(values), borrow(p10), borrow(i10), borrow(text)
    starts, lens, status = borrow(starts), borrow(lens), borrow(status)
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


_ASCII0 = np.uint64(0x3030303030303030)
_LANE7F = np.uint64(0x0000007F0000007F)
_LANE0F = np.uint64(0x000F000F000F000F)


@_inline
def _put8(u, text, q):
    """The 8 decimal digits of ``u < 10**8`` (uint64, leading zeros included) at
    ``text[q:q+8]``. Little-endian machines: all eight digits in one word and one store
    (halves in 32-bit lanes, pairs in 16-bit lanes, digits in bytes: each split a
    multiply-shift that is exact in its range, y // 100 = y * 10486 >> 20 for y < 10**4,
    z // 10 = z * 103 >> 10 for z < 100). Else split in halves and pairs, from a table."""
    c4 = np.uint64(10000)
    hi = u // c4
    lo = u - hi * c4
    if LITTLE_ENDIAN:
        halves = hi | (lo << np.uint64(32))
        h = ((halves * np.uint64(10486)) >> np.uint64(20)) & _LANE7F
        pairs = h | ((halves - h * np.uint64(100)) << np.uint64(16))
        t = ((pairs * np.uint64(103)) >> np.uint64(10)) & _LANE0F
        digits = t | ((pairs - t * np.uint64(10)) << np.uint64(8))
        store8(text, q, digits | _ASCII0)
        return
    c2 = np.uint64(100)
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


# ---------------------------------------------------------------- shortest repr: Schubfach
# Hand-written: no maintained Python package renders float64 arrays as repr's shortest
# digits without a Python object per value; the algorithm is Giulietti's (module docstring),
# its integer steps written here without any signed overflow (numba's integer adds may
# assume there is none).

_K_MIN, _K_MAX = -324, 292  # floor(q log10 2) over the binary exponents q of float64


def _flog2pow10(e: int) -> int:
    """floor(e * log2(10)) for |e| <= 1233 (exact by the fixed-point constant)."""
    return (e * 913_124_641_741) >> 38


def _power_table() -> tuple[np.ndarray, np.ndarray]:
    """For k in [_K_MIN, _K_MAX]: g = floor(10**-k * 2**-r) + 1 with r chosen so that
    2**125 <= g < 2**126 (an upper bound of 10**-k with 126 significant bits), split as
    g = g1 * 2**63 + g0; exact integer arithmetic."""
    g1 = np.zeros(_K_MAX - _K_MIN + 1, np.int64)
    g0 = np.zeros(_K_MAX - _K_MIN + 1, np.int64)
    for k in range(_K_MIN, _K_MAX + 1):
        r = _flog2pow10(-k) - 125
        if k <= 0:
            g = (10 ** -k >> r if r >= 0 else 10 ** -k << -r) + 1
        else:
            g = (1 << -r) // 10 ** k + 1
        g1[k - _K_MIN] = g >> 63
        g0[k - _K_MIN] = g & ((1 << 63) - 1)
    return g1, g0


_G1, _G0 = _power_table()
_MASK63 = np.int64((1 << 63) - 1)


@intrinsic
def _mulhi(typingctx, a, b):
    """The high 64 bits of the 128-bit product of two int64 in [0, 2**63)."""
    from llvmlite import ir as llir
    from numba import types as nbtypes

    sig = nbtypes.int64(nbtypes.int64, nbtypes.int64)

    def codegen(context, builder, signature, args):
        i128 = llir.IntType(128)
        prod = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        return builder.trunc(builder.lshr(prod, llir.Constant(i128, 64)), llir.IntType(64))

    return sig, codegen


@intrinsic
def _mullo(typingctx, a, b):
    """The low 64 bits of a * b, wrapping."""
    from numba import types as nbtypes

    sig = nbtypes.int64(nbtypes.int64, nbtypes.int64)

    def codegen(context, builder, signature, args):
        return builder.mul(args[0], args[1])

    return sig, codegen


@intrinsic
def _bits(typingctx, x):
    """The IEEE 754 bits of a float64, as int64."""
    from llvmlite import ir as llir
    from numba import types as nbtypes

    sig = nbtypes.int64(nbtypes.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llir.IntType(64))

    return sig, codegen


@_inline
def _rop(g1, g0, cp):
    """Round to odd of cp * g / 2**127 (g = g1 2**63 + g0, 0 <= cp < 2**63): the floor,
    with its lowest bit set when the product was not an integer."""
    x1 = _mulhi(g0, cp)
    y0h = (_mullo(g1, cp) >> 1) & _MASK63
    y1 = _mulhi(g1, cp)
    room = _MASK63 - y0h
    if x1 > room:  # y0h + x1 carries into bit 63
        return (y1 + 1) | (1 if x1 - room - 1 != 0 else 0)
    return y1 | (1 if y0h + x1 != 0 else 0)


@_inline
def _to_decimal(b, g1t, g0t):
    """(d, k): the float64 of bits ``b`` (normal, positive, not a power of two) as d * 10**k,
    the shortest decimal that reads back as it, the closest of those, ties to even; d has
    16 to 18 digits (trailing zeros where shorter). Schubfach with the interval's bounds at
    c 2**q -+ 2**(q-1), included when c is even (round half to even when read back)."""
    c = (b & ((1 << 52) - 1)) | (1 << 52)
    q = ((b >> 52) & 0x7FF) - 1075
    out = c & 1
    cb = c << 2
    k = (q * 661_971_961_083) >> 41  # floor(q log10 2)
    h = q + ((-k * 913_124_641_741) >> 38) + 2
    g1 = g1t[k - _K_MIN]
    g0 = g0t[k - _K_MIN]
    vb = _rop(g1, g0, cb << h)  # 4 x 10**-k, rounded to odd
    vbl = _rop(g1, g0, (cb - 2) << h)  # the interval's bounds, likewise
    vbr = _rop(g1, g0, (cb + 2) << h)
    s = vb >> 2
    if s >= 100:  # one digit fewer: 10 floor(s / 10) or the next multiple of 10
        sp10 = 10 * (s // 10)
        tp10 = sp10 + 10
        upin = vbl + out <= (sp10 << 2)
        wpin = (tp10 << 2) + out <= vbr
        if upin != wpin:
            return (sp10 if upin else tp10), k
    t = s + 1
    uin = vbl + out <= (s << 2)
    win = (t << 2) + out <= vbr
    if uin != win:
        return (s if uin else t), k
    cmp = vb - ((s + t) << 1)  # both read back: the closer, ties to even
    return (s if (cmp < 0 or (cmp == 0 and (s & 1) == 0)) else t), k


@_inline
def write_shortest(x, text, q, p10, i10):
    """Write ``repr(x)`` at ``text[q:]`` (at most 24 bytes); returns the new q, or -1 (nothing
    written) for a value outside the kernel's range (not finite, a power of two, magnitude
    below about 1e-7 or from 1e16 up): then Python formats it. The digits are
    :func:`_to_decimal`'s (Schubfach), written as repr writes them (:func:`_repr_out`)."""
    b = _bits(x)
    bq = (b >> 52) & 0x7FF
    if bq == 0x7FF:  # nan, inf
        return -1
    neg = b < 0
    if bq == 0 and (b & ((1 << 52) - 1)) == 0:  # +-0.0
        if neg:
            text[q] = 45
            q += 1
        text[q] = 48
        text[q + 1] = 46
        text[q + 2] = 48
        return q + 3
    if (b & ((1 << 52) - 1)) == 0:  # a power of two: uneven spacing, let Python do it
        return -1
    e10 = ((bq - 1023) * 78913) >> 18  # floor(log10 |x|) or one less
    if e10 > 15 or e10 < -7:  # also every subnormal
        return -1
    d, k = _to_decimal(b & ((1 << 63) - 1), _G1, _G0)
    nd = 16
    while d >= i10[nd]:
        nd += 1
    e10 = k + nd - 1  # the decimal exponent of the first digit
    n, nd = _strip(d, nd)
    if neg:
        text[q] = 45
        q += 1
    return _repr_out(n, nd, e10, text, q)


@_inline
def write_digits(x, sig, text, q, p10, i10):
    """Write ``x`` rounded to ``sig`` (1..15) significant digits (ties to even, exactly:
    :func:`_round_scaled`) at ``text[q:]`` as a positional decimal with its trailing zeros
    dropped, as ``"%.{sig}g"`` writes the digits but never in exponent form (at most 40
    bytes); returns the new q, or -1 (nothing written) outside the kernel's range (not
    finite, ``sig`` out of range, a magnitude from 1e15 up or below 1e-7, or of more
    integer digits than ``sig``): the caller formats it otherwise. The turned coordinates
    of a frame carry their input's digits."""
    if not (x == x) or x - x != 0.0 or sig < 1 or sig > 15:
        return -1
    ax = -x if x < 0 else x
    if ax == 0.0:
        text[q] = 48
        return q + 1
    if ax >= 1e15 or ax < 1e-7:
        return -1
    # floor(log10 ax) from the binary exponent (that or one less; fixed below): no log10
    e = np.int64((((_bits(ax) >> 52) & 0x7FF) - 1023) * 78913 >> 18)
    if (ax >= p10[e + 1]) if e + 1 >= 0 else (ax * p10[-e - 1] >= 1.0):
        e += 1
    n = np.int64(-1)
    k = np.int64(0)
    for _ in range(3):
        k = sig - 1 - e            # decimals: 10**-k is the unit of the last digit
        if k < 0:
            # a number of sig digits above the point: its integer digits rounded
            n = np.int64(-1)
            break
        n, _r1, _r2 = _round_scaled(ax, k, p10)
        if n < 0:
            return -1
        if n >= i10[sig]:          # rounded up to one more digit, or e too small
            e += 1
        elif n < i10[sig - 1]:     # e too large
            e -= 1
        else:
            break
    if k < 0 or k > 22 or n < 0 or n >= i10[sig] or (n < i10[sig - 1] and n != 0):
        return -1
    if n == 0:
        text[q] = 48
        return q + 1
    if x < 0:
        text[q] = 45
        q += 1
    while k > 0 and n % 10 == 0:   # trailing zeros dropped
        n //= 10
        k -= 1
    nd = 1
    while nd < 19 and n >= i10[nd]:
        nd += 1
    if k >= nd:   # below 1: "0.", the zeros after the point, the digits
        text[q] = 48
        text[q + 1] = 46
        q += 2
        for _ in range(k - nd):
            text[q] = 48
            q += 1
        return _put_digits(n, text, q)
    ip = n // i10[k]
    q = _put_digits(ip, text, q)
    if k > 0:
        text[q] = 46
        q += 1
        f = n - ip * i10[k]
        for j in range(k - 1, -1, -1):
            text[q + j] = 48 + f % 10
            f //= 10
        q += k
    return q


@_inline
def sig_digits(buf, s, e):
    """Significant digits of the number text ``buf[s:e]`` (leading zeros and the point not
    counted, trailing zeros counted: ``0.04150`` has 4); stops at an exponent."""
    n = 0
    lead = True
    for i in range(s, e):
        c = buf[i]
        if c == 46 or c == 43 or c == 45:   # . + -
            continue
        if c < 48 or c > 57:
            break
        if lead and c == 48:
            continue
        lead = False
        n += 1
    return n


@_jit
def _shortest_kernel(values, p10, i10, text, starts, lens, status):
    values, p10, i10, text = borrow(values), borrow(p10), borrow(i10), borrow(text)
    starts, lens, status = borrow(starts), borrow(lens), borrow(status)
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


@_jit
def _digits_kernel(values, sig, p10, i10, text, starts, lens, status):
    values, p10, i10, text = borrow(values), borrow(p10), borrow(i10), borrow(text)
    starts, lens, status = borrow(starts), borrow(lens), borrow(status)
    q = 0
    for i in range(values.size):
        starts[i] = q
        w = write_digits(values[i], sig, text, q, p10, i10)
        if w < 0:
            w = write_shortest(values[i], text, q, p10, i10)
        if w < 0:
            status[i] = 1
            lens[i] = 0
        else:
            status[i] = 0
            lens[i] = w - q
            q = w
    return q


@_jit
def span_digits(buf, starts, lens):
    """The most significant digits (:func:`sig_digits`) of the number texts at ``starts``
    with ``lens`` in ``buf`` (0 for none)."""
    buf, starts, lens = borrow(buf), borrow(starts), borrow(lens)
    most = 0
    for i in range(starts.size):
        d = sig_digits(buf, starts[i], starts[i] + lens[i])
        if d > most:
            most = d
    return most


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


def digit_texts(values: np.ndarray, sig: int) -> Texts:
    """Every value rounded to ``sig`` significant digits, positional, trailing zeros dropped
    (:func:`write_digits`); where that kernel does not take a value (``sig`` above 15, a
    magnitude outside 1e-7..1e15) its ``repr``, as :func:`shortest_texts`."""
    return _run(_digits_kernel, values, int(sig), repr)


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
    text, t_s, t_l, prefix = borrow(text), borrow(t_s), borrow(t_l), borrow(prefix)
    seps, eol, out = borrow(seps), borrow(eol), borrow(out)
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
