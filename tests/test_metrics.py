"""Naturalness metrics on hand-worked cases and on the demo."""

from __future__ import annotations

import numpy as np
import pytest

from kinesync.metrics import (
    ACCEL_MIN,
    acceleration_change,
    accelerations,
    all_metrics,
    foot_skate,
    relation_residual,
    speed_change,
)


class _Take:
    def __init__(self, root, feet, fps=10.0):
        self.name, self.root, self.feet, self.fps, self.up = "P", root, feet, fps, 1
        self.foot_names = ("L",)
        self.n_frames = len(root)


class _Edit:
    def __init__(self, times, disp):
        self.frame_times, self.displacement = times, disp


class _Perf:
    def __init__(self, take, before, after):
        self.take, self.before, self.after, self.floor = take, before, after, 0.0
        self.unedited = before
        self.name = take.name


class _Result:
    def __init__(self, perf):
        self.performers = (perf,)


def _case(after_disp, n=11, fps=10.0, root=None):
    feet = np.zeros((n, 1, 3))  # one foot planted on the floor at the origin
    root = np.zeros((n, 3)) if root is None else root
    t = np.arange(n) / fps
    before = _Edit(t, np.zeros((n, 3)))
    return _Result(_Perf(_Take(root, feet, fps), before, _Edit(t, after_disp)))


def test_planted_foot_no_displacement_change_no_slide():
    r = _case(np.zeros((11, 3)))
    fs = foot_skate(r)["P"]
    assert fs["contact_steps"] == 10
    assert fs["added_slide_cm"] == 0.0
    assert fs["mean_speed_cm_s"] == {"before": 0.0, "after": 0.0}


def test_constant_displacement_adds_no_skate_nor_acceleration():
    d = np.tile([0.3, 0.0, -0.2], (11, 1))
    r = _case(d, root=np.column_stack([np.linspace(0, 1, 11) ** 2, np.ones(11), np.zeros(11)]))
    fs = foot_skate(r)["P"]
    assert fs["added_slide_cm"] == pytest.approx(0.0, abs=1e-12)
    assert fs["mean_speed_cm_s"]["after"] == pytest.approx(0.0, abs=1e-9)
    assert fs["skate_share"]["after"] == 0.0
    ac = acceleration_change(r)["P"]
    assert ac["rms_m_s2"] == pytest.approx(0.0, abs=1e-9)
    assert ac["sign_flips"] == 0


def test_ramp_displacement_slide_equals_ramp_length():
    n = 11
    d = np.zeros((n, 3))
    d[:, 0] = np.linspace(0.0, 0.05, n)  # 5 cm ramp along x over the contact
    fs = foot_skate(_case(d))["P"]
    assert fs["added_slide_cm"] == pytest.approx(5.0)
    assert fs["mean_speed_cm_s"]["after"] == pytest.approx(5.0)  # 0.5 cm per 0.1 s
    assert fs["p95_speed_cm_s"]["after"] == pytest.approx(5.0)


def test_lifted_or_fast_foot_is_not_contact():
    n = 11
    feet = np.zeros((n, 1, 3))
    feet[5:, 0, 1] = 0.2  # lifted from frame 5
    r = _case(np.zeros((n, 3)))
    r.performers[0].take.feet = feet
    assert foot_skate(r)["P"]["contact_steps"] == 4
    feet = np.zeros((n, 1, 3))
    feet[:, 0, 0] = np.arange(n) * 0.03  # 0.3 m/s > 0.2 m/s: moving, not contact
    r.performers[0].take.feet = feet
    assert foot_skate(r)["P"]["contact_steps"] == 0


def test_accelerations_nonuniform_times():
    t = np.array([0.0, 0.1, 0.3, 0.4, 0.7])
    x = np.zeros((5, 3))
    x[:, 0] = 0.5 * 3.0 * t**2  # a = 3 m/s² exactly
    a = accelerations(x, t)
    assert np.all(np.isnan(a[[0, -1]]))
    np.testing.assert_allclose(a[1:-1, 0], 3.0)


def test_sign_flips_hand_made():
    n, fps = 9, 10.0
    t = np.arange(n) / fps
    # before: x accelerates +2 m/s² throughout; z constant (no acceleration at all)
    root = np.zeros((n, 3))
    root[:, 0] = 0.5 * 2.0 * t**2
    # after: displacement adds -4 m/s² on x for the whole take -> x acceleration -2: a flip
    # at every interior frame; on z a tiny acceleration below ACCEL_MIN: ignored
    d = np.zeros((n, 3))
    d[:, 0] = 0.5 * -4.0 * t**2
    d[:, 2] = 0.5 * (ACCEL_MIN / 10) * t**2
    r = _case(d, n=n, fps=fps, root=root)
    ac = acceleration_change(r)["P"]
    assert ac["sign_flips"] == n - 2
    assert ac["compared"] == n - 2
    assert ac["sign_flip_share"] == 1.0
    assert ac["sign_flip_share_axis"]["z"] is None
    assert ac["rms_m_s2"] == pytest.approx(np.hypot(4.0, ACCEL_MIN / 10))
    # half the frames flipped: only the second half gets the reversing push
    d2 = np.zeros((n, 3))
    tt = np.clip(t - t[4], 0, None)
    d2[:, 0] = 0.5 * -4.0 * tt**2
    ac2 = acceleration_change(_case(d2, n=n, fps=fps, root=root))["P"]
    # interior frames 1..7; at frame 4 the push starts: a_after = 2 - 2 = 0 (no sign, no
    # flip); frames 5, 6, 7 have a_after = -2: three flips
    assert ac2["sign_flips"] == 3
    assert ac2["compared"] == n - 2


@pytest.fixture(scope="module")
def demo_result(demo_composed):
    return demo_composed


def test_relation_residual_zero_for_demo(demo_result):
    kr = relation_residual(demo_result)
    # the demo's relations are at its shared keyframes 2..n: events 2..n
    assert kr["events"] == list(range(2, len(demo_result.performers[0].take.keyframes) + 1))
    assert kr["kind"] == ["offset"] * len(kr["events"])
    assert kr["after"]["max_position_cm"] < 1e-6
    assert kr["after"]["max_time_ms"] < 1e-6
    assert kr["before"]["max_position_cm"] > 1.0  # the demo is off before the edit


def test_speed_change_and_all_metrics_demo(demo_result):
    sc = speed_change(demo_result)
    for i, p in enumerate(demo_result.performers):
        want = np.abs(demo_result.timing.performers[i].rates / p.take.fps - 1)
        np.testing.assert_allclose(sc[p.name]["per_segment"], want)
        assert sc[p.name]["per_segment"][-1] == pytest.approx(0.0)
    m = all_metrics(demo_result)
    assert set(m) == {"foot_skate", "acceleration_change", "speed_change", "relation_residual"}
    assert set(m["foot_skate"]) == set(demo_result.names)
    import json

    json.dumps(m, allow_nan=False)  # report.json-ready
