"""The composed timeline: source frame times and sampling."""

import numpy as np
import pytest

from kinesync import timeline


def test_sample_and_end():
    ft = np.array([0.0, 0.5, 1.0])
    s = timeline.source_frames_at(ft, np.array([0.0, 0.25, 1.0, 1.5]))
    assert s[:3] == pytest.approx([0, 0.5, 2]) and np.isnan(s[3])
    vals = np.array([[0.0], [10.0], [20.0]])
    out = timeline.interp_frames(vals, s)
    assert out[:3, 0] == pytest.approx([0, 5, 20]) and np.isnan(out[3, 0])


def test_output_times_include_end():
    assert timeline.output_times(1.0, 4.0) == pytest.approx([0, 0.25, 0.5, 0.75, 1.0])
