"""Each performer's sound follows its motion (kinesync.sound): on the composed demo (A at
60 fps sped up to 1.18x in a segment, B at 25 fps with a flight), clicks at known source
frames sound at those frames' output times (20 ms) in the edited timeline and at their
original times in the unedited one; a tone keeps its pitch (1 %); a flight's sound is the
input's, sample for sample; silence where the performer does not play; the mix never
clips; the report's stretch per segment comes from the frames' own output times; bad sound
files end with an exit-2 message naming the scene key."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from kinesync import sound
from kinesync.cli import main
from kinesync.errors import InputError
from kinesync.io.sound import SoundInfo, decode_bytes, encode
from kinesync.timeline import Edit

from .inputs import write_tiny_inputs
from .test_tsm import onset, pitch

RATE = 48_000


def track(name: str, x: np.ndarray, rate: int = RATE, **kw) -> sound.Track:
    x = np.asarray(x, dtype=np.float32).reshape(len(x), -1)
    info = SoundInfo(path=Path(f"/in/{name}.wav"), rate=rate, channels=x.shape[1],
                     frames=len(x), format="WAV", subtype="PCM_16")
    return sound.Track(key="performers[?].audio", info=info, samples=x, first=0, **kw)


def clicks_at(frames, fps: float, n_frames: int, tone_hz: float | None = None,
              rate: int = RATE) -> np.ndarray:
    """A take's sound: a click at each source frame of ``frames`` (and a quiet tone)."""
    n = int(math.ceil(n_frames / fps * rate))
    t = np.arange(n) / rate
    x = np.zeros(n) if tone_hz is None else 0.2 * np.sin(2 * np.pi * tone_hz * t)
    burst = 0.7 * np.hanning(32) * np.sign(np.sin(np.arange(32) * 1.3))
    for f in frames:
        i = int(round(f / fps * rate))
        x[i: i + 32] += burst[: n - i]
    return x


@pytest.fixture(scope="module")
def heard(demo_composed):
    """The composed demo with clicks every 7th source frame of A and every 3rd of B."""
    r = demo_composed
    a, b = r.performers
    fa, fb = np.arange(3, a.take.n_frames - 3, 7), np.arange(2, b.take.n_frames - 2, 3)
    snd = sound.SceneSound({
        "A": track("A", clicks_at(fa, a.take.fps, a.take.n_frames)),
        "B": track("B", clicks_at(fb, b.take.fps, b.take.n_frames))})
    res = dataclasses.replace(r, sound=snd)
    return res, sound.render(res), {"A": fa, "B": fb}


@pytest.mark.parametrize("name", ["A", "B"])
def test_clicks_sound_at_the_output_times_of_their_frames(heard, name) -> None:
    res, rendered, frames = heard
    p = next(q for q in res.performers if q.name == name)
    y = rendered.tracks[name][0][:, 0]
    times = p.after.frame_times[frames[name]]
    err = np.array([onset(y, t, window=0.03) - t for t in times])
    assert np.abs(err).max() < 0.020, (name, np.round(err * 1000, 1))
    # the edit moved them: at the source timing they would be off by more than that
    shift = np.abs(p.after.frame_times[frames[name]] - frames[name] / p.take.fps)
    assert shift.max() > 0.05


def test_the_unedited_mix_is_the_sound_as_captured(heard) -> None:
    """The unedited takes play at their own timing from 0 s: their mix is each take's sound
    as captured, sample for sample (here A's alone; its peak needs no level change)."""
    res, rendered, frames = heard
    a = res.performers[0]
    only_a = dataclasses.replace(res, sound=sound.SceneSound({"A": res.sound.performers["A"]}))
    out = sound.render(only_a)
    x = res.sound.performers["A"].samples[:, 0]
    n = int(a.before.frame_times[-1] * RATE) - int(sound.FADE_S * RATE) - 1
    assert out.gain == 1.0 and a.before.frame_times[0] == 0.0
    assert np.array_equal(out.before[:n, 0], x[:n])
    assert not np.array_equal(out.after[:n, 0], x[:n])     # the edit moved it


def test_a_tone_keeps_its_pitch(demo_composed) -> None:
    r = demo_composed
    a = r.performers[0]
    x = clicks_at([], a.take.fps, a.take.n_frames, tone_hz=330.0)
    res = dataclasses.replace(r, sound=sound.SceneSound({"A": track("A", x)}))
    y = sound.render(res).tracks["A"][0][:, 0]
    ft = a.after.frame_times
    kf = a.take.keyframes
    speeds = []
    for k in range(len(kf) - 1):   # each segment, away from its keyframes' ramps
        t0, t1 = ft[kf[k]] + 0.12, ft[kf[k + 1]] - 0.12
        if t1 - t0 > 0.1:
            assert pitch(y[int(t0 * RATE): int(t1 * RATE)]) == pytest.approx(330.0, rel=0.01)
            speeds.append((kf[k + 1] - kf[k]) / a.take.fps / (ft[kf[k + 1]] - ft[kf[k]]))
    assert max(abs(s - 1) for s in speeds) > 0.15   # a resampling would shift it that much


def test_a_flight_is_untouched(demo_composed) -> None:
    """B's flight (frames 29-33 of the demo) is its input, sample for sample; and a long
    flight in a made-up take: untouched wherever the method's frames lie inside it."""
    r = demo_composed
    b = r.performers[1]
    f0, f1 = (int(v) for v in np.flatnonzero(b.flight)[[0, -1]])
    x = (np.random.default_rng(3).standard_normal(int(b.take.n_frames / b.take.fps * RATE))
         * 0.1).astype(np.float32)
    res = dataclasses.replace(r, sound=sound.SceneSound({"B": track("B", x)}))
    y = sound.render(res).tracks["B"][0][:, 0] / np.float32(1.0)
    o0, o1 = b.after.frame_times[f0] * RATE, b.after.frame_times[f1] * RATE
    # a rate ramp leaves this flight at 0.9985x (frame_times): the flight plays its input
    # as it is, aligned with the map within the flight's drift (a few samples)
    shift = int(round(f0 / b.take.fps * RATE - o0))
    seg = np.arange(int(o0), int(o1))
    same = max(int((y[seg] == x[seg + s]).sum()) for s in range(shift - 48, shift + 49))
    assert same > 0.02 * RATE, same                  # 20 ms and more, exactly the input
    assert not np.array_equal(y[: int(o0)], x[shift: int(o0) + shift])  # stretched elsewhere

    # a take of 4 s at 30 fps sped up to 1.12x but for a 1 s flight (frames 40-70)
    fps, n = 30.0, 121
    step = np.full(n - 1, 1 / (fps * 1.12))
    step[40:70] = 1 / fps
    ft = np.r_[0.0, np.cumsum(step)]
    flight = np.zeros(n, dtype=bool)
    flight[40:71] = True
    p = SimpleNamespace(take=SimpleNamespace(n_frames=n, fps=fps), flight=flight)
    edit = Edit(ft, np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    x = (np.random.default_rng(4).standard_normal(int(n / fps * RATE)) * 0.1).astype(np.float32)
    y = sound.retime(edit, p, track("C", x), 0, float(ft[-1]))[:, 0]
    o0, o1 = int(ft[40] * RATE), int(ft[70] * RATE)
    shift = int(round(40 / fps * RATE - ft[40] * RATE))
    m = 2 * 2048
    assert np.array_equal(y[o0 + m: o1 - m], x[o0 + m + shift: o1 - m + shift])


def test_silent_where_the_performer_does_not_play() -> None:
    """A performer that starts 1 s into the timeline and ends at 3 s (as events of any pair
    allow): its sound is silent before and after, faded in and out there."""
    fps, n = 30.0, 61
    ft = 1.0 + np.arange(n) / fps                  # plays from 1 s to 3 s
    p = SimpleNamespace(take=SimpleNamespace(n_frames=n, fps=fps), flight=np.zeros(n, bool))
    edit = Edit(ft, np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    x = np.full(int(3 * RATE), 0.5, dtype=np.float32)   # the sound runs past the take
    y = sound.retime(edit, p, track("C", x), 0, 4.0)[:, 0]
    assert len(y) == sound.n_samples(4.0, RATE)
    assert not y[: RATE].any() and not y[3 * RATE + 1:].any()
    assert np.allclose(y[int(1.1 * RATE): int(2.9 * RATE)], 0.5)
    assert 0 < y[RATE + 10] < 0.5                    # faded in, no click


def test_offset_gain_and_trim_place_the_sound(demo_composed) -> None:
    """audio_offset_s: the sound's first sample plays at that take time; trim_first: the
    sound still starts at the capture's frame 0; audio_gain_db scales it."""
    r = demo_composed
    a = r.performers[0]
    fps = a.take.fps
    x = clicks_at([30], fps, a.take.n_frames + 40)   # a click at 0.5 s of the sound
    for offset, trim in ((0.25, 0), (-0.2, 0), (0.0, 6)):
        tr = track("A", x, offset_s=offset, gain_db=-6.0)
        pos = sound.source_position(a, trim, offset, RATE)
        # the click is at sound time 0.5: take time 0.5 + offset, kept frame that - trim
        frame = (0.5 + offset) * fps - trim
        assert np.interp(frame, np.arange(a.take.n_frames), pos) == pytest.approx(0.5 * RATE)
        y = sound.retime(a.before, a, tr, trim, float(a.before.frame_times[-1]))[:, 0]
        t = frame / fps
        assert onset(y, t, window=0.01) == pytest.approx(t, abs=2e-3)
        assert np.abs(y).max() == pytest.approx(0.7 * 10 ** (-6 / 20), rel=0.05)


def test_stretch_per_segment_comes_from_the_frames(demo_composed) -> None:
    r = demo_composed
    for i, p in enumerate(r.performers):
        segs = sound.segments(p)
        kf = p.take.keyframes
        for k, s in enumerate(segs[: len(kf) - 1]):
            assert s["frames"] == [int(kf[k]), int(kf[k + 1])]
            # the timing's own rate (only for this check: the module never reads it)
            assert s["speed"] == pytest.approx(r.timing.rates[i, k] / p.take.fps, rel=1e-6)
            assert s["speed_min"] <= s["speed"] + 1e-9 <= s["speed_max"] + 2e-9
        if p.name == "B":
            assert any(s["flight_frames"] for s in segs)


def test_the_mix_never_clips_and_keeps_the_levels(demo_composed) -> None:
    r = demo_composed
    a, b = r.performers
    xa = clicks_at([], a.take.fps, a.take.n_frames, tone_hz=220.0) * 4.0   # 0.8 peak
    xb = clicks_at([], b.take.fps, b.take.n_frames, tone_hz=220.0) * 4.0
    res = dataclasses.replace(r, sound=sound.SceneSound({
        "A": track("A", xa), "B": track("B", xb, gain_db=-6.0)}))
    out = sound.render(res)
    limit = 10 ** (sound.PEAK_DBFS / 20)
    for y in (out.after, out.before, *(t for t, _ in out.tracks.values())):
        assert np.abs(y).max() <= limit + 1e-6
    assert out.gain < 1.0 and out.gain_db < 0
    ra = np.abs(out.tracks["A"][0]).max() / np.abs(out.tracks["B"][0]).max()
    assert ra == pytest.approx(10 ** (6 / 20), rel=0.02)   # B stays 6 dB under A


def test_music_plays_unchanged_under_the_composition(demo_composed) -> None:
    r = demo_composed
    song = clicks_at(np.arange(0, 600, 30), 60.0, 600, tone_hz=500.0)   # 10 s at 60 "fps"
    res = dataclasses.replace(r, sound=sound.SceneSound({}, music=track("song", song)))
    out = sound.render(res)
    m, rate = out.music
    assert rate == RATE and len(m) == sound.n_samples(sound._duration(r, "after"), RATE)
    assert np.allclose(m[:, 0], song[: len(m)], atol=1e-7)     # no gain needed: unchanged
    assert np.allclose(out.after[:, 0], song[: len(m)], atol=1e-6)
    w = sound.warnings(res)
    assert not [x for x in w if x["code"] == "music_length"]


def test_encode_is_deterministic_and_exact_to_the_step() -> None:
    y = (np.random.default_rng(0).uniform(-0.9, 0.9, (4800, 2))).astype(np.float32)
    a, b = encode(y, RATE), encode(y.copy(), RATE)
    assert a == b and a[:4] == b"RIFF"
    back, rate = decode_bytes(a)
    assert rate == RATE and back.shape == y.shape
    assert np.abs(back - y).max() <= 0.5 / 32768 + 1e-9
    assert encode(back, RATE) == a                   # a PCM sample read is written back
    deep, _ = decode_bytes(encode(y, RATE, deep=True))
    assert np.abs(deep - y).max() <= 0.5 / 8388608 + 1e-9


# ------------------------------------------------------------------------------------------
# the scene keys and their errors (exit 2, the key named)


def wav(path: Path, seconds: float, rate: int = 16_000, value: float = 0.1) -> Path:
    path.write_bytes(encode(np.full(int(seconds * rate), value), rate))
    return path


def tiny_with(folder: Path, a_extra: str = "", scene_extra: str = "") -> Path:
    """The tiny scene (tests/inputs.py) with lines added to [scene] and to performer A."""
    path = write_tiny_inputs(folder)
    text = path.read_text()
    text = text.replace('name = "A"\n', 'name = "A"\n' + a_extra, 1)
    text = text.replace("[scene]\n", "[scene]\n" + scene_extra, 1)
    path.write_text(text)
    return path


def edit(scene: Path, out: Path, capsys) -> tuple[int, str]:
    """``kinesync edit``'s exit status and what it printed (errors, then the report)."""
    rc = main(["edit", str(scene), "--out", str(out), "--no-report"])
    said = capsys.readouterr()
    return rc, said.err + said.out


def test_a_sound_with_the_tiny_scene(tmp_path: Path, capsys) -> None:
    scene = tiny_with(tmp_path / "in", 'audio = "a.wav"\naudio_gain_db = -3.0\n')
    wav(tmp_path / "in" / "a.wav", 2.0)        # the take: 60 frames at 30 fps
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 0, err
    out = tmp_path / "out"
    assert {p.name for p in out.glob("*.wav")} == {"A.wav", "scene.wav", "scene_before.wav"}
    rep = json.loads((out / "report.json").read_text())
    assert rep["performers"][0]["files"]["audio"] == "A.wav"
    assert "audio" not in rep["performers"][1]["files"]
    assert rep["sound"]["performers"]["A"]["gain_db"] == -3.0
    assert rep["sound"]["mix"]["file"] == "scene.wav"
    assert not [w for w in rep["warnings"] if w["code"] == "sound_length"]


def test_a_sound_shorter_or_longer_than_its_take_is_said(tmp_path: Path, capsys) -> None:
    scene = tiny_with(tmp_path / "in", 'audio = "a.wav"\naudio_offset_s = 0.5\n')
    wav(tmp_path / "in" / "a.wav", 1.0)        # starts 0.5 s in, ends 0.5 s early
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    w = [x for x in rep["warnings"] if x["code"] == "sound_length"]
    assert len(w) == 1 and w[0]["performer"] == "A"
    assert w[0]["silent_head_s"] == pytest.approx(0.5) and w[0]["silent_tail_s"] > 0.4
    assert "silent" in w[0]["message"]
    y, _ = decode_bytes((tmp_path / "out" / "A.wav").read_bytes())
    assert not y[: int(0.45 * 16000)].any()     # padded with silence at the start

    wav(tmp_path / "in" / "a.wav", 5.0)        # from 0.5 s to 5.5 s: 3.5 s past the take
    rc, err = edit(scene, tmp_path / "out2", capsys)
    rep = json.loads((tmp_path / "out2" / "report.json").read_text())
    w = [x for x in rep["warnings"] if x["code"] == "sound_length"]
    assert w and w[0]["cut_tail_s"] == pytest.approx(0.5 + 5.0 - 2.0, abs=0.01)
    assert "cut" in w[0]["message"]
    assert "A's sound a.wav" in err and "differ" in err    # shown in the terminal too


BAD = [
    ("missing", 'audio = "nope.wav"\n', None, "performers[1].audio", "does not exist"),
    ("text", 'audio = "a.wav"\n', b"this is not a sound\n", "performers[1].audio",
     "not a sound file"),
    ("empty file", 'audio = "a.wav"\n', b"", "performers[1].audio", "not a sound file"),
    ("no samples", 'audio = "a.wav"\n', "zero", "performers[1].audio", "zero length"),
    ("folder", 'audio = "sub"\n', "dir", "performers[1].audio", "folder"),
    ("offset alone", "audio_offset_s = 1.0\n", None, "performers[1].audio_offset_s",
     "needs a sound"),
    ("gain", 'audio = "a.wav"\naudio_gain_db = 60.0\n', "ok", "performers[1].audio_gain_db",
     "must be in"),
    ("offset type", 'audio = "a.wav"\naudio_offset_s = "soon"\n', "ok",
     "performers[1].audio_offset_s", "finite number"),
    ("audio type", "audio = 3\n", None, "performers[1].audio", "path string"),
]


@pytest.mark.parametrize("what,lines,content,key,says", BAD, ids=[b[0] for b in BAD])
def test_bad_sound_inputs_exit_2_naming_the_key(tmp_path: Path, capsys, what, lines, content,
                                                key, says) -> None:
    scene = tiny_with(tmp_path / "in", lines)
    f = tmp_path / "in" / "a.wav"
    if content == "ok":
        wav(f, 2.0)
    elif content == "zero":
        f.write_bytes(encode(np.zeros(0), 16000))
    elif content == "dir":
        (tmp_path / "in" / "sub").mkdir()
    elif isinstance(content, bytes):
        f.write_bytes(content)
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 2, err
    assert key in err and says in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_bad_music_and_reserved_names(tmp_path: Path, capsys) -> None:
    scene = tiny_with(tmp_path / "in", scene_extra='music = "song.mp3"\n')
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 2 and "scene.music" in err and "does not exist" in err
    (tmp_path / "in" / "song.mp3").write_bytes(b"ID3" + bytes(200))
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 2 and "scene.music" in err and "not a sound file" in err, err
    scene = tiny_with(tmp_path / "in2", 'audio = "a.wav"\n')
    wav(tmp_path / "in2" / "a.wav", 2.0)
    scene.write_text(scene.read_text().replace('name = "A"', 'name = "scene"'))
    text = scene.read_text().replace('between = ["A", "B"]', 'between = ["scene", "B"]')
    scene.write_text(text)
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 2 and "performers[1].name" in err and "scene.wav" in err, err


def test_formats_libsndfile_reads(tmp_path: Path, capsys) -> None:
    """FLAC, OGG and MP3 inputs read as WAV does (the same sound, by libsndfile)."""
    import soundfile

    y = 0.3 * np.sin(2 * np.pi * 440 * np.arange(32000) / 16000)
    for fmt, sub, ext in (("FLAC", "PCM_16", "flac"), ("OGG", "VORBIS", "ogg"),
                          ("MP3", "MPEG_LAYER_III", "mp3")):
        folder = tmp_path / ext
        scene = tiny_with(folder, f'audio = "a.{ext}"\n')
        soundfile.write(folder / f"a.{ext}", y, 16000, format=fmt, subtype=sub)
        rc, err = edit(scene, tmp_path / f"out-{ext}", capsys)
        assert rc == 0, err
        back, rate = decode_bytes((tmp_path / f"out-{ext}" / "scene_before.wav").read_bytes())
        assert rate == 16000
        assert pitch(back[4000:20000, 0], 16000) == pytest.approx(440.0, rel=0.01)


def test_inputs_are_never_written(tmp_path: Path, capsys) -> None:
    scene = tiny_with(tmp_path / "in", 'audio = "a.wav"\n', 'music = "m.wav"\n')
    for name in ("a.wav", "m.wav"):
        wav(tmp_path / "in" / name, 2.0, value=0.05)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "in").iterdir()
              if p.is_file()}
    rc, err = edit(scene, tmp_path / "out", capsys)
    assert rc == 0, err
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (tmp_path / "in").iterdir()
             if p.is_file()}
    assert before == after
    assert (tmp_path / "out" / "music.wav").is_file()


def test_evaluate_keeps_the_sound_record_and_sees_a_changed_sound(tmp_path: Path,
                                                                   capsys) -> None:
    scene = tiny_with(tmp_path / "in", 'audio = "a.wav"\n')
    wav(tmp_path / "in" / "a.wav", 2.0)
    assert edit(scene, tmp_path / "out", capsys)[0] == 0
    mix = json.loads((tmp_path / "out" / "report.json").read_text())["sound"]["mix"]
    assert main(["evaluate", str(scene), "--out", str(tmp_path / "out")]) == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["sound"]["mix"] == mix and rep["performers"][0]["files"]["audio"] == "A.wav"
    wav(tmp_path / "in" / "a.wav", 2.0, value=0.2)
    capsys.readouterr()
    assert main(["evaluate", str(scene), "--out", str(tmp_path / "out")]) == 2
    assert "audio input of performer 'A'" in capsys.readouterr().err


def test_a_scene_without_sound_writes_no_sound(tmp_path: Path, capsys) -> None:
    scene = write_tiny_inputs(tmp_path / "in")
    assert edit(scene, tmp_path / "out", capsys)[0] == 0
    assert not list((tmp_path / "out").glob("*.wav"))
    assert "sound" not in json.loads((tmp_path / "out" / "report.json").read_text())


# ------------------------------------------------------------------------------------------
# the result folder records them; read_result checks them


def test_read_result_checks_the_sound_files(demo: Path) -> None:
    from kinesync.result_folder import read_result

    res = demo / "result"
    folder = read_result(res)
    assert folder.sound is not None and folder.sound.mix.name == "scene.wav"
    assert {p.name: p.audio.name for p in folder.performers} == {"A": "A.wav", "B": "B.wav"}
    broken = demo / "broken"
    shutil.copytree(res, broken)
    (broken / "scene.wav").unlink()
    with pytest.raises(InputError, match="mix of the composition is missing"):
        read_result(broken)
    (broken / "scene.wav").write_bytes(b"RIFF not really")
    with pytest.raises(InputError, match="not a sound file"):
        read_result(broken)
    shutil.copy(res / "scene.wav", broken / "scene.wav")
    rep = json.loads((broken / "report.json").read_text())
    rep["performers"][0]["files"]["audio"] = "../../A.wav"
    (broken / "report.json").write_text(json.dumps(rep))
    with pytest.raises(InputError, match="outside the result folder"):
        read_result(broken)
    rep["performers"][0]["files"]["audio"] = "A.wav"
    rep["sound"]["mix"]["file"] = "scene_before.wav"    # longer than the edited timeline
    (broken / "report.json").write_text(json.dumps(rep))
    with pytest.raises(InputError, match="not the WAV file kinesync wrote"):
        read_result(broken)


def test_the_demo_is_heard(demo_session: Path) -> None:
    """The demo's takes each have their own sound (steps, a clap at the handshake); in the
    composition the two claps sound together at the handshake's keyframe, where in the
    takes as captured they are apart."""
    from kinesync.io.sound import read_sound
    from kinesync.tools.demo import CLAP_KEYFRAME

    res = demo_session / "result"
    rep = json.loads((res / "report.json").read_text())
    key = next(e for e in rep["events"] if e.get("keyframe") == CLAP_KEYFRAME)
    claps = {}
    for name in ("A", "B"):
        y, info = read_sound(res / f"{name}.wav")
        d = np.abs(np.diff(y[:, 0]))
        claps[name] = float(np.argmax(d)) / info.rate      # the clap is the sharpest sound
        assert claps[name] == pytest.approx(key["time_s"], abs=0.02)
        src, _ = read_sound(demo_session / "input" / f"{name}.wav")
        assert np.abs(src).max() > 0.2 and len(src) > 4 * RATE
    before, _ = read_sound(res / "scene_before.wav")
    d = np.abs(np.diff(before[:, 0]))
    own = {n: key["performers"][n]["frame"] / p["source_fps"]
           for n, p in zip(("A", "B"), rep["performers"], strict=True)}
    assert abs(own["A"] - own["B"]) > 0.05        # apart as captured
    for t in own.values():                        # and the unedited mix has each there
        i = int(t * RATE)
        assert d[i - 480: i + 480].max() > 0.1


def test_the_stretch_warning(demo_composed) -> None:
    """Beyond 1 ± 0.15 (the speed of a segment's frames outside flights) the report warns:
    the demo's A plays at 1.18x in segment 2; B's fastest segment, 1.14x, is not warned."""
    r = demo_composed
    snd = sound.SceneSound({n: track(n, np.zeros(RATE)) for n in ("A", "B")})
    w = [x for x in sound.warnings(dataclasses.replace(r, sound=snd))
         if x["code"] == "sound_stretch"]
    assert [(x["performer"], x["segments"]) for x in w] == [("A", [2])]
    assert w[0]["speed"] == pytest.approx(r.timing.rates[0, 1] / 60.0)
    assert "1.18×" in w[0]["message"] and "audible" in w[0]["message"]
    b = sound.segments(r.performers[1])
    assert max(abs(s["sound_speed"] - 1) for s in b) == pytest.approx(1 / 0.875 - 1, abs=0.01)


def test_the_report_shows_the_sound(demo_session: Path) -> None:
    """report.html has the sound's section: each performer's stretch per segment (the
    numbers of report.json), the mix's files and level; report.json names the files."""
    res = demo_session / "result"
    rep = json.loads((res / "report.json").read_text())
    html = (res / "report.html").read_text()
    assert "<h2>Sound</h2>" in html and "scene_before.wav" in html
    for name in ("A", "B"):
        for sg in rep["sound"]["performers"][name]["segments"]:
            assert f"<td>{sg['stretch']:.3f}</td>" in html
    assert f"gain {rep['sound']['mix']['gain_db']:.1f} dB" in html
    assert rep["sound"]["mix"]["tracks"] == {"A": "A.wav", "B": "B.wav"}
    assert [w["code"] for w in rep["warnings"]].count("sound_stretch") == 1


def test_the_studio_composes_with_the_sound_and_names_a_bad_one(tmp_path: Path) -> None:
    from kinesync.studio.session import Session

    scene = tiny_with(tmp_path / "in", 'audio = "a.wav"\n')
    session = Session(scene)
    with pytest.raises(InputError,
                       match=r"performers\[1\]\.audio.*sound file .*(not found|does not exist)"):
        session.compose()
    wav(tmp_path / "in" / "a.wav", 2.0)
    _, body = session.compose()
    assert body["view"]["sound"]["after"]["url"].startswith("./api/sound/after?compose=")
    after, rate = decode_bytes(session.sound_wav("after"))
    assert rate == 16_000 and len(after) > 16_000
    (tmp_path / "in" / "a.wav").write_bytes(b"garbage")
    with pytest.raises(InputError, match=r"performers\[1\]\.audio.*not a sound file"):
        session.compose()
