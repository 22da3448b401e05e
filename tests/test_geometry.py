"""geometry.box: the corners of points (..., 3), numpy's min and max over the leading axes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kinesync.geometry import box


@settings(max_examples=80, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 5), st.just(3)),
              elements=st.floats(-1e6, 1e6) | st.just(np.nan)))
def test_box_is_min_and_max_over_the_leading_axes(a):
    """Bit for bit numpy's min and max over every axis but the last, NaN included, for
    (N, J, 3) points and their (N*J, 3) rows."""
    lo, hi = box(a)
    np.testing.assert_array_equal(lo, a.min(axis=(0, 1)))
    np.testing.assert_array_equal(hi, a.max(axis=(0, 1)))
    lo2, hi2 = box(a.reshape(-1, 3))
    np.testing.assert_array_equal(lo2, lo)
    np.testing.assert_array_equal(hi2, hi)


def test_box_of_nothing_is_refused_as_numpy_refuses_it():
    with pytest.raises(ValueError):
        box(np.zeros((0, 3)))
