"""Fuzz: seeded mutations of the real BVH, OBJ, PLY and scene files through the CLI.

The corpus is generated here from ``../shared/data`` (CMU 18_01/19_01, the Vlasic samba
meshes): every case is one real input with one to three mutations (bytes flipped, cut,
inserted, lines dropped or repeated, numbers replaced by extreme ones, scene values of the
wrong type). Each runs ``kinesync.cli.main`` in this process (a subprocess costs more than a
case) under an alarm, and must end with exit 0 or 2, never an exception (exit 1), never a
hang; on exit 2 ``--out`` is absent, and the inputs are unchanged either way. Special files
(FIFO, devices) run in subprocesses with a timeout. Seeded: a failure names its case, and
``FUZZ_SEED`` / ``FUZZ_CASES`` environment variables rerun or widen the corpus. The test
command runs 300 cases (every mutation kind several times per format, both outcomes);
``FUZZ_CASES=250`` runs 750, ``FUZZ_CASES=2000`` is a long run.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import io
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from kinesync.cli import main
from kinesync.tools.scene_file import Performer, relations_at, scene_document, scene_text

pytestmark = pytest.mark.realdata

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SEED = int(os.environ.get("FUZZ_SEED", "20261215"))
#: cases per format (BVH and scene; OBJ 2/5 and each PLY 3/10 of it); FUZZ_CASES=2000 for a
#: long run (about 6 s of the test command's time per 100)
CASES = int(os.environ.get("FUZZ_CASES", "100"))
ALARM_S = 60                                        # a case running longer is a hang

A = Performer(name="A", bvh="a.bvh", units="cmu", keyframes=[0, 30, 60])
B_BVH = {"bvh": "b.bvh", "units": "cmu", "keyframes": [0, 35, 65]}


def scene(b: dict, evaluation: dict | None = None, a_units: str = "cmu") -> str:
    """The text of a scene of A (a.bvh) and B (``b``: its source, units and keyframes)
    placed apart."""
    performers = [dataclasses.replace(A, units=a_units),
                  Performer(name="B", place={"yaw_deg": 10.0, "translate": [0.5, 0.0, 0.0]},
                            **b)]
    return scene_text(scene_document(
        performers, relations_at([[1.0, 0.0, 0.2], [0.8, 0.0, 0.0]]),
        timing={"policy": "paper", "airborne_height": 0.10},
        path={"gamma": 0.5, "alpha": 5.0, "v_k": 0.6}, evaluation=evaluation))


BVH_SCENE = scene(B_BVH, {"reference": {"A": "a.bvh", "B": "b.bvh"}})


def mesh_scene(ext: str, evaluation: dict | None = None) -> str:
    return scene({"mesh": f"m/frame_%02d.{ext}", "fps": 30, "root": "centroid", "units": "m",
                  "keyframes": [0, 1, 2]}, evaluation)


# ---------------------------------------------------------------- the seeds (real files)


def _bvh_excerpt(path: Path, frames: int) -> bytes:
    """The real file's hierarchy and its first ``frames`` motion rows (its own bytes)."""
    data = path.read_bytes()
    head, motion = data.split(b"Frame Time:", 1)
    lines = motion.splitlines(keepends=True)
    head = re.sub(rb"Frames:\s*\d+", b"Frames: %d" % frames, head)
    return head + b"Frame Time:" + b"".join(lines[: frames + 1])


def _samba_frame() -> bytes:
    tar = DATA / "mesh4d" / "vlasic_samba" / "samba_mesh_0000-0174.obj.tar.xz"
    with tarfile.open(tar, "r:xz") as tf:
        for m in tf:
            if m.isfile() and m.name.endswith(".obj"):
                f = tf.extractfile(m)
                assert f is not None
                return f.read()
    raise AssertionError("no OBJ in the samba archive")


def _ply_from_obj(obj: bytes, binary: bool) -> bytes:
    """The real frame's vertices and faces as a PLY (binary little-endian or ASCII)."""
    v, f = [], []
    for ln in obj.splitlines():
        if ln.startswith(b"v "):
            v.append([float(t) for t in ln.split()[1:4]])
        elif ln.startswith(b"f "):
            f.append([int(t.split(b"/")[0]) - 1 for t in ln.split()[1:4]])
    v = np.array(v[:2000], dtype="<f4")
    f = np.array([t for t in f if max(t) < len(v)][:3000], dtype="<i4")
    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
            "comment from the Vlasic samba frame 0\n"
            f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    if not binary:
        body = "".join(f"{a:.6g} {b:.6g} {c:.6g}\n" for a, b, c in v.tolist())
        body += "".join(f"3 {a} {b} {c}\n" for a, b, c in f.tolist())
        return (head + body).encode()
    rows = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, f
    return head.encode() + v.tobytes() + rows.tobytes()


@pytest.fixture(autouse=True)
def one_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Mesh frames read in this process: a worker pool per case costs more than the case."""
    from kinesync.io import meshseq

    monkeypatch.setattr(meshseq, "_workers", lambda n=None: 1, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 1)


def _obj_excerpt(obj: bytes, n_vertices: int = 1500) -> bytes:
    """The real frame's first vertices, the faces among them and every other line, as they
    are in the file (a smaller seed: cases run faster, the structure is the same)."""
    out, v = [], 0
    for ln in obj.splitlines(keepends=True):
        if ln.startswith(b"v "):
            v += 1
            if v > n_vertices:
                continue
        elif ln.startswith(b"f "):
            idx = [int(t.split(b"/")[0]) for t in ln.split()[1:]]
            if max(idx) > n_vertices:
                continue
        out.append(ln)
    return b"".join(out)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    if not DATA.is_dir():
        pytest.skip(f"real data folder {DATA} not present")
    cmu = DATA / "cmu" / "interaction_18_19"
    obj = _obj_excerpt(_samba_frame())
    seeds = {"a.bvh": _bvh_excerpt(cmu / "18_01.bvh", 80),
             "b.bvh": _bvh_excerpt(cmu / "19_01.bvh", 80),
             "obj": obj, "ply": _ply_from_obj(obj, True), "ascii_ply": _ply_from_obj(obj, False)}
    _warm_up(seeds, tmp_path_factory.mktemp("warm"))
    return seeds


def _warm_up(seeds: dict[str, bytes], tmp: Path) -> None:
    """One unmutated case per format, without the alarm: just-in-time compilation (numba)
    happens here, not inside a timed case."""
    for key, ext in (("obj", "obj"), ("ply", "ply"), ("ascii_ply", "ply")):
        folder = tmp / key / "in"
        folder.mkdir(parents=True)
        _mesh_case(seeds, key, ext, mutated=False)(folder, random.Random(0))
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert main(["edit", str(folder / "scene.toml"), "--out", str(tmp / key / "out"),
                         "--no-report", "--jobs", "1"]) == 0


# ---------------------------------------------------------------- mutations

SPECIAL = [b"nan", b"inf", b"-inf", b"1e308", b"-1e309", b"5e-324", b"0", b"-0", b"1e300",
           b"99999999999999999999", b"-1", b"", b"0x10", b"1_0", b"\x00", b"\xff\xfe"]
TOML_VALUES = ["[]", "{}", "5", "1.5", '""', '"x"', "true", "1e300", "-1", "0", "nan", "inf",
               '"' + "a" * 5000 + '"', "[1, 2]", '"../x"', '"/dev/zero"', "[[]]", '"a/../../b"',
               "1e-320", '{ A = 1 }', '"%d%d"', '"*"', '"."']
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


#: how often each mutation kind was applied in the current ``_fuzz`` run
OPS: collections.Counter[str] = collections.Counter()
BYTE_OPS, TEXT_OPS = 5, 9   # mutate()'s kinds for binary and for text data


def _lines(b: bytes) -> list[bytes]:
    return b.splitlines(keepends=True)


def mutate(data: bytes, rng: random.Random, text: bool = True) -> bytes:
    """One to three random mutations of ``data``."""
    b = data
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(TEXT_OPS if text else BYTE_OPS)
        OPS[f"op{op}"] += 1
        n = len(b)
        k = rng.randrange(max(n, 1))
        if op == 0:    # a random byte
            b = b[:k] + bytes([rng.randrange(256)]) + b[k + 1:]
        elif op == 1:  # cut a span
            b = b[:k] + b[k + rng.randint(1, 64):]
        elif op == 2:  # insert a special token
            b = b[:k] + rng.choice(SPECIAL) + b[k:]
        elif op == 3:  # truncate
            b = b[:k]
        elif op == 4:  # repeat a span
            span = b[k:k + rng.randint(1, 200)]
            b = b[:k] + span * rng.randint(2, 5) + b[k:]
        elif op == 5:  # replace a number by an extreme one, or change it a little
            nums = list(NUMBER.finditer(b, max(0, k - 2000), k + 2000))
            if nums:
                m = rng.choice(nums)
                new = rng.choice(SPECIAL)
                if rng.random() < 0.5:
                    new = repr(float(m.group()) * rng.uniform(0.5, 2.0)).encode()
                b = b[:m.start()] + new + b[m.end():]
        elif op == 6:  # drop a line
            ls = _lines(b)
            if ls:
                del ls[rng.randrange(len(ls))]
                b = b"".join(ls)
        elif op == 7:  # repeat or swap lines
            ls = _lines(b)
            if len(ls) > 1:
                i, j = rng.randrange(len(ls)), rng.randrange(len(ls))
                if rng.random() < 0.5:
                    ls.insert(j, ls[i])
                else:
                    ls[i], ls[j] = ls[j], ls[i]
                b = b"".join(ls)
        else:          # line endings: CR only, CRLF, none
            b = b.replace(b"\n", rng.choice([b"\r", b"\r\n", b" "]))
    return b


def mutate_toml(text: str, rng: random.Random) -> bytes:
    """A scene value of the wrong type or size, or a byte-level mutation."""
    if rng.random() < 0.6:
        ls = text.splitlines(keepends=True)
        idx = [i for i, ln in enumerate(ls) if " = " in ln]
        for _ in range(rng.randint(1, 2)):
            i = rng.choice(idx)
            key = ls[i].split(" = ", 1)[0]
            ls[i] = f"{key} = {rng.choice(TOML_VALUES)}\n"
            OPS["toml_value"] += 1
        return "".join(ls).encode()
    return mutate(text.encode(), rng)


# ---------------------------------------------------------------- running a case


class Hang(BaseException):
    """A case ran past ALARM_S (BaseException: no ``except Exception`` swallows it)."""


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def run_case(folder: Path, label: str, extra: tuple[str, ...] = ()) -> int:
    """Run ``kinesync edit`` on ``folder/scene.toml`` in process; assert the promises."""
    out = folder.parent / "out"
    before = _digest(folder)

    def alarm(*_a: object) -> None:
        raise Hang(label)

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(ALARM_S)
    err = io.StringIO()
    try:
        with (contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()),
              warnings.catch_warnings(record=True) as caught):
            warnings.simplefilter("always")
            rc = main(["edit", str(folder / "scene.toml"), "--out", str(out), "--no-report",
                       "--jobs", "1", *extra])
    except Hang:
        pytest.fail(f"{label}: hung for {ALARM_S} s")
    except SystemExit as e:  # argparse only
        rc = int(e.code or 0)
    except BaseException as e:  # noqa: BLE001 - this is exactly what must not happen
        import traceback

        pytest.fail(f"{label}: traceback (exit 1):\n{traceback.format_exc()}\n{e!r}")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert rc in (0, 2), f"{label}: exit {rc}: {err.getvalue()}"
    numpy_warnings = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not numpy_warnings, f"{label}: {numpy_warnings[0].message} before the message"
    if rc == 2:
        assert not out.exists(), f"{label}: --out written on failure"
        assert err.getvalue().startswith("error:"), f"{label}: {err.getvalue()!r}"
    else:
        assert (out / "report.json").is_file(), label
    assert _digest(folder) == before, f"{label}: an input changed"
    leftovers = [p.name for p in folder.parent.iterdir() if p.name not in ("in", "out")]
    assert not leftovers, f"{label}: left behind {leftovers}"
    shutil.rmtree(out, ignore_errors=True)
    return rc


def _fuzz(tmp_path: Path, make: Callable[[Path, random.Random], None], fmt: str,
          cases: int = CASES) -> dict[int, int]:
    rng = random.Random(f"{SEED}-{fmt}")
    OPS.clear()
    counts = {0: 0, 2: 0}
    for case in range(cases):
        folder = tmp_path / f"c{case}" / "in"
        folder.mkdir(parents=True)
        make(folder, rng)
        counts[run_case(folder, f"{fmt} case {case} (FUZZ_SEED={SEED})")] += 1
        shutil.rmtree(folder.parent)
    return counts


def _check_mix(counts: dict[int, int], fmt: str, kinds: int = TEXT_OPS) -> None:
    # both outcomes occur: the mutations are neither all harmless nor all fatal
    assert counts[0] > 0 and counts[2] > 0, f"{fmt}: {counts}"
    # and every kind of mutation was tried (the corpus is small enough to check)
    missing = {f"op{k}" for k in range(kinds)} - set(OPS)
    assert not missing, f"{fmt}: no case used {sorted(missing)} (FUZZ_SEED={SEED})"


def test_fuzz_bvh(tmp_path: Path, seeds: dict[str, bytes]) -> None:
    def make(folder: Path, rng: random.Random) -> None:
        (folder / "scene.toml").write_text(BVH_SCENE)
        which = rng.choice(["a.bvh", "b.bvh"])
        for name in ("a.bvh", "b.bvh"):
            data = seeds[name]
            (folder / name).write_bytes(mutate(data, rng) if name == which else data)

    _check_mix(_fuzz(tmp_path, make, "bvh"), "bvh")


def test_fuzz_scene(tmp_path: Path, seeds: dict[str, bytes]) -> None:
    def make(folder: Path, rng: random.Random) -> None:
        (folder / "a.bvh").write_bytes(seeds["a.bvh"])
        (folder / "b.bvh").write_bytes(seeds["b.bvh"])
        (folder / "scene.toml").write_bytes(mutate_toml(BVH_SCENE, rng))

    counts = _fuzz(tmp_path, make, "scene")
    assert OPS["toml_value"] > 0, OPS
    _check_mix(counts, "scene")


def _mesh_case(seeds: dict[str, bytes], key: str, ext: str, mutated: bool = True,
               ) -> Callable[[Path, random.Random], None]:
    def make(folder: Path, rng: random.Random) -> None:
        (folder / "scene.toml").write_text(mesh_scene(ext))
        (folder / "a.bvh").write_bytes(seeds["a.bvh"])
        (folder / "m").mkdir()
        bad = rng.randrange(3)
        for i in range(3):
            data = seeds[key]
            (folder / "m" / f"frame_{i:02d}.{ext}").write_bytes(
                mutate(data, rng, text=key != "ply") if mutated and i == bad else data)

    return make


def test_fuzz_obj(tmp_path: Path, seeds: dict[str, bytes]) -> None:
    _check_mix(_fuzz(tmp_path, _mesh_case(seeds, "obj", "obj"), "obj", CASES * 2 // 5), "obj")


def test_fuzz_ply(tmp_path: Path, seeds: dict[str, bytes]) -> None:
    counts = _fuzz(tmp_path / "bin", _mesh_case(seeds, "ply", "ply"), "ply", CASES * 3 // 10)
    _check_mix(counts, "ply", BYTE_OPS)
    counts = _fuzz(tmp_path / "ascii", _mesh_case(seeds, "ascii_ply", "ply"), "ascii_ply",
                   CASES * 3 // 10)
    _check_mix(counts, "ascii ply")


# ---------------------------------------------------------------- special files (subprocess)


_RUNNER = """
import sys
from kinesync.cli import main
for scene in sys.argv[1:]:
    print("case", scene, file=sys.stderr, flush=True)
    out = scene.rsplit("/", 2)[0] + "/out"
    rc = main(["edit", scene, "--out", out, "--no-report", "--jobs", "1"])
    print("exit", rc, file=sys.stderr, flush=True)
"""
SPECIAL_CASES = ["fifo_bvh", "fifo_scene", "fifo_frame", "zero_frame", "urandom_bvh",
                 "fifo_reference"]


def _special_case(folder: Path, seeds: dict[str, bytes], special: str) -> None:
    folder.mkdir(parents=True)
    _mesh_case(seeds, "obj", "obj", mutated=False)(folder, random.Random(0))
    frame = folder / "m" / "frame_01.obj"
    if special.endswith("frame"):
        frame.unlink()
    if special == "fifo_bvh":
        (folder / "a.bvh").unlink()
        os.mkfifo(folder / "a.bvh")
    elif special == "fifo_scene":
        (folder / "scene.toml").unlink()
        os.mkfifo(folder / "scene.toml")
    elif special == "fifo_frame":
        os.mkfifo(frame)
    elif special == "zero_frame":
        frame.symlink_to("/dev/zero")
    elif special == "urandom_bvh":
        (folder / "a.bvh").unlink()
        (folder / "a.bvh").symlink_to("/dev/urandom")
    else:
        os.mkfifo(folder / "ref.bvh")
        (folder / "scene.toml").write_text(
            mesh_scene("obj", {"reference": {"A": "ref.bvh", "B": "a.bvh"}}))


@pytest.mark.skipif(not hasattr(os, "mkfifo") or not Path("/dev/zero").exists(),
                    reason="needs FIFOs and /dev/zero")
def test_special_files(tmp_path: Path, seeds: dict[str, bytes]) -> None:
    """FIFOs and devices as inputs: refused at once (one subprocess for all, with a timeout:
    a hang cannot stop the test run)."""
    scenes = []
    for special in SPECIAL_CASES:
        _special_case(tmp_path / special / "in", seeds, special)
        scenes.append(str(tmp_path / special / "in" / "scene.toml"))
    try:
        r = subprocess.run([sys.executable, "-c", _RUNNER, *scenes], capture_output=True,
                           text=True, timeout=120)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"hung; last output: {(e.stderr or b'')[-500:]!r}")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    reports = r.stderr.split("case ")[1:]
    assert len(reports) == len(SPECIAL_CASES), r.stderr
    for special, text in zip(SPECIAL_CASES, reports, strict=True):
        assert text.rstrip().endswith("exit 2"), (special, text)
        assert re.search(r"error: .*(FIFO|character device)", text), (special, text)
        assert not (tmp_path / special / "out").exists(), special


# ---------------------------------------------------------------- deep hierarchies


def _deep_bvh(depth: int, frames: int = 3) -> str:
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for i in range(depth):
        lines += [f"JOINT J{i}", "{", "OFFSET 0 0.001 0",
                  "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 0.001 0", "}"] + ["}"] * depth
    for side in ("Left", "Right"):
        lines += [f"JOINT {side}Foot", "{", "OFFSET 0.1 -0.9 0",
                  "CHANNELS 3 Zrotation Xrotation Yrotation", "End Site", "{", "OFFSET 0 0 0.1",
                  "}", "}"]
    lines += ["}", "MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    n = 6 + 3 * (depth + 2)
    for f in range(frames):
        lines.append(" ".join([f"{0.1 * f:.3f}", "0.95", "0"] + ["0"] * (n - 3)))
    return "\n".join(lines) + "\n"


def test_deep_hierarchy_written(tmp_path: Path) -> None:
    """1 200 nested joints read, compose and write (the writer does not recurse per
    joint)."""
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "a.bvh").write_text(_deep_bvh(1200, 70))
    (folder / "b.bvh").write_text(_deep_bvh(5, 70))
    (folder / "scene.toml").write_text(scene({**B_BVH, "units": "m"}, a_units="m"))
    assert run_case(folder, "1200 nested joints") == 0


# --------------------------------------------------------------------------- tampered results
#: seconds of the test command each of the fuzzers below may spend (they stop early)
BUDGET_S = float(os.environ.get("FUZZ_BUDGET_S", "4"))
#: values a tampered field takes: wrong types, out-of-range and huge numbers, deep nesting
ODD_VALUES: list[object] = [None, True, -1, 0, 10**9, 2**70, 1e308, -1e308, "x", "",
                            [], {}, [1], {"a": 1}, [[[[[]]]]], "../../../etc/passwd.ply"]


def _leaves(doc: object, path: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) to a value in ``doc``, a few per long list."""
    out = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _leaves(v, (*path, k))
    elif isinstance(doc, list):
        for i in sorted({0, 1, len(doc) // 2, len(doc) - 1} & set(range(len(doc)))):
            out += _leaves(doc[i], (*path, i))
    return out


def _tamper(folder: Path, rng: random.Random) -> str:
    """One random change to a copy of a result folder; says what it did."""
    name = rng.choice(["report.json", "B/timeline.json", "timeline.csv", "A_root.csv",
                       "file"])
    f = folder / name
    if name == "file":
        victim = rng.choice(["A.bvh", "B_before.bvh", "B/frame_00002.ply", "timeline.csv"])
        (folder / victim).unlink()
        return f"deleted {victim}"
    if name.endswith(".csv"):
        lines = f.read_text().splitlines()
        i = rng.randrange(1, len(lines))
        lines[i] = rng.choice(["", "1", "x,y,z", lines[i] + ",9", "-5,-1,-1,-1,-1",
                               ",".join(["nan"] * 5), "1e400,1,1,1,1"])
        f.write_text("\n".join(lines) + "\n")
        return f"{name} line {i + 1}"
    doc = json.loads(f.read_text())
    path = rng.choice(_leaves(doc)[1:])
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if rng.random() < 0.2 and isinstance(parent, dict):
        del parent[path[-1]]
        what = "deleted"
    else:
        parent[path[-1]] = rng.choice(ODD_VALUES)
        what = f"= {parent[path[-1]]!r}"[:40]
    f.write_text(json.dumps(doc))
    return f"{name} {'.'.join(map(str, path))} {what}"


def _run_quiet(args: list[str], label: str) -> int:
    err = io.StringIO()

    def alarm(*_a: object) -> None:
        raise Hang(label)

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(ALARM_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(args)
    except Hang:
        pytest.fail(f"{label}: hung for {ALARM_S} s")
    except BaseException:  # noqa: BLE001 - exactly what must not happen
        import traceback

        pytest.fail(f"{label}: traceback (exit 1):\n{traceback.format_exc()}")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert rc in (0, 2), f"{label}: exit {rc}: {err.getvalue()}"
    return rc


def test_fuzz_tampered_results(tmp_path: Path, demo_session: Path) -> None:
    """Random fields of a result folder changed (types, ranges, deletions, short CSV rows,
    deleted files): view --export, export --usd and evaluate end with exit 0 or 2, never a
    traceback or a hang, and a page written is valid JSON (no NaN)."""
    import time

    from kinesync.viewer.server import read_export

    rng = random.Random(SEED)
    src = demo_session / "result"
    scene = demo_session / "input" / "scene.toml"
    t0, n, refused = time.monotonic(), 0, 0
    while time.monotonic() - t0 < BUDGET_S or n < 6:
        d = tmp_path / f"r{n}"
        shutil.copytree(src, d)
        label = _tamper(d, rng)
        cmd = rng.choice(["view", "usd", "evaluate"]) if n >= 3 else \
            ["view", "usd", "evaluate"][n]
        out = tmp_path / f"o{n}"
        args = {"view": ["view", str(d), "--export", str(out) + ".html"],
                "usd": ["export", str(d), "--usd", str(out) + ".usdc"],
                "evaluate": ["evaluate", str(scene), "--out", str(d), "--no-report"]}[cmd]
        rc = _run_quiet(args, f"{cmd} after {label}")
        refused += rc == 2
        if rc == 0 and cmd == "view":
            text = json.dumps(read_export(Path(str(out) + ".html")), allow_nan=False)
            assert text
        shutil.rmtree(d)
        n += 1
    assert refused >= n // 2, f"only {refused} of {n} tampered folders refused"


def test_fuzz_studio_api(tmp_path: Path) -> None:
    """Random bodies to the studio's API (wrong types, deep JSON, huge numbers and names,
    truncated bodies): every answer is 200, 400 or 404-ish, never 500, and the studio keeps
    answering."""
    import http.client
    import time

    from kinesync.studio import start_server

    from ..inputs import write_tiny_inputs

    scene = write_tiny_inputs(tmp_path / "in")
    url, stop, session = start_server(scene)
    hostport = url.split("//", 1)[1].split("/", 1)[0]
    token = url.split("token=", 1)[1]
    port = int(hostport.split(":")[1])
    good = json.loads(json.dumps(session.data))
    rng = random.Random(SEED)

    def call(method: str, path: str, body: bytes | None) -> int:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        h = {"Host": hostport, "X-Kinesync-Token": token}
        conn.request(method, path, body=body, headers=h)
        st = conn.getresponse().status
        conn.close()
        return st

    try:
        t0, n = time.monotonic(), 0
        while time.monotonic() - t0 < BUDGET_S or n < 10:
            doc = json.loads(json.dumps(good))
            kind = rng.randrange(5)
            if kind == 0:
                path = rng.choice(_leaves(doc)[1:])
                parent = doc
                for k in path[:-1]:
                    parent = parent[k]
                parent[path[-1]] = rng.choice(
                    [*ODD_VALUES, "A" * 100_000, "/etc/shadow", "/proc/self/environ",
                     "loop/**/*.ply"])
                body = json.dumps(rng.choice([doc, {"scene": doc}])).encode()
            elif kind == 1:
                depth = rng.choice([100, 5000, 100_000])
                body = b"[" * depth + b"]" * depth
            elif kind == 2:
                body = b'{"scene": ' + b"9" * rng.choice([100, 5000, 100_000]) + b"}"
            elif kind == 3:
                body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
            else:  # the client sends half the body it announced and closes its side
                import socket

                body = json.dumps(doc).encode()
                with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
                    sock.sendall(f"PUT /api/scene HTTP/1.1\r\nHost: {hostport}\r\n"
                                 f"X-Kinesync-Token: {token}\r\nContent-Length: "
                                 f"{len(body)}\r\n\r\n".encode() + body[: len(body) // 2])
                    sock.shutdown(socket.SHUT_WR)
                    answer = sock.recv(200)
                assert answer.startswith(b"HTTP/1.0 400") or answer.startswith(
                    b"HTTP/1.1 400"), answer
                n += 1
                continue
            st = call("PUT", "/api/scene", body)
            assert st in (200, 400, 413), f"case {n} ({kind}): {st}"
            if rng.random() < 0.2:
                assert call("POST", rng.choice(["/api/compose", "/api/save"]), b"") in (
                    200, 400)
            n += 1
        assert call("GET", "/api/scene", None) == 200
    finally:
        stop()


def test_fuzz_mesh_globs(tmp_path: Path) -> None:
    """Random ``**`` globs over a tree with symbolic-link loops end at once with the
    frames or an InputError."""
    import time

    from kinesync.errors import InputError
    from kinesync.io.meshseq import resolve_sequence

    root = tmp_path / "tree"
    for sub in ("a", "a/b", "c"):
        (root / sub).mkdir(parents=True)
        for i in range(3):
            (root / sub / f"frame_{i:05d}.ply").write_bytes(b"ply\n")
    os.symlink("..", root / "a" / "up")
    os.symlink("../..", root / "a" / "b" / "top")
    os.symlink(root, root / "c" / "root")
    rng = random.Random(SEED)
    parts = ["**", "*", "a", "b", "c", "up", "top", "root", "frame_*.ply", "*.ply",
             "frame_0000[0-9].ply", ".*"]
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < BUDGET_S / 3 or n < 30:
        pat = "/".join(rng.choice(parts) for _ in range(rng.randrange(1, 5)))
        if not pat.endswith(".ply"):
            pat += "/**/*.ply"
        t = time.monotonic()
        try:
            got = resolve_sequence(pat, root)
            assert got and all(p.suffix == ".ply" for p in got), pat
        except InputError:
            pass
        assert time.monotonic() - t < 5, f"{pat}: {time.monotonic() - t:.1f} s"
        n += 1
