"""Fixtures of the viewer tests: the demo result and a tiny generated mesh result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

# vertex colour of the generated cubes (0..1 in the OBJ files)
CUBE_RGB = (0.1, 0.8, 0.2)


@pytest.fixture(scope="session")
def demo_root(demo_session) -> Path:
    """The session's demo result folder (read only; ``demo_result`` is a private copy)."""
    return demo_session / "result"


@pytest.fixture
def demo_result(demo_root, tmp_path) -> Path:
    """A private copy of the demo result (tests may delete files in it)."""
    dst = tmp_path / "result"
    shutil.copytree(demo_root, dst)
    return dst


def _cube_obj(centre, size: float, rgb, faces: bool = True) -> str:
    cx, cy, cz = centre
    h = size / 2
    lines = ["# cube"]
    for x in (-h, h):
        for y in (-h, h):
            for z in (-h, h):
                lines.append(f"v {cx + x:.6f} {cy + y:.6f} {cz + z:.6f} {rgb[0]} {rgb[1]} {rgb[2]}")
    if faces:
        quads = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
        lines += ["f " + " ".join(f"{i}//{i}" for i in q) for q in quads]
    return "\n".join(lines) + "\n"


def make_mesh_result(root: Path, n_source: int = 6, up: str = "y") -> Path:
    """A minimal result folder with one mesh performer 'M' (cubes, file units = cm)."""
    src = root / "input" / "M"
    res = root / "result"
    mdir = res / "M"
    src.mkdir(parents=True)
    mdir.mkdir(parents=True)
    mpu = 0.01
    fps = 30.0
    disp = [[0.5 + 0.1 * i, 0.0, 0.2] for i in range(n_source)]  # metres
    sources, frames = [], []
    for i in range(n_source):
        c_src = (20.0 * i, 50.0, 0.0) if up == "y" else (20.0 * i, 0.0, 50.0)
        s = src / f"frame_{i:05d}.obj"  # meshout keeps source names
        s.write_text(_cube_obj(c_src, 60.0, CUBE_RGB))
        sources.append(str(s))
        d = disp[i] if up == "y" else [disp[i][0], disp[i][2], 0.0]
        c_out = tuple(c + dd / mpu for c, dd in zip(c_src, d, strict=True))
        f = f"frame_{i:05d}.obj"
        (mdir / f).write_text(_cube_obj(c_out, 60.0, CUBE_RGB))
        frames.append({"source_frame": i, "file": f, "displacement_m": d})
    # output: 2 output frames per source frame (half speed)
    n_out = 2 * n_source - 1
    output = [{"output_frame": k, "time_s": k / fps, "source_frame": k // 2} for k in range(n_out)]
    before = {
        "output": [{"output_frame": k, "source_frame": k} for k in range(n_source)],
        "sources": sources,
        "offset_m": [0.3, 0.0, 0.0],
    }
    (mdir / "timeline.json").write_text(
        json.dumps(
            {
                "name": "M",
                "format": "obj",
                "metres_per_unit": mpu,
                "frames": frames,
                "output": output,
                "before": before,
            }
        )
    )
    rows = ["output_frame,time_s,M_source_frame"]
    roots = ["time_s,source_frame,x,y,z"]
    for k in range(n_out):
        sf = k / 2
        rows.append(f"{k},{k / fps:.6f},{sf}")
        i = int(sf)
        x = 0.2 * sf + disp[i][0]
        roots.append(
            f"{k / fps:.6f},{sf},{x},{0.5 if up == 'y' else 0.2},{0.2 if up == 'y' else 0.5}"
        )
    (res / "timeline.csv").write_text("\n".join(rows) + "\n")
    (res / "M_root.csv").write_text("\n".join(roots) + "\n")
    report = {
        "kinesync": "0.1.0",
        "up": up,
        "output_fps": fps,
        "names": ["M"],
        "performers": [
            {
                "name": "M",
                "kind": "mesh",
                "source_fps": fps / 2,
                "frames": n_source,
                "metres_per_unit": mpu,
                "floor_m": 0.2,
                "files": {"root_csv": "M_root.csv", "mesh_dir": "M"},
            }
        ],
        "segments": [
            {
                "index": 1,
                "kind": "tail",
                "duration_s": (n_out - 1) / fps,
                "performers": {
                    "M": {
                        "fps": fps,
                        "source_fps": fps / 2,
                        "speed": 0.5,
                        "airborne": False,
                        "frames": [0, n_source - 1],
                    }
                },
            }
        ],
        "keyframes": [
            {
                "index": 1,
                "time_s": 0.0,
                "performers": {"M": {"frame": 0, "time_s": 0.0, "root": [0.5, 0.5, 0.2]}},
            }
        ],
        "l": [0.0, 0.0, 0.0],
        "metrics": {},
    }
    (res / "report.json").write_text(json.dumps(report, indent=1))
    return res


@pytest.fixture
def mesh_result(tmp_path) -> Path:
    return make_mesh_result(tmp_path)
