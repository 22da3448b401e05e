"""Mesh rewrite on a Dask cluster: frames per second with 1 and 2 worker processes, the
overhead of one task, and what N machines would give (``kinesync edit --cluster``).

Generates ``--frames`` binary PLY (or OBJ) frames of about ``--vertices`` vertices in a
temporary folder, then measures in the same run:

- ``local``: :func:`kinesync.meshjobs.run_jobs` in this process (``Run(jobs=1)``), the
  baseline every ratio is against;
- ``cluster xW``: the same jobs on a ``distributed.LocalCluster`` of W single-thread worker
  processes on loopback (:func:`kinesync.cluster.run_frame_jobs`, batched tasks);
- ``task overhead``: ``--tasks`` one-item tasks of a no-op on 2 workers, wall time per task.

It then prints the model behind the README's table: N machines of ``--workers-per-machine``
workers (each machine its own cores) give N x W x (frames/s of one worker process), until
the shared filesystem's bandwidth (``--fs-mbps``, every frame read once and written once)
caps it. The page cache is warm, so the measured per-worker rate is CPU-bound. The
2-worker efficiency printed is this machine's (its cores may be busy with other work).

    python bench/cluster_scaling.py                       # 48 PLY frames x 200k vertices
    python bench/cluster_scaling.py --format obj --frames 24 --vertices 50000
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from kinesync import cluster  # noqa: E402
from kinesync.meshjobs import FrameJob, run_jobs  # noqa: E402
from kinesync.run import Run  # noqa: E402


def make_frames(folder: Path, n: int, vertices: int, fmt: str) -> list[Path]:
    """One mesh of ``vertices`` random vertices and 2x as many triangles, hard-linked as
    ``n`` frames (the rewrite reads each as a separate file)."""
    rng = np.random.default_rng(0)
    v = rng.uniform(-1.0, 1.0, (vertices, 3))
    f = rng.integers(0, vertices, (2 * vertices, 3))
    one = folder / f"one.{fmt}"
    if fmt == "ply":
        from plyfile import PlyData, PlyElement

        vert = np.empty(vertices, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"),
                                         ("red", "u1"), ("green", "u1"), ("blue", "u1")])
        vert["x"], vert["y"], vert["z"] = v.T
        vert["red"] = vert["green"] = vert["blue"] = 200
        face = np.empty(len(f), dtype=[("vertex_indices", "i4", (3,))])
        face["vertex_indices"] = f
        PlyData([PlyElement.describe(vert, "vertex"),
                 PlyElement.describe(face, "face")]).write(str(one))
    else:
        with open(one, "w") as fh:
            np.savetxt(fh, v, fmt="v %.6f %.6f %.6f")
            np.savetxt(fh, f + 1, fmt="f %d %d %d")
    src = folder / "src"
    src.mkdir()
    paths = []
    for k in range(n):
        p = src / f"frame_{k:05d}.{fmt}"
        os.link(one, p)
        paths.append(p)
    return paths


def jobs_into(paths: list[Path], out: Path) -> list[FrameJob]:
    out.mkdir()
    return [FrameJob(src=p, dst=out / p.name, offset=(0.125, -0.5, 2.0)) for p in paths]


def timed(fn) -> float:  # noqa: ANN001
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--vertices", type=int, default=200_000)
    ap.add_argument("--format", choices=["ply", "obj"], default="ply")
    ap.add_argument("--tasks", type=int, default=200, help="no-op tasks for the overhead")
    ap.add_argument("--fs-mbps", type=float, default=1000.0,
                    help="shared filesystem bandwidth assumed for the table (MB/s)")
    ap.add_argument("--workers-per-machine", type=int, default=16)
    args = ap.parse_args()

    import distributed

    with tempfile.TemporaryDirectory(prefix="kinesync-cluster-bench-") as tmp:
        root = Path(tmp)
        paths = make_frames(root, args.frames, args.vertices, args.format)
        size = paths[0].stat().st_size
        print(f"{args.frames} {args.format.upper()} frames of {args.vertices} vertices, "
              f"{size / 1e6:.1f} MB each; this machine: {os.cpu_count()} cores")
        run_jobs(jobs_into(paths[:2], root / "warm"), Run(jobs=1))  # page cache, imports
        t_local = timed(lambda: run_jobs(jobs_into(paths, root / "local"), Run(jobs=1)))
        fps_local = args.frames / t_local
        rows = [("local (this process)", 1, fps_local)]
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", scheduler_port=0,
                                      dashboard_address="127.0.0.1:0",
                                      silence_logs=40) as lc, \
                distributed.Client(lc, set_as_default=False) as client:
            for w in (1, 2):
                lc.scale(w)
                client.wait_for_workers(w, timeout=120)
                cluster.run_frame_jobs(client, jobs_into(paths[:w * 2], root / f"w{w}"))
                t = timed(lambda w=w: cluster.run_frame_jobs(
                    client, jobs_into(paths, root / f"c{w}")))
                rows.append((f"cluster x{w} workers", w, args.frames / t))
            n = args.tasks
            t_tasks = timed(lambda: cluster.map_frames(client, abs, range(n), batch=1))
        per_task_ms = 1000 * t_tasks / n
        print(f"\n{'run':24s} {'workers':>7s} {'frames/s':>9s} {'MB/s':>7s} {'vs local':>8s}")
        for name, w, fps in rows:
            print(f"{name:24s} {w:7d} {fps:9.1f} {fps * size / 1e6:7.0f} "
                  f"{fps / fps_local:8.2f}")
        fps1 = rows[1][2]
        eff = rows[2][2] / (2 * fps1)
        batch = cluster.batch_size(args.frames, 2)
        print(f"\ntask overhead: {per_task_ms:.1f} ms per task ({n} no-op tasks on 2 workers);"
              f" a batch of {batch} frames takes {1000 * batch / fps1:.0f} ms, so the "
              f"overhead is {100 * per_task_ms / (1000 * batch / fps1):.1f} % of a task")
        print(f"2-worker efficiency on this machine: {eff:.2f} (2 cores shared with others)")
        cap = args.fs_mbps * 1e6 / (2 * size)  # each frame read once, written once
        wpm = args.workers_per_machine
        print(f"\nmodel: N machines x {wpm} workers x {fps1:.1f} frames/s, capped by a "
              f"{args.fs_mbps:.0f} MB/s shared filesystem ({cap:.0f} frames/s)")
        print(f"{'machines':>8s} {'frames/s':>9s} {'bound':>12s}")
        for machines in (1, 2, 4, 8, 16, 32):
            cpu = machines * wpm * fps1
            print(f"{machines:8d} {min(cpu, cap):9.0f} "
                  f"{'filesystem' if cap < cpu else 'CPU':>12s}")
        knee = cap / (wpm * fps1)
        print(f"scaling stops at about {math.ceil(knee)} machine(s) "
              f"({knee * wpm:.0f} workers)")


if __name__ == "__main__":
    main()
