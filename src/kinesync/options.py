"""The named choices of kinesync, each written once as a ``Literal`` type with its tuple of
values: the scene checks a value against the tuple once (:func:`check_choice`), the CLI
builds its ``choices=`` from it, and the type checker sees the narrowed type after that."""

from __future__ import annotations

from typing import Literal, TypeVar, get_args

__all__ = ["DIFFICULTIES", "MESH_FORMATS", "POLICIES", "PRESETS", "ROOT_MODES", "UP_AXES_NAMES",
           "Difficulty", "MeshFormat", "Policy", "Preset", "RootMode", "UpAxisName",
           "check_choice"]

#: ``default`` adds the measured improvements beyond the paper; ``paper`` is the paper exactly.
Preset = Literal["default", "paper"]
#: Keyframe timing policy (spec §2.3.2): eq. 2 (the shorter duration) or the geometric mean.
Policy = Literal["paper", "geometric"]
#: What stands for a performer's root: the skeleton's root joint, or a mesh's vertex centroid
#: or bounding-box centre (spec §3.1).
RootMode = Literal["skeleton", "centroid", "bbox_center"]
UpAxisName = Literal["y", "z"]
MeshFormat = Literal["ply", "obj"]
#: The benchmark protocol's difficulty: ``hard`` adds a slow drift.
Difficulty = Literal["easy", "hard"]

PRESETS: tuple[Preset, ...] = get_args(Preset)
POLICIES: tuple[Policy, ...] = get_args(Policy)
ROOT_MODES: tuple[RootMode, ...] = get_args(RootMode)
UP_AXES_NAMES: tuple[UpAxisName, ...] = get_args(UpAxisName)
MESH_FORMATS: tuple[MeshFormat, ...] = get_args(MeshFormat)
DIFFICULTIES: tuple[Difficulty, ...] = get_args(Difficulty)

T = TypeVar("T", bound=str)


def check_choice(value: object, choices: tuple[T, ...]) -> T | None:
    """``value`` as one of ``choices`` (typed), or None when it is not one of them."""
    if isinstance(value, str) and value in choices:
        return value
    return None
