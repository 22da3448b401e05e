"""Scene keys of issue 9: exact vectors, the turn bound, the flight duration, trim_first."""

from __future__ import annotations

import pytest

from kinesync.errors import InputError
from kinesync.scene import load_scene

from .test_scene import GOOD, write


@pytest.mark.parametrize("old,new,key", [
    ("offset = [0.8, 0.0, 0.0]", "offset = [0.17, -0.718]", r"relations\[2\]\.offset"),
    ("offset = [0.8, 0.0, 0.0]", "offset = [0.17, 0.0, -0.7, 1.0]", r"relations\[2\]\.offset"),
    ("translate = [2.0, 0.0, 0.0]", "translate = [2.0, 0.0]",
     r"performers\[2\]\.place\.translate"),
])
def test_vectors_are_exactly_three_numbers(tmp_path, old, new, key):
    """A two-number offset in a Y-up scene would put its second number into the ignored
    vertical: refuse it, naming the key (issue 9, point 7)."""
    assert old in GOOD
    with pytest.raises(InputError, match=key) as e:
        load_scene(write(tmp_path, GOOD.replace(old, new, 1)))
    assert "exactly 3 numbers" in str(e.value)
