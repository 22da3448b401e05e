"""Benchmark: read_bvh (parse + checks + pybvh FK) on the largest BVH in ../shared/data.

Prints frames per second of ``read_bvh`` against numpy alone parsing the same MOTION
numbers (np.loadtxt and np.fromstring on the decompressed text), best of 5, same run.

Run: ``python bench/bvh_load.py`` from the repository root.
"""

from __future__ import annotations

import gzip
import io
import sys
from pathlib import Path

import numpy as np
import pybvh

from clock import best

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def _text(p: Path) -> str:
    data = p.read_bytes()
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    return data.decode("utf-8", errors="replace").replace("\r\n", "\n")


def _frames(text: str) -> int:
    i = text.find("Frames:")
    return int(text[i:].split(None, 2)[1]) if i >= 0 else 0


def main() -> int:
    try:
        from kinesync.io.bvh import read_bvh
    except ImportError:  # not installed: use the source tree
        sys.path.insert(0, str(ROOT / "src"))
        from kinesync.io.bvh import read_bvh

    files = sorted(p for p in DATA.rglob("*") if p.name.endswith((".bvh", ".bvh.gz")))
    if not files:
        print(f"no BVH files under {DATA}")
        return 1
    texts = {p: _text(p) for p in files}
    path = max(files, key=lambda p: _frames(texts[p]))
    text = texts[path]
    start = text.index("\n", text.index("Frame Time:")) + 1
    motion = text[start:]

    take = read_bvh(path)
    n, j = take.n_frames, len(take.node_names)
    t_read = best(lambda: read_bvh(path))
    t_loadtxt = best(lambda: np.loadtxt(io.StringIO(motion), ndmin=2))
    t_fromstring = best(lambda: np.fromstring(motion, sep=" "))
    t_fk = best(lambda: pybvh.frames_to_node_positions(take.bvh))
    t_numpy = min(t_loadtxt, t_fromstring)

    print(f"file: {path.relative_to(DATA)}  ({n} frames, {j} nodes, {len(text) / 1e6:.2f} MB text)")
    print(f"read_bvh + FK      : {t_read * 1e3:8.1f} ms  {n / t_read:10.0f} frames/s")
    print(f"  of which pybvh FK: {t_fk * 1e3:8.1f} ms  {n / t_fk:10.0f} frames/s")
    print(f"np.loadtxt motion  : {t_loadtxt * 1e3:8.1f} ms  {n / t_loadtxt:10.0f} frames/s")
    print(f"np.fromstring      : {t_fromstring * 1e3:8.1f} ms  {n / t_fromstring:10.0f} frames/s")
    print(f"ratio read_bvh / fastest numpy parse (time): {t_read / t_numpy:.2f}x  (best of 5)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
