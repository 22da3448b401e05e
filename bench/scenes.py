"""Scenes the benchmarks share, made from ``../shared/data`` (never copied into the repo)."""

from __future__ import annotations

import tarfile
from pathlib import Path

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def samba_scene(tmp: Path, name: str = "scene.toml") -> Path:
    """The samba scene under ``tmp``: CMU 18_01 (skeleton, 120 fps) as A, the Vlasic samba's
    175 OBJ frames (30 fps, extracted to ``tmp/samba``) as B; the scene file's path."""
    from kinesync.tools.scene_file import Performer, relations_at, write_scene

    with tarfile.open(DATA / "mesh4d" / "vlasic_samba" / "samba_mesh_0000-0174.obj.tar.xz",
                      "r:xz") as tar:
        tar.extractall(tmp, filter="data")
    return write_scene(
        tmp / name,
        [Performer(name="A", bvh=DATA / "cmu" / "interaction_18_19" / "18_01.bvh",
                   units="cmu", keyframes=[0, 150, 303]),
         Performer(name="B", mesh="samba/mesh_%04d.obj", fps=30, units="m", root="centroid",
                   keyframes=[0, 40, 80])],
        relations_at([[1.2, 0.0, 0.2], [1.0, 0.0, 0.0]]), output_fps=60)
