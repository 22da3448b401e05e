"""Benchmark of step 6 ("Apply to the 3D video"): rewriting a mesh sequence frame by frame.

Generates (in a temporary folder) a sequence of ``--frames`` meshes of about ``--vertices``
vertices each (a perturbed UV sphere with ~2V triangles and per-vertex colours), as binary
PLY and as OBJ, then measures in the same run, for each format:

- ``copy``: ``shutil.copy`` of every frame, one after another (the I/O floor);
- ``copy xN``: the same copies from N threads (what parallel I/O alone reaches);
- ``run_jobs``: the lossless translate of every frame with all cores (kinesync's default
  thread pool);
- ``read_track``: vertex-only reading of the sequence (centroid/bbox per frame), all cores;

``--formats splat`` times the same on 3D Gaussian splat PLYs of the binary PLY mesh's frame
size (SH degree 3), translated and turned (a turn rewrites each Gaussian's rot and SH);

and prints throughput in MB/s (source bytes per second) and the ratio to copy. For OBJ it
also times one frame's stages in-process in CPU time (read, compiled translate, write) and
the vertex-only read per core. The page cache is warmed first, so copy speed is a
memory-bandwidth figure, not a disk one.

    python bench/mesh_rewrite.py                      # 300 frames x 100k vertices
    python bench/mesh_rewrite.py --frames 40 --vertices 20000 --formats ply
    python bench/mesh_rewrite.py --micro              # the OBJ number kernels, one frame
    python bench/mesh_rewrite.py --micro --src ../other-checkout/src   # the same, another checkout

``--micro`` times the OBJ number kernels on one frame of ``--vertices`` vertices written as
``v %.6f %.6f %.6f`` plus ~2V ``f a b c`` lines (the frames of ``bench/edit_mesh.py``), one
thread, best CPU time of ``--repeat`` (at least 5) interleaved runs: a memory copy and a
numba newline scan of the buffer (baselines of the same run), SHA-256 and BLAKE3 of the
frame (the provenance hash), the vertex read, the fused track statistics, the plain and the
turned translate, each also on the vertex lines alone (what an edit parses and rewrites:
the rest of a frame is scanned once by the track read and copied by the kernel), and the
viewer's whole-mesh read; milliseconds, MB/s and the ratio to the newline scan. Then the
shortest repr (``float_text.shortest_texts``) of 300 000 values, in ns a value.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_SRC = Path(__file__).resolve().parents[1] / "src"
if "--src" in sys.argv:  # time another checkout's kernels (before/after in one session)
    _SRC = Path(sys.argv[sys.argv.index("--src") + 1]).resolve()
sys.path.insert(0, str(_SRC))

from kinesync.io import obj as obj_mod  # noqa: E402

DISTINCT = 8  # distinct vertex blocks written in rotation (keeps generation fast)


def sphere(n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """UV-sphere grid of about n_vertices vertices (rows x cols) and its triangles."""
    cols = max(8, int(round(np.sqrt(2 * n_vertices))))
    rows = max(4, n_vertices // cols)
    th = np.linspace(0.05, np.pi - 0.05, rows)
    ph = np.linspace(0, 2 * np.pi, cols, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.cos(t) + 1.0, np.sin(t) * np.sin(p)], -1)
    v = v.reshape(-1, 3) * 0.9
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1], np.roll(idx, -1, axis=1)[:-1]
    c, d = idx[1:], np.roll(idx, -1, axis=1)[1:]
    f = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    )
    return v, f


def generate(
    folder: Path, frames: int, n_vertices: int, formats: list[str]
) -> dict[str, list[Path]]:
    base, faces = sphere(n_vertices)
    rng = np.random.default_rng(0)
    colors = rng.integers(0, 256, size=(len(base), 3), dtype=np.uint8)
    blocks = []
    for k in range(min(frames, DISTINCT)):
        wobble = 1.0 + 0.05 * np.sin(5 * base[:, 1] + 0.7 * k)
        blocks.append(base * wobble[:, None] + [0.01 * k, 0.0, 0.0])
    out: dict[str, list[Path]] = {}
    if "ply" in formats:
        d = folder / "ply"
        d.mkdir()
        head = (
            "ply\nformat binary_little_endian 1.0\ncomment kinesync bench\n"
            f"element vertex {len(base)}\nproperty float x\nproperty float y\nproperty float z\n"
            "property uchar red\nproperty uchar green\nproperty uchar blue\n"
            f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
        ).encode()
        fd = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        fd["n"], fd["i"] = 3, faces
        face_bytes = fd.tobytes()
        vbytes = []
        for b in blocks:
            vd = np.empty(len(b), dtype=[("p", "<f4", (3,)), ("c", "u1", (3,))])
            vd["p"], vd["c"] = b, colors
            vbytes.append(vd.tobytes())
        out["ply"] = []
        for i in range(frames):
            p = d / f"frame_{i:05d}.ply"
            p.write_bytes(head + vbytes[i % len(vbytes)] + face_bytes)
            out["ply"].append(p)
    if "splat" in formats:
        # 3D Gaussian splats (the 3DGS layout, SH degree 3: 248 bytes a splat) in frames of
        # the binary PLY mesh's size: the same bytes per frame, about V / 6 splats
        from kinesync.tools.splat import splats_of_mesh, write_splat_ply

        mesh_bytes = 15 * len(base) + 13 * len(faces)
        n = max(1, mesh_bytes // 248)
        d = folder / "splat"
        d.mkdir()
        rows = [splats_of_mesh(b, faces, colors, n, seed=k, floaters=0)
                for k, b in enumerate(blocks)]
        out["splat"] = [write_splat_ply(d / f"frame_{i:05d}.ply", rows[i % len(rows)])
                        for i in range(frames)]
    if "obj" in formats:
        d = folder / "obj"
        d.mkdir()
        face_text = (("f %d %d %d\n" * len(faces)) % tuple((faces + 1).ravel().tolist())).encode()
        col = colors / 255.0
        vtext = []
        for b in blocks:
            rows = np.concatenate([b, col], axis=1).ravel().tolist()
            vtext.append((("v %.6f %.6f %.6f %.4f %.4f %.4f\n" * len(b)) % tuple(rows)).encode())
        head = b"# kinesync bench\nmtllib none.mtl\no sphere\n"
        out["obj"] = []
        for i in range(frames):
            p = d / f"frame_{i:05d}.obj"
            p.write_bytes(head + vtext[i % len(vtext)] + b"usemtl skin\n" + face_text)
            out["obj"].append(p)
    return out


def total_mb(paths: list[Path]) -> float:
    return sum(p.stat().st_size for p in paths) / 1e6


def warm(paths: list[Path]) -> None:
    for p in paths:
        with open(p, "rb") as fh:
            while fh.read(1 << 24):
                pass


REPEAT = 2


def timed(fn, after=None) -> float:
    """Best wall time of REPEAT runs (``after`` cleans up between runs)."""
    best = float("inf")
    for _ in range(REPEAT):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
        if after:
            after()
    return best


def obj_stages(path: Path, o: np.ndarray) -> dict[str, float]:
    """CPU seconds per stage of one OBJ translate by ``o`` (ground plane: x, z), in-process
    (``time.process_time``: meaningful on a busy machine): read, the one-pass compiled
    translate (scan + exact sums + splice), write; and the vertex-only read of the track."""
    s: dict[str, float] = {}
    clock = time.process_time
    t = clock()
    data = path.read_bytes()
    s["read"] = clock() - t
    t = clock()
    out = obj_mod.translate_obj_bytes(data, path, tuple(o.tolist()))
    s["translate (kernel)"] = clock() - t
    t = clock()
    obj_mod._atomic_write(path.with_name("stage_test.obj"), out)
    s["write"] = clock() - t
    path.with_name("stage_test.obj").unlink()
    return s


def obj_frame(n_vertices: int) -> bytes:
    """One frame as ``bench/edit_mesh.py`` writes it: ``v %.6f %.6f %.6f`` and ``f a b c``."""
    base, faces = sphere(n_vertices)
    wobble = 1.0 + 0.05 * np.sin(5 * base[:, 1])
    b = base * wobble[:, None] + [-2.0, 0.0, 0.0]
    face_text = (("f %d %d %d\n" * len(faces)) % tuple((faces + 1).ravel().tolist())).encode()
    vtext = (("v %.6f %.6f %.6f\n" * len(b)) % tuple(b.ravel().tolist())).encode()
    return b"# bench\no sphere\n" + vtext + b"usemtl skin\n" + face_text


def micro(n_vertices: int, repeat: int, tmp: str | None) -> None:
    """Times of the OBJ number kernels on one frame, one thread (see the module docstring)."""
    import numba

    @numba.njit(cache=False, nogil=True)
    def newlines(buf):
        n = 0
        for i in range(buf.size):
            if buf[i] == 10:
                n += 1
        return n

    data = obj_frame(n_vertices)
    mb = len(data) / 1e6
    folder = Path(tempfile.mkdtemp(prefix="kinesync_micro_", dir=tmp))
    path = folder / "frame.obj"
    path.write_bytes(data)
    buf = np.frombuffer(data, np.uint8)
    cases = [
        ("memory copy", lambda: buf.copy()),
        ("newline scan (numba)", lambda: newlines(buf)),
        ("read file", lambda: path.read_bytes()),
        ("sha256 (hashlib)", lambda: hashlib.sha256(data).digest()),
    ]
    try:  # the frame hash of the provenance record
        import blake3

        cases.append(("blake3", lambda: blake3.blake3(data).digest()))
    except ImportError:
        pass
    cases += [
        ("read_obj_vertices", lambda: obj_mod.read_obj_vertices(path)),
    ]
    head = data  # the vertex lines: what an edit parses and rewrites
    if hasattr(obj_mod, "obj_track_stats"):
        cases.append(("obj_track_stats", lambda: obj_mod.obj_track_stats(path)))
        head = data[:obj_mod.obj_track_stats(path).vertex_end]
        cases.append(("  its vertex lines", lambda: obj_mod.obj_track_stats(path, head)))
    cases += [
        ("translate (0.1, 0, 0.25)",
         lambda: obj_mod.translate_obj_bytes(data, path, (0.1, 0.0, 0.25))),
        ("  its vertex lines", lambda: obj_mod.translate_obj_bytes(head, path, (0.1, 0.0, 0.25))),
        ("translate 17-digit offset",
         lambda: obj_mod.translate_obj_bytes(data, path, (0.123456789012345, 0.0, -0.3))),
        ("turned 0.3 + (0.1, 0, 0.25)",
         lambda: obj_mod.translate_obj_bytes(data, path, (0.1, 0.0, 0.25), 0.3, 1)),
        ("  its vertex lines",
         lambda: obj_mod.translate_obj_bytes(head, path, (0.1, 0.0, 0.25), 0.3, 1)),
        ("read_obj_mesh (the viewer's)", lambda: obj_mod.read_obj_mesh(path)),
    ]
    print(f"micro: one OBJ frame, {n_vertices} vertices, {mb:.1f} MB, src {_SRC}")
    try:
        for _, fn in cases:
            fn()  # compile / load the cache
        best: list[float] = [float("inf")] * len(cases)
        clock = time.process_time  # CPU time: steadier than wall time on a shared machine
        for _ in range(repeat):  # interleaved, so a busy moment hits every case alike
            for k, (_, fn) in enumerate(cases):
                t = clock()
                fn()
                best[k] = min(best[k], clock() - t)
        scan = best[1]  # the newline scan
        for (label, _), t in zip(cases, best, strict=True):
            size = len(head) / 1e6 if label == "  its vertex lines" else mb
            print(f"  {label:30s} {t * 1e3:7.1f} ms  {size / t:7.0f} MB/s  {t / scan:6.2f} x scan")
        from kinesync.io.float_text import shortest_texts

        values = np.random.default_rng(1).standard_normal(300_000) * 2.0
        shortest_texts(values[:10])
        t_best = float("inf")
        for _ in range(repeat):
            t = clock()
            shortest_texts(values)
            t_best = min(t_best, clock() - t)
        print(f"  shortest repr of 300 000 float64: {t_best / values.size * 1e9:.1f} ns a value")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    # imported here: bench/edit_mesh.py and bench/studio_compose.py import this module for
    # its frames (sphere), on any tree
    from kinesync.meshjobs import FrameJob, read_track, run_jobs
    from kinesync.run import Run

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--jobs", type=int, default=None, help="workers (default: all cores)")
    ap.add_argument("--formats", default="ply,obj")
    ap.add_argument("--tmp", default=None, help="folder for the temporary files")
    ap.add_argument("--repeat", type=int, default=2, help="runs per measurement (best is kept)")
    ap.add_argument("--micro", action="store_true", help="time the OBJ kernels on one frame")
    ap.add_argument("--src", default=None, help="the src/ folder of kinesync to time")
    args = ap.parse_args(argv)
    if args.micro:
        micro(args.vertices, max(args.repeat, 5), args.tmp)
        return 0
    global REPEAT
    REPEAT = max(1, args.repeat)
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    jobs = args.jobs or os.cpu_count() or 1
    root = Path(tempfile.mkdtemp(prefix="kinesync_bench_", dir=args.tmp))
    print(
        f"cores: {os.cpu_count()}, workers: {jobs}, frames: {args.frames}, "
        f"vertices/frame: ~{args.vertices}, folder: {root}"
    )
    try:
        t = time.perf_counter()
        seqs = generate(root, args.frames, args.vertices, formats)
        print(f"generated in {time.perf_counter() - t:.1f} s")
        rng = np.random.default_rng(1)
        summary = []
        for fmt in formats:
            paths = seqs[fmt]
            mb = total_mb(paths)
            warm(paths)
            cdir = root / f"copy_{fmt}"
            cdir.mkdir()

            def fresh(d: Path = cdir) -> None:
                shutil.rmtree(d)
                d.mkdir()

            t_copy = timed(
                lambda paths=paths, cdir=cdir: [shutil.copy(p, cdir) for p in paths], fresh
            )

            def pcopy(paths=paths, cdir=cdir) -> None:
                with cf.ThreadPoolExecutor(jobs) as ex:
                    list(ex.map(lambda q: shutil.copy(q, cdir), paths))

            t_pcopy = timed(pcopy, fresh)
            offs = rng.normal(scale=0.5, size=(len(paths), 3))
            offs[:, 1] = 0.0  # ground-plane displacements: the up axis never moves
            fjobs = [
                FrameJob(p, cdir / p.name, tuple(o))
                for p, o in zip(paths, offs.tolist(), strict=True)
            ]
            t_jobs = timed(lambda fjobs=fjobs: run_jobs(fjobs, Run(jobs=jobs)), fresh)
            t_turn = None
            if fmt == "splat":  # turned too: each Gaussian's rot and SH turn with it
                tjobs = [FrameJob(j.src, j.dst, j.offset, yaw=0.26) for j in fjobs]
                t_turn = timed(lambda tjobs=tjobs: run_jobs(tjobs, Run(jobs=jobs)), fresh)
            shutil.rmtree(cdir)
            t_track = timed(lambda paths=paths: read_track(paths, run=Run(jobs=jobs)))
            per_frame = mb / len(paths)
            print(f"\n{fmt.upper()}: {len(paths)} frames, {mb:.0f} MB ({per_frame:.1f} MB/frame)")
            print(f"  copy (sequential)     {t_copy:7.2f} s  {mb / t_copy:8.0f} MB/s")
            print(f"  copy ({jobs} threads)     {t_pcopy:7.2f} s  {mb / t_pcopy:8.0f} MB/s")
            print(
                f"  run_jobs ({jobs} workers) {t_jobs:7.2f} s  {mb / t_jobs:8.0f} MB/s  "
                f"= {t_copy / t_jobs:.2f} x sequential copy, {t_pcopy / t_jobs:.2f} x threaded copy"
            )
            if t_turn is not None:
                print(f"  run_jobs, turned      {t_turn:7.2f} s  {mb / t_turn:8.0f} MB/s  "
                      f"= {t_copy / t_turn:.2f} x sequential copy, "
                      f"{t_pcopy / t_turn:.2f} x threaded copy")
            print(
                f"  read_track            {t_track:7.2f} s  {mb / t_track:8.0f} MB/s  "
                f"({1e3 * t_track / len(paths):.1f} ms/frame)"
            )
            summary.append((fmt, mb / t_jobs, t_copy / t_jobs))
            if fmt == "obj":
                obj_mod.translate_obj_bytes(paths[0].read_bytes(), paths[0], (0.5, 0.0, 0.5))
                for label, o in (("offset as in run_jobs (17-digit floats)", offs[0]),
                                 ("offset rounded to 1e-6", np.round(offs[0], 6))):
                    st = min((obj_stages(paths[0], o) for _ in range(3)),
                             key=lambda d: sum(d.values()))
                    tot = sum(st.values())
                    print(f"  one frame in-process, {label}: {tot * 1e3:.0f} ms CPU "
                          f"({per_frame / tot:.0f} MB/s per core)")
                    for k, v in sorted(st.items(), key=lambda kv: -kv[1]):
                        print(f"    {k:26s} {v * 1e3:7.1f} ms  {100 * v / tot:5.1f} %")
                clock = time.process_time
                t = clock()
                for _ in range(3):
                    obj_mod.read_obj_vertices(paths[0])
                t_read = (clock() - t) / 3
                print(f"  root-track read of one frame: {t_read * 1e3:.0f} ms CPU "
                      f"({per_frame / t_read:.0f} MB/s per core)")
            if fmt == "ply":
                bound = "I/O (copy)" if t_jobs < 2.0 * t_copy else "CPU"
                print(f"  PLY limited by: {bound}")
        print(
            "\nsummary: " + ", ".join(f"{f}: {r:.0f} MB/s ({x:.2f} x copy)" for f, r, x in summary)
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
