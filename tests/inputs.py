"""Inputs the tests share: a small walking BVH and the two-performer scene made of it, the
real CMU pair's folder, and the relations of a together-captured pair.

Test files import these (``from ..inputs import tiny_bvh``); fixtures that build data once
per session are in conftest.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.tools.scene_file import Performer, relations_at, scene_document, scene_text

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: CMU 18_01 / 19_01, two people captured together (a handshake), 120 fps, Y-up
CMU_PAIR = DATA / "cmu" / "interaction_18_19"

HIERARCHY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 0.1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftFoot
    {
      OFFSET 0 -0.9 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 0.1
      }
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -0.1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightFoot
    {
      OFFSET 0 -0.9 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 0.1
      }
    }
  }
}
MOTION
"""


def tiny_bvh(n: int = 60, frame_time: str | float = 1 / 30, speed: float = 1.0,
             seed: int = 0) -> str:
    """A walking two-legged skeleton of ``n`` frames, metres, Y-up; ``frame_time`` as a
    string is written as given (the motion is sampled at 30 fps then)."""
    rng = np.random.default_rng(seed)
    dt = float(frame_time) if not isinstance(frame_time, str) else 1 / 30
    t = np.arange(n) * dt
    rows = np.zeros((n, 18))
    rows[:, 0] = speed * t
    rows[:, 1] = 0.95 + 0.02 * np.sin(6 * t)
    rows[:, 2] = 0.1 * np.sin(t)
    rows[:, 7] = 20 * np.sin(6 * t)
    rows[:, 13] = -20 * np.sin(6 * t)
    rows += rng.normal(scale=1e-3, size=rows.shape)
    body = "\n".join(" ".join(f"{x:.6f}" for x in r) for r in rows)
    ft = frame_time if isinstance(frame_time, str) else f"{frame_time:.7f}"
    return HIERARCHY + f"Frames: {n}\nFrame Time: {ft}\n" + body + "\n"


def tiny_performers(b: dict[str, Any] | None = None) -> list[Performer]:
    """A (a.bvh, keyframes 0, 20, 40) and B (b.bvh, 0, 25, 45), metres; ``b`` changes B's
    fields (``{"bvh": None, "mesh": ...}``)."""
    fields = {"name": "B", "bvh": "b.bvh", "units": "m", "keyframes": [0, 25, 45], **(b or {})}
    return [Performer(name="A", bvh="a.bvh", units="m", keyframes=[0, 20, 40]),
            Performer(**fields)]


#: The relations of the tiny scene: B 1 m beside A, then 0.8 m.
TINY_RELATIONS = relations_at([[1.0, 0.0, 0.0], [0.8, 0.0, 0.0]])


def tiny_scene(performers: Sequence[Performer | dict[str, Any]] | None = None,
               **options: Any) -> str:
    """The text of the tiny scene (:func:`tiny_performers` at 30 fps output)."""
    options.setdefault("output_fps", 30)
    return scene_text(scene_document(performers or tiny_performers(), TINY_RELATIONS,
                                     **options))


def write_tiny_inputs(folder: Path, scene: str | None = None, a: str | None = None,
                      b: str | None = None) -> Path:
    """a.bvh, b.bvh (:func:`tiny_bvh`) and scene.toml (``scene``, else :func:`tiny_scene`)
    in ``folder``; returns the scene's path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "a.bvh").write_text(a if a is not None else tiny_bvh())
    (folder / "b.bvh").write_text(b if b is not None else tiny_bvh(seed=1, speed=0.8))
    path = folder / "scene.toml"
    path.write_text(scene if scene is not None else tiny_scene())
    return path


def true_relations(a_root: np.ndarray, b_root: np.ndarray, keys: Sequence[int],
                   keys_b: Sequence[int] | None = None) -> list[dict[str, Any]]:
    """The relations of a together-captured pair (Y-up, metres): root(B) - root(A) on the
    ground at every keyframe from 2 on (frames ``keys`` of A, ``keys_b`` of B)."""
    d = b_root[list(keys if keys_b is None else keys_b)] - a_root[list(keys)]
    return relations_at([float(v[0]), 0.0, float(v[2])] for v in d[1:])
