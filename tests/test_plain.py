"""summary.plain: a report's values as their JSON text reads back, without the text."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.summary import json_default, plain


def _round_trip(o):
    return json.loads(json.dumps(o, allow_nan=False, default=json_default))


_leaf = (st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.text(max_size=4)
         | st.floats(allow_nan=False, allow_infinity=False)
         | st.floats(-1e6, 1e6).map(np.float64) | st.integers(-99, 99).map(np.int64)
         | st.booleans().map(np.bool_)
         | st.lists(st.floats(-1e3, 1e3), max_size=4).map(np.array))
_key = st.text(max_size=3) | st.integers(-5, 5) | st.booleans() | st.none() \
    | st.floats(-10, 10)
_values = st.recursive(_leaf, lambda inner: st.lists(inner, max_size=4)
                       | st.lists(inner, max_size=3).map(tuple)
                       | st.dictionaries(_key, inner, max_size=4), max_leaves=30)


@settings(max_examples=300, deadline=None)
@given(_values)
def test_plain_is_the_json_round_trip(o):
    """Equal to the round trip, type for type (the two texts are the same)."""
    got, want = plain(o), _round_trip(o)
    assert json.dumps(got) == json.dumps(want)
    assert got == want


@pytest.mark.parametrize("bad", [float("nan"), [np.inf], {"x": np.float64("nan")},
                                 (1, -np.inf), np.array([1.0, np.nan])])
def test_a_value_not_finite_is_refused_as_the_text_refuses_it(bad):
    with pytest.raises(ValueError):
        _round_trip(bad)
    with pytest.raises(ValueError):
        plain(bad)


@pytest.mark.parametrize("bad", [{(1, 2): 3}, object(), {"k": {1, 2}}])
def test_what_json_cannot_hold_is_refused_as_the_text_refuses_it(bad):
    with pytest.raises(TypeError):
        _round_trip(bad)
    with pytest.raises(TypeError):
        plain(bad)
