"""Exact decimal arithmetic of the text rewrite (io/decimal_text.py) against Python's
``decimal`` and ``float`` on random tokens: signs, exponents, leading zeros, ``-0``, many
digits."""

from __future__ import annotations

from decimal import Decimal, localcontext

import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.io import decimal_text as dtext


@st.composite
def tokens(draw: st.DrawFn) -> str:
    """A decimal token as files write them: [+-] digits [. digits] [e[+-]digits]."""
    sign = draw(st.sampled_from(["", "-", "+"]))
    lead = "0" * draw(st.integers(0, 3))
    ip = draw(st.text("0123456789", min_size=0, max_size=draw(st.sampled_from([3, 12, 25]))))
    fp = draw(st.text("0123456789", min_size=0, max_size=draw(st.sampled_from([6, 17, 30]))))
    if not (ip or fp):
        ip = draw(st.sampled_from(["0", "7"]))
    body = lead + ip
    if fp or draw(st.booleans()):
        body += "." + fp
    if draw(st.integers(0, 3)) == 0:
        e = draw(st.sampled_from(["e", "E"]))
        es = draw(st.sampled_from(["", "-", "+"]))
        body += e + es + "0" * draw(st.integers(0, 2)) + str(draw(st.integers(0, 40)))
    return sign + body


offsets = st.one_of(
    st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.1, -0.1, 1e-7, -2.5e-12, 123456.789, 0.30000000000000004, 1.0, -0.0]),
    st.integers(-10**6, 10**6).map(lambda k: round(k * 1e-6, 6)),
)


def buffer_of(toks: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    text = " ".join(toks).encode()
    starts, pos = [], 0
    for t in toks:
        starts.append(pos)
        pos += len(t) + 1
    return (np.frombuffer(text, np.uint8), np.array(starts, np.int64),
            np.array([len(t) for t in toks], np.int64))


def positions(a: Decimal, b: Decimal) -> int:
    """Digit positions of the exact sum as the kernel lays it out: the larger integer
    part, a carry digit, the larger fraction (trailing zeros dropped)."""
    def parts(d: Decimal) -> tuple[int, int]:
        if d == 0:
            return 0, 0
        d = d.normalize()
        return max(d.adjusted() + 1, 0), max(-d.as_tuple().exponent, 0)

    (ia, fa), (ib, fb) = parts(a), parts(b)
    return max(ia, ib) + 1 + max(fa, fb)


def shortest_positional(d: Decimal) -> str:
    s = format(d, "f")
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    if s in ("-0", "+0", ""):
        s = "0"
    return s


@settings(max_examples=400, deadline=None)
@given(toks=st.lists(tokens(), min_size=1, max_size=8), offs=st.lists(offsets, min_size=1,
                                                                       max_size=3))
def test_moved_texts_are_exact_decimal_sums(toks: list[str], offs: list[float]) -> None:
    buf, ts, tl = buffer_of(toks)
    o = np.array([offs[i % len(offs)] for i in range(len(toks))])
    (text, s, ln), bad = dtext.moved_texts(buf, ts, tl, o)
    assert not bad.any()
    with localcontext() as ctx:
        ctx.prec = 2000  # every sum here exactly
        for i, tok in enumerate(toks):
            new = text[s[i] : s[i] + ln[i]].tobytes().decode()
            exact = Decimal(tok) + Decimal(repr(float(o[i])))
            want = shortest_positional(exact)
            if positions(Decimal(tok), Decimal(repr(float(o[i])))) <= dtext.MAX_DIGITS:
                assert new == want, (tok, o[i], new, want)
            else:  # outside the exact range: the float64 sum, shortest repr
                assert new == repr(float(tok) + float(o[i])), (tok, o[i], new)


@settings(max_examples=400, deadline=None)
@given(toks=st.lists(st.one_of(tokens(), st.sampled_from(
    ["nan", "-inf", "inf", "1..2", "x", "1e", "--1", ".", "-", "1e+", "1_0", "0x1p3"])),
    min_size=1, max_size=8))
def test_parse_floats_equals_float(toks: list[str]) -> None:
    buf, ts, tl = buffer_of(toks)
    value, bad = dtext.parse_floats(buf, ts, tl)
    for i, tok in enumerate(toks):
        try:
            want = float(tok)
        except ValueError:
            assert bad[i], tok
            continue
        assert not bad[i], tok
        if np.isnan(want):
            assert np.isnan(value[i])
        else:
            assert value[i] == want and np.signbit(value[i]) == np.signbit(want), tok


def test_hand_worked_sums() -> None:
    toks = ["0.1", "-0.1", "8.48982e-005", "-1.25", "0", "100", "-0", "1e-3", "+7", ".75",
            "12e3", "-0.5", "0.000"]
    buf, ts, tl = buffer_of(toks)
    (text, s, ln), _ = dtext.moved_texts(buf, ts, tl, np.full(len(toks), 0.2))
    got = [text[a : a + b].tobytes() for a, b in zip(s, ln, strict=True)]
    assert got == [b"0.3", b"0.1", b"0.2000848982", b"-1.05", b"0.2", b"100.2", b"0.2",
                   b"0.201", b"7.2", b"0.95", b"12000.2", b"-0.3", b"0.2"]
    (text, s, ln), _ = dtext.moved_texts(buf, ts, tl, np.full(len(toks), 0.5))
    assert text[s[11] : s[11] + ln[11]].tobytes() == b"0"  # -0.5 + 0.5: no "-0"


def test_splice_and_line_tokens() -> None:
    data = b"v 1 2 3\n  v\t4 5 6 7\nf 1 2 3"
    buf = np.frombuffer(data, np.uint8)
    starts, ends = dtext.line_bounds(buf)
    ts, tl = dtext.line_tokens(buf, starts, ends, (3, 1))
    assert [data[a : a + b] for a, b in zip(ts[:, 0], tl[:, 0], strict=True)] == [b"3", b"6",
                                                                                 b"3"]
    assert [data[a : a + b] for a, b in zip(ts[:, 1], tl[:, 1], strict=True)] == [b"1", b"4",
                                                                                 b"1"]
    texts = (np.frombuffer(b"xyzw", np.uint8), np.array([0, 1]), np.array([1, 3]))
    out = dtext.splice(buf, buf.size, ts[:2, 0], tl[:2, 0], texts)
    assert out.tobytes() == b"v 1 2 x\n  v\t4 5 yzw 7\nf 1 2 3"


# ---------------------------------------------------------------- the one-pass int64 paths

EDGE_TOKENS = ["-0", "+0", "-0.000", "1.", "-1.", ".5", "-.5", "+.5", "+7", "007.250", "0",
               "123456789012345678", "1234567890123456789", "12345678901234567890",
               "0.123456789012345678", "0.1234567890123456789", "-99999999999999999.9",
               "9007199254740992", "9007199254740993", "900719925474099.3", "9007199254740991",
               "000000000000000001", "0000000000000000001", "1.5e3", "-2E-05", "1e+0",
               "999999999999999999", "-999999999999999999", "0.000000000000000001"]


@st.composite
def long_tokens(draw: st.DrawFn) -> str:
    """Plain decimals of 15 to 20 digits, the edge of the int64 fast path."""
    nd = draw(st.integers(15, 20))
    digits = draw(st.text("0123456789", min_size=nd, max_size=nd))
    cut = draw(st.integers(0, nd))
    sign = draw(st.sampled_from(["", "-", "+"]))
    dot = draw(st.booleans()) or cut < nd
    return sign + digits[:cut] + ("." if dot else "") + digits[cut:]


@numba.njit(cache=False)
def _digit_path_sums(buf, ts, tl, oidx, o_neg, o_dig, o_n, o_f, o_int, text, tstart, tlen):
    """The digit-array path alone (the reference of the int64 path)."""
    a = np.zeros(o_dig.shape[1], np.uint8)
    r = np.zeros(o_dig.shape[1] + 2, np.uint8)
    pos = 0
    for i in range(ts.size):
        tstart[i] = pos
        q, st_ = dtext.write_sum_digits(buf, ts[i], ts[i] + tl[i], oidx[i], o_neg, o_dig, o_n,
                                        o_f, o_int, a, r, text, pos)
        tlen[i] = q - pos if st_ == 0 else -1
        pos = q
    return pos


def _digit_path(buf, ts, tl, offs) -> list[bytes | None]:
    uniq, oidx = np.unique(offs, return_inverse=True)
    table = dtext.offset_table(uniq)
    n = ts.size
    text = np.zeros(n * (dtext.MAX_DIGITS + 3), np.uint8)
    tstart, tlen = np.zeros(n, np.int64), np.zeros(n, np.int64)
    oidx = oidx.astype(np.int64).ravel()
    _digit_path_sums(buf, ts, tl, oidx, *table[:-1], text, tstart, tlen)
    unusable = table[-1][oidx]  # offsets of too many digits: Python's float decides
    return [None if ln < 0 or u else text[s : s + ln].tobytes()
            for s, ln, u in zip(tstart, tlen, unusable, strict=True)]


@settings(max_examples=300, deadline=None)
@given(toks=st.lists(st.one_of(tokens(), long_tokens(), st.sampled_from(EDGE_TOKENS)),
                     min_size=1, max_size=10),
       offs=st.lists(offsets, min_size=1, max_size=3))
def test_int64_sums_equal_the_digit_path_and_decimal(toks: list[str], offs: list[float]) -> None:
    """Every token, whichever path takes it, gets byte for byte the digit-array path's text,
    which is the exact decimal sum (no exponent, no trailing zeros, no -0)."""
    buf, ts, tl = buffer_of(toks)
    o = np.array([offs[i % len(offs)] for i in range(len(toks))])
    (text, s, ln), bad = dtext.moved_texts(buf, ts, tl, o)
    ref = _digit_path(buf, ts, tl, o)
    with localcontext() as ctx:
        ctx.prec = 2000
        for i, tok in enumerate(toks):
            new = text[s[i] : s[i] + ln[i]].tobytes()
            if ref[i] is not None:
                assert new == ref[i], (tok, o[i], new, ref[i])
                exact = Decimal(tok) + Decimal(repr(float(o[i])))
                assert new.decode() == shortest_positional(exact), (tok, o[i])


def test_int_sum_hand_worked() -> None:
    toks = ["-0", "1.", ".5", "-.5", "+7", "007.250", "99999999999999999.5", "-0.000",
            "123456789012345678", "0.000000000000000001"]
    buf, ts, tl = buffer_of(toks)
    (text, s, ln), _ = dtext.moved_texts(buf, ts, tl, np.full(len(toks), 0.5))
    got = [text[a : a + b].tobytes() for a, b in zip(s, ln, strict=True)]
    assert got == [b"0.5", b"1.5", b"1", b"0", b"7.5", b"7.75", b"100000000000000000",
                   b"0.5", b"123456789012345678.5", b"0.500000000000000001"]
    (text, s, ln), _ = dtext.moved_texts(buf, ts, tl, np.full(len(toks), -1.0))
    got = [text[a : a + b].tobytes() for a, b in zip(s, ln, strict=True)]
    assert got[:6] == [b"-1", b"0", b"-0.5", b"-1.5", b"6", b"6.25"]


@settings(max_examples=300, deadline=None)
@given(toks=st.lists(st.one_of(long_tokens(), st.sampled_from(EDGE_TOKENS)), min_size=1,
                     max_size=10))
def test_parse_long_and_edge_tokens_equals_float(toks: list[str]) -> None:
    buf, ts, tl = buffer_of(toks)
    value, bad = dtext.parse_floats(buf, ts, tl)
    assert not bad.any()
    for i, tok in enumerate(toks):
        want = float(tok)
        assert value[i] == want and np.signbit(value[i]) == np.signbit(want), tok
