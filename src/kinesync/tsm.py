"""Time-scale modification of sound along a time map: the pitch kept, the timing followed.

WSOLA (waveform-similarity overlap-add; Verhelst and Roelands, ICASSP 1993), with a
variable rate: output frames of ``N`` samples (Hann windows, hop ``N/2``) are cut from the
input around the position the time map gives for each frame's centre, each shifted by up to
``tolerance`` samples to the position whose waveform best continues the frame before
(normalised cross-correlation, computed by FFT). A tone therefore keeps its period (its
pitch), and every input instant lands within ``tolerance`` plus a fraction of a frame of
where the map puts it. Where the map runs at speed 1 (a flight, an unchanged take) the frames
(and where the caller says so: a flight) the frames follow each other in the input without a
search: the output there is the input, sample for sample, moved by a whole number of
samples (at the first such frame: any drift of the map from speed 1 within it, at most
``tolerance``, is made up where the search resumes).

The choice of this method over Rubber Band (pedalboard, GPL-3.0) and what it measures:
docs/decisions/sound.md; ``bench/sound_tsm.py`` measures it.
"""

from __future__ import annotations

import math

import numpy as np

#: Frame length (s) the window is chosen near (a power of two in samples): 43 ms, 2 048
#: samples at 44.1 and 48 kHz: long enough for a voice's and an instrument's low partials,
#: short enough that a footstep is not smeared.
FRAME_S = 0.043
#: Largest shift (s) of a frame from the map's position in search of a continuation.
TOLERANCE_S = 0.010
#: |speed - 1| below which the map counts as speed 1 (frames copied, no search).
UNIT = 1e-9


def frame_length(rate: float) -> int:
    """Samples per frame at ``rate`` Hz: the power of two nearest :data:`FRAME_S`."""
    return int(2 ** round(math.log2(max(64.0, FRAME_S * rate))))


def _hann(n: int) -> np.ndarray:
    """The periodic Hann window: its copies at hop n/2 add up to exactly 1."""
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)


def _unit_frames(centres: np.ndarray, out_knots: np.ndarray, unit: np.ndarray,
                 reach_lo: float, reach_hi: float) -> np.ndarray:
    """Per frame centre: does the map run at speed 1 over [centre - reach_lo, centre +
    reach_hi] (every knot interval that span touches is a ``unit`` interval)?"""
    bad = np.r_[0, np.cumsum(~unit)]           # non-unit intervals before knot j
    lo = np.clip(np.searchsorted(out_knots, centres - reach_lo, "right") - 1, 0, len(unit))
    hi = np.clip(np.searchsorted(out_knots, centres + reach_hi, "left"), 0, len(unit))
    return (bad[hi] - bad[lo]) == 0


def stretch(x: np.ndarray, out_knots: np.ndarray, in_knots: np.ndarray, n_out: int, *,
            rate: float, copy: np.ndarray | None = None) -> np.ndarray:
    """``x`` (L, C) played along a piecewise-linear time map: output sample position
    ``out_knots[j]`` shows input sample position ``in_knots[j]`` (both increasing), linear
    between knots. Returns (n_out, C) float32: the output between the first and the last
    knot; zero outside. Input positions outside ``x`` are silence.

    ``copy`` (len(knots) - 1,): intervals to play without a search although their speed is
    not exactly 1 (a flight: its frames at the map's positions); intervals at speed 1 are
    copied anyway."""
    x = np.asarray(x, dtype=np.float32)
    if x.ndim == 1:
        x = x[:, None]
    out_knots = np.asarray(out_knots, dtype=np.float64)
    in_knots = np.asarray(in_knots, dtype=np.float64)
    y = np.zeros((n_out, x.shape[1]), dtype=np.float64)
    if len(out_knots) < 2 or n_out <= 0:
        return y.astype(np.float32)
    n = frame_length(rate)
    hop = n // 2
    tol = max(1, int(round(TOLERANCE_S * rate)))
    win = _hann(n)
    d_out = np.diff(out_knots)
    speed = np.diff(in_knots) / np.where(d_out > 0, d_out, 1.0)
    unit = np.abs(speed - 1.0) < UNIT
    if copy is not None:
        unit = unit | np.asarray(copy, dtype=bool)
    # the output span this map covers, and the frames whose windows reach into it
    m0, m1 = out_knots[0], out_knots[-1]
    k0 = int(math.floor((m0 - n) / hop))
    k1 = int(math.ceil((m1 + n) / hop))
    centres = np.arange(k0, k1 + 1, dtype=np.float64) * hop
    # the map, continued at its end speeds so a window that reaches past an end has input
    s0 = speed[0] if len(speed) else 1.0
    s1 = speed[-1] if len(speed) else 1.0
    ext_out = np.r_[m0 - 4 * n, out_knots, m1 + 4 * n]
    ext_in = np.r_[in_knots[0] - 4 * n * s0, in_knots, in_knots[-1] + 4 * n * s1]
    nominal = np.rint(np.interp(centres, ext_out, ext_in)).astype(np.int64)
    copied = _unit_frames(centres, out_knots, unit, n, n / 2)
    # the input padded so every window (and every search) lies inside it
    lo_in = int(min(nominal.min(), 0)) - n - tol - hop - 2
    hi_in = int(max(nominal.max(), len(x))) + n + tol + hop + 2
    pad = np.zeros((hi_in - lo_in, x.shape[1]), dtype=np.float32)
    a, b = max(0, lo_in), min(len(x), hi_in)
    if b > a:
        pad[a - lo_in: b - lo_in] = x[a:b]
    mono = pad.mean(axis=1, dtype=np.float64)
    energy = np.r_[0.0, np.cumsum(mono * mono)]
    half = n // 2
    span = n + 2 * tol
    nfft = 1 << int(math.ceil(math.log2(span + n)))
    yo = k0 * hop - half                    # output index of y_pad[0]
    y_pad = np.zeros((len(centres) * hop + n + hop, x.shape[1]), dtype=np.float64)
    prev: int | None = None
    for k, c in enumerate(centres):
        pos = int(nominal[k]) - lo_in        # the frame's centre in ``pad``
        if prev is not None and copied[k] and copied[k - 1] and abs(prev + hop - pos) <= tol:
            # played as it is: the next frame of the input, whatever the map's few samples
            # of drift (a flight whose frames a rate ramp moved by a fraction of a percent)
            pos = prev + hop
        elif prev is not None and not copied[k]:
            # the waveform that would follow the previous frame, and where it best fits
            # near the map's position (normalised cross-correlation over the lags)
            t0 = prev + hop - half
            tmpl = mono[t0: t0 + n]
            t_energy = float(tmpl @ tmpl)
            if t_energy > 1e-12:
                r0 = pos - tol - half
                region = mono[r0: r0 + span]
                spec = np.fft.rfft(region, nfft) * np.conj(np.fft.rfft(tmpl, nfft))
                corr = np.fft.irfft(spec, nfft)[: 2 * tol + 1]
                e = energy[r0 + n: r0 + n + 2 * tol + 1] - energy[r0: r0 + 2 * tol + 1]
                score = corr / np.sqrt(np.maximum(e, 1e-12 * t_energy))
                best = int(np.argmax(score))
                if score[best] > 0:
                    pos += best - tol
        start = int(round(c)) - half - yo
        y_pad[start: start + n] += win[:, None] * pad[pos - half: pos + half]
        prev = pos
    # back onto the output's index, and silent outside the map's span
    first = k0 * hop - half
    lo, hi = max(0, first), min(n_out, first + len(y_pad))
    if hi > lo:
        y[lo:hi] = y_pad[lo - first: hi - first]
    i0, i1 = int(math.ceil(m0 - 1e-9)), int(math.floor(m1 + 1e-9))
    y[: max(0, min(n_out, i0))] = 0.0
    y[max(0, i1 + 1):] = 0.0
    return y.astype(np.float32)


def fade_edges(y: np.ndarray, first: int, last: int, samples: int) -> None:
    """Fade ``y`` in over ``samples`` from ``first`` and out over ``samples`` up to ``last``
    (in place): where a performer appears or leaves inside the timeline its sound starts and
    stops without a click."""
    n = len(y)
    if samples <= 0:
        return
    ramp = (np.arange(1, samples + 1, dtype=np.float32) / (samples + 1))[:, None]
    if 0 < first < n:
        m = min(samples, n - first)
        y[first: first + m] *= ramp[:m]
    if 0 <= last < n - 1:
        m = min(samples, last + 1)
        y[last - m + 1: last + 1] *= ramp[:m][::-1]
