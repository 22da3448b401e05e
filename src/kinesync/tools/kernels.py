"""kinesync's file kernels in numba's cache: how warm it is (``kinesync kernels``), and
compiling every kernel into it ahead of the first command (``kinesync kernels --build``).
The kernels and their cache folder are ``kinesync.io.kernel``.

The build:

1. runs :func:`workload` in two processes at once (its parts ``obj`` and ``rest``): tiny
   inputs through the codecs' public functions (OBJ, PLY, BVH, number text), the calls the
   commands make, so every kernel compiles into the cache in the argument types the
   commands call it with (about a minute on two cores with an empty cache);
2. runs the whole workload again in a fresh process, which must load every kernel it calls
   from the cache (numba's ``stats``: no cache miss): numba honours the folder and the
   cache holds every kernel the workload calls;
3. writes :data:`kinesync.io.kernel.WARM_RECORD` there (the kernels and their signatures),
   which ``kinesync kernels`` reads, and removes the folders of other kernel sources beside
   it that no process has written to for a day.

The workload imports the codecs (``kinesync.io``) and the capsule kernels of the clearance
measure (``kinesync.method.capsules``), never the pipeline.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.errors import KinesyncError
from kinesync.io import kernel

__all__ = ["PARTS", "BuildError", "build", "status", "warm", "workload"]

#: the workload's parts, each run by a process of its own while the cache fills
PARTS = ("obj", "rest")

#: a tiny OBJ with what the fast paths meet: mtllib, groups, normals, UVs, faces
_OBJ = (
    "# warm\nmtllib none.mtl\no body\n"
    "v 0.125 1.5 -2.25\nv 1.0 2.0 3.0\nv -0.5 0.25 1e-3\nv 2 3 4\n"
    "vn 0 1 0\nvn 0.6 0.8 0\nvt 0.5 0.5\n"
    "usemtl skin\nf 1/1/1 2/1/2 3/1/1\nf 1 3 4 2\n"
)
#: a tiny BVH: a root with its position channels after its rotations, two joints of
#: other rotation orders, an end site
_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition
\tJOINT Chest
\t{
\t\tOFFSET 0 5.5 0.25
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 4 0
\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 2 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 4
Frame Time: 0.0083333
10 -5 90 1.5 90.25 -3 0 0 0 1 2 3
12 -4 91 1.75 90.5 -2.5 5 0 -2.5 1.5 2 3.25
14 -3 93 2.0 90.75 -2 10 1e-3 -5 2 2 3.5
16 -2 95 2.25 91.0 -1.5 15 0.5 -7.5 2.5 2 3.75
"""


class BuildError(KinesyncError, RuntimeError):
    """The kernels did not compile into the cache, or a fresh process did not load them
    from it: a message for the user."""


def _workload_obj(tmp: Path) -> None:
    """OBJ: the root track's statistics (fast and general paths), translate and turn with
    and without the track's tail, the whole-mesh and vertex reads."""
    from kinesync.errors import InputError
    from kinesync.io.files import Tail, read_bytes_stat
    from kinesync.io.mesh import read_mesh, read_vertices, translate_frame
    from kinesync.io.obj import obj_track_stats, read_obj_vertices

    frames = []
    for i, text in enumerate((_OBJ, _OBJ.replace("\n", "\r\n"),
                              _OBJ.replace("1e-3", "0.001").replace("vn", "# vn"))):
        p = tmp / f"f_{i}.obj"
        p.write_bytes(text.encode())
        frames.append(p)
    tails = []
    for p in frames:  # as the root track reads a frame (kinesync.io.meshseq)
        data, st = read_bytes_stat(p)
        s = obj_track_stats(p, data)
        assert st is not None
        tails.append(Tail(int(s.vertex_end), int(st.st_size), int(st.st_mtime_ns), s.mtllibs))
    bad = tmp / "nan.obj"  # the general path, which names the bad vertex
    bad.write_bytes(b"v 0 0 0\nv nan 1 2\nf 1 2 2\n")
    obj_track_stats(bad, bad.read_bytes())
    try:
        read_obj_vertices(bad)
    except InputError:
        pass
    for i, p in enumerate(frames):
        read_mesh(p)
        read_vertices(p)
        for yaw in (0.0, 0.3):
            for off in ((0.1, 0.0, 0.25), (0.1, -0.02, 0.25)):
                translate_frame(p, tmp / f"out_{i}_{yaw}_{off[1]}.obj", off, yaw, 1,
                                tail=tails[i])
                translate_frame(p, tmp / f"whole_{i}_{yaw}_{off[1]}.obj", off, yaw, 2)


def _workload_rest(tmp: Path) -> None:
    """PLY of each encoding, the OBJ writer, number formatting (the CSV and mesh writers'
    calls), and BVH read, forward kinematics and write (resampled, turned by one yaw or one
    per frame)."""
    from kinesync.io import decimal_text as dtext
    from kinesync.io import float_text
    from kinesync.io.bvh import read_bvh, write_bvh
    from kinesync.io.mesh import MeshData, read_mesh, read_vertices, translate_frame, write_mesh

    v = np.array([[0.125, 1.5, -2.25], [1.0, 2.0, 3.0], [-0.5, 0.25, 0.001]])
    mesh = MeshData(v, np.array([[0, 1, 2]], np.int32), np.full((3, 3), 0.5), None)
    write_mesh(tmp / "m.obj", mesh)  # read and rewritten in the obj part
    for enc in ("ply_ascii", "ply_binary_little_endian", "ply_binary_big_endian"):
        p = tmp / f"m_{enc}.ply"
        write_mesh(p, mesh, enc)
        read_vertices(p)
        read_mesh(p)
        for yaw in (0.0, 0.3):
            translate_frame(p, tmp / f"o_{enc}_{yaw}.ply", (0.1, -0.02, 0.25), yaw, 1)
    splat = _splat_ply(tmp / "s.ply")
    translate_frame(splat, tmp / "s_turned.ply", (0.1, 0.0, 0.25), 0.3, 1)  # 3DGS turn
    x = np.array([0.1, -2.5, 1e-7, 3.0e20, 123456.789])
    rows = np.stack([x, x])
    float_text.shortest_texts(x)
    float_text.fixed_texts(x, 6)
    float_text.fixed_rows(rows, 6)
    text, starts, lens = float_text.general_texts(rows, 9)  # as the CSV writer
    dtext.join_rows((text, starts, lens), 2, 5, seps=b"," * 4, eol=b"\r\n")
    dtext.join_rows(dtext.int_texts(np.arange(6).reshape(2, 3)), 2, 3, b"f ")
    dtext.float_texts(rows)
    src = tmp / "take.bvh"
    src.write_text(_BVH)
    take = read_bvh(src, metres_per_unit=0.01)
    frames = np.array([0.0, 0.5, 1.25, 3.0])
    root = np.zeros((4, 3))
    yaws: tuple[Any, ...] = (0.0, 0.4, np.array([0.0, 0.1, 0.2, 0.3]))
    for yaw in yaws:
        write_bvh(tmp / "out.bvh", take, source_frames=frames, root_m=root, yaw_rad=yaw,
                  up=1, fps=30.0)
        write_bvh(tmp / "int.bvh", take, source_frames=np.arange(4.0), root_m=root,
                  yaw_rad=yaw, up=1, fps=30.0)
    read_bvh(tmp / "out.bvh")
    _workload_capsules()


def _workload_capsules() -> None:
    """The clearance measure's kernels (``kinesync.method.capsules``) on two tiny bodies, in
    the types the measure and the path's pull call them with."""
    from kinesync.method import capsules

    m, nx, ny, nc = 3, 2, 3, 5
    rng = np.random.default_rng(0)
    xa, xb = rng.normal(size=(m, nx, 3)), rng.normal(size=(m, nx, 3))
    ya, yb = rng.normal(size=(m, ny, 3)), rng.normal(size=(m, ny, 3))
    xr, yr = np.full(nx, 0.1), np.full(ny, 0.1)
    xt, yt = np.array([True, False]), np.array([False, True, True])
    xc, yc = np.zeros(nx, dtype=np.intp), np.zeros(ny, dtype=np.intp)
    rows = np.array([0, 1, -1], dtype=np.intp)
    xj, yj = np.concatenate([xa, xb], axis=1), np.concatenate([ya, yb], axis=1)
    xe = (np.arange(nx, dtype=np.intp), np.arange(nx, 2 * nx, dtype=np.intp))
    ye = (np.arange(ny, dtype=np.intp), np.arange(ny, 2 * ny, dtype=np.intp))
    for parts in (True, False):
        capsules.pair_clearances(xj, rows, rows, np.full(m, 0.5), *xe, xr, xt, xc,
                                 yj, rows, rows, np.zeros(m), *ye, yr, yt, yc, parts,
                                 np.empty(m), np.empty(m),
                                 np.zeros((m if parts else 0, nc, nc)))
    capsules.pulled_pairs(xa, xb, xr, xt, ya, yb, yr, yt, np.zeros(m), np.full(m, np.inf),
                          np.full((m, 3), np.nan), np.full((m, 3), np.nan),
                          np.full(m, -1, dtype=np.intp), np.full(m, -1, dtype=np.intp))


def _splat_ply(path: Path, n: int = 4) -> Path:
    """A tiny binary 3D Gaussian splat PLY (the 3DGS layout, SH degree 3, unit rotations),
    written here so that the workload needs nothing beyond the codecs."""
    names = (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
             + [f"f_rest_{i}" for i in range(45)]
             + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
    rows = np.zeros(n, dtype=[(k, "<f4") for k in names])
    rows["x"] = np.arange(n) * 0.1
    rows["rot_0"] = 1.0
    rows["f_rest_0"] = 0.2
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    head += [f"property float {k}" for k in names] + ["end_header\n"]
    path.write_bytes("\n".join(head).encode("ascii") + rows.tobytes())
    return path


def workload(tmp: Path, part: str) -> None:
    """Push tiny inputs through the codec calls the commands make (``part``: ``obj`` or
    ``rest``), writing into the folder ``tmp``: every kernel compiles into the cache, in
    the argument types the commands use."""
    {"obj": _workload_obj, "rest": _workload_rest}[part](Path(tmp))


def _stats(parts: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Run ``parts`` of the workload in this process; per kernel it called from Python,
    its signatures and how many of them loaded from numba's cache or compiled."""
    with tempfile.TemporaryDirectory(prefix="kinesync_kernels_") as d:
        for part in parts:
            workload(Path(d), part)
    out = {}
    for name, disp in sorted(kernel.kernels().items()):
        hits, misses = disp.stats.cache_hits, disp.stats.cache_misses
        if hits or misses:
            out[name] = {"signatures": sorted(str(s) for s in disp.signatures),
                         "loaded": sum(hits.values()), "compiled": sum(misses.values()),
                         "cache": str(disp.stats.cache_path)}
    return out


def _run(parts: tuple[str, ...]) -> subprocess.Popen:
    """A fresh process that runs ``parts`` of the workload and prints :func:`_stats`."""
    return subprocess.Popen([sys.executable, "-m", "kinesync.tools.kernels", *parts],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen, what: str) -> dict[str, dict[str, Any]]:
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise BuildError(f"the kernels' {what} failed:\n{(out + err).strip()[-4000:]}")
    return dict(json.loads(out.strip().splitlines()[-1]))


def build(say: Callable[[str], None] = print) -> dict:
    """Compile every kernel the commands call into :data:`kinesync.io.kernel.CACHE_DIR`
    (quick where they are cached already), check that a fresh process loads them all from
    there, and write the record ``kinesync kernels`` reads. Returns the record; raises
    :class:`BuildError`. ``say`` gets a line per step."""
    t0 = time.perf_counter()
    say(f"compiling kinesync's kernels into {kernel.CACHE_DIR}")
    fill = [_run((part,)) for part in PARTS]
    compiled: dict[str, Any] = {}
    for part, proc in zip(PARTS, fill, strict=True):
        got = _result(proc, f"workload ({part})")
        n = sum(k["compiled"] for k in got.values())
        say(f"  {part}: {len(got)} kernels, {n} signatures compiled")
        compiled.update(got)
    t1 = time.perf_counter()
    check = _result(_run(PARTS), "check")
    missed = sorted(n for n, k in check.items() if k["compiled"])
    if missed:
        raise BuildError("a fresh process compiled these kernels again instead of loading "
                         f"them from {kernel.CACHE_DIR}: {', '.join(missed)}")
    elsewhere = sorted(n for n, k in check.items()
                       if not k["cache"].startswith(str(kernel.CACHE_DIR)))
    if elsewhere:
        raise BuildError(f"numba cached these kernels outside {kernel.CACHE_DIR}: "
                         f"{', '.join(elsewhere)}")
    import numba

    record: dict[str, Any] = {
        "digest": kernel.source_digest(), "numba": str(numba.__version__),
        "built": time.strftime("%Y-%m-%d %H:%M:%S"), "compile_s": round(t1 - t0, 1),
        "kernels": {n: k["signatures"] for n, k in check.items()},
        "files": cache_files()}
    tmp = kernel.WARM_RECORD.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, kernel.WARM_RECORD)
    removed = _remove_stale()
    n = sum(len(v) for v in record["kernels"].values())
    say(f"kinesync kernels compiled: {len(check)} kernels, {n} signatures, in "
        f"{time.perf_counter() - t0:.0f} s (compile {t1 - t0:.0f} s)"
        + (f"; removed {removed} stale cache folders" if removed else ""))
    return record


def _stale() -> list[Path]:
    """The cache folders of other kernel sources beside :data:`CACHE_DIR`."""
    here = kernel.CACHE_DIR
    return sorted(d for d in here.parent.glob("kernels-*") if d.is_dir() and d != here)


def _remove_stale(age_s: float = 86400.0) -> int:
    """Remove the folders of :func:`_stale` not written to for ``age_s`` (a process of
    other sources may still be using a newer one). Returns how many it removed."""
    now = time.time()
    removed = 0
    for d in _stale():
        try:
            if now - d.stat().st_mtime > age_s:
                shutil.rmtree(d)
                removed += 1
        except OSError:
            pass
    return removed


def _size(folder: Path) -> int:
    try:
        return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    except OSError:
        return 0


def cache_files(folder: Path | None = None) -> dict[str, str]:
    """Each file of numba's cache (its index ``.nbi`` and data ``.nbc`` files), by path
    relative to the cache folder: its BLAKE2b digest."""
    import hashlib

    root = kernel.CACHE_DIR if folder is None else folder
    out: dict[str, str] = {}
    for f in sorted(root.rglob("*")):
        if f.suffix in (".nbi", ".nbc") and f.is_file():
            try:
                out[f.relative_to(root).as_posix()] = hashlib.blake2b(
                    f.read_bytes(), digest_size=16).hexdigest()
            except OSError:
                out[f.relative_to(root).as_posix()] = ""
    return out


def _record() -> dict[str, Any] | None:
    """The build's record when it is well formed and every cache file it lists is still
    the one it wrote (a file changed, removed or overwritten: None, as numba would
    recompile those kernels); a damaged record is None too, never an error."""
    record = kernel.warm_record()
    if not isinstance(record, dict):
        return None
    files, kernels = record.get("files"), record.get("kernels")
    if not isinstance(files, dict) or not files or not isinstance(kernels, dict) or not all(
            isinstance(v, list) for v in kernels.values()):
        return None
    now = cache_files()
    if any(now.get(k) != v for k, v in files.items()):
        return None
    return record


def warm() -> bool:
    """Whether ``kinesync kernels --build`` filled the cache of these sources and every
    file it wrote there is as it wrote it."""
    return _record() is not None


def status() -> dict:
    """The kernels' cache: ``backend`` (:func:`kinesync.io.kernel.backend`), ``folder``,
    ``warm``, ``bytes``, ``stale`` (folders of other sources beside it), and from the
    record of the build, ``built``, ``numba``, ``compile_s`` and ``kernels`` (name: its
    signatures)."""
    record = _record() or {}
    out: dict[str, Any] = {"backend": kernel.backend(warm=bool(record)),
                           "folder": str(kernel.CACHE_DIR),
                           "warm": bool(record), "bytes": _size(kernel.CACHE_DIR),
                           "stale": [str(d) for d in _stale()]}
    for key in ("built", "numba", "compile_s", "kernels"):
        if key in record:
            out[key] = record[key]
    return out


if __name__ == "__main__":  # a process of the build: the parts named, then its stats
    _parts = tuple(sys.argv[1:]) or PARTS
    _stats_out = _stats(_parts)
    print(json.dumps(_stats_out))
