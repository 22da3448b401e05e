"""Benchmark: a crowd's compose against the two-performer compose, in one run.

Scenes from the CMU salsa takes of ``../shared/data`` (the 14 takes, played in turn; or
``--takes``), written by ``kinesync new --crowd`` (``kinesync.tools.crowd``):

- ``events N``: N performers on a ring, each meeting its left and its right neighbour in
  four rounds of ``[[events]]`` (at the ring's spacing, 2 m), N = 2, 16, 50, 100;
- ``shared N``: N performers with shared keyframes at the same rounds, every relation to the
  first (their places on the ring), N = 2 and 16 (the paper's form with many performers).

Each scene is composed in a fresh process, twice (``kinesync.compose`` from the scene file,
the takes read by it: the second compose is timed, wall and CPU), then a third time while
a thread samples the process's resident size every 2 ms: the compose's memory is its peak
less the size before it ("memory MB"); the process's peak resident size is printed too.
The sizes alternate, ``--repeat`` rounds of all of them; each ratio is to the two-performer
scene of the same form in the same round, and the table gives the median ratio and the
range over the rounds. The machine's speed drifts: compare ratios, not seconds.

    python bench/crowd.py [--repeat 3] [--sizes 2,16,50,100] [--takes A.bvh B.bvh ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import DATA  # noqa: E402

SALSA = DATA / "cmu" / "salsa_60_61"

_CHILD = r"""
import json, os, resource, sys, threading, time
from kinesync import compose, load_scene

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


scene = load_scene(sys.argv[1])
compose(scene)                                   # warm: kernels loaded, imports done
t, c = time.perf_counter(), time.process_time()
res = compose(scene)
wall, cpu = time.perf_counter() - t, time.process_time() - c
# the memory a compose holds at its peak: resident size sampled every 2 ms while a third
# compose runs, less the size before it (the takes are read inside it)
del res
base = rss()
top = [base]
stop = threading.Event()


def sample():
    while not stop.wait(0.002):
        top[0] = max(top[0], rss())


th = threading.Thread(target=sample)
th.start()
res = compose(scene)
stop.set()
th.join()
after = res.clearance["after"]
print(json.dumps({"wall": wall, "cpu": cpu, "peak_mb": (top[0] - base) / 1e6,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3,
                  "near": len(after["pairs"]), "pairs": len(after["pairs"])
                  + len(after["never_near"]), "events": len(scene.all_events),
                  "frames": sum(p.take.n_frames for p in res.performers)}))
"""


def write_scenes(tmp: Path, takes: list[Path], sizes: list[int]) -> dict[str, Path]:
    """The crowd scenes, by name ("events 16", "shared 2", ...)."""
    from kinesync.tools import crowd
    from kinesync.tools.scene_file import write_text
    from kinesync.tools.suggest import new_scene_tables

    bare = new_scene_tables(takes, tmp, units=None if takes[0].parent != SALSA else ["1.3"],
                            up="y", least=1)
    loaded = crowd.load_crowd_takes(bare, tmp / "scene.toml")
    out = {}
    forms = [("events", n, False) for n in sizes] + [("shared", n, True) for n in (2, 16)]
    for form, n, shared in forms:
        tables = crowd.crowd_tables(bare, loaded, n, layout="ring", shared=shared)
        path = tmp / f"{form}_{n}.toml"
        write_text(path, crowd.crowd_text(tables))
        out[f"{form} {n}"] = path
    return out


def run(path: Path) -> dict[str, float]:
    got = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True,
                         text=True, check=False)
    if got.returncode != 0:
        raise SystemExit(f"{path.name}: {got.stderr[-3000:]}")
    return dict(json.loads(got.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", default="2,16,50,100")
    ap.add_argument("--takes", type=Path, nargs="+", default=None)
    args = ap.parse_args()
    takes = args.takes or sorted(SALSA.glob("*.bvh.gz"))
    sizes = sorted({2, *(int(x) for x in args.sizes.split(","))})
    with tempfile.TemporaryDirectory(prefix="bench-crowd-") as d:
        scenes = write_scenes(Path(d), list(takes), sizes)
        rows: dict[str, list[dict[str, float]]] = {k: [] for k in scenes}
        for r in range(args.repeat):
            for name, path in scenes.items():
                rows[name].append(run(path))
                got = rows[name][-1]
                print(f"round {r + 1}: {name:>10}: {got['wall']:.3f} s wall, "
                      f"{got['cpu']:.3f} s CPU", file=sys.stderr, flush=True)
    print(f"\n{len(takes)} takes; each compose the second of two in a fresh process; "
          f"median over {args.repeat} rounds (ratio range in brackets)\n")
    head = (f"{'scene':>10} | {'frames':>7} | {'events':>6} | {'near pairs':>11} | "
            f"{'compose s':>9} | {'CPU s':>6} | {'x two (wall)':>20} | {'x two (CPU)':>12} | "
            f"{'memory MB':>9} | {'RSS MB':>7}")
    print(head)
    print("-" * len(head))
    for name, got in rows.items():
        base = rows[f"{name.split()[0]} 2"]
        ratio = [g["wall"] / b["wall"] for g, b in zip(got, base, strict=True)]
        ratio_c = [g["cpu"] / b["cpu"] for g, b in zip(got, base, strict=True)]
        g0 = got[0]
        print(f"{name:>10} | {int(g0['frames']):>7} | {int(g0['events']):>6} | "
              f"{int(g0['near']):>4} / {int(g0['pairs']):<5} | "
              f"{statistics.median(g['wall'] for g in got):>9.3f} | "
              f"{statistics.median(g['cpu'] for g in got):>6.3f} | "
              f"{statistics.median(ratio):>6.1f}x ({min(ratio):.1f}-{max(ratio):.1f}) | "
              f"{statistics.median(ratio_c):>11.1f}x | "
              f"{statistics.median(g['peak_mb'] for g in got):>9.0f} | "
              f"{statistics.median(g['rss_mb'] for g in got):>7.0f}")


if __name__ == "__main__":
    main()
