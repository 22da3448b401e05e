"""Compile kinesync's numba kernels into their cache (``__pycache__`` beside the sources)
before the test suite runs, in two processes that share the work.

On a fresh clone nothing is cached, and each pytest-xdist worker compiled every kernel it
met on its own: the same ~55 s of compilation twice, inside the suite. ``scripts/test.sh``
runs ``--part obj`` and ``--part rest`` in the background while ruff and mypy run, and waits
for both before pytest. Each part pushes a few tiny inputs through the public mesh, BVH and
text APIs (the calls the pipeline makes, so the compiled signatures are the ones it uses).
With a warm cache a part takes about a second. Both parts run under numba's JIT
(``KINESYNC_KERNELS=jit``), whatever is built ahead of time: the suite calls kernels both
ways. ``scripts/build_kernels.py`` runs the same workload to record the signatures it builds.

    python scripts/warm_kernels.py --part obj     # OBJ: track, translate, turn, read
    python scripts/warm_kernels.py --part rest    # PLY, BVH, number formatting, the demo
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

# this script fills numba's cache: every call under the JIT, whatever is built ahead of time
os.environ.setdefault("KINESYNC_KERNELS", "jit")

import numpy as np

OBJ = (
    "# warm\nmtllib none.mtl\no body\n"
    "v 0.125 1.5 -2.25\nv 1.0 2.0 3.0\nv -0.5 0.25 1e-3\nv 2 3 4\n"
    "vn 0 1 0\nvn 0.6 0.8 0\nvt 0.5 0.5\n"
    "usemtl skin\nf 1/1/1 2/1/2 3/1/1\nf 1 3 4 2\n"
)


def _obj(tmp: Path) -> None:
    from kinesync.errors import InputError
    from kinesync.io import meshseq
    from kinesync.io.mesh import read_mesh, read_vertices, translate_frame

    frames = []
    for i, text in enumerate((OBJ, OBJ.replace("\n", "\r\n"),
                              OBJ.replace("1e-3", "0.001").replace("vn", "# vn"))):
        p = tmp / f"f_{i}.obj"
        p.write_bytes(text.encode())
        frames.append(p)
    track = meshseq.read_track(frames, jobs=1)
    bad = tmp / "nan.obj"  # the track's general path, which names the bad vertex
    bad.write_bytes(b"v 0 0 0\nv nan 1 2\nf 1 2 2\n")
    try:
        meshseq.read_track([bad], jobs=1)
    except InputError:
        pass
    for i, p in enumerate(frames):
        read_mesh(p)
        read_vertices(p)
        for yaw in (0.0, 0.3):
            for off in ((0.1, 0.0, 0.25), (0.1, -0.02, 0.25)):
                translate_frame(p, tmp / f"out_{i}_{yaw}_{off[1]}.obj", off, yaw, 1,
                                tail=track.tails[i])
                translate_frame(p, tmp / f"whole_{i}_{yaw}_{off[1]}.obj", off, yaw, 2)


def _rest(tmp: Path) -> None:
    from kinesync.io import float_text, meshseq
    from kinesync.io.mesh import MeshData, read_mesh, translate_frame, write_mesh
    from kinesync.tools.demo import make_demo

    v = np.array([[0.125, 1.5, -2.25], [1.0, 2.0, 3.0], [-0.5, 0.25, 0.001]])
    mesh = MeshData(v, np.array([[0, 1, 2]], np.int32), np.full((3, 3), 0.5), None)
    for enc in ("ply_ascii", "ply_binary_little_endian", "ply_binary_big_endian"):
        p = tmp / f"m_{enc}.ply"
        write_mesh(p, mesh, enc)
        meshseq.read_track([p], jobs=1)
        read_mesh(p)
        for yaw in (0.0, 0.3):
            translate_frame(p, tmp / f"o_{enc}_{yaw}.ply", (0.1, -0.02, 0.25), yaw, 1)
    x = np.array([0.1, -2.5, 1e-7, 3.0e20, 123456.789])
    float_text.shortest_texts(x)
    float_text.fixed_texts(x, 6)
    float_text.general_texts(x, 9)
    float_text.fixed_rows(np.stack([x, x]), 6)
    from kinesync.cli import main as cli

    scene = make_demo(tmp / "demo")  # BVH read, FK, BVH and CSV writers, a PLY 3D video
    cli(["edit", str(scene), "--out", str(tmp / "result"), "--no-report"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("obj", "rest"), required=True)
    args = ap.parse_args(argv)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="kinesync_warm_") as d:
        (_obj if args.part == "obj" else _rest)(Path(d))
    print(f"numba kernels ({args.part}) ready in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
