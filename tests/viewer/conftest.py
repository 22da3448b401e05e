"""Fixtures of the viewer tests: the demo result and a tiny generated mesh result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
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


def _shape_obj(kind: int, centre, size: float, rgb) -> str:
    """Frame of topology ``kind``: 0 the cube, 1 the cube with each quad split along the
    other diagonal (same vertices, other faces), k >= 2 a cone over a ring of k + 2 points."""
    if kind == 0:
        return _cube_obj(centre, size, rgb)
    if kind == 1:
        text = _cube_obj(centre, size, rgb)
        rows = text.splitlines()
        return "\n".join(r if not r.startswith("f ") else
                         "f " + " ".join(r.split()[2:] + r.split()[1:2]) for r in rows) + "\n"
    cx, cy, cz = centre
    n = kind + 2
    lines = [f"# cone {n}", f"v {cx:.6f} {cy + size / 2:.6f} {cz:.6f} {rgb[0]} {rgb[1]} {rgb[2]}"]
    for j in range(n):
        a = 2 * np.pi * j / n
        lines.append(f"v {cx + size / 2 * np.cos(a):.6f} {cy - size / 2:.6f} "
                     f"{cz + size / 2 * np.sin(a):.6f} {rgb[0]} {rgb[1]} {rgb[2]}")
    lines += [f"f 1 {2 + j} {2 + (j + 1) % n}" for j in range(n)]
    return "\n".join(lines) + "\n"


def make_mesh_result(root: Path, n_source: int = 6, up: str = "y", kinds: int = 1) -> Path:
    """A minimal result folder with one mesh performer 'M' (file units = cm): cubes, or with
    ``kinds`` > 1 frame i of topology ``i % kinds`` (:func:`_shape_obj`; ``kinds=n_source``:
    the topology changes every frame)."""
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
        s.write_text(_shape_obj(i % kinds, c_src, 60.0, CUBE_RGB))
        sources.append(str(s))
        d = disp[i] if up == "y" else [disp[i][0], disp[i][2], 0.0]
        c_out = tuple(c + dd / mpu for c, dd in zip(c_src, d, strict=True))
        f = f"frame_{i:05d}.obj"
        (mdir / f).write_text(_shape_obj(i % kinds, c_out, 60.0, CUBE_RGB))
        frames.append({"source_frame": i, "file": f, "displacement_m": d})
    # output: 2 output frames per source frame (half speed)
    n_out = 2 * n_source - 1
    output = [{"output_frame": k, "time_s": k / fps, "source_frame": k // 2} for k in range(n_out)]
    from kinesync.io.files import frame_digest

    before = {
        "output": [{"output_frame": k, "source_frame": k} for k in range(n_source)],
        "sources": sources,
        # each input frame's BLAKE3, as the writer records it (the viewer reads an input
        # frame only when it is the one named)
        "digests": [frame_digest(Path(q).read_bytes()) for q in sources],
        "yaw_deg": 0.0,
        "offset_m": [0.3, 0.0, 0.0],
    }
    (mdir / "timeline.json").write_text(
        json.dumps(
            {
                "name": "M",
                "format": "obj",
                "metres_per_unit": mpu,
                "source_fps": fps / 2,
                "output_fps": fps,
                "yaw_deg": 0.0,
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
        "schema": 2,
        "scene": str(root / "input" / "scene.toml"),
        "preset": "default",
        "up": up,
        "output_fps": fps,
        "parameters": {"timing": {}, "path": {}, "clearance": {}, "floor": None,
                       "placement": {}},
        "names": ["M"],
        "performers": [
            {
                "name": "M",
                "kind": "mesh",
                "label": "3D video",
                "source_fps": fps / 2,
                "frames": n_source,
                "trim_first": 0,
                "source": {"bvh": None, "mesh": str(src / "frame_%05d.obj")},
                "metres_per_unit": mpu,
                "placement": {"yaw_deg": 0.0, "translate": [0.0, 0.0, 0.0]},
                "floor_m": 0.2,
                "feet": [],
                "height_m": None,
                "airborne_frames": 0,
                "flights": [],
                "ignored_lifts": [],
                "duration_s": {"before": n_source / (fps / 2), "after": n_out / fps},
                "timing": {"start_s": 0.0, "end_s": (n_out - 1) / fps, "events": [1],
                           "segments": []},
                "files": {"root_csv": "M_root.csv", "mesh_dir": "M"},
            }
        ],
        "segments": [
            {
                "index": 1,
                "kind": "tail",
                "start_s": 0.0,
                "end_s": (n_out - 1) / fps,
                "duration_s": (n_out - 1) / fps,
                "performers": {
                    "M": {
                        "fps": fps,
                        "source_fps": fps / 2,
                        "speed": 0.5,
                        "airborne": False,
                        "frames": [0, n_source - 1],
                        "flight_frames": [],
                        "source_duration_s": (n_source - 1) / (fps / 2),
                        "own_segment": 1,
                    }
                },
            }
        ],
        "events": [
            {
                "index": 1,
                "title": "keyframe 1",
                "label": None,
                "keyframe": 1,
                "where": "keyframe 1",
                "time_s": 0.0,
                "performers": {"M": {"frame": 0, "time_s": 0.0, "root": [0.5, 0.5, 0.2],
                                     "source_root": [0.0, 0.5, 0.2],
                                     "speed_before": 1.0, "speed_after": 0.5}},
                "relations": [],
                "timing_residual_ms": 0.0,
            }
        ],
        "l": [0.0, 0.0, 0.0],
        "translations": {"M": [0.0, 0.0, 0.0]},
        "orientation": {},
        "warnings": [],
        "metrics": {},
        "clearance": None,
    }
    (res / "report.json").write_text(json.dumps(report, indent=1))
    return res


@pytest.fixture
def mesh_result(tmp_path) -> Path:
    return make_mesh_result(tmp_path)


@pytest.fixture
def make_mesh(tmp_path):
    """``make_mesh(name, **kw)``: :func:`make_mesh_result` in ``tmp_path / name``."""
    return lambda name, **kw: make_mesh_result(tmp_path / name, **kw)


# ----------------------------------------------------------------------------- browser
@pytest.fixture
def open_page(browser):
    """``open_page(url, on_response=None)`` -> (page, console errors): a fresh page, once
    the viewer is ready (``on_response`` sees every response from the start)."""
    def _open(url: str, on_response=None):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        if on_response is not None:
            page.on("response", on_response)
        logs: list[str] = []
        page.on("console", lambda m: logs.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
        page.goto(url)
        page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
        return page, logs

    return _open
