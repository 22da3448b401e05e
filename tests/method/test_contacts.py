"""Floor estimate and the airborne test (§2.3.2)."""

import numpy as np

from kinesync.method import contacts


def test_airborne_segments_by_hand():
    bottom = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.3])
    flight = contacts.airborne_frames(bottom, 0.0, 0.1)
    assert flight.tolist() == [False, False, True, False, False, False, False, True]
    # segments [0,2], [2,4], [4,6], [6,7]: a flight frame on a keyframe only touches
    # the segments on either side (no time in flight inside them)
    assert contacts.airborne_segments(flight, np.array([0, 2, 4, 6, 7])).tolist() == [
        False, False, False, False]
    # a frame inside a segment, or a step between two flight frames, is flight in it
    assert contacts.airborne_segments(flight, np.array([0, 3, 7])).tolist() == [True, False]
    two = np.array([False, False, True, True, False, False])
    assert contacts.airborne_segments(two, np.array([0, 2, 3, 5])).tolist() == [
        False, True, False]
    assert contacts.airborne_segments(two, np.array([0, 3, 5])).tolist() == [True, False]


def test_both_feet_needed():
    feet = np.zeros((3, 2, 3))
    feet[1, 0, 1] = 0.5  # one foot up: not flight
    feet[2, :, 1] = 0.5  # both up: flight
    low = contacts.lowest_point(feet, up=1)
    assert contacts.airborne_frames(low, 0.0, 0.1).tolist() == [False, False, True]


def test_floor_estimate_robust():
    rng = np.random.default_rng(0)
    bottom = 0.05 + rng.uniform(0, 0.01, 1000)
    bottom[:5] = -1.0  # a few glitches below the floor
    bottom[500:600] = 0.4  # a jump
    assert 0.04 < contacts.estimate_floor(bottom) < 0.06


def test_real_hop_flight_phase(data_dir):
    """CMU 131_03 has one clear flight phase (frames ~799-824, README of hop_131)."""
    from kinesync.scene import PerformerSpec
    from kinesync.take import load_take

    spec = PerformerSpec(
        name="hop",
        keyframes=(0, 700, 900),
        metres_per_unit=1.0,
        bvh=data_dir / "cmu/hop_131/scaled_131_03.bvh",
    )
    take = load_take(spec, up=1)
    floor = contacts.estimate_floor(take.bottom)
    flight = contacts.airborne_frames(take.bottom, floor, 0.10)
    frames = np.flatnonzero(flight)
    assert len(frames) > 10
    assert frames.min() >= 795 and frames.max() <= 828
    assert contacts.airborne_segments(flight, take.keyframes).tolist() == [False, True]
    # the salsa and handshake takes have no flight at the default height
    spec2 = PerformerSpec(
        name="a",
        keyframes=(0, 100),
        metres_per_unit=0.0254 / 0.45,
        bvh=data_dir / "cmu/interaction_18_19/18_01.bvh",
    )
    t2 = load_take(spec2, up=1)
    assert not contacts.airborne_frames(t2.bottom, contacts.estimate_floor(t2.bottom), 0.10).any()
