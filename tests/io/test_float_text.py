"""float64 -> text kernels (io/float_text.py) equal Python's repr, %.6f and %.9g byte for
byte: hand-picked edge cases and hypothesis floats of every magnitude."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.io import float_text as ft

EDGES = [0.0, -0.0, 1.0, -1.0, 0.5, 0.1, 0.2, 0.3, 0.30000000000000004, 1 / 3, 2 / 3, 12300.0,
         1e15, 1e16, 9.999999999999999e15, 9.9999999999999998e-5, 1e-4, 1e-5, 1e-7, 123.456,
         -2.5, 0.0000005, 0.0000015, 0.0000025, 2.675, 1.0000005, 999999.9999995, 5e-324,
         1e300, 1.7976931348623157e308, float("nan"), float("inf"), float("-inf"), 2.0**52,
         2.0**53 + 2, 4.5e12, 1e9, 999999999.5, 0.000123456789, 1e-14, 123456789012.0]

FORMATS = {
    "repr": (ft.shortest_texts, repr),
    "%.6f": (lambda v: ft.fixed_texts(v, 6), lambda x: f"{x:.6f}"),
    "%.9g": (lambda v: ft.general_texts(v, 9), lambda x: f"{x:.9g}"),
    "%.3f": (lambda v: ft.fixed_texts(v, 3), lambda x: f"{x:.3f}"),
    "%.4g": (lambda v: ft.general_texts(v, 4), lambda x: f"{x:.4g}"),
}


def texts(values: list[float], fmt: str) -> list[str]:
    text, s, ln = FORMATS[fmt][0](np.array(values, dtype=np.float64))
    return [text[a : a + b].tobytes().decode() for a, b in zip(s, ln, strict=True)]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_edges(fmt: str) -> None:
    ref = FORMATS[fmt][1]
    assert texts(EDGES, fmt) == [ref(x) for x in EDGES]


scaled = st.builds(lambda m, e: m * 10.0**e, st.floats(-10, 10), st.integers(-9, 17))


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.one_of(st.floats(), scaled), min_size=1, max_size=50),
       fmt=st.sampled_from(list(FORMATS)))
def test_equals_python(values: list[float], fmt: str) -> None:
    ref = FORMATS[fmt][1]
    assert texts(values, fmt) == [ref(x) for x in values]


def test_csv_writer_is_csv_module_bytes(tmp_path) -> None:
    """output._write_csv writes exactly what csv.writer with f"{x:.9g}" (empty when not
    finite) wrote, from the whole array."""
    import csv
    import io

    from kinesync.result_writer import _write_csv

    rng = np.random.default_rng(2)
    rows = rng.normal(size=(500, 5)) * 10.0 ** rng.integers(-12, 12, size=(500, 5))
    rows[3, 1], rows[7, 4], rows[9, 0] = np.nan, np.inf, -0.0
    header = ["time_s", "source_frame", "x", "y, odd", "z"]
    _write_csv(tmp_path / "a.csv", header, rows)
    ref = io.StringIO(newline="")
    w = csv.writer(ref)
    w.writerow(header)
    for row in rows.tolist():
        w.writerow(["" if not np.isfinite(x) else f"{x:.9g}" for x in row])
    assert (tmp_path / "a.csv").read_bytes() == ref.getvalue().encode()


@settings(max_examples=100, deadline=None)
@given(rows=st.lists(st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                        scaled), min_size=3, max_size=3), min_size=1,
                     max_size=20))
def test_fixed_rows_equals_percent_format(rows: list[list[float]]) -> None:
    a = np.array(rows)
    want = ((" ".join(["%.6f"] * 3) + "\n") * len(rows)) % tuple(a.ravel().tolist())
    assert ft.fixed_rows(a, 6).tobytes().decode() == want


@settings(max_examples=100, deadline=None)
@given(rows=st.lists(st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                        scaled), min_size=4, max_size=4), min_size=1,
                     max_size=12),
       decimals=st.lists(st.integers(0, 15), min_size=4, max_size=4))
def test_fixed_rows_per_column_equals_percent_format(rows: list[list[float]],
                                                     decimals: list[int]) -> None:
    """Decimals per column: each column its own ``%.{d}f``, the kernel's range and beyond
    it (huge values: Python's %) alike."""
    a = np.array(rows)
    fmt = " ".join(f"%.{d}f" for d in decimals) + "\n"
    want = (fmt * len(rows)) % tuple(a.ravel().tolist())
    assert ft.fixed_rows(a, decimals).tobytes().decode() == want


def test_fixed_rows_refuses_decimals_out_of_range() -> None:
    with pytest.raises(ValueError, match="0..15"):
        ft.fixed_rows(np.zeros((1, 2)), [3, 16])


def test_shortest_equals_repr_in_bulk() -> None:
    """Schubfach (ft.write_shortest) against repr on 330 000 values of the kernel's range:
    log-uniform magnitudes, turned mesh coordinates, short decimals and their float64
    neighbours (the values whose rounding interval holds a much shorter decimal)."""
    rng = np.random.default_rng(12)
    n = 60_000
    mags = np.exp(rng.uniform(np.log(1e-7), np.log(1e16), n)) * rng.choice([-1.0, 1.0], n)
    x6, z6 = np.round(rng.uniform(-2, 2, (2, n)), 6)
    turned = np.cos(0.3) * x6 - np.sin(0.3) * z6 + 0.1
    scale = 10.0 ** rng.integers(0, 9, n)
    short = np.round(rng.uniform(-1000, 1000, n) * scale) / scale
    v = np.concatenate([mags, turned, short, np.nextafter(short, np.inf),
                        np.nextafter(short, -np.inf), rng.integers(-10**6, 10**6, 30_000) / 8.0])
    text, s, ln = ft.shortest_texts(v)
    got = text.tobytes().decode()
    bad = [(x, got[a:a + b]) for x, a, b in zip(v.tolist(), s.tolist(), ln.tolist(), strict=True)
           if got[a:a + b] != repr(x)]
    assert not bad, bad[:5]


def test_schubfach_power_table_bounds_every_power_of_ten() -> None:
    """g(k) = floor(10**-k 2**-r) + 1 with 2**125 <= g < 2**126: (g - 1) 2**r <= 10**-k <
    g 2**r, exactly, for every k of float64's range."""
    from fractions import Fraction

    for k in range(ft._K_MIN, ft._K_MAX + 1):
        g = (int(ft._G1[k - ft._K_MIN]) << 63) + int(ft._G0[k - ft._K_MIN])
        r = ft._flog2pow10(-k) - 125
        assert 2**125 <= g < 2**126
        p = Fraction(10) ** -k / Fraction(2) ** r
        assert g - 1 <= p < g, k


def test_digit_texts_are_g_digits_positional() -> None:
    """``digit_texts(v, s)``: the value ``"%.{s}g"`` gives (its digits, correctly rounded,
    ties to even), written positionally with the trailing zeros dropped; the shortest repr
    where the digits do not apply."""
    from decimal import Decimal

    from kinesync.io.float_text import digit_texts

    rng = np.random.default_rng(3)
    v = np.concatenate([rng.standard_normal(20_000) * 10.0 ** rng.integers(-6, 12, 20_000),
                        [0.0, -0.0, 1.0, -1.0, 0.5, 9.9999995, 99999.95, 1e-7, 1e15, 123456.5,
                         2.5, 0.125, 1e-8, float("nan"), float("inf")]])
    for sig in (1, 3, 6, 7, 10, 15, 16):
        text, starts, lens = digit_texts(v, sig)
        for x, a, n in zip(v.tolist(), starts.tolist(), lens.tolist(), strict=True):
            t = bytes(text[a:a + n]).decode()
            if sig > 15 or not (x == x and abs(x) != float("inf")) or (
                    x != 0.0 and not 1e-7 <= abs(x) < 1e15) or (
                    x != 0.0 and float(f"{abs(x):.{sig}g}") >= 10.0 ** sig):
                assert t == repr(x), (x, sig, t)
                continue
            assert "e" not in t and not (t.endswith("0") and "." in t), (x, sig, t)
            assert float(t) == float(f"{x:.{sig}g}"), (x, sig, t)
            assert Decimal(t) == Decimal(f"{x:.{sig}g}"), (x, sig, t)
