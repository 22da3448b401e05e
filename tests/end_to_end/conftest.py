"""Fixtures of the end-to-end tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from ..inputs import write_tiny_inputs


@pytest.fixture
def tiny_inputs(tmp_path: Path) -> Path:
    """The tiny scene (tests/inputs.py) with its two BVHs in ``tmp_path/in``: the scene's
    path."""
    return write_tiny_inputs(tmp_path / "in")
