"""One "before": the unedited composition that the BVHs, the viewer data, the report and
the relative-error metric all use, translated by the printed l."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinesync.cli import main
from kinesync.io.bvh import read_bvh

CMU = 0.0254 / 0.45


@pytest.fixture(scope="module")
def hard_pair(tmp_path_factory, data_dir):
    """make-benchmark 18_01 19_01 --seed 3 --difficulty hard --trim-first 1, then edit."""
    d = data_dir / "cmu" / "interaction_18_19"
    tmp = tmp_path_factory.mktemp("before")
    bm = tmp / "bm"
    assert main(["make-benchmark", str(d / "18_01.bvh"), str(d / "19_01.bvh"), "--seed", "3",
                 "--difficulty", "hard", "--trim-first", "1", "--out", str(bm)]) == 0
    res = tmp / "r"
    assert main(["edit", str(bm / "scene.toml"), "--out", str(res), "--no-report"]) == 0
    return bm, res, json.loads((res / "report.json").read_text())


def test_before_bvh_of_the_reference_is_shifted_by_the_printed_l(hard_pair, capsys):
    bm, res, rep = hard_pair
    assert rep["orientation"]["B"]["yaw_deg"] != 0.0       # B was turned: the hard case
    a = read_bvh(bm / "A.bvh", metres_per_unit=CMU)
    before = read_bvh(res / "A_before.bvh", metres_per_unit=CMU)
    assert before.n_frames == a.n_frames               # same rate, original timing
    shift = before.root - a.root
    l = np.array(rep["l"])
    assert shift[:, [0, 2]] == pytest.approx(np.broadcast_to(l[[0, 2]], (a.n_frames, 2)),
                                             abs=2e-6)
    assert shift[:, 1] == pytest.approx(0.0, abs=2e-6)
    # the same l as report.json's translation of A and as printed
    assert rep["translations"]["A"] == pytest.approx(rep["l"])


def test_before_keeps_the_papers_alignment(hard_pair):
    """However the before is anchored, keyframe 2's relation holds in it (eq. 4) and the
    relative error before is the paper's (a common translation changes no relation)."""
    bm, res, rep = hard_pair
    kr = rep["metrics"]["relation_residual"]
    j = kr["events"].index(2)
    assert kr["before"]["position_cm"][j] == pytest.approx(0.0, abs=1e-6)
    b_src = read_bvh(bm / "B.bvh", metres_per_unit=CMU)
    b_before = read_bvh(res / "B_before.bvh", metres_per_unit=CMU)
    a_before = read_bvh(res / "A_before.bvh", metres_per_unit=CMU)
    # B before: its original placement (not the fitted turn), translated as a whole
    d = b_before.root - b_src.root
    assert np.ptp(d, axis=0) == pytest.approx(np.zeros(3), abs=2e-6)
    k_a, k_b = (rep["events"][1]["performers"][n]["frame"] for n in "AB")
    want = np.array(rep["events"][1]["relations"][0]["offset"])
    got = b_before.root[k_b] - a_before.root[k_a]
    assert got[[0, 2]] == pytest.approx(want[[0, 2]], abs=1e-5)
