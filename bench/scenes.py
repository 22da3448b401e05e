"""Scenes the benchmarks share, made from ``../shared/data`` (never copied into the repo)."""

from __future__ import annotations

import tarfile
from pathlib import Path

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def samba_scene(tmp: Path, name: str = "scene.toml") -> Path:
    """Issue 12's samba scene under ``tmp``: CMU 18_01 (skeleton, 120 fps) as A, the Vlasic
    samba's 175 OBJ frames (30 fps, extracted to ``tmp/samba``) as B; the scene file's path."""
    with tarfile.open(DATA / "mesh4d" / "vlasic_samba" / "samba_mesh_0000-0174.obj.tar.xz",
                      "r:xz") as tar:
        tar.extractall(tmp, filter="data")
    a = DATA / "cmu" / "interaction_18_19" / "18_01.bvh"
    scene = tmp / name
    scene.write_text(f"""
[scene]
up = "y"
output_fps = 60
[[performers]]
name = "A"
bvh = "{a}"
units = "cmu"
keyframes = [0, 150, 303]
[[performers]]
name = "B"
mesh = "samba/mesh_%04d.obj"
fps = 30
units = "m"
root = "centroid"
keyframes = [0, 40, 80]
[[relations]]
keyframe = 2
offset = [1.2, 0.0, 0.2]
[[relations]]
keyframe = 3
offset = [1.0, 0.0, 0.0]
""")
    return scene
