"""Time-scale modification of a performer's sound: kinesync's WSOLA (``kinesync.tsm``)
against Rubber Band (``pedalboard.time_stretch``, GPL-3.0) when pedalboard is importable.

Usage: ``python bench/sound_tsm.py [--seconds 30] [--rate 48000] [--runs 3] [--demo [DIR]]``

Each signal is played along a time map like a composed salsa pair's: segments of 2-4 s whose
speed changes by up to ±12 % (the issue's held-out pairs), a rate ramp of 0.1 s at each
keyframe, a flight of 0.4 s at speed 1 (``--amount`` changes the ±12 %). Measured, per method:

- click timing: every click of a click track (a click each 0.37 s over a 440 Hz tone) is
  found in the output (its sharpest change) and compared with its instant's output time:
  the largest and the median error, ms (the tests' bar: 20 ms);
- pitch: the tone's strongest frequency between clicks, largest relative error (bar: 1 %);
- spectral distance to the ideal output: the same signals synthesised directly on the output
  clock (the tones keep their pitch, every click at its mapped instant), as the mean
  log-spectral distance of 43 ms frames, dB: a click track over a tone, a chord of three
  tones (220, 277, 330 Hz) with noise bursts (music-like), and a voice-like buzz (a 120 Hz
  pulse train through three formants, syllables of 0.25 s);
- tone purity: pure tones of 60, 90, 150 and 440 Hz played along the map, the energy
  outside 3 Hz of the tone against the tone's, dB (lower is cleaner: a low tone is where a
  waveform search too short for its period breaks);
- time per second of audio (the median of ``--runs``).

``--demo [DIR]`` (kinesync's own environment): the built-in demo (``kinesync demo --out DIR``,
made in a temporary folder when DIR is not given): the time to make its whole sound
(``sound.render``: both takes retimed, both mixes) and what its sound adds to the
``view --export`` page (the page's size with and without the result's sound).

pedalboard is not a dependency of kinesync (docs/decisions/sound.md): install it in a
virtual environment of its own (``pip install pedalboard soundfile``) and run this file with
that environment's Python; kinesync's ``tsm`` needs only numpy.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from kinesync import tsm  # noqa: E402


def salsa_like_map(seconds: float, amount: float, fps: float = 120.0, seed: int = 1
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(source time, output time) of every frame: segments of 2-4 s at speeds within 1 ±
    ``amount``, ramped over 0.1 s at each keyframe, and a 0.4 s flight at speed 1."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fps) + 1
    src = np.arange(n) / fps
    bounds = [0.0]
    while bounds[-1] < seconds:
        bounds.append(bounds[-1] + rng.uniform(2.0, 4.0))
    speeds = rng.uniform(1 - amount, 1 + amount, len(bounds))
    seg = np.searchsorted(bounds, src, "right") - 1
    speed = speeds[np.clip(seg, 0, len(speeds) - 1)]
    k = max(1, int(0.1 * fps))
    speed = np.convolve(np.pad(speed, k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1),
                        "same")[k:-k]
    fl = (src > seconds * 0.45) & (src < seconds * 0.45 + 0.4)
    speed[fl] = 1.0
    out = np.r_[0.0, np.cumsum(np.diff(src) / speed[:-1])]
    return src, out


def clicks_over_tone(seconds: float, rate: int, clock=None) -> tuple[np.ndarray, np.ndarray]:
    """A 440 Hz tone with a click every 0.37 s; ``clock`` maps a click's instant (the tone
    runs on the clock it is made on): the ideal output when it is the time map."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    x = 0.3 * np.sin(2 * np.pi * 440.0 * t)
    clicks = np.arange(0.4, seconds - 0.6, 0.37)
    at = clicks if clock is None else clock(clicks)
    burst = 0.9 * np.hanning(48) * np.sign(np.sin(np.arange(48) * 1.3))
    for c in at:
        i = int(round(c * rate))
        if 0 <= i < n - 48:
            x[i: i + 48] += burst
    return x.astype(np.float32), clicks


def chord_with_bursts(seconds: float, rate: int, clock=None) -> np.ndarray:
    """Three tones (220, 277, 330 Hz) with a decaying noise burst every 0.5 s."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    x = sum(0.15 * np.sin(2 * np.pi * f * t) for f in (220.0, 277.18, 329.63))
    rng = np.random.default_rng(5)
    hits = np.arange(0.3, seconds - 0.6, 0.5)
    at = hits if clock is None else clock(hits)
    burst = rng.standard_normal(int(0.05 * rate)) * np.exp(-np.arange(int(0.05 * rate))
                                                           / (0.01 * rate)) * 0.3
    for c in at:
        i = int(round(c * rate))
        if 0 <= i < n - len(burst):
            x[i: i + len(burst)] += burst
    return x.astype(np.float32)


def buzz(seconds: float, rate: int, clock=None) -> np.ndarray:
    """A voice-like sound: a 120 Hz pulse train through formants at 700, 1200 and 2600 Hz,
    in syllables of 0.25 s (its envelope follows ``clock``: the ideal keeps the pitch)."""
    from scipy.signal import lfilter

    n = int(seconds * rate)
    t = np.arange(n) / rate
    src_t = t if clock is None else clock.inverse(t)
    pulses = (np.diff(np.floor(t * 120.0), prepend=0.0) > 0).astype(float)
    y = np.zeros(n)
    for f, bw in ((700.0, 80.0), (1200.0, 90.0), (2600.0, 120.0)):
        r = np.exp(-np.pi * bw / rate)
        a = [1.0, -2 * r * np.cos(2 * np.pi * f / rate), r * r]
        y += lfilter([1 - r], a, pulses)
    env = 0.5 * (1 - np.cos(2 * np.pi * np.clip((src_t % 0.25) / 0.25, 0, 1)))
    y = y * env
    return (0.4 * y / np.abs(y).max()).astype(np.float32)


class Clock:
    """The time map as a function (source time -> output time) and its inverse."""

    def __init__(self, src: np.ndarray, out: np.ndarray) -> None:
        self.src, self.out = src, out

    def __call__(self, s):
        return np.interp(s, self.src, self.out)

    def inverse(self, t):
        return np.interp(t, self.out, self.src)


def run_kinesync(x: np.ndarray, clock: Clock, rate: int, n: int) -> np.ndarray:
    return tsm.stretch(x[:, None], clock.out * rate, clock.src * rate, n, rate=rate)[:, 0]


def run_rubberband(x: np.ndarray, clock: Clock, rate: int, n: int) -> np.ndarray:
    import pedalboard

    s = np.arange(len(x)) / rate
    speed = np.gradient(clock.src) / np.gradient(clock.out)     # per frame
    per_sample = np.interp(s, clock.src, speed).astype(np.float64)
    y = pedalboard.time_stretch(x[None].astype(np.float32), rate, per_sample)[0]
    out = np.zeros(n, dtype=np.float32)
    m = min(n, len(y))
    out[:m] = y[:m]
    return out


def onset(y: np.ndarray, near: float, rate: int, window: float = 0.05) -> float:
    d = np.abs(np.diff(y, prepend=y[:1]))
    i0, i1 = max(0, int((near - window) * rate)), min(len(y), int((near + window) * rate))
    return (i0 + int(np.argmax(d[i0:i1]))) / rate


def pitch(seg: np.ndarray, rate: int) -> float:
    n = len(seg)
    spec = np.abs(np.fft.rfft(seg * np.hanning(n), 8 * n))
    k = int(np.argmax(spec))
    a, b, c = np.log(spec[k - 1: k + 2] + 1e-20)
    return (k + 0.5 * (a - c) / (a - 2 * b + c)) * rate / (8 * n)


def lsd(y: np.ndarray, ideal: np.ndarray, rate: int) -> float:
    """Mean log-spectral distance (dB) of 43 ms Hann frames, hop a quarter frame, over the
    frames where the ideal is not silent."""
    n = tsm.frame_length(rate)
    hop = n // 4
    m = min(len(y), len(ideal)) - n
    w = np.hanning(n)
    idx = np.arange(0, m, hop)[:, None] + np.arange(n)
    a = np.abs(np.fft.rfft(y[idx] * w, axis=1)) ** 2 + 1e-10
    b = np.abs(np.fft.rfft(ideal[idx] * w, axis=1)) ** 2 + 1e-10
    loud = b.sum(axis=1) > 1e-6 * b.sum(axis=1).max()
    d = 10 * np.log10(a / b)
    return float(np.sqrt((d[loud] ** 2).mean(axis=1)).mean())


def purity(y: np.ndarray, f: float, rate: int, span: tuple[float, float]) -> float:
    """Energy of ``y`` over ``span`` (s) outside 3 Hz of ``f`` against the energy within, dB."""
    seg = y[int(span[0] * rate): int(span[1] * rate)]
    spec = np.abs(np.fft.rfft(seg * np.hanning(len(seg)))) ** 2
    near = np.abs(np.fft.rfftfreq(len(seg), 1 / rate) - f) < 3.0
    return float(10 * np.log10(spec[~near].sum() / spec[near].sum()))


def demo_figures(folder: str | None, runs: int) -> None:
    """The demo's sound: render time, and the bytes it adds to the exported page."""
    import json
    import shutil
    import tempfile

    import kinesync
    from kinesync import sound
    from kinesync.tools.demo import make_demo
    from kinesync.viewer.server import export_html, read_export

    tmp = Path(tempfile.mkdtemp())
    try:
        root = Path(folder) if folder else tmp / "demo"
        if not (root / "result").is_dir():
            kinesync.edit(make_demo(root / "input"), root / "result", force=True)
        result = sound.attach(kinesync.compose(kinesync.load_scene(root / "input" /
                                                                   "scene.toml")))
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            r = sound.render(result)
            times.append(time.perf_counter() - t0)
        assert r is not None
        secs = sum(len(y) / rate for y, rate in r.tracks.values()) + (
            len(r.after) + len(r.before)) / r.rate
        print(f"demo: its sound ({secs:.1f} s of tracks and mixes) made in "
              f"{statistics.median(times) * 1000:.0f} ms")
        page = export_html(root / "result", tmp / "with.html")
        flac = read_export(page)["sound"]
        quiet = tmp / "quiet"
        shutil.copytree(root / "result", quiet)
        rep = json.loads((quiet / "report.json").read_text())
        del rep["sound"]
        for p in rep["performers"]:
            p["files"].pop("audio", None)
        (quiet / "report.json").write_text(json.dumps(rep))
        bare = export_html(quiet, tmp / "without.html")
        print(f"demo export: {page.stat().st_size / 1e6:.2f} MB with its sound, "
              f"{bare.stat().st_size / 1e6:.2f} MB without ("
              f"{(page.stat().st_size - bare.stat().st_size) / 1e3:.0f} kB more; FLAC "
              f"{(flac['after']['bytes'] + flac['before']['bytes']) / 1e3:.0f} kB)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=int, default=48_000)
    ap.add_argument("--amount", type=float, default=0.12)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--demo", nargs="?", const="", default=None, metavar="DIR",
                    help="the demo's sound: render time and the export's bytes")
    args = ap.parse_args()
    if args.demo is not None:
        demo_figures(args.demo or None, args.runs)
        return
    rate, secs = args.rate, args.seconds
    clock = Clock(*salsa_like_map(secs, args.amount))
    n = int(clock.out[-1] * rate) + rate
    methods = {"kinesync WSOLA (MIT)": run_kinesync}
    try:
        import pedalboard  # noqa: F401

        methods["Rubber Band, pedalboard (GPL-3.0)"] = run_rubberband
    except ImportError:
        print("pedalboard not importable: Rubber Band is not measured (see the docstring)")
    speed = np.diff(clock.src) / np.diff(clock.out)
    print(f"{secs:g} s at {rate} Hz along a map of speeds {speed.min():.3f}-{speed.max():.3f}")
    x, clicks = clicks_over_tone(secs, rate)
    ideal_x, _ = clicks_over_tone(clock.out[-1] + 1, rate, clock)
    chord = chord_with_bursts(secs, rate)
    ideal_chord = chord_with_bursts(clock.out[-1] + 1, rate, clock)
    voice = buzz(secs, rate)
    ideal_voice = buzz(clock.out[-1] + 1, rate, clock)
    expected = clock(clicks)
    for name, fn in methods.items():
        times = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            y = fn(x, clock, rate, n)
            times.append(time.perf_counter() - t0)
        err = np.array([onset(y, e, rate) - e for e in expected]) * 1000
        p = [pitch(y[int((a + 0.03) * rate): int((b - 0.03) * rate)], rate)
             for a, b in zip(expected[:-1], expected[1:], strict=True)]
        perr = np.abs(np.array(p) / 440.0 - 1).max() * 100
        d = {k: lsd(fn(s, clock, rate, n), ideal, rate) for k, s, ideal in (
            ("clicks", x, ideal_x), ("chord", chord, ideal_chord), ("voice", voice, ideal_voice))}
        t = np.arange(int(secs * rate)) / rate
        pure = {f: purity(fn((0.5 * np.sin(2 * np.pi * f * t)).astype(np.float32), clock,
                             rate, n), f, rate, (1.0, clock.out[-1] - 1.0))
                for f in (60.0, 90.0, 150.0, 440.0)}
        print(f"{name}: tone purity " + ", ".join(f"{f:g} Hz {v:.1f} dB"
                                                  for f, v in pure.items()))
        print(f"{name}: clicks max {np.abs(err).max():.1f} ms, median "
              f"{np.median(np.abs(err)):.1f} ms; pitch max {perr:.3f} %; spectral distance "
              f"to the ideal: clicks {d['clicks']:.2f} dB, chord {d['chord']:.2f} dB, voice "
              f"{d['voice']:.2f} dB; {statistics.median(times) / secs * 1000:.1f} ms per "
              "second of audio")


if __name__ == "__main__":
    main()
