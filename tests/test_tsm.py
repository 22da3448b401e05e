"""The time-scale modification (kinesync.tsm): along a time map that changes speed by up to
±15 % (as the salsa pairs' segments do), clicks sound at the output times of their input
instants (within 20 ms), a tone keeps its pitch (within 1 %), and where the map runs at
speed 1 the output is the input sample for sample."""

from __future__ import annotations

import numpy as np
import pytest

from kinesync import tsm

RATE = 48_000


def clicks_and_tone(seconds: float, rate: int = RATE, clicks: np.ndarray | None = None,
                    tone_hz: float = 440.0) -> tuple[np.ndarray, np.ndarray]:
    """A 0.3 tone with short loud clicks at ``clicks`` (s); returns (signal, click times)."""
    t = np.arange(int(seconds * rate)) / rate
    x = 0.3 * np.sin(2 * np.pi * tone_hz * t)
    if clicks is None:
        clicks = np.arange(0.4, seconds - 0.4, 0.37)
    burst = 0.9 * np.hanning(48) * np.sign(np.sin(np.arange(48) * 1.3))
    for c in clicks:
        i = int(round(c * rate))
        x[i: i + 48] += burst
    return x.astype(np.float32), clicks


def varying_map(seconds: float, fps: float = 30.0, amount: float = 0.13,
                flight: tuple[int, int] | None = None, start: float = 0.25
                ) -> tuple[np.ndarray, np.ndarray]:
    """Source time (s) of each frame and its output time: speed 1 ± ``amount`` (a sine of
    4 s), at speed 1 over the frames ``flight``, the take starting at ``start`` s."""
    n = int(seconds * fps) + 1
    src = np.arange(n) / fps
    speed = 1 + amount * np.sin(2 * np.pi * src / 4.0)
    step = np.diff(src) / speed[:-1]
    if flight is not None:
        step[flight[0]: flight[1]] = 1 / fps
    return src, start + np.r_[0.0, np.cumsum(step)]


def onset(y: np.ndarray, near: float, rate: int = RATE, window: float = 0.05) -> float:
    """Time (s) of the sharpest change of ``y`` within ``window`` of ``near``."""
    d = np.abs(np.diff(y, prepend=y[:1]))
    i0 = max(0, int((near - window) * rate))
    i1 = min(len(y), int((near + window) * rate))
    return (i0 + int(np.argmax(d[i0:i1]))) / rate


def pitch(seg: np.ndarray, rate: int = RATE) -> float:
    """The strongest frequency of ``seg`` (Hann window, 8x zero padding, parabolic peak)."""
    n = len(seg)
    spec = np.abs(np.fft.rfft(seg * np.hanning(n), 8 * n))
    k = int(np.argmax(spec))
    a, b, c = np.log(spec[k - 1: k + 2] + 1e-20)
    return (k + 0.5 * (a - c) / (a - 2 * b + c)) * rate / (8 * n)


@pytest.fixture(scope="module")
def stretched():
    x, clicks = clicks_and_tone(10.0)
    src, out = varying_map(10.0, flight=(100, 130))
    n = int(out[-1] * RATE) + RATE
    y = tsm.stretch(x[:, None], out * RATE, src * RATE, n, rate=RATE)[:, 0]
    return x, clicks, src, out, y


def test_clicks_sound_at_the_output_times_of_their_instants(stretched) -> None:
    x, clicks, src, out, y = stretched
    expected = np.interp(clicks, src, out)
    err = np.array([onset(y, e) - e for e in expected])
    assert np.abs(err).max() < 0.020, np.round(err * 1000, 1)
    # without the time map a click would be up to the map's drift away: the test can fail
    drift = np.abs(expected - clicks - 0.25).max()
    assert drift > 0.1


def test_a_tone_keeps_its_pitch(stretched) -> None:
    x, clicks, src, out, y = stretched
    expected = np.interp(clicks, src, out)
    heard = [pitch(y[int((a + 0.03) * RATE): int((b - 0.03) * RATE)])
             for a, b in zip(expected[:-1], expected[1:], strict=True)]
    assert np.abs(np.array(heard) / 440.0 - 1).max() < 0.01
    # a resampling along the same map would move it by the speed (up to 13 %)
    speed = np.diff(src) / np.diff(out)
    assert np.abs(speed - 1).max() > 0.1


def test_speed_one_is_the_input_sample_for_sample(stretched) -> None:
    x, clicks, src, out, y = stretched
    # the flight (frames 100-130), away from its ends by a frame of the method
    shift = int(round(src[100] * RATE - out[100] * RATE))
    a = int(out[100] * RATE) + 2 * tsm.frame_length(RATE)
    b = int(out[130] * RATE) - 2 * tsm.frame_length(RATE)
    assert b - a > RATE // 4
    assert np.array_equal(y[a:b], x[a + shift: b + shift])


def test_a_map_at_speed_one_everywhere_moves_the_input_by_whole_samples() -> None:
    x, _ = clicks_and_tone(3.0)
    n = len(x) + RATE
    knots = np.array([0.0, len(x) - 1.0])
    y = tsm.stretch(x, knots + 0.5 * RATE, knots, n, rate=RATE)[:, 0]
    assert np.array_equal(y[RATE // 2: RATE // 2 + len(x)], x)
    assert not y[: RATE // 2].any() and not y[RATE // 2 + len(x):].any()


def test_silent_outside_the_map_and_where_the_input_ends() -> None:
    x = np.ones(RATE, dtype=np.float32) * 0.5           # 1 s of sound, a 2 s take
    src = np.array([0.0, 2.0]) * RATE
    out = np.array([1.0, 3.4]) * RATE                   # slowed, starting at 1 s
    y = tsm.stretch(x, out, src, 4 * RATE, rate=RATE)[:, 0]
    assert not y[: RATE - 1].any()                      # before the take: nothing
    assert not y[int(3.4 * RATE) + 1:].any()            # after it: nothing
    assert np.abs(y[int(1.5 * RATE): int(2.0 * RATE)] - 0.5).max() < 1e-3
    assert np.abs(y[int(2.5 * RATE):int(3.3 * RATE)]).max() == 0.0   # input ended: silence


def test_stereo_channels_move_together() -> None:
    x, clicks = clicks_and_tone(4.0)
    st = np.column_stack([x, -0.5 * x])
    src, out = varying_map(4.0)
    y = tsm.stretch(st, out * RATE, src * RATE, int(out[-1] * RATE) + 10, rate=RATE)
    assert np.allclose(y[:, 1], -0.5 * y[:, 0], atol=1e-6)


@pytest.mark.parametrize("rate", [16_000, 22_050, 44_100, 96_000])
def test_other_rates(rate: int) -> None:
    x, clicks = clicks_and_tone(6.0, rate=rate)
    src, out = varying_map(6.0)
    y = tsm.stretch(x, out * rate, src * rate, int(out[-1] * rate) + 10, rate=rate)[:, 0]
    expected = np.interp(clicks, src, out)
    err = [onset(y, e, rate) - e for e in expected]
    assert max(map(abs, err)) < 0.020
