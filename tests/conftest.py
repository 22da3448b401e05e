"""Shared fixtures: the real data folder (../shared/data beside the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"real data folder {DATA} not present")
    return DATA


@pytest.fixture(scope="session")
def demo_scene(tmp_path_factory) -> Path:
    """The demo's inputs (``kinesync demo``), made once per test session: scene.toml, A.bvh,
    B.bvh with its 3D video B_mesh/ (PLY), B_together.bvh. Tests must not change them."""
    from kinesync.tools.demo import make_demo

    return make_demo(tmp_path_factory.mktemp("demo") / "input")
