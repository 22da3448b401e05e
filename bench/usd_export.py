"""Benchmark of the USD export: time and size of the stage against the result.

Two scenes, each composed here with ``kinesync edit`` (timed as the baseline of the run):

- **samba**: A = CMU 18_01 (BVH, 120 fps, CMU units), B = Vlasic et al.'s samba (175 OBJ
  frames, 9 971 vertices, fixed topology, metres, +Y; its frame rate is not stated, 30 fps
  is assumed here), unpacked into a temporary folder;
- **demo**: the built-in demo (B a re-meshed 3D video: topology changes every frame).

For each: edit time, export time (.usdc with the default chunk of 120 output frames, with
``--chunk-frames`` 0 = one layer and 30, and .usda), and the stage's size (root layer plus
clip layers) next to the size of the rewritten frames; ratios against the edit of the same
run.

    .venv/bin/python bench/usd_export.py              # both scenes
    .venv/bin/python bench/usd_export.py --only demo
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import kinesync
from kinesync.cli import main as cli
from kinesync.export.usd import clips_folder

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes import samba_scene  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


def size(path: Path) -> int:
    """Bytes of a file, or of every file under a folder."""
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def demo_scene(tmp: Path) -> Path:
    assert cli(["demo", "--out", str(tmp / "demo")]) == 0
    return tmp / "demo" / "input" / "scene.toml"


def run(name: str, scene: Path, tmp: Path) -> None:
    out = tmp / f"{name}-result"
    t0 = time.perf_counter()
    kinesync.edit(scene, out, report=False)
    t_edit = time.perf_counter() - t0
    frames = size(out / "B")
    print(f"\n{name}: edit {t_edit:.2f} s, rewritten frames of B {frames / 1e6:.1f} MB "
          f"({len(list((out / 'B').glob('*.[op][bl][jy]')))} files)")
    print(f"{'stage':<22}{'export s':>9}{'x edit':>8}{'MB':>8}{'x frames':>10}{'layers':>8}")
    kinesync.export_usd(out, tmp / f"{name}-warm.usdc")  # loads USD's plugins: not timed
    for label, suffix, chunk in (("usdc chunk 120", ".usdc", 120), ("usdc one layer", ".usdc", 0),
                                 ("usdc chunk 30", ".usdc", 30), ("usda chunk 120", ".usda", 120)):
        target = tmp / f"{name}-{chunk}-{suffix[1:]}{suffix}"
        t0 = time.perf_counter()
        kinesync.export_usd(out, target, chunk_frames=chunk)
        dt = time.perf_counter() - t0
        clips = clips_folder(target)
        total = size(target) + (size(clips) if clips.exists() else 0)
        n_layers = 1 + (len(list(clips.glob("*"))) if clips.exists() else 0)
        print(f"{label:<22}{dt:>9.2f}{dt / t_edit:>8.2f}{total / 1e6:>8.1f}"
              f"{total / frames:>10.2f}{n_layers:>8}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["samba", "demo"], default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="kinesync-usd-bench-") as d:
        tmp = Path(d)
        if args.only in (None, "demo"):
            run("demo", demo_scene(tmp), tmp)
        if args.only in (None, "samba"):
            if not (DATA / "mesh4d" / "vlasic_samba").is_dir():
                print(f"skipping samba: {DATA} not present")
            else:
                run("samba", samba_scene(tmp), tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
