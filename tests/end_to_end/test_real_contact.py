"""Contacts on a real couple (CMU salsa 60_01 / 61_01, captured together, hands held): B made
a separate capture (turned 16°, shifted, time-warped: the benchmark protocol, seed 4), then
composed with, at each interaction keyframe, the two hands that were closest in the
together capture named as a contact, kept as far apart as they were (``gap``)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from kinesync.compose import compose
from kinesync.io.bvh import read_bvh
from kinesync.scene import Relation, load_scene
from kinesync.tools.benchmark import simulate_separate

from ..inputs import DATA

SALSA = DATA / "cmu" / "salsa_60_61"
HANDS = ("rHand", "lHand")
pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def contact_scene(tmp_path_factory):
    if not SALSA.is_dir():
        pytest.skip("no CMU salsa data")
    out = tmp_path_factory.mktemp("salsa_contact")
    path = simulate_separate(SALSA / "60_01_scaled.bvh.gz", SALSA / "61_01_scaled.bvh.gz",
                             seed=4, difficulty="easy", units=1.3, out_dir=out)
    scene = load_scene(path)
    rec = json.loads((out / "benchmark.json").read_text())
    a = read_bvh(out / "A_together.bvh", metres_per_unit=1.3)
    b = read_bvh(out / "B_together.bvh", metres_per_unit=1.3)
    rels = []
    for k, f in enumerate(rec["keyframes"]["together"][1:], start=2):
        # the hand pair that held each other at this moment of the together capture
        pairs = [(np.linalg.norm((a.positions[f, a.node_names.index(x)]
                                  - b.positions[f, b.node_names.index(y)])[[0, 2]]), x, y)
                 for x in HANDS for y in HANDS]
        d, x, y = min(pairs)
        rels.append(Relation(keyframe=k, offset=None, between=("A", "B"), contact=(x, y),
                             gap=float(d)))
    return dataclasses.replace(scene, relations=tuple(rels)), rec


def test_contacts_hold_to_a_millimetre_after_the_fitted_turn(contact_scene):
    scene, rec = contact_scene
    assert scene.orient                                 # the default preset fits B's turn
    res = compose(scene)
    assert rec["place"]["yaw_deg"] == pytest.approx(16.1, abs=0.1)
    # the fit on the contacts' joints undoes the simulated turn
    assert res.orientation["B"].yaw_deg == pytest.approx(-rec["place"]["yaw_deg"], abs=1.5)
    ev = scene.all_events
    # the joints from an independent forward kinematics (pybvh) of the input BVHs, under the
    # composition's rigid transform of their frames
    import pybvh

    from kinesync.geometry import yaw_matrix

    fk = {}
    for p in res.performers:
        bvh = pybvh.read_bvh_file(str(p.take.skeleton.path), warn_on_world_up_disagreement=False)
        fk[p.name] = (bvh.node_positions() * 1.3, [n.name for n in bvh.nodes])
    worst = 0.0
    for r in res.relations:
        e = ev[r.event]
        pts = []
        for name, joint in zip(r.relation.between, r.relation.contact, strict=True):
            p = res.performers[res.names.index(name)]
            f = e.frame(name)
            pos, names = fk[name]
            x = pos[f, names.index(joint)]
            pts.append(yaw_matrix(float(p.after.yaw[f]), 1) @ x + p.after.shift[f])
        worst = max(worst, abs(float(np.linalg.norm((pts[1] - pts[0])[[0, 2]]))
                               - r.relation.gap))
    assert worst < 1e-3                                 # every contact to 1 mm
    m = res.metrics["relation_residual"]
    gaps = [r.relation.gap * 100 for r in res.relations]
    assert m["after"]["joint_distance_cm"] == pytest.approx(gaps, abs=0.1)
    assert max(abs(b - g) for b, g in zip(m["before"]["joint_distance_cm"], gaps,
                                          strict=True)) > 10.0


def test_contacts_bring_the_couple_closer_to_the_truth(contact_scene):
    """A contact fixes one point of each body: the rest of the relation follows from the
    poses, so the roots land within a few centimetres of the truth, far closer than the
    unedited composition (the root offsets, which are the truth itself, land closer still)."""
    scene, _ = contact_scene
    e = compose(scene).metrics["relative_error_cm"]
    assert e["after_mean"] < 0.7 * e["before_mean"]
    assert e["after_mean"] < 10.0
