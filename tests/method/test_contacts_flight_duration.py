"""A flight needs a minimum duration: marker blips are not flights."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync.method import contacts
from kinesync.tools.scene_file import Performer, relations_at, write_scene


def test_short_runs_dropped_by_hand():
    f = np.array([1, 0, 1, 1, 1, 0, 0, 1, 1], dtype=bool)
    assert contacts.flight_runs(f).tolist() == [[0, 0], [2, 4], [7, 8]]
    assert contacts.drop_short_flights(f, 3).astype(int).tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 0]
    assert contacts.drop_short_flights(f, 1).tolist() == f.tolist()
    assert contacts.drop_short_flights(f, 0).tolist() == f.tolist()
    assert not contacts.drop_short_flights(f, 4).any()
    assert contacts.flight_runs(np.zeros(4, dtype=bool)).shape == (0, 2)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=60), st.integers(0, 8))
def test_kept_runs_are_long_and_dropped_runs_short(bits, m):
    f = np.array(bits, dtype=bool)
    g = contacts.drop_short_flights(f, m)
    assert not (g & ~f).any()                        # nothing is added
    for s, e in contacts.flight_runs(g):
        assert e - s + 1 >= m and f[s: e + 1].all()
        assert (s == 0 or not f[s - 1]) and (e == len(f) - 1 or not f[e + 1])  # whole runs
    for s, e in contacts.flight_runs(f & ~g):
        assert e - s + 1 < m


def _edit(tmp_path, a, b, name="scene.toml", **options):
    """``kinesync edit`` of performers ``a`` and ``b`` 1 m apart at every keyframe (120 fps
    output): its report.json."""
    from kinesync.cli import main

    rel = relations_at([[1.0, 0.0, 0.0]] * (len(a.keyframes) - 1))
    scene = write_scene(tmp_path / name, [a, b], rel, output_fps=120, **options)
    out = tmp_path / (name + ".out")
    assert main(["edit", str(scene), "--out", str(out), "--no-report"]) == 0
    return json.loads((out / "report.json").read_text())


def test_marker_glitch_is_not_a_flight(data_dir, tmp_path):
    """CMU salsa 60_04: both foot end sites jump above 10 cm for two frames (345-346, a
    marker glitch): with the default min_flight_s the segment keeps being retimed; with
    min_flight_s = 0 (the literal rule) it would be locked."""
    s = data_dir / "cmu" / "salsa_60_61"
    lead = Performer(name="A", bvh=s / "60_04_scaled.bvh.gz", units=1.3,
                     keyframes=[0, 300, 400, 600])
    follow = Performer(name="B", bvh=s / "61_04_scaled.bvh.gz", units=1.3,
                       keyframes=[0, 280, 420, 610])
    rep = _edit(tmp_path, lead, follow)
    seg = rep["segments"][1]["performers"]["A"]
    assert not seg["airborne"] and seg["flight_frames"] == []
    a = next(p for p in rep["performers"] if p["name"] == "A")
    assert a["ignored_lifts"] == [[345, 346]]
    assert rep["parameters"]["timing"]["min_flight_s"] == pytest.approx(0.08)
    literal = _edit(tmp_path, lead, follow, "literal.toml", timing={"min_flight_s": 0})
    assert literal["segments"][1]["performers"]["A"]["airborne"]
    assert literal["segments"][1]["performers"]["A"]["flight_frames"] == [[345, 346]]


def test_real_hop_is_still_a_flight(data_dir, tmp_path):
    """CMU 131_03 hops over frames ~799-824: with the default minimum it is a flight, and
    report.json says which frames made the segment airborne."""
    hop = data_dir / "cmu" / "hop_131" / "scaled_131_03.bvh"
    d = data_dir / "cmu" / "interaction_18_19"
    rep = _edit(tmp_path, Performer(name="A", bvh=hop, units=1.0, keyframes=[0, 700, 900]),
                Performer(name="B", bvh=d / "19_01.bvh", units="cmu", keyframes=[0, 150, 250]))
    seg = rep["segments"][1]["performers"]["A"]
    assert seg["airborne"] and seg["speed"] == pytest.approx(1.0)
    (s, e), = seg["flight_frames"]
    assert 795 <= s and e <= 828 and e - s + 1 >= 10
