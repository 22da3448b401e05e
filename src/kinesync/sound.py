"""Each performer's sound on the output timeline: it follows the performer's frames.

A performer's ``audio`` plays with its take: the sound's first sample is the capture's
frame 0 (before ``trim_first`` drops frames), moved by ``audio_offset_s`` (the take time at
which it starts). The edit plays source frame i at output time ``Edit.frame_times[i]``; the
sound follows the same time map, piecewise linear between frames (every segment's rate, the
ramps at keyframes, a flight at speed 1, all already in ``frame_times``), through a
time-scale modification that keeps the pitch (:mod:`kinesync.tsm`). Where the performer
does not play (before its first frame, after its last) its sound is silent. Nothing here
reads ``Timing``: the map is the edit's own, so it holds for any timing the core gives.

:func:`check_inputs` checks the files before any work, :func:`attach` reads the part of
each that plays, :func:`render` makes the tracks and the mixes, :func:`report_section`
and :func:`warnings` say what was done (report.json's ``sound``). The result folder writes
the files (``<name>.wav``, ``scene.wav``, ``scene_before.wav``, ``music.wav``).

Levels: each performer at its captured level times ``audio_gain_db``, the music at its own;
the mix is their sum, and when any track or mix (edited or unedited) would peak above
:data:`PEAK_DBFS`, every one of them is scaled by the one gain that puts the loudest peak
there (no compression: the levels between performers stay as given).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import layout
from .io.sound import SoundInfo, db_to_gain, gain_to_db, read_sound, sound_info
from .scene import SOUND_FILES
from .tsm import TOLERANCE_S, fade_edges, frame_length, stretch

if TYPE_CHECKING:
    from .result import PerformerResult, Result
    from .scene import Scene
    from .timeline import Edit

#: A speed of a performer's sound over a segment (source duration / output duration of its
#: frames outside flights) outside 1 ± this is warned about: a time-scale change of speech
#: or music beyond about 15 % may be heard.
WARN_STRETCH = 0.15
#: The loudest peak of any written track when the levels as given would pass it (dBFS).
PEAK_DBFS = -1.0
#: Fade (s) where a performer's sound starts or stops inside the timeline.
FADE_S = 0.005
#: The files of the result folder (a performer's own is ``<name>.wav``).
MIX_FILE, BEFORE_FILE, MUSIC_FILE = SOUND_FILES
METHOD = ("WSOLA time-scale modification (kinesync.tsm): the pitch kept, every instant at its "
          "frame's output time (give or take the search, "
          f"{TOLERANCE_S * 1000:g} ms, and a part of a frame); speed 1 copied sample for sample")


@dataclass(frozen=True)
class Track:
    """One sound input, the part of it that can play: ``samples`` (n, C) float32 are the
    file's samples ``[first, first + n)``; ``key`` the scene key that names it."""

    key: str
    info: SoundInfo
    samples: np.ndarray
    first: int
    gain_db: float = 0.0
    offset_s: float = 0.0


@dataclass(frozen=True)
class SceneSound:
    """The sounds of a scene, read: per performer name its :class:`Track`; the scene's
    music (played unchanged from output time 0) or None."""

    performers: dict[str, Track]
    music: Track | None = None

    @property
    def deep(self) -> bool:
        """Write 24-bit PCM: some input has more than 16 bits."""
        tracks = [*self.performers.values(), *([self.music] if self.music else [])]
        return any(t.info.deep for t in tracks)


def scene_sounds(scene: Scene) -> list[tuple[str, Path]]:
    """(scene key, path) of every sound the scene names, in scene order."""
    out = [(f"performers[{i}].audio", s.audio)
           for i, s in enumerate(scene.performers, 1) if s.audio is not None]
    if scene.music is not None:
        out.append(("scene.music", scene.music))
    return out


def check_inputs(scene: Scene) -> dict[str, SoundInfo]:
    """Every sound file the scene names, its header checked before any work (missing, not
    a regular file, too big, not a sound, zero length, an implausible rate): InputError
    naming the scene key otherwise. Returns the headers by key."""
    keys = scene_sounds(scene)
    if keys:
        from .scene import check_files

        check_files(scene)   # a missing file (a take's too) named as the scene names it
    return {key: sound_info(path, key, scene.path) for key, path in keys}


def _margin(rate: float) -> int:
    """Input samples a window and its search reach past a span's ends."""
    return 2 * frame_length(rate) + int(math.ceil(TOLERANCE_S * rate)) + 4


def source_position(p: PerformerResult, spec_trim: int, offset_s: float, rate: float
                    ) -> np.ndarray:
    """File sample position (N,) of every source frame of the take: frame i is the
    capture's frame ``i + trim_first``, at take time ``(i + trim_first) / fps``; the sound's
    sample n is at take time ``n / rate + audio_offset_s``."""
    t = p.take
    return ((np.arange(t.n_frames) + spec_trim) / t.fps - offset_s) * rate


def attach(result: Result, infos: dict[str, SoundInfo] | None = None) -> Result:
    """The result with its scene's sounds read (``result.sound``): of each performer's
    sound the part that plays with its take, of the music the part that plays under the
    timeline. A scene without sound gives the result unchanged."""
    scene = result.scene
    keys = scene_sounds(scene)
    if not keys:
        return result
    specs = {s.name: (i, s) for i, s in enumerate(scene.performers, 1)}
    tracks: dict[str, Track] = {}
    for p in result.performers:
        i, spec = specs[p.name]
        if spec.audio is None:
            continue
        key = f"performers[{i}].audio"
        info = (infos or {}).get(key) or sound_info(spec.audio, key, scene.path)
        pos = source_position(p, spec.trim_first, spec.audio_offset_s, info.rate)
        m = _margin(info.rate)
        first = max(0, int(math.floor(pos[0])) - m)
        last = int(math.ceil(pos[-1] + info.rate / p.take.fps)) + m
        if first >= info.frames or last <= 0:
            data, info = read_sound(spec.audio, key, scene.path, start=0, frames=0)
            first = 0
        else:
            data, info = read_sound(spec.audio, key, scene.path, start=first,
                                    frames=last - first)
        tracks[p.name] = Track(key=key, info=info, samples=data, first=first,
                               gain_db=spec.audio_gain_db, offset_s=spec.audio_offset_s)
    music = None
    if scene.music is not None:
        key = "scene.music"
        info = (infos or {}).get(key) or sound_info(scene.music, key, scene.path)
        span = max(_duration(result, "after"), _duration(result, "before"))
        data, info = read_sound(scene.music, key, scene.path, start=0,
                                frames=int(math.ceil(span * info.rate)) + 2)
        music = Track(key=key, info=info, samples=data, first=0)
    return dataclasses.replace(result, sound=SceneSound(tracks, music))


def _duration(result: Result, which: str) -> float:
    return max(float(getattr(p, which).frame_times[-1]) for p in result.performers)


def n_samples(duration: float, rate: float) -> int:
    """Samples of a track that covers output time [0, duration] at ``rate``."""
    return int(math.floor(duration * rate + 1e-6)) + 1


# ------------------------------------------------------------------------------------------
# what the report says


def segments(p: PerformerResult) -> list[dict[str, Any]]:
    """The stretch of the performer's sound per segment of its own keyframes, from its
    ``frame_times`` alone: ``stretch`` = output duration / source duration of the segment
    (1.10: 10 % longer, slower), ``speed`` its inverse (the speed factor of the terminal's
    table), ``speed_min``/``speed_max`` the extremes from one source frame to the next
    (the ramps at keyframes, a flight's 1), ``sound_speed`` the speed over the segment's
    frames outside its flights (what the time-scale modification does to the sound; the
    warning's measure), ``flight_frames`` the runs of flight frames (at speed 1 by
    construction: their sound untouched). The tail after the last keyframe is a segment of
    kind ``tail`` when it has frames."""
    t = p.take
    ft = np.asarray(p.after.frame_times, dtype=np.float64)
    kf = [int(k) for k in t.keyframes]
    bounds = [(a, b, "inner") for a, b in zip(kf[:-1], kf[1:], strict=True)]
    if kf[-1] < t.n_frames - 1:
        bounds.append((kf[-1], t.n_frames - 1, "tail"))
    step = np.diff(ft)
    local = 1.0 / (step * t.fps)            # speed from one source frame to the next
    flying = np.asarray(p.flight[:-1], dtype=bool) & np.asarray(p.flight[1:], dtype=bool)
    out = []
    from .method.contacts import flight_runs

    for k, (a, b, kind) in enumerate(bounds, 1):
        seg = local[a:b]
        moved = ~flying[a:b]                # the frames whose sound is time-scaled
        runs = [[int(x) + a, int(y) + a] for x, y in flight_runs(p.flight[a: b + 1])]
        out.append({"index": k, "kind": kind, "frames": [a, b],
                    "source_duration_s": (b - a) / t.fps,
                    "duration_s": float(ft[b] - ft[a]),
                    "stretch": float((ft[b] - ft[a]) * t.fps / (b - a)),
                    "speed": float((b - a) / ((ft[b] - ft[a]) * t.fps)),
                    "speed_min": float(seg.min()), "speed_max": float(seg.max()),
                    # over the frames off the floor's flights: the speed the sound takes
                    "sound_speed": (float(moved.sum() / (step[a:b][moved].sum() * t.fps))
                                    if moved.any() else 1.0),
                    "flight_frames": runs})
    return out


def _coverage(p: PerformerResult, track: Track, trim: int) -> dict[str, float]:
    """Seconds of the take without sound (``silent_head_s``, ``silent_tail_s``) and of the
    sound outside the take (``cut_head_s``, ``cut_tail_s``)."""
    rate = track.info.rate
    pos = source_position(p, trim, track.offset_s, rate)
    start, end = pos[0], pos[-1] + rate / p.take.fps   # through the last frame's duration
    length = track.info.frames
    return {"silent_head_s": max(0.0, -start) / rate,
            "silent_tail_s": max(0.0, end - length) / rate,
            "cut_head_s": max(0.0, min(start, length)) / rate,
            "cut_tail_s": max(0.0, length - max(end, 0.0)) / rate}


def _tolerance(fps: float) -> float:
    """A sound and a take differ in length by up to one frame (and a millisecond) by
    nature: a frame lasts 1/fps."""
    return 1.0 / fps + 1e-3


def report_section(result: Result) -> dict[str, Any] | None:
    """report.json's ``sound`` (None without sound): per performer its input, how it
    covers the take and its stretch per segment (:func:`segments`); the music; the method.
    The writer adds the files and the mix's level (:func:`mix_report`)."""
    snd = getattr(result, "sound", None)
    if snd is None:
        return None
    specs = {s.name: s for s in result.scene.performers}
    per: dict[str, Any] = {}
    for p in result.performers:
        tr = snd.performers.get(p.name)
        if tr is None:
            continue
        per[p.name] = {
            "key": tr.key, "source": str(Path(tr.info.path).resolve()),
            "sample_rate": tr.info.rate, "channels": tr.info.channels,
            "duration_s": tr.info.duration, "offset_s": tr.offset_s, "gain_db": tr.gain_db,
            "take_duration_s": p.take.n_frames / p.take.fps,
            **_coverage(p, tr, specs[p.name].trim_first),
            "segments": segments(p)}
    music = None
    if snd.music is not None:
        m = snd.music
        span = _duration(result, "after")
        music = {"key": m.key, "source": str(Path(m.info.path).resolve()),
                 "sample_rate": m.info.rate, "channels": m.info.channels,
                 "duration_s": m.info.duration, "scene_duration_s": span,
                 "cut_tail_s": max(0.0, m.info.duration - span),
                 "silent_tail_s": max(0.0, span - m.info.duration)}
    return {"method": METHOD, "warn_stretch": WARN_STRETCH, "peak_dbfs": PEAK_DBFS,
            "performers": per, "music": music}


def warnings(result: Result) -> list[dict[str, Any]]:
    """``sound_stretch``: a performer's sound stretched beyond 1 ± :data:`WARN_STRETCH`
    somewhere (may be audible); ``sound_length``: a sound shorter or longer than its take
    by more than a frame (silent or cut there); ``music_length``: music that ends before
    the composed scene does."""
    sec = report_section(result)
    if sec is None:
        return []
    out: list[dict[str, Any]] = []
    b = WARN_STRETCH
    for name, v in sec["performers"].items():
        file = Path(v["source"]).name
        bad = [s for s in v["segments"] if abs(s["sound_speed"] - 1.0) > b]
        if bad:
            worst = max((s["sound_speed"] for s in bad), key=lambda x: abs(x - 1.0))
            segs = ", ".join(str(s["index"]) for s in bad)
            out.append({
                "code": "sound_stretch", "performer": name,
                "segments": [s["index"] for s in bad], "speed": worst, "threshold": b,
                "message": f"{name}'s sound ({file}) plays at {worst:.2f}× its captured "
                           f"speed in segment{'s' if len(bad) > 1 else ''} {segs} (its pitch "
                           f"kept; beyond 1 ± {b:g} a time-scale change may be audible)",
                "hint": f"listen to {name}.wav; to keep the change smaller bound the speed "
                        f"with [timing] max_speed_change = {b:g}, or move keyframes so the "
                        "segments last about as long"})
        tol = _tolerance(next(p.take.fps for p in result.performers if p.name == name))
        parts = []
        if v["silent_head_s"] > tol:
            parts.append(f"starts {v['silent_head_s']:.2f} s after the take: silent there")
        if v["cut_head_s"] > tol:
            parts.append(f"starts {v['cut_head_s']:.2f} s before the take: that part is cut")
        if v["silent_tail_s"] > tol:
            parts.append(f"ends {v['silent_tail_s']:.2f} s before the take ends: silent for "
                         "the rest")
        if v["cut_tail_s"] > tol:
            parts.append(f"runs {v['cut_tail_s']:.2f} s past the take's end: that part is cut")
        if parts:
            out.append({
                "code": "sound_length", "performer": name, "key": v["key"],
                **{k: v[k] for k in ("silent_head_s", "silent_tail_s", "cut_head_s",
                                     "cut_tail_s")},
                "message": f"{name}'s sound {file} ({v['duration_s']:.2f} s, offset "
                           f"{v['offset_s']:g} s) and its take ({v['take_duration_s']:.2f} s) "
                           "differ: it " + "; it ".join(parts),
                "hint": f"check {v['key']} is the take's own sound; set "
                        f"{v['key'].rsplit('.', 1)[0]}.audio_offset_s to where it starts in "
                        "the take"})
    m = sec["music"]
    if m is not None and m["silent_tail_s"] > 1e-3:
        out.append({
            "code": "music_length", "performer": None, "key": m["key"],
            "silent_tail_s": m["silent_tail_s"],
            "message": f"the music {Path(m['source']).name} ({m['duration_s']:.2f} s) ends "
                       f"{m['silent_tail_s']:.2f} s before the composed scene "
                       f"({m['scene_duration_s']:.2f} s)",
            "hint": "give a longer piece, or leave it: the scene is silent of music there"})
    return out


# ------------------------------------------------------------------------------------------
# the sound itself


def time_map(edit: Edit, p: PerformerResult, track: Track, trim: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """The knots of the sound's time map at its own rate: output sample position
    ``edit.frame_times[i] * rate`` shows the track's sample position of source frame i
    (:func:`source_position`, counted from ``track.first``)."""
    rate = track.info.rate
    out = np.asarray(edit.frame_times, dtype=np.float64) * rate
    src = source_position(p, trim, track.offset_s, rate) - track.first
    return out, src


def retime(edit: Edit, p: PerformerResult, track: Track, trim: int, duration: float
           ) -> np.ndarray:
    """The track (n, C) float32 on the output timeline [0, ``duration``] at its own rate:
    every source frame's sound at its output time (:func:`time_map`), the pitch kept, the
    flights (and every stretch at speed 1) copied sample for sample, silent where the
    performer does not play, the captured level times the track's gain."""
    rate = track.info.rate
    out, src = time_map(edit, p, track, trim)
    n = n_samples(duration, rate)
    flight = np.asarray(p.flight, dtype=bool)
    y = stretch(track.samples, out, src, n, rate=rate, copy=flight[:-1] & flight[1:])
    fade_edges(y, int(math.ceil(out[0] - 1e-9)), int(math.floor(out[-1] + 1e-9)),
               int(round(FADE_S * rate)))
    if track.gain_db:
        y *= np.float32(db_to_gain(track.gain_db))
    return y


def _resample(x: np.ndarray, rate: int, to: int, n: int) -> np.ndarray:
    """``x`` (m, C) from ``rate`` to ``to`` Hz (polyphase, scipy), ``n`` samples long."""
    if rate != to and len(x):
        from scipy.signal import resample_poly

        r = Fraction(to, rate).limit_denominator(10_000)
        x = resample_poly(x.astype(np.float64), r.numerator, r.denominator, axis=0)
    y = np.zeros((n, x.shape[1]), dtype=np.float64)
    m = min(n, len(x))
    y[:m] = x[:m]
    return y


def _channels(x: np.ndarray, c: int) -> np.ndarray:
    """``x`` (n, C) as ``c`` (1 or 2) channels: mono to both sides, more than two averaged."""
    if x.shape[1] == c:
        return x
    if c == 1 or x.shape[1] > 2:
        m = x.mean(axis=1, keepdims=True)
        return m if c == 1 else np.repeat(m, 2, axis=1)
    return np.repeat(x, c, axis=1)


@dataclass(frozen=True)
class Rendered:
    """The sound of a composition: ``tracks`` per performer (the edited timeline, its own
    rate and channels), the mixes ``after`` and ``before`` (the unedited takes, as
    captured) and ``music`` (the edited timeline's length, its own rate), all with the one
    level ``gain`` (:data:`PEAK_DBFS`) applied; ``rate`` and ``channels`` of the mixes."""

    tracks: dict[str, tuple[np.ndarray, int]]
    after: np.ndarray
    before: np.ndarray
    music: tuple[np.ndarray, int] | None
    rate: int
    channels: int
    gain: float
    peak: float
    deep: bool

    @property
    def gain_db(self) -> float:
        return gain_to_db(self.gain)


def render(result: Result) -> Rendered | None:
    """Every track and both mixes of the result's sound (None without sound)."""
    snd = getattr(result, "sound", None)
    if snd is None:
        return None
    specs = {s.name: s for s in result.scene.performers}
    inputs = [*snd.performers.values(), *([snd.music] if snd.music else [])]
    rate = max(t.info.rate for t in inputs)
    chans = 1 if all(t.info.channels == 1 for t in inputs) else 2
    dur = {w: _duration(result, w) for w in ("after", "before")}
    n_mix = {w: n_samples(d, rate) for w, d in dur.items()}
    mixes = {w: np.zeros((n_mix[w], chans), dtype=np.float64) for w in dur}
    tracks: dict[str, tuple[np.ndarray, int]] = {}
    for p in result.performers:
        tr = snd.performers.get(p.name)
        if tr is None:
            continue
        trim = specs[p.name].trim_first
        for w in ("after", "before"):
            y = retime(getattr(p, w), p, tr, trim, dur[w])
            if w == "after":
                tracks[p.name] = (y, tr.info.rate)
            mixes[w] += _channels(_resample(y, tr.info.rate, rate, n_mix[w]), chans)
    music = None
    if snd.music is not None:
        m = snd.music
        mx = m.samples[: n_samples(dur["after"], m.info.rate)]
        music = (mx, m.info.rate)
        for w in dur:
            mixes[w] += _channels(_resample(m.samples, m.info.rate, rate, n_mix[w]), chans)
    peaks = [float(np.abs(a).max(initial=0.0)) for a in mixes.values()]
    peaks += [float(np.abs(y).max(initial=0.0)) for y, _ in tracks.values()]
    if music is not None:
        peaks.append(float(np.abs(music[0]).max(initial=0.0)))
    peak = max(peaks)
    limit = db_to_gain(PEAK_DBFS)
    gain = limit / peak if peak > limit else 1.0
    g32 = np.float32(gain)
    return Rendered(
        tracks={n: (y * g32 if gain != 1.0 else y, r) for n, (y, r) in tracks.items()},
        after=(mixes["after"] * gain).astype(np.float32),
        before=(mixes["before"] * gain).astype(np.float32),
        music=None if music is None else ((music[0] * g32 if gain != 1.0 else music[0]),
                                          music[1]),
        rate=rate, channels=chans, gain=gain, peak=peak * gain, deep=snd.deep)


def mix_report(r: Rendered, names: list[str]) -> dict[str, Any]:
    """report.json's ``sound.mix``: the files and how their level was set."""
    return {"file": MIX_FILE, "before": BEFORE_FILE,
            "music": MUSIC_FILE if r.music is not None else None,
            "tracks": {n: layout.audio(n) for n in names if n in r.tracks},
            "sample_rate": r.rate, "channels": r.channels, "bits": 24 if r.deep else 16,
            "gain_db": r.gain_db, "peak_dbfs": gain_to_db(r.peak) if r.peak > 0 else None,
            "levels": ("each performer at its captured level times audio_gain_db, the music "
                       "at its own; summed; every track scaled by gain_db so that no peak "
                       f"passes {PEAK_DBFS:g} dBFS (no compression)")}
