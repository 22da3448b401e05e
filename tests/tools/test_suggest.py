"""Keyframe suggestions (spec "Keyframe selection", "Beyond the paper"): events found in
hand-made takes, order-keeping matching, the TOML snippet and the command on the demo."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import kinesync
from kinesync.cli import build_parser
from kinesync.errors import InputError
from kinesync.scene import load_scene, parse_scene
from kinesync.tools.suggest import Event, events, match, snippet, suggest

FPS = 60.0


def _smoothstep(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _take(root: np.ndarray, *, hand: np.ndarray | None = None,
          bottom: np.ndarray | None = None, fps: float = FPS) -> SimpleNamespace:
    """A duck-typed Take (Y up): root (N, 3); optional right hand (N, 3) on a skeleton."""
    n = len(root)
    skeleton = None
    if hand is not None:
        skeleton = SimpleNamespace(positions=np.stack([root, hand], axis=1),
                                   node_names=("Hips", "RightHand"))
    return SimpleNamespace(name="P", fps=fps, root=root, up=1, skeleton=skeleton,
                           bottom=np.zeros(n) if bottom is None else bottom, floor=0.0,
                           n_frames=n)


def _kinds(evs: list[Event], kind: str) -> np.ndarray:
    return np.array([e.time_s for e in evs if e.kind == kind])


def test_root_that_moves_and_stops():
    t = np.arange(int(5 * FPS) + 1) / FPS
    root = np.zeros((len(t), 3))
    root[:, 0] = 2.0 * _smoothstep(t, 1.0, 3.0)
    root[:, 1] = 0.9
    evs = events(_take(root))
    assert all(np.diff([e.frame for e in evs]) >= 0)
    starts, stops = _kinds(evs, "root_start"), _kinds(evs, "root_stop")
    assert len(starts) == 1 and abs(starts[0] - 1.0) < 0.2
    assert len(stops) == 1 and abs(stops[0] - 3.0) < 0.2
    assert all(0.0 <= e.score <= 1.0 for e in evs)


def test_hand_that_reaches_and_stops():
    t = np.arange(int(5 * FPS) + 1) / FPS
    root = np.zeros((len(t), 3))
    root[:, 1] = 0.9
    hand = root.copy()
    hand[:, 1] = 1.1
    out = 0.2 + 0.5 * _smoothstep(t, 2.0, 2.5) - 0.5 * _smoothstep(t, 3.5, 4.0)
    hand[:, 0] = out
    evs = events(_take(root, hand=hand))
    stops, leaves = _kinds(evs, "hand_stop"), _kinds(evs, "hand_start")
    assert np.min(np.abs(stops - 2.5)) < 0.1            # the reach stops
    assert np.min(np.abs(leaves - 3.5)) < 0.1           # the hand leaves after the hold
    reach = _kinds(evs, "reach")
    assert len(reach) >= 1 and np.all((reach > 2.4) & (reach < 3.6))
    assert "RightHand" in next(e for e in evs if e.kind == "hand_stop").reason


def test_flight_gives_takeoff_and_landing():
    t = np.arange(int(4 * FPS) + 1) / FPS
    root = np.zeros((len(t), 3))
    root[:, 1] = 0.9
    u = (t - 2.0) / 0.4
    bottom = np.where((u > 0) & (u < 1), 1.2 * u * (1 - u), 0.0)    # 30 cm high, 0.4 s
    evs = events(_take(root, bottom=bottom))
    up = _kinds(evs, "takeoff")
    down = _kinds(evs, "landing")
    flight = t[bottom > 0.10]
    # the last ground frame before the flight and the first after it
    assert len(up) == 1 and up[0] == pytest.approx(flight[0] - 1 / FPS)
    assert len(down) == 1 and down[0] == pytest.approx(flight[-1] + 1 / FPS)


def test_hop_takeoff_keyframe_does_not_lock_the_segment_before(data_dir):
    """CMU 131_03: the flight is frames 802-818. A keyframe on 802 (the first flight frame)
    only touches the flight at its end: the segment before it is not airborne; suggest
    proposes the ground frames around the flight (801, 819), so the flight lies in one
    segment."""
    from kinesync.method import contacts
    from kinesync.scene import PerformerSpec
    from kinesync.take import load_take

    spec = PerformerSpec(name="hop", keyframes=(0, 400, 802, 900), metres_per_unit=1.0,
                         bvh=data_dir / "cmu/hop_131/scaled_131_03.bvh")
    take = load_take(spec, up=1)
    flight = contacts.airborne_frames(take.bottom, contacts.estimate_floor(take.bottom), 0.10)
    assert contacts.flight_runs(flight).tolist() == [[802, 818]]
    assert contacts.airborne_segments(flight, take.keyframes).tolist() == [False, False, True]
    evs = events(take)
    assert [e.frame for e in evs if e.kind == "takeoff"] == [801]
    assert [e.frame for e in evs if e.kind == "landing"] == [819]
    assert contacts.airborne_segments(flight, np.array([0, 801, 819, 900])).tolist() == [
        False, True, False]


def _ev(times: np.ndarray, kinds: list[str], fps: float, rng: np.random.Generator,
        ) -> list[Event]:
    return [Event(int(round(x * fps)), round(x * fps) / fps, k, k, float(rng.uniform(0.3, 1)))
            for x, k in zip(times, kinds, strict=True)]


def test_match_finds_the_corresponding_events_of_a_slower_take():
    rng = np.random.default_rng(0)
    kinds = ["hand_stop", "reach", "root_stop", "takeoff", "landing", "hand_start"] * 2
    ta = np.sort(rng.uniform(0.5, 9.5, len(kinds)))
    ta = ta[0] + np.cumsum(np.r_[0, np.maximum(np.diff(ta), 0.4)])
    ea = _ev(ta, kinds, 120.0, rng)
    eb = _ev(ta * 1.15, kinds, 25.0, rng)                # B 15 % slower, another rate
    end = ta[-1] + 1.0
    pairs = match(ea, eb, 120.0, 25.0, 12,
                  n_frames=(int(end * 120) + 1, int(end * 1.15 * 25) + 1))
    assert len(pairs) == len(kinds)
    for a, b in pairs:
        assert a.kind == b.kind and abs(a.time_s * 1.15 - b.time_s) < 0.05


@pytest.mark.parametrize("seed", range(10))
def test_match_keeps_order_and_spacing(seed):
    rng = np.random.default_rng(seed)
    kinds = ["hand_stop", "reach", "root_stop", "root_slow", "takeoff"]
    ea = sorted(_ev(rng.uniform(0, 20, 80), list(rng.choice(kinds, 80)), 120.0, rng),
                key=lambda e: e.frame)
    eb = _ev(rng.uniform(0, 22, 70), list(rng.choice(kinds, 70)), 30.0, rng)
    n_max = int(rng.integers(3, 15))
    pairs = match(ea, eb, 120.0, 30.0, n_max, n_frames=(2401, 661))
    assert 0 < len(pairs) <= n_max
    fa = np.array([0] + [a.frame for a, _ in pairs])
    fb = np.array([0] + [b.frame for _, b in pairs])
    assert np.all(np.diff(fa) >= 0.3 * 120.0) and np.all(np.diff(fb) >= 0.3 * 30.0)
    assert fa[-1] <= 2400 - 36 and fb[-1] <= 660 - 9


def test_match_empty():
    assert match([], [Event(5, 0.1, "reach", "r", 1.0)], 60.0, 60.0, 12) == []


def test_suggest_and_snippet_on_the_demo(demo_scene: Path):
    scene = load_scene(demo_scene)
    sug = suggest(scene, n_max=12)
    assert len(sug.pairs) >= 3
    text = snippet(sug, scene)
    data = tomllib.loads(text)
    ks = {p["name"]: p["keyframes"] for p in data["performers"]}
    assert set(ks) == {"A", "B"}
    assert len(ks["A"]) == len(ks["B"]) == len(sug.pairs) + 1
    for k in ks.values():
        assert k[0] == 0 and np.all(np.diff(k) > 0)
    assert [r["keyframe"] for r in data["relations"]] == list(range(2, len(ks["A"]) + 1))
    # pasted into the scene, it is a valid scene
    raw = tomllib.loads(demo_scene.read_text())
    for p in raw["performers"]:
        p["keyframes"] = ks[p["name"]]
    raw["relations"] = data["relations"]
    parse_scene(raw, demo_scene)
    # the demo's handshake (A frames 186, 228) is among the suggestions
    true = np.array(scene.performers[0].keyframes[1:])
    assert np.median(np.abs(true[:, None] - np.array(ks["A"])[None]).min(axis=1)) <= 6


def _parser() -> argparse.ArgumentParser:
    return build_parser()


def test_cli_on_the_demo(demo_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    out = tmp_path / "snippet.toml"
    args = _parser().parse_args(["suggest", str(demo_scene), "--out", str(out), "--max", "4"])
    assert args.func(args) == 0
    data = tomllib.loads(out.read_text())
    assert all(len(p["keyframes"]) <= 5 for p in data["performers"])
    assert "scene snippet written" in capsys.readouterr().out
    args = _parser().parse_args(["suggest", str(demo_scene)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "reasons" in printed and "[[relations]]" in printed
    with pytest.raises(InputError):
        a = _parser().parse_args(["suggest", str(demo_scene), "--max", "0"])
        a.func(a)
    with pytest.raises(InputError):
        a = _parser().parse_args(["suggest", str(tmp_path / "missing.toml")])
        a.func(a)


def _bare_scene(path: Path, performers: list[dict], **scene: object) -> Path:
    from kinesync.tools.scene_file import scene_document, scene_text

    path.write_text(scene_text(scene_document(performers, **scene)))
    return path


def _composes(scene: Path, tmp_path: Path) -> dict:
    """`kinesync edit` on the scene as it stands: exit 0; its report."""
    import json

    from kinesync.cli import main

    out = tmp_path / "result"
    assert main(["edit", str(scene), "--out", str(out), "--no-report"]) == 0
    return json.loads((out / "report.json").read_text())


def test_suggest_on_bare_takes_writes_a_starter_that_composes(tmp_path, capsys, data_dir):
    """The handshake (CMU 18_01/19_01) with only bvh and units per performer: `suggest
    --out` writes a complete scene, every relation commented with why, that composes as it
    stands with no turn left to fit and no warning."""
    from kinesync.cli import main

    from ..inputs import CMU_PAIR

    bare = _bare_scene(tmp_path / "bare.toml",
                       [{"name": "A", "bvh": str(CMU_PAIR / "18_01.bvh"), "units": "cmu"},
                        {"name": "B", "bvh": str(CMU_PAIR / "19_01.bvh"), "units": "cmu"}],
                       output_fps=120)
    (tmp_path / "s").mkdir()
    starter = tmp_path / "s" / "starter.toml"
    assert main(["suggest", str(bare), "--out", str(starter)]) == 0
    assert "starter scene written" in capsys.readouterr().out
    text = starter.read_text()
    scene = load_scene(starter)
    n = len(scene.performers[0].keyframes)
    assert n >= 3 and len(scene.relations) == n - 1
    rel_lines = [ln for ln in text.splitlines()
                 if ln.startswith(("keyframe =", "offset =", "contact ="))]
    assert len(rel_lines) == 2 * (n - 1) and all(" # " in ln for ln in rel_lines)
    # captured together, walking up to each other: the relations as captured, B not moved
    assert "RightHand" in text and "as captured" in text
    rep = _composes(starter, tmp_path)
    assert abs(rep["orientation"]["B"]["yaw_deg"]) < 1.0
    assert not [w for w in rep["warnings"] if w["code"] in ("turn_bound", "units", "up")]


def test_a_starter_keeps_the_sound(tmp_path, capsys, data_dir):
    """A bare scene with a performer's audio and the scene's music: the starter written
    into another folder names both, from there."""
    import numpy as np

    from kinesync.cli import main
    from kinesync.io.sound import encode

    from ..inputs import CMU_PAIR

    (tmp_path / "in").mkdir()
    for f in ("a.wav", "song.wav"):
        (tmp_path / "in" / f).write_bytes(encode(np.zeros(16000), 16000))
    bare = _bare_scene(tmp_path / "in" / "bare.toml",
                       [{"name": "A", "bvh": str(CMU_PAIR / "18_01.bvh"), "units": "cmu",
                         "audio": "a.wav", "audio_offset_s": 0.5},
                        {"name": "B", "bvh": str(CMU_PAIR / "19_01.bvh"), "units": "cmu"}],
                       output_fps=120, music="song.wav")
    (tmp_path / "s").mkdir()
    starter = tmp_path / "s" / "starter.toml"
    assert main(["suggest", str(bare), "--out", str(starter)]) == 0
    scene = load_scene(starter)
    assert scene.performers[0].audio.resolve() == (tmp_path / "in" / "a.wav").resolve()
    assert scene.performers[0].audio_offset_s == 0.5
    assert scene.music.resolve() == (tmp_path / "in" / "song.wav").resolve()


def test_new_from_two_takes_guesses_units_and_composes(tmp_path, capsys, data_dir):
    """`kinesync new A.bvh B.bvh --out scene.toml`: names A and B, units guessed (cmu), the
    same starter; a relative path from the scene's folder."""
    import shutil

    from kinesync.cli import main

    from ..inputs import CMU_PAIR

    takes = tmp_path / "takes"
    takes.mkdir()
    for f in ("18_01.bvh", "19_01.bvh"):
        shutil.copy(CMU_PAIR / f, takes / f)
    out = tmp_path / "scene.toml"
    assert main(["new", str(takes / "18_01.bvh"), str(takes / "19_01.bvh"),
                 "--out", str(out)]) == 0
    data = tomllib.loads(out.read_text())
    assert [p["name"] for p in data["performers"]] == ["A", "B"]
    assert [p["units"] for p in data["performers"]] == ["cmu", "cmu"]
    assert data["performers"][0]["bvh"] == "takes/18_01.bvh"
    assert data["scene"]["up"] == "y"
    _composes(out, tmp_path)
    # an existing file is kept without --force
    assert main(["new", str(takes / "18_01.bvh"), str(takes / "19_01.bvh"),
                 "--out", str(out)]) == 2


def test_new_takes_a_gzipped_bvh_and_names_other_compressed_files(tmp_path, capsys):
    """A take as CMU ships it (``.bvh.gz``) is a skeleton to `kinesync new`, as to the scene
    reader; another compressed file gets a message that says to unpack it."""
    import gzip

    from kinesync.cli import main

    from ..inputs import tiny_bvh

    for name in ("a", "b"):
        with gzip.open(tmp_path / f"{name}.bvh.gz", "wt") as fh:
            fh.write(tiny_bvh(30))
    out = tmp_path / "scene.toml"
    assert main(["new", str(tmp_path / "a.bvh.gz"), str(tmp_path / "b.bvh.gz"),
                 "--out", str(out), "--units", "m"]) == 0
    assert [p["bvh"] for p in tomllib.loads(out.read_text())["performers"]] == [
        "a.bvh.gz", "b.bvh.gz"]
    capsys.readouterr()
    (tmp_path / "frames.obj.xz").write_bytes(b"\xfd7zXZ\x00")
    assert main(["new", str(tmp_path / "a.bvh.gz"), str(tmp_path / "frames.obj.xz"),
                 "--fps", "30", "--out", str(tmp_path / "s2.toml")]) == 2
    err = capsys.readouterr().err
    assert "is compressed ('.xz')" in err and "unxz" in err


def test_new_on_the_samba_with_a_skeleton_composes(tmp_path, data_dir):
    """CMU 18_01 (a skeleton) and the Vlasic samba's mesh frames (a 3D video at 30 fps):
    `new` guesses both units (cmu, m) and the starter composes."""
    import tarfile

    from kinesync.cli import main

    from ..inputs import CMU_PAIR

    frames = tmp_path / "samba"
    frames.mkdir()
    with tarfile.open(data_dir / "mesh4d/vlasic_samba/samba_mesh_0000-0174.obj.tar.xz",
                      "r:xz") as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".obj") and int(m.name[-8:-4]) <= 90:
                (frames / Path(m.name).name).write_bytes(tar.extractfile(m).read())
    out = tmp_path / "scene.toml"
    assert main(["new", str(CMU_PAIR / "18_01.bvh"), str(frames), "--fps", "30",
                 "--out", str(out)]) == 0
    data = tomllib.loads(out.read_text())
    assert [p["units"] for p in data["performers"]] == ["cmu", "m"]
    assert data["performers"][1]["mesh"] == "samba" and data["performers"][1]["fps"] == 30
    _composes(out, tmp_path)


@pytest.mark.parametrize(("names", "width"), [(("A", "B"), 66), (("Lead", "Follow"), 80),
                                             (("Lead", "Follow"), 120)])
def test_table_wraps_reasons_to_the_terminal(names, width):
    """At a terminal's width the reasons wrap under their column, a performer's a line,
    a number with its unit; without one each keyframe is one line."""
    from kinesync.tools.suggest import Event, Suggestion, table

    a = Event(498, 4.15, "start", "starts to move (to 0.88 m/s) with the left hand high", 0.5)
    b = Event(38, 1.27, "start", "stops after moving at 0.68 m/s", 0.4)
    na, nb = names
    sug = Suggestion(names=names, fps=(120.0, 30.0), pairs=[(a, b)],
                     keyframes={na: [0, 498], nb: [0, 38]},
                     offsets=np.zeros((1, 3)), similarity=[0.46], events={})
    one = table(sug).splitlines()
    assert len(one) == 3 and one[2].endswith(f"{na}: {a.reason}; {nb}: {b.reason}")
    lines = table(sug, width).splitlines()
    assert max(len(x) for x in lines) <= width
    assert lines[0].index("match") + 1 == lines[2].index("0.46")   # columns line up
    words = " ".join(" ".join(x.split()[6:]) if k == 0 else x.strip()
                     for k, x in enumerate(lines[2:]))
    assert " ".join(f"{na}: {a.reason}; {nb}: {b.reason}".split()) == " ".join(words.split())
    assert not any(x.rstrip().endswith(("0.88", "0.68")) for x in lines)   # unit kept
    if width < 100:
        assert any(x.lstrip().startswith(f"{nb}:") for x in lines[3:])


# --- the starter keeps what the takes say (a couple, lengths, groups, heights) ------------

def _salsa(tmp_path, name):
    import gzip
    import shutil

    from ..inputs import DATA

    src = DATA / "cmu" / "salsa_60_61" / f"{name}_scaled.bvh.gz"
    if not src.is_file():
        pytest.skip("no CMU salsa data")
    out = tmp_path / f"{name}.bvh"
    with gzip.open(src, "rb") as f, open(out, "wb") as g:
        shutil.copyfileobj(f, g)
    return out


def test_new_keeps_a_couple_that_danced_together_together(tmp_path, capsys):
    """The salsa couple 60_01/61_01, danced together, given to `new` as two takes: hands that
    meet as captured become contacts that keep their distance, B is not pushed away, and the
    composition stays within a few cm of the capture (the starter used to move B 1 m:
    "no keyframe closer than 0.6 m", and the relation error was 1 m)."""
    import tomllib

    from kinesync.cli import main

    a, b = _salsa(tmp_path, "60_01"), _salsa(tmp_path, "61_01")
    out = tmp_path / "scene.toml"
    assert main(["new", str(a), str(b), "--out", str(out), "--units", "1.3"]) == 0
    said = capsys.readouterr().out
    assert "standing heights: A 1.62 m, B 1.63 m" in said
    text = out.read_text()
    data = tomllib.loads(text)
    contacts = [r for r in data["relations"] if "contact" in r]
    assert len(contacts) >= 4 and "meet as captured" in text
    assert "moved" not in text.split("[scene]")[0]            # B stays where it danced
    data["evaluation"] = {"reference": {"A": a.name, "B": b.name}}
    from kinesync.scene import parse_scene

    res = kinesync.compose(parse_scene(data, out))
    err = res.metrics["relative_error_cm"]
    assert err["after_mean"] < 15.0
    assert res.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-6


def test_new_on_takes_of_very_different_lengths_keeps_the_span_they_share(tmp_path, capsys,
                                                                          data_dir):
    """Salsa (18.7 s) with the samba (5.8 s): the keyframes lie within the 5.8 s both have,
    nobody plays beyond ±30 % of its speed, and `new` says so; the heights (1.62 and
    1.79 m) are printed."""
    import tarfile

    from kinesync.cli import main

    a = _salsa(tmp_path, "60_01")
    samba = data_dir / "mesh4d" / "vlasic_samba" / "samba_mesh_0000-0174.obj.tar.xz"
    with tarfile.open(samba, "r:xz") as tf:
        tf.extractall(tmp_path, filter="data")
    out = tmp_path / "mix.toml"
    assert main(["new", str(a), str(tmp_path / "samba"), "--fps", "30", "--units", "1.3",
                 "m", "--out", str(out)]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "A lasts 18.7 s and B 5.8 s: the keyframes lie in the 5.8 s both have" in said
    assert "standing heights: A 1.62 m, B 1.79 m" in said
    scene = kinesync.load_scene(out)
    assert scene.performers[0].keyframes[-1] / 120.0 <= 5.8
    res = kinesync.compose(scene)
    for pt in res.timing.performers:
        assert np.all(np.abs(pt.speed - 1.0) <= 0.3 + 1e-9)
    from kinesync.summary import warnings

    assert not [w for w in warnings(res) if w["code"] == "speed"]


def test_new_with_three_takes_writes_events_each_meeting_the_next(tmp_path, capsys):
    from kinesync.cli import main

    a, b = _salsa(tmp_path, "60_01"), _salsa(tmp_path, "61_01")
    c = _salsa(tmp_path, "60_02")
    out = tmp_path / "three.toml"
    assert main(["new", str(a), str(b), str(c), "--units", "1.3", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "A and B:" in said and "B and C:" in said
    scene = kinesync.load_scene(out)
    assert not scene.shared_keyframes
    pairs = {frozenset(e.names) for e in scene.all_events}
    assert pairs == {frozenset("AB"), frozenset("BC")}
    res = kinesync.compose(scene)
    assert res.metrics["relation_residual"]["after"]["max_position_cm"] < 1e-6


def test_heights_that_disagree_are_a_warning_naming_the_units(tmp_path):
    """A 1.15 m tall skeleton beside a 1.79 m one: one of them is in other units."""
    from kinesync.plausibility import height_note

    note = height_note({"A": 1.15, "B": 1.79}, {"A": 1.0, "B": 0.01})
    assert note is not None
    assert 'A stands 1.15 m tall beside B\'s 1.79 m (units: A "m", B "cm")' in note
    assert height_note({"A": 1.6, "B": 1.79}, {"A": 1.0, "B": 1.0}) is None
