"""Benchmark: two-performer ``kinesync edit`` of long skeleton takes (BVH I/O speed).

Tiles the CMU pair 18_01/19_01 (``../shared/data``) to ``--frames`` frames each (120 000 by
default, ~180 MB of BVH in all), writes a scene with keyframes spread over the take, and
runs ``kinesync edit scene.toml --out ... --no-report`` ``--repeat`` times in a fresh process,
alternating with the same edit with ``[path] clearance = false`` (the baseline: the
clearance pull's cost is the ratio of the two, bar <= 1.3x), printing the median wall
times, the CPU time of the process, and the split of one run in-process (read + FK, solve,
BVH writes, CSV writes) from cProfile. Files go under ``--tmp`` (default /tmp) and are
deleted. Before each timed command the machine is left alone for ``--settle`` seconds (3 by
default, not timed), as bench/edit_mesh.py does: removing the last run's 360 MB result
frees that memory, and on this project's virtual machines the host takes freed memory back
about two seconds later; a command that starts at once pays for it in the kernel, whichever
command it is (``--settle 0`` measures without the pause).

    python bench/edit_long_bvh.py                      # 2 x 120 000 frames
    python bench/edit_long_bvh.py --frames 20000 --repeat 1
    python bench/edit_long_bvh.py --against ../old/src   # another checkout too, alternating

Both trees are compiled to bytecode first with ``--against`` (else the one without it
compiles every module on every run).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import against  # noqa: E402
from kinesync.tools.scene_file import Performer, relations_at, write_scene  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "cmu" / "interaction_18_19"


def tile(src: Path, dst: Path, frames: int) -> None:
    """``src`` with its motion rows (T-pose frame 0 dropped) repeated to ``frames`` rows."""
    text = src.read_text().replace("\r\n", "\n")
    head, motion = text.split("MOTION\n", 1)
    rows = [r for r in motion.split("\n")[2:] if r.strip()][1:]
    reps = -(-frames // len(rows))
    body = "\n".join((rows * reps)[:frames])
    ft = motion.split("\n")[1]
    dst.write_text(f"{head}MOTION\nFrames: {frames}\n{ft}\n{body}\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=120_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tmp", default="/tmp")
    ap.add_argument("--against", default=None, metavar="SRC", help=against.HELP)
    ap.add_argument("--settle", type=float, default=3.0, metavar="SECONDS",
                    help="pause before each timed command (default 3, not timed)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no CMU data at {DATA}")
        return 1
    root = Path(tempfile.mkdtemp(prefix="kinesync_bvh_bench_", dir=args.tmp))
    exe = shutil.which("kinesync") or str(Path(sys.executable).with_name("kinesync"))
    try:
        tile(DATA / "18_01.bvh", root / "A.bvh", args.frames)
        tile(DATA / "19_01.bvh", root / "B.bvh", args.frames)
        n = args.frames
        keys = [0, n // 4, n // 2, 3 * n // 4, n - 1]
        for file, on in (("scene.toml", True), ("scene_off.toml", False)):
            write_scene(root / file,
                        [Performer(name=n, bvh=f"{n}.bvh", units="inch", keyframes=keys)
                         for n in "AB"],
                        relations_at([[0.8, 0.0, 0.0]] * (len(keys) - 1)), output_fps=120,
                        path={"clearance": on})
        mb = sum((root / f).stat().st_size for f in ("A.bvh", "B.bvh")) / 1e6
        print(f"2 x {n} frames, {mb:.0f} MB of BVH; {against.kernels_line(exe)}")
        walls, cpus, olds, offs, off_cpus = [], [], [], [], []
        old_env = against.prepare(args.against)
        edit = [exe, "edit", str(root / "scene.toml"), "--out", str(root / "out"), "--force",
                "--no-report"]
        edit_off = [exe, "edit", str(root / "scene_off.toml"), "--out", str(root / "out"),
                    "--force", "--no-report"]
        settle = max(0.0, args.settle)
        for _ in range(args.repeat):
            shutil.rmtree(root / "out", ignore_errors=True)   # the baseline: clearance off
            time.sleep(settle)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run(edit_off, check=True, stdout=subprocess.DEVNULL)
            offs.append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            off_cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            # into a fresh folder each run, as bench/edit_mesh.py (removing the last run's
            # result is not part of an edit)
            shutil.rmtree(root / "out", ignore_errors=True)
            time.sleep(settle)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run(edit, check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            if args.against:  # the other checkout, in the same minutes
                shutil.rmtree(root / "out", ignore_errors=True)
                time.sleep(settle)
                t = time.perf_counter()
                subprocess.run(edit, check=True, stdout=subprocess.DEVNULL, env=old_env)
                olds.append(time.perf_counter() - t)
        print(f"kinesync edit: median {statistics.median(walls):.2f} s wall "
              f"(runs {', '.join(f'{w:.2f}' for w in walls)}), "
              f"{statistics.median(cpus):.2f} s CPU")
        ratios = [w / o for w, o in zip(walls, offs, strict=True)]
        print(f"clearance off: median {statistics.median(offs):.2f} s wall "
              f"(runs {', '.join(f'{w:.2f}' for w in offs)}), "
              f"{statistics.median(off_cpus):.2f} s CPU; on / off = "
              f"{statistics.median(walls) / statistics.median(offs):.2f} wall (runs "
              f"{', '.join(f'{r:.2f}' for r in ratios)}; bar <= 1.3), "
              f"{statistics.median(cpus) / statistics.median(off_cpus):.2f} CPU")
        if olds:
            print(f"--against:     median {statistics.median(olds):.2f} s wall "
                  f"(runs {', '.join(f'{w:.2f}' for w in olds)}); this one / that one = "
                  f"{statistics.median(walls) / statistics.median(olds):.2f}")
        prof = root / "edit.prof"
        subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "kinesync.cli",
                        "edit", str(root / "scene.toml"), "--out", str(root / "out"), "--force",
                        "--no-report"], check=True, stdout=subprocess.DEVNULL)
        import pstats

        st = pstats.Stats(str(prof))
        wanted = {"read_bvh": "read + FK", "_fk_positions": "  FK", "write_bvh": "BVH writes",
                  "_write_csv": "CSV writes", "compose": "compose (solve)",
                  "write_result": "write result"}
        for (_file, _line, name), row in sorted(st.stats.items(), key=lambda kv: -kv[1][3]):
            if name in wanted:
                print(f"  {wanted.pop(name):16s} {row[3]:6.2f} s ({row[1]} calls)")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
