"""Where one ``kinesync edit`` spends its wall time: timestamps of its phases in one run.

Runs the console script's ``main`` in this process (its process settings first, as
``kinesync`` does) on ``SCENE`` into a fresh ``--out`` folder, and prints, in seconds since
this script started: the import of ``kinesync.cli``; the import of the kernel modules (with
numba); the loads (``compose._load_takes``) with the first and the median root-track frame
(the first one waits for the first kernel call: numba loading it from its cache);
the step from the loads to the first mesh write (the solve, and the ``scipy.linalg`` import
it brings); each performer's mesh write with its first and median frame and the CPU it
used; the end; and the garbage collections made (count and seconds). Mesh performers only
are timed frame by frame (``meshjobs``' frame workers).

    python bench/edit_timeline.py scene.toml [--out DIR] [--gc] [--src ../old/src]
    python bench/edit_mesh.py --timeline      # on the benchmark's own scene, after its runs
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

T0 = time.perf_counter()
ROOT = Path(__file__).resolve().parents[1]


def _now() -> float:
    return time.perf_counter() - T0


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--out", default=None, help="result folder (default: a temporary one)")
    ap.add_argument("--gc", action="store_true",
                    help="keep the garbage collector on during the start-up and the loads "
                         "(the CLI turns it off there), to count what it would cost")
    ap.add_argument("--src", default=str(ROOT / "src"),
                    help="the kinesync sources to time (another checkout's src/: compile it "
                         "to bytecode first, python -m compileall)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(args.src).resolve()))
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="kinesync_tl_")) / "o"
    shutil.rmtree(out, ignore_errors=True)

    import kinesync_cli

    kinesync_cli._tune_process()  # as the console script: before numpy loads
    if args.gc:
        gc.enable()
    gcs: list[float] = []
    started: dict[str, float] = {}

    def on_gc(phase: str, _info: dict) -> None:
        if phase == "start":
            started["gc"] = time.perf_counter()
        else:
            gcs.append(time.perf_counter() - started["gc"])

    gc.callbacks.append(on_gc)
    rows: list[tuple[str, float, float, str]] = []
    t = _now()
    import kinesync.cli as cli
    rows.append(("import kinesync.cli", t, _now(), ""))
    t = _now()
    import kinesync.io.obj  # noqa: F401  (the kernel modules, and numba under the JIT)
    rows.append(("import kernel modules", t, _now(), ""))

    compose = importlib.import_module("kinesync.compose")
    meshout = importlib.import_module("kinesync.meshout")
    try:   # the frame workers: kinesync.meshjobs (older trees: io.meshseq's)
        jobs_mod = importlib.import_module("kinesync.meshjobs")
        stats_name = "frame_stats"
    except ImportError:
        jobs_mod = importlib.import_module("kinesync.io.meshseq")
        stats_name = "_frame_stats"
    frames: list[tuple[str, float, float]] = []  # (kind, start, end) of every frame job
    lock = threading.Lock()

    def timed_frames(kind: str, fn):
        def run(x):
            a = _now()
            try:
                return fn(x)
            finally:
                with lock:
                    frames.append((kind, a, _now()))
        return run

    setattr(jobs_mod, stats_name, timed_frames("track", getattr(jobs_mod, stats_name)))
    jobs_mod._run_job = timed_frames("write", jobs_mod._run_job)

    def phase(mod, name: str, label):
        fn = getattr(mod, name)

        def run(*a, **k):
            t, c, n = _now(), _cpu(), len(frames)
            try:
                return fn(*a, **k)
            finally:
                rows.append((label(a), t, _now(), _frames_note(frames[n:], _cpu() - c)))
        setattr(mod, name, run)

    phase(compose, "_load_takes", lambda a: "loads (root tracks)")
    phase(meshout, "write_mesh_frames", lambda a: f"mesh write of {a[1].take.name}")
    rc = cli.main(["edit", args.scene, "--out", str(out), "--no-report"])
    end = _now()
    gc.callbacks.remove(on_gc)
    if args.out is None:
        shutil.rmtree(out.parent, ignore_errors=True)
    rows.sort(key=lambda r: r[1])
    import kinesync.io.kernel as kernel_mod

    how = kernel_mod.backend()
    print(f"kinesync edit {args.scene}: exit {rc}, {end:.3f} s in all; kernels: {how}")
    print(f"  {'phase':34s} {'start':>6s} {'end':>6s} {'wall':>6s}")
    last = 0.0
    for label, a, b, note in rows:
        if a - last > 0.005:
            print(f"  {'(between)':34s} {last:6.3f} {a:6.3f} {a - last:6.3f}")
        print(f"  {label:34s} {a:6.3f} {b:6.3f} {b - a:6.3f}  {note}")
        last = max(last, b)
    print(f"  {'(to the end)':34s} {last:6.3f} {end:6.3f} {end - last:6.3f}")
    print(f"garbage collections: {len(gcs)}, {sum(gcs):.3f} s")
    return rc


def _frames_note(frames: list[tuple[str, float, float]], cpu: float) -> str:
    if not frames:
        return f"cpu {cpu:.2f} s"
    ms = [1e3 * (b - a) for _k, a, b in sorted(frames, key=lambda f: f[1])]
    return (f"cpu {cpu:.2f} s, {len(ms)} frames: first {ms[0]:.1f} ms, "
            f"median {statistics.median(ms):.1f} ms")


if __name__ == "__main__":
    raise SystemExit(main())
