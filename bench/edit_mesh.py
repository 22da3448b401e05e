"""Benchmark: ``kinesync edit`` of a two-performer 3D-video scene against ``cp -r``.

Generates (under ``--tmp``, default /tmp) two OBJ sequences of ``--frames`` frames of about
``--vertices`` vertices (the perturbed sphere of ``bench/mesh_rewrite.py``, ~7 MB a frame,
walking along a line), a scene with two mesh-only performers, and then measures in the
same run, ``--repeat`` times each, alternating:

- ``cp -r`` of the two sequence folders (the I/O floor: the same bytes read and written);
- ``kinesync edit scene.toml --out ... --no-report`` (a fresh process: imports, root tracks
  of both sequences, the solve, every frame rewritten losslessly);
- the root-track read alone (``read_track`` of one sequence, in this process, all cores)
  and per core (one thread);

and prints the medians and the ratios edit / copy. Before each timed command the page
cache's dirty pages are written back (``sync``, not timed; ``--no-sync`` leaves them): else
the writeback of the last run's 650 MB lands in the next run, whichever command that is.
Then the machine is left alone for ``--settle`` seconds (3 by default, not timed): on this
project's virtual machines the aftermath of deleting the last command's 650 MB (most likely
the kernel reporting the freed memory to the hypervisor, which virtio_balloon does about two
seconds after a free) landed in the next command in some hours, and then only in the edit,
the command that follows a deletion at once: its system
time went from 0.5-0.6 s to 2.5-3 s, spent in the kernel copying its output into the page
cache, while ``cp -r`` stayed at 0.19-0.20 s (the edit at 12-15x, and 8.9x with the pause,
in the same quarter of an hour). ``--settle 0`` measures without the pause. In other hours
every command that writes into freshly freed memory is slowed, ``cp -r`` as well (0.19 s one
run, 1.8-4 s the next, all of it system time): the medians then mean little, and the line of
the fastest runs (noise only adds time) says more, and a warning says when cp -r varied by
half or the edit's system time passed 1 s.
Everything is deleted at the end.

    python bench/edit_mesh.py                 # 2 x 48 frames x 100k vertices (~650 MB of OBJ)
    python bench/edit_mesh.py --frames 8 --vertices 20000 --repeat 1
    python bench/edit_mesh.py --no-turn       # B only translated (orient = false)
    python bench/edit_mesh.py --format splat  # 3D Gaussian splat PLYs of the OBJ frames' size
    python bench/edit_mesh.py --against ../old/src   # also another checkout's edit, alternating
    python bench/edit_mesh.py --timeline      # then one edit's phases (bench/edit_timeline.py)
    python bench/edit_mesh.py --to-disk       # each command timed until its bytes are on disk

``--format splat`` makes each frame a 3D Gaussian splat PLY (the 3DGS layout, SH degree 3,
248 bytes a splat) of the OBJ frame's size, about 28 000 Gaussians on the same sphere: the
same bytes to copy, and a turn of B rewrites each Gaussian's rot and SH as well.

``--against SRC`` runs the same edit with ``PYTHONPATH=SRC`` (another checkout's ``src/``)
after each edit of this one, and prints its median and the ratio new / old: the machine's
speed drifts, so code is compared within the same minutes. Both trees are compiled to
bytecode first (else the one without it compiles every module on every run).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

import against  # noqa: E402
from kinesync.tools.scene_file import Performer, relations_at, write_scene  # noqa: E402
from mesh_rewrite import sphere  # noqa: E402


def write_scene_file(path: Path, keyframes: list[int], turn: bool, suffix: str = "obj") -> Path:
    """Two mesh-only performers A and B (25 fps, metres) 1.5 m then 1.2 m apart; with
    ``turn`` false B is only translated (orient = false)."""
    return write_scene(
        path, [Performer(name=n, mesh=f"{n}/frame_%05d.{suffix}", fps=25, units="m",
                         keyframes=keyframes) for n in "AB"],
        relations_at([[1.5, 0.0, 0.0], [1.2, 0.0, 0.3]]), output_fps=25,
        placement=None if turn else {"orient": False})


def generate(folder: Path, name: str, frames: int, n_vertices: int, x0: float,
             splat: bool = False) -> list[Path]:
    """A sphere walking along x, one OBJ per frame (8 distinct vertex blocks reused), or
    (``splat``) one 3D Gaussian splat PLY of the OBJ frame's size per frame."""
    base, faces = sphere(n_vertices)
    face_text = (("f %d %d %d\n" * len(faces)) % tuple((faces + 1).ravel().tolist())).encode()
    d = folder / name
    d.mkdir(parents=True)
    blocks = []
    for k in range(min(frames, 8)):
        wobble = 1.0 + 0.05 * np.sin(5 * base[:, 1] + 0.7 * k)
        blocks.append(base * wobble[:, None])
    if splat:
        from kinesync.tools.splat import splats_of_mesh, write_splat_ply

        obj_bytes = 26 * len(base) + len(face_text)   # "v %.6f %.6f %.6f\n" about 26 bytes
        n = max(1, obj_bytes // 248)
        rows = [splats_of_mesh(b, faces, None, n, seed=k, floaters=0)
                for k, b in enumerate(blocks)]
        out = []
        for i in range(frames):
            r = rows[i % len(rows)].copy()
            r["x"] += x0 + 0.03 * i
            out.append(write_splat_ply(d / f"frame_{i:05d}.ply", r))
        return out
    out = []
    for i in range(frames):
        b = blocks[i % len(blocks)] + [x0 + 0.03 * i, 0.0, 0.0]
        vtext = (("v %.6f %.6f %.6f\n" * len(b)) % tuple(b.ravel().tolist())).encode()
        p = d / f"frame_{i:05d}.obj"
        p.write_bytes(b"# bench\no sphere\n" + vtext + b"usemtl skin\n" + face_text)
        out.append(p)
    return out


CPU: list[float] = []  # CPU seconds (user + system) of the last timed call's children
SYS: list[float] = []  # of which system time (the kernel's copies: where the noise lands)


SYNC = True  # write back dirty pages before each timed command (not timed)


SETTLE = 3.0  # seconds of quiet before each timed command (not timed)
TO_DISK = False  # time the command's bytes to disk too (a sync inside the timing)


def _frames_mb(out: Path) -> float:
    """MB of the mesh frames a result folder holds (its performers' folders)."""
    return sum(p.stat().st_size for p in out.glob("*/*.[op][bl][jy]")) / 1e6


def timed(fn) -> float:
    if SYNC:
        os.sync()
    time.sleep(SETTLE)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    fn()
    if TO_DISK:
        os.sync()
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    SYS.append(after.ru_stime - before.ru_stime)
    return wall


def main(argv: list[str] | None = None) -> int:
    # imported here: bench/studio_compose.py imports this module for its scenes, on any tree
    from kinesync.meshjobs import read_track
    from kinesync.run import Run

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tmp", default="/tmp")
    ap.add_argument("--no-sync", action="store_true",
                    help="do not write back dirty pages before each timed command")
    ap.add_argument("--against", default=None, metavar="SRC", help=against.HELP)
    ap.add_argument("--no-turn", action="store_true",
                    help="[placement] orient = false: B is only translated (no turn path)")
    ap.add_argument("--format", choices=("obj", "splat"), default="obj",
                    help="the frames: OBJ meshes, or 3D Gaussian splat PLYs of their size")
    ap.add_argument("--timeline", action="store_true",
                    help="after the runs, one edit's phases (bench/edit_timeline.py)")
    ap.add_argument("--to-disk", action="store_true",
                    help="time each command until its bytes are on disk (a sync inside the "
                         "timing): the size of what it writes counts")
    ap.add_argument("--settle", type=float, default=3.0, metavar="SECONDS",
                    help="quiet time before each timed command (default 3; 0: none)")
    args = ap.parse_args(argv)
    global SYNC, SETTLE, TO_DISK
    SYNC = not args.no_sync
    SETTLE = max(0.0, args.settle)
    TO_DISK = args.to_disk
    root = Path(tempfile.mkdtemp(prefix="kinesync_edit_bench_", dir=args.tmp))
    exe = shutil.which("kinesync") or str(Path(sys.executable).with_name("kinesync"))
    try:
        splat = args.format == "splat"
        pa = generate(root / "in", "A", args.frames, args.vertices, -2.0, splat)
        pb = generate(root / "in", "B", args.frames, args.vertices, 1.0, splat)
        last = args.frames - 1
        ka = [0, last // 2, last]
        write_scene_file(root / "in" / "scene.toml", ka, turn=not args.no_turn,
                         suffix="ply" if splat else "obj")
        mb = sum(p.stat().st_size for p in pa + pb) / 1e6
        print(f"{2 * args.frames} frames, {mb:.0f} MB, cores: {os.cpu_count()}, folder {root}, "
              + ("no sync" if args.no_sync else "sync before each timed command")
              + f", {SETTLE:g} s settle; {against.kernels_line(exe)}")
        subprocess.run(["cp", "-r", str(root / "in"), str(root / "warm")], check=True)
        shutil.rmtree(root / "warm")
        t_cp, t_edit, t_track, t_track1, t_old = [], [], [], [], []
        old_env = against.prepare(args.against)
        c_cp, c_edit, s_cp, s_edit = [], [], [], []
        out_mb: list[float] = []
        old_mb: list[float] = []
        for _ in range(args.repeat):
            dst = root / "copy"
            dst.mkdir()
            t_cp.append(timed(lambda dst=dst: subprocess.run(
                ["cp", "-r", str(root / "in" / "A"), str(root / "in" / "B"), str(dst)],
                check=True)))
            c_cp.append(CPU[-1])
            s_cp.append(SYS[-1])
            shutil.rmtree(dst)
            out = root / "out"
            t_edit.append(timed(lambda out=out: subprocess.run(
                [exe, "edit", str(root / "in" / "scene.toml"), "--out", str(out), "--force",
                 "--no-report"], check=True, stdout=subprocess.DEVNULL)))
            c_edit.append(CPU[-1])
            s_edit.append(SYS[-1])
            out_mb.append(_frames_mb(out))
            shutil.rmtree(out)
            if args.against:
                t_old.append(timed(lambda out=out: subprocess.run(
                    [exe, "edit", str(root / "in" / "scene.toml"), "--out", str(out),
                     "--no-report"], check=True, stdout=subprocess.DEVNULL, env=old_env)))
                old_mb.append(_frames_mb(out))
                shutil.rmtree(out)
            t_track.append(timed(lambda: read_track(pa)))
            t_track1.append(timed(lambda: read_track(pa, run=Run(jobs=1))))
        med = statistics.median
        mb_a = sum(p.stat().st_size for p in pa) / 1e6
        print(("to disk (a sync inside each timing): " if TO_DISK else "")
              + f"the edit's rewritten frames {out_mb[0]:.0f} MB (inputs {mb:.0f} MB)"
              + (f", the --against edit's {old_mb[0]:.0f} MB" if old_mb else ""))
        print(f"cp -r                 {med(t_cp):6.2f} s   {mb / med(t_cp):6.0f} MB/s")
        print(f"kinesync edit         {med(t_edit):6.2f} s   {mb / med(t_edit):6.0f} MB/s   "
              f"= {med(t_edit) / med(t_cp):.1f} x cp -r   (runs: "
              + ", ".join(f"{e / c:.1f}x" for e, c in zip(t_edit, t_cp, strict=True)) + ")")
        if t_old:
            print(f"--against edit        {med(t_old):6.2f} s   = {med(t_old) / med(t_cp):.1f} x "
                  f"cp -r; this one / that one = {med(t_edit) / med(t_old):.2f}   (runs: "
                  + ", ".join(f"{o:.2f}" for o in t_old) + " s)")
        # noise on these machines only adds time (see --settle): the fastest runs of each
        # are the other robust figure
        print(f"fastest runs: cp -r {min(t_cp):.2f} s, edit {min(t_edit):.2f} s "
              f"= {min(t_edit) / min(t_cp):.1f} x cp -r")
        print(f"CPU time: cp -r {med(c_cp):.2f} s (system {med(s_cp):.2f}), edit "
              f"{med(c_edit):.2f} s (system {med(s_edit):.2f}) "
              f"(= {med(c_edit) / med(c_cp):.1f} x; wall time on a busy machine inflates)")
        if max(t_cp) > 1.5 * min(t_cp) or med(s_edit) > 1.0:
            print("warning: the machine's memory was disturbed in this run (cp -r took "
                  f"{min(t_cp):.2f}-{max(t_cp):.2f} s; the edit's system time, 0.5-0.6 s when "
                  f"quiet, {min(s_edit):.2f}-{max(s_edit):.2f} s): the ratios say little, "
                  "run again later")
        print(f"read_track, all cores {med(t_track):6.2f} s   {mb_a / med(t_track):6.0f} MB/s")
        print(f"read_track, 1 thread  {med(t_track1):6.2f} s   {mb_a / med(t_track1):6.0f} MB/s "
              "per core")
        if args.timeline:
            time.sleep(SETTLE)
            subprocess.run([sys.executable, str(ROOT / "bench" / "edit_timeline.py"),
                            str(root / "in" / "scene.toml"), "--out", str(root / "out")],
                           check=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
