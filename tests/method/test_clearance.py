"""Clearance between performers: capsule distances, body parts from joint names, the
measure, and the path solve's non-penetration pull (docs/method.md eq. 18-19)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinesync import compose, load_scene
from kinesync.errors import InputError
from kinesync.method import clearance as cl
from kinesync.method import path
from kinesync.tools.scene_file import write_scene

from ..inputs import tiny_bvh, tiny_performers

coord = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord, coord)


@settings(max_examples=150, deadline=None)
@given(point, point, point, point)
def test_segment_closest_is_the_closest_pair(p1, q1, p2, q2):
    """The closest points lie on the segments and no sampled pair of points is closer."""
    p1, q1, p2, q2 = (np.array(v) for v in (p1, q1, p2, q2))
    c1, c2 = cl.segment_closest(p1, q1, p2, q2)
    best = np.linalg.norm(c1 - c2)
    s = np.linspace(0.0, 1.0, 41)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    brute = np.linalg.norm(a[:, None] - b[None], axis=-1).min()
    assert best <= brute + 1e-6      # a segment shorter than 1 µm counts as a point
    # on the segments: distance to the segment of each closest point is zero
    for c, p, q in ((c1, p1, q1), (c2, p2, q2)):
        d = q - p
        t = np.clip((c - p) @ d / max(d @ d, 1e-300), 0, 1) if d @ d > 0 else 0.0
        assert np.linalg.norm(p + t * d - c) < 1e-7


def test_segment_closest_hand_worked():
    """Crossing segments at 1 m height difference; parallel ones; a point and a segment."""
    c1, c2 = cl.segment_closest(np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]),
                                np.array([0.0, 1, -1]), np.array([0.0, 1, 1]))
    assert np.allclose(c1, [0, 0, 0]) and np.allclose(c2, [0, 1, 0])
    c1, c2 = cl.segment_closest(np.array([0.0, 0, 0]), np.array([1.0, 0, 0]),
                                np.array([2.0, 0.5, 0]), np.array([3.0, 0.5, 0]))
    assert np.isclose(np.linalg.norm(c1 - c2), np.hypot(1.0, 0.5))
    c1, c2 = cl.segment_closest(np.array([0.5, 2, 0]), np.array([0.5, 2, 0]),
                                np.array([0.0, 0, 0]), np.array([1.0, 0, 0]))
    assert np.allclose(c2, [0.5, 0, 0]) and np.allclose(c1, [0.5, 2, 0])


@pytest.mark.parametrize(("parent", "child", "part"), [
    ("Hips", "LowerBack", "torso"), ("Spine1", "Neck", "torso"), ("Neck", "Head", "head"),
    ("Head", "EndSiteHead", "head"), ("LeftShoulder", "LeftArm", "upper_arm"),
    ("LeftArm", "LeftForeArm", "upper_arm"), ("LeftForeArm", "LeftHand", "forearm"),
    ("LeftHand", "LeftFingerBase", "hand"), ("LHipJoint", "LeftUpLeg", "torso"),
    ("LeftUpLeg", "LeftLeg", "thigh"), ("LeftLeg", "LeftFoot", "shin"),
    ("LeftFoot", "LeftToeBase", "foot"),
    # the salsa takes' names
    ("chest", "rCollar", "torso"), ("rCollar", "rShldr", "upper_arm"),
    ("rShldr", "rForeArm", "upper_arm"), ("rForeArm", "rHand", "forearm"),
    ("rButtock", "rThigh", "torso"), ("rThigh", "rShin", "thigh"), ("rShin", "rFoot", "shin"),
    ("hip", "abdomen", "torso"), ("neck", "head", "head"), ("rThumb1", "rThumb2", None),
])
def test_body_parts_from_joint_names(parent, child, part):
    assert cl.part_of(parent, child) == part


def _capsule(x: np.ndarray, radius: float = 0.13) -> cl.Bodies:
    """An upright torso capsule 0.5 m long at ground positions x (N, 2) (Y-up)."""
    n = len(x)
    a = np.zeros((n, 1, 3))
    a[:, 0, 0], a[:, 0, 2], a[:, 0, 1] = x[:, 0], x[:, 1], 0.8
    b = a.copy()
    b[:, 0, 1] = 1.3
    return cl.Bodies(a, b, np.array([radius]), np.array([True]), ("torso",))


def test_clearance_of_two_capsules():
    """Two upright capsules 1 m apart: clearance 1 - 2·0.13; the closest points face."""
    x = _capsule(np.array([[0.0, 0.0]]))
    y = _capsule(np.array([[1.0, 0.0]]))
    d, px, py = cl.clearance(x, y)
    assert d[0] == pytest.approx(1.0 - 0.26)
    assert px[0, 0] == pytest.approx(0.0) and py[0, 0] == pytest.approx(1.0)


def _solver(c: list[np.ndarray], keys: list[np.ndarray], fps: float,
            planted: list[np.ndarray] | None = None):
    """solve(i, weight, target) of eq. 8 with the pull, for ground paths c[i] (N, 3); the
    ``planted`` steps tied (as compose.edit_paths ties them)."""
    params = path.PathParams()

    def solve(i: int, weight: np.ndarray, target: np.ndarray) -> np.ndarray:
        ci = c[i][:, [0, 2]]
        k = keys[i]
        out = np.zeros_like(c[i])
        for j in range(len(k) - 1):
            sl = slice(k[j], k[j + 1] + 1)
            seg = ci[sl]
            w = path.velocity_weights(seg, fps, params)
            cb = path.solve_segment(seg, seg[0], seg[-1], w, params.gamma,
                                    pull=(weight[sl], target[sl][:, [0, 2]]),
                                    tied=None if planted is None
                                    else planted[i][k[j]: k[j + 1]])
            out[sl][:, [0, 2]] = cb - seg
        return out

    return solve


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.2))
def test_keep_apart_on_random_paths(seed, lateral):
    """Random crossing paths: the keyframes stay where they are (exactly), the vertical is
    untouched, the torsos end no deeper than the allowance, and the result is the same on a
    second run (deterministic)."""
    rng = np.random.default_rng(seed)
    n, fps = 61, 30.0
    t = np.linspace(0.0, 1.0, n)[:, None]
    start = rng.uniform(-0.3, 0.3, 2)
    wob = rng.normal(scale=0.05, size=(n, 2)).cumsum(axis=0) * 0.1
    xa = np.hstack([-1.0 + 2.0 * t, lateral + 0 * t]) + wob
    xb = np.hstack([1.0 - 2.0 * t, 0 * t]) + start * (1 - t) * t
    bodies = [_capsule(xa), _capsule(xb)]
    keys = [np.array([0, n - 1]), np.array([0, n - 1])]
    times = [np.arange(n) / fps, np.arange(n) / fps]
    zero = [np.zeros((n, 3)), np.zeros((n, 3))]
    roots = [np.stack([x[:, 0], np.full(n, 1.0), x[:, 1]], axis=1) for x in (xa, xb)]
    solve = _solver(roots, keys, fps)
    d1, apart = cl.keep_apart(("A", "B"), bodies, times, keys, zero, solve, up=1)
    d2, _ = cl.keep_apart(("A", "B"), bodies, times, keys, zero, solve, up=1)
    for a, b in zip(d1, d2, strict=True):
        assert np.array_equal(a, b)
    for d in d1:
        assert np.all(d[:, 1] == 0.0)
        assert np.abs(d[[0, -1]]).max() < 1e-12
    moved = [b.moved(d) for b, d in zip(bodies, d1, strict=True)]
    dist, _, _ = cl.clearance(moved[0], moved[1], torso_only=True)
    if not apart.left_m:
        assert (-dist[1:-1]).max() <= cl.CONTACT + cl.TOLERANCE + 1e-9


def test_keep_apart_changes_nothing_far_apart():
    """Two performers 3 m apart: no pull, the displacement is returned as given."""
    n = 31
    xa = np.zeros((n, 2))
    xb = np.full((n, 2), 3.0)
    d0 = [np.full((n, 3), 0.25), np.full((n, 3), -0.25)]
    for d in d0:
        d[:, 1] = 0.0
    out, apart = cl.keep_apart(("A", "B"), [_capsule(xa), _capsule(xb)],
                               [np.arange(n) / 30.0] * 2, [np.array([0, n - 1])] * 2, d0,
                               lambda *_: pytest.fail("no solve expected"), up=1)
    assert apart.pulled == {"A": 0, "B": 0} and apart.left_m == {}
    assert all(np.array_equal(a, b) for a, b in zip(out, d0, strict=True))


# ------------------------------------------------------------------------------------------
# the whole method on a hand-built scene


def _crossing_scene(tmp_path, on: bool, lateral: float = 0.1, **extra):
    """A walks +x; B (turned 180°) walks -x; the relations put B 1.2 m ahead of A at
    keyframe 2 and 1.2 m behind it at keyframe 3: between them B walks through A."""
    (tmp_path / "a.bvh").write_text(tiny_bvh(n=60, speed=1.0))
    (tmp_path / "b.bvh").write_text(tiny_bvh(n=60, seed=1, speed=1.0))
    perf = tiny_performers({"keyframes": [0, 20, 40],
                            "place": {"yaw_deg": 180.0, "translate": [3.0, 0.0, 0.0]}})
    rels = [{"keyframe": 2, "offset": [1.2, 0.0, lateral]},
            {"keyframe": 3, "offset": [-1.2, 0.0, lateral]}]
    return write_scene(tmp_path / "scene.toml", perf, rels, output_fps=30,
                       path={"clearance": on}, placement={"orient": False}, **extra)


def _relation_error(res) -> float:
    a, b = res.performers
    worst = 0.0
    for k, off in ((1, [1.2, 0.1]), (2, [-1.2, 0.1])):
        ra = a.edited_root[a.take.keyframes[k]][[0, 2]]
        rb = b.edited_root[b.take.keyframes[k]][[0, 2]]
        worst = max(worst, float(np.abs(rb - ra - off).max()))
    return worst


def segment(pair: dict, k: int) -> dict:
    """Segment k (1-based) of a pair's clearance report; a segment where the pair never came
    within ``near_m`` is not listed: then no overlap, no closest approach."""
    got = [s for s in pair["segments"] if s["index"] == k]
    return got[0] if got else {"index": k, "min_distance_m": None, "overlap_frames": [],
                               "max_depth_m": 0.0, "torso_max_depth_m": 0.0,
                               "parts_depth_m": {}}


def test_walking_through_each_other_is_separated(tmp_path):
    """Without clearance the torsos pass through each other between keyframes 2 and 3; with
    it they stay apart (no deeper than contact), the relations still hold to 1e-9 m and
    the vertical of every root is as captured."""
    off = compose(load_scene(_crossing_scene(tmp_path, False)))
    on = compose(load_scene(_crossing_scene(tmp_path, True)))
    deep_off = segment(off.clearance["after"]["pairs"]["A|B"], 2)["torso_max_depth_m"]
    deep_on = segment(on.clearance["after"]["pairs"]["A|B"], 2)["torso_max_depth_m"]
    assert deep_off > 0.1
    assert deep_on <= cl.CONTACT + 2 * cl.TOLERANCE
    assert on.clearance["apart"]["pulled_frames"]["A"] > 0
    assert _relation_error(on) < 1e-9 and _relation_error(off) < 1e-9
    for p in on.performers:
        assert np.all(p.after.displacement[:, 1] == 0.0)
        assert np.array_equal(p.edited_root[:, 1], p.take.root[:, 1])
    warn = [w for w in __import__("kinesync.summary", fromlist=["x"]).warnings(off)
            if w["code"] == "overlap"]
    assert warn and "their torsos by 17 cm" in warn[0]["message"]
    assert "clearance = true" in warn[0]["hint"]


def test_far_apart_output_unchanged(tmp_path):
    """Two performers that never come close: the composition with clearance on equals the
    one without to 1e-12 m."""
    off = compose(load_scene(_crossing_scene(tmp_path, False, lateral=3.0)))
    on = compose(load_scene(_crossing_scene(tmp_path, True, lateral=3.0)))
    assert on.clearance["apart"]["pulled_frames"] == {"A": 0, "B": 0}
    for a, b in zip(off.performers, on.performers, strict=True):
        assert np.abs(a.after.displacement - b.after.displacement).max() <= 1e-12
        assert np.abs(a.after.shift - b.after.shift).max() <= 1e-12


def test_preset_defaults_and_scene_keys(tmp_path):
    """[path] clearance is on in the default preset and off in the paper's; radii and
    warn_depth are read, checked, and bad values name their key."""
    p = _crossing_scene(tmp_path, True)
    text = p.read_text().replace("clearance = true\n", "")
    p.write_text(text)
    assert load_scene(p).path_params.clearance is True
    assert load_scene(p, preset="paper").path_params.clearance is False
    q = _crossing_scene(tmp_path, True, clearance={"radii": {"torso": 0.2},
                                                   "warn_depth": 0.02})
    sc = load_scene(q)
    assert sc.clearance.radius("torso") == 0.2 and sc.clearance.radius("head") == 0.10
    assert sc.clearance.warn_depth == 0.02 and sc.clearance.contact == cl.CONTACT
    q2 = _crossing_scene(tmp_path, True, clearance={"contact": 0.2})
    assert load_scene(q2).clearance.contact == 0.2
    for bad, key in (({"radii": {"tail": 0.1}}, "tail"), ({"radii": {"torso": -1}},
                                                         "clearance.radii.torso"),
                     ({"warn_depth": "x"}, "clearance.warn_depth"),
                     ({"contact": 2.0}, "clearance.contact"),
                     ({"depth": 1}, "depth")):
        r = _crossing_scene(tmp_path, True, clearance=bad)
        with pytest.raises(InputError, match=key):
            load_scene(r)
    s = _crossing_scene(tmp_path, True)
    s.write_text(s.read_text().replace("clearance = true", "clearance = 1"))
    with pytest.raises(InputError, match="path.clearance"):
        load_scene(s)


def test_radii_change_the_measure(tmp_path):
    """Fatter torsos, a smaller clearance: the radii of the scene are the measure's."""
    thin = compose(load_scene(_crossing_scene(tmp_path, False, lateral=1.0)))
    fat = compose(load_scene(_crossing_scene(tmp_path, False, lateral=1.0,
                                             clearance={"radii": {"torso": 0.3}})))
    a = thin.clearance["after"]["pairs"]["A|B"]["torso_distance_m"]
    b = fat.clearance["after"]["pairs"]["A|B"]["torso_distance_m"]
    assert np.allclose(np.array(a) - np.array(b), 2 * (0.3 - 0.13), atol=2e-5)
    assert dataclasses.replace(thin.scene).clearance.warn_depth == cl.WARN_DEPTH


def test_report_and_folder_carry_the_clearance(tmp_path):
    """The result folder's report.json holds the clearance per pair and segment and the
    overlap warning; report.html embeds the clearance plot (clearance.png)."""
    import json

    from kinesync import write_result

    res = compose(load_scene(_crossing_scene(tmp_path, False)))
    out = write_result(res, tmp_path / "out")
    rep = json.loads((out / "report.json").read_text())
    pair = rep["clearance"]["after"]["pairs"]["A|B"]
    seg = segment(pair, 2)
    assert seg["torso_max_depth_m"] > 0.1 and seg["overlap_frames"]
    first, last = seg["overlap_frames"][0]
    assert all(pair["distance_m"][f] < 0 for f in range(first, last + 1))
    assert rep["parameters"]["path"]["clearance"] is False
    assert rep["parameters"]["clearance"]["warn_depth"] == cl.WARN_DEPTH
    codes = [w["code"] for w in rep["warnings"]]
    assert "overlap" in codes
    assert (out / "clearance.png").read_bytes()[:4] == b"\x89PNG"
    assert "Clearance between performers" in (out / "report.html").read_text()


def test_planted_runs_move_together():
    """A push on a frame of a planted run moves the whole run alike (no foot slide); a
    keyframe in the run stays fixed; frames outside planted runs keep their own push."""
    planted = np.array([False, True, True, False, False, True])   # steps 0..5, frames 0..6
    g = cl._groups(planted)
    assert g.tolist() == [0, 1, 1, 1, 2, 3, 3]
    push = np.zeros((7, 3))
    hit = np.zeros(7, dtype=bool)
    push[2] = [0.1, 0, 0]
    hit[2] = True
    push[4] = [0, 0, 0.05]
    hit[4] = True
    push[6] = [0.2, 0, 0]
    hit[6] = True
    out, on = cl._spread(push, hit, g, np.array([0, 6]))
    assert on.tolist() == [False, True, True, True, True, True, False]
    assert np.array_equal(out[1], [0.1, 0, 0]) and np.array_equal(out[3], [0.1, 0, 0])
    assert np.array_equal(out[4], [0, 0, 0.05]) and np.array_equal(out[5], [0.2, 0, 0])


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_one_pass_equals_the_pairwise_clearance(seed):
    """clearances (every pair at once) gives what clearance gives, for any and torso."""
    rng = np.random.default_rng(seed)
    m, bx, by = 7, 5, 4

    def bodies(b: int) -> cl.Bodies:
        a = rng.normal(size=(m, b, 3))
        return cl.Bodies(a, a + rng.normal(scale=0.3, size=(m, b, 3)),
                         rng.uniform(0.02, 0.2, b), rng.random(b) < 0.5, ("x",) * b)

    x, y = bodies(bx), bodies(by)
    d, dt = cl.clearances(x, y)
    assert np.allclose(d, cl.clearance(x, y)[0])
    assert np.allclose(dt, cl.clearance(x, y, torso_only=True)[0], equal_nan=True)


def test_relation_wins_and_the_warning_says_where(tmp_path):
    """A relation that puts B's torso into A's at keyframe 2: the relation holds exactly,
    the overlap stays there, and the warning names the keyframe."""
    from kinesync.summary import warnings

    (tmp_path / "a.bvh").write_text(tiny_bvh(n=60, speed=1.0))
    (tmp_path / "b.bvh").write_text(tiny_bvh(n=60, seed=1, speed=1.0))
    perf = tiny_performers({"keyframes": [0, 20, 40],
                            "place": {"yaw_deg": 180.0, "translate": [3.0, 0.0, 0.0]}})
    rels = [{"keyframe": 2, "offset": [0.1, 0.0, 0.0]},
            {"keyframe": 3, "offset": [-1.2, 0.0, 0.5]}]
    res = compose(load_scene(write_scene(tmp_path / "scene.toml", perf, rels, output_fps=30,
                                         placement={"orient": False})))
    a, b = res.performers
    k = 1
    got = (b.edited_root[b.take.keyframes[k]] - a.edited_root[a.take.keyframes[k]])[[0, 2]]
    assert np.abs(got - [0.1, 0.0]).max() < 1e-9
    assert res.clearance["apart"]["keyframe_depth_m"]["A|B"][1] > 0.1
    (w,) = [w for w in warnings(res) if w["code"] == "overlap"]
    assert w["keyframes"] == [2] and "keyframe 2" in w["message"]
    assert "relation wins" in w["message"] and "offset apart" in w["hint"]


def test_contact_sets_the_tolerated_overlap(tmp_path):
    """[clearance] contact = 0.3: the walk-through (17 cm deep) is tolerated, nothing pulled."""
    res = compose(load_scene(_crossing_scene(tmp_path, True, clearance={"contact": 0.3})))
    assert res.clearance["apart"]["pulled_frames"] == {"A": 0, "B": 0}


def _skeleton(rng: np.random.Generator, n: int, x0: float):
    """A random skeleton-like figure: hips, spine, neck, head, both arms and legs (names
    from CMU), jittered joint positions over ``n`` frames around x = ``x0`` (Y-up)."""
    names = ["Hips", "Spine", "Neck", "Head", "EndSiteHead", "LeftArm", "LeftForeArm",
             "LeftHand", "EndSiteLeftHand", "RightArm", "RightForeArm", "RightHand",
             "EndSiteRightHand", "LeftUpLeg", "LeftLeg", "LeftFoot", "EndSiteLeftFoot"]
    parents = [-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15]
    rest = np.array([[0, 1.0, 0], [0, 1.3, 0], [0, 1.5, 0], [0, 1.6, 0], [0, 1.75, 0],
                     [0.2, 1.45, 0], [0.45, 1.4, 0], [0.65, 1.35, 0], [0.75, 1.35, 0],
                     [-0.2, 1.45, 0], [-0.45, 1.4, 0], [-0.65, 1.35, 0], [-0.75, 1.35, 0],
                     [0.1, 0.9, 0], [0.1, 0.5, 0], [0.1, 0.05, 0], [0.1, 0.0, 0.15]])
    pos = rest[None] + rng.normal(scale=0.15, size=(n, len(names), 3))
    pos[:, :, 0] += x0 + rng.normal(scale=0.3, size=(n, 1))
    return pos, names, parents


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.5), st.floats(-3.1, 3.1))
def test_a_figure_builds_the_bodies_and_its_reach_bounds_them(seed, apart, turn):
    """A skeleton's figure builds, at any frames, the capsules skeleton_bodies gives; its
    reach (all capsules, torso capsules) bounds every capsule's distance from its centre on
    the ground plane, turned or not; so the centres' distance less the reaches is a lower
    bound of the pulled clearance, and a figure of given capsules equals them."""
    rng = np.random.default_rng(seed)
    n = 12
    params = cl.ClearanceParams()
    figs, full = [], []
    for x0 in (0.0, apart):
        pos, names, parents = _skeleton(rng, n, x0)
        yaw = np.full(n, turn) if rng.random() < 0.5 else rng.uniform(-3, 3, n)
        shift = rng.normal(size=(n, 3)) * [0.1, 0.0, 0.1]
        fig = cl.skeleton_figure(pos, names, parents, yaw, shift, 1, params)
        whole = cl.skeleton_bodies(pos, names, parents, yaw, shift, 1, params)
        some = np.array([1, 5, 7])
        part = fig.build(some)
        assert np.array_equal(part.a, whole.a[some]) and np.array_equal(part.b, whole.b[some])
        assert part.parts == whole.parts and "upper_arm" in whole.parts
        for col, sel in ((0, np.ones(len(whole.radius), bool)), (1, whole.torso)):
            for ends in (whole.a, whole.b):
                far = np.linalg.norm((ends[:, sel] - fig.centre[:, None])[..., [0, 2]],
                                     axis=-1) + whole.radius[sel]
                assert np.all(far.max(axis=1) <= fig.reach[:, col] + 1e-9)
        figs.append(fig)
        full.append(whole)
    d, *_ = cl.pulled_clearance(full[0], full[1], np.full(n, np.inf))
    gap = (np.linalg.norm((figs[0].centre - figs[1].centre)[:, [0, 2]], axis=1)
           - np.maximum(figs[0].reach[:, 0] + figs[1].reach[:, 1],
                        figs[0].reach[:, 1] + figs[1].reach[:, 0]))
    assert np.all(gap <= d + 1e-9)
    given_ = cl.Figure.of(full[0], 1).build(np.arange(n))
    assert np.array_equal(given_.a, full[0].a) and given_.parts == full[0].parts


def test_pulled_clearance_counts_a_limb_only_wholly_in_a_torso():
    """Torso against torso: eq. 18a; an arm against a torso: negative only once the arm's
    capsule is wholly inside the torso's (a hand on a back presses into the capsule);
    an arm against an arm: not counted (limbs may touch)."""
    torso = _capsule(np.array([[0.0, 0.0]] * 3))
    a = np.zeros((3, 1, 3))
    a[:, 0, 1] = 1.0
    a[:, 0, 0] = [0.20, 0.10, 0.05]           # the arm's axis 20, 10, 5 cm from the spine
    b = a.copy()
    b[:, 0, 2] = 0.3                           # a 30 cm forearm, sideways
    arm = cl.Bodies(a, b, np.array([0.05]), np.array([False]), ("forearm",))
    d, _, _, bx, by = cl.pulled_clearance(arm, torso, np.full(3, np.inf))
    assert d == pytest.approx([0.20 - 0.13 + 0.05, 0.10 - 0.08, 0.05 - 0.08])
    assert bx.tolist() == [0, 0, 0] and by.tolist() == [0, 0, 0]
    d2, *_ = cl.pulled_clearance(torso, arm, np.full(3, np.inf))
    assert d2 == pytest.approx(d)
    d3, *_ = cl.pulled_clearance(arm, arm, np.full(3, np.inf))
    assert np.all(np.isinf(d3))
    d4, *_ = cl.pulled_clearance(torso, _capsule(np.array([[0.2, 0.0]] * 3)), 0.0)
    assert d4 == pytest.approx([0.2 - 0.26] * 3)


def _arm_reaching(x: np.ndarray, reach: np.ndarray) -> cl.Bodies:
    """A torso capsule at ground positions x (N, 2) and a forearm from its chest out along
    -x by ``reach`` (N,) metres (Y-up)."""
    t = _capsule(x)
    a = np.zeros((len(x), 1, 3))
    a[:, 0, 0], a[:, 0, 2], a[:, 0, 1] = x[:, 0], x[:, 1], 1.2
    b = a.copy()
    b[:, 0, 0] -= reach
    return cl.Bodies(np.concatenate([t.a, a], axis=1), np.concatenate([t.b, b], axis=1),
                     np.array([0.13, 0.05]), np.array([True, False]), ("torso", "forearm"))


def test_an_arm_into_the_partner_s_torso_is_pulled_out():
    """B stands 0.6 m from A (torsos well apart); mid-segment B's arm reaches 0.7 m, wholly
    into A's torso: the pull moves them apart until it is no deeper than contact; an arm
    that only presses 5 cm into the torso's capsule (a hand on a back) is left as it is."""
    n, fps = 41, 30.0
    xa = np.zeros((n, 2))
    xb = np.zeros((n, 2))
    xb[:, 0] = 0.6
    bump = np.exp(-0.5 * ((np.arange(n) - 20) / 4.0) ** 2)
    keys = [np.array([0, n - 1])] * 2
    times = [np.arange(n) / fps] * 2
    roots = [np.stack([x[:, 0], np.full(n, 1.0), x[:, 1]], axis=1) for x in (xa, xb)]
    zero = [np.zeros((n, 3)), np.zeros((n, 3))]
    for reach, pulled in ((0.6 * bump + 0.05, True), (0.45 * bump + 0.05, False)):
        bodies = [_capsule(xa), _arm_reaching(xb, reach)]
        out, apart = cl.keep_apart(("A", "B"), bodies, times, keys, zero,
                                   _solver(roots, keys, fps), up=1)
        assert (apart.pulled["B"] > 0) is pulled
        moved = [b.moved(d) for b, d in zip(bodies, out, strict=True)]
        d, *_ = cl.pulled_clearance(moved[0], moved[1], np.full(n, np.inf))
        if pulled:
            assert (-d).max() <= cl.CONTACT + cl.TOLERANCE + 1e-9
            assert out[1][20, 0] > 0.0 > out[0][20, 0]        # both moved apart
            assert set(apart.left_parts) <= {"A|B"} and not apart.left_m
        else:
            assert all(np.array_equal(o, z) for o, z in zip(out, zero, strict=True))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_keep_apart_adds_no_slide(seed):
    """Crossing paths with random planted steps: with the planted steps tied in the solve,
    the displacement changes by nothing on any planted step (no foot slide added), the
    keyframes hold, and where a planted run holds a keyframe and the overlap, nothing
    moves there and the frames are reported as pinned."""
    rng = np.random.default_rng(seed)
    n, fps = 61, 30.0
    t = np.linspace(0.0, 1.0, n)[:, None]
    xa = np.hstack([-1.0 + 2.0 * t, 0.05 + 0 * t])
    xb = np.hstack([1.0 - 2.0 * t, 0 * t])
    planted = [rng.uniform(size=n - 1) < 0.6 for _ in range(2)]
    bodies = [_capsule(xa), _capsule(xb)]
    keys = [np.array([0, 10, 50, n - 1])] * 2
    times = [np.arange(n) / fps] * 2
    zero = [np.zeros((n, 3)), np.zeros((n, 3))]
    roots = [np.stack([x[:, 0], np.full(n, 1.0), x[:, 1]], axis=1) for x in (xa, xb)]
    out, apart = cl.keep_apart(("A", "B"), bodies, times, keys, zero,
                               _solver(roots, keys, fps, planted), up=1, planted=planted)
    for d, pl, k in zip(out, planted, keys, strict=True):
        assert np.abs(np.diff(d, axis=0)[pl]).max(initial=0.0) < 1e-12
        assert np.abs(d[k]).max() < 1e-12
        pinned = cl._pinned(n, k, cl._groups(pl))
        assert np.abs(d[pinned]).max() < 1e-12
    assert apart.pulled["A"] > 0 and apart.pulled["B"] > 0       # they cross mid-segment
    moved = [b.moved(d) for b, d in zip(bodies, out, strict=True)]
    dist, *_ = cl.pulled_clearance(moved[0], moved[1], np.full(n, np.inf))
    if not (apart.pinned["A"] or apart.pinned["B"]):
        assert not apart.left_m and (-dist).max() <= cl.CONTACT + cl.TOLERANCE + 1e-9


def test_a_pinned_overlap_is_reported_not_slid():
    """Every step planted: the relations leave no room (the planted run holds both
    keyframes); nothing moves, the overlap is left and said (pinned frames, left_m)."""
    n, fps = 41, 30.0
    t = np.linspace(0.0, 1.0, n)[:, None]
    xa = np.hstack([-0.5 + 1.0 * t, 0 * t])
    xb = np.hstack([0.5 - 1.0 * t, 0 * t])
    planted = [np.ones(n - 1, dtype=bool)] * 2
    keys = [np.array([0, n - 1])] * 2
    zero = [np.zeros((n, 3)), np.zeros((n, 3))]
    out, apart = cl.keep_apart(("A", "B"), [_capsule(xa), _capsule(xb)],
                               [np.arange(n) / fps] * 2, keys, zero,
                               lambda *_: pytest.fail("no solve expected"), up=1,
                               planted=planted)
    assert all(np.array_equal(o, z) for o, z in zip(out, zero, strict=True))
    assert apart.pinned["A"] > 0 and apart.left_m["A|B"] > 0.1
    assert apart.left_parts["A|B"] == {"torso|torso": apart.left_m["A|B"]}
    assert apart.as_dict()["pinned_frames"] == apart.pinned


def test_a_long_timeline_is_measured_every_kth_frame(tmp_path, monkeypatch):
    """Past MEASURE_SAMPLES instants the measure samples every k-th output frame: its lists
    hold the samples (``stride`` k), and its overlap ranges, in output frames, cover the
    frames the full measure finds."""
    scene = load_scene(_crossing_scene(tmp_path, False))
    full = compose(scene).clearance["after"]
    monkeypatch.setattr(cl, "MEASURE_SAMPLES", 12)
    coarse = compose(scene).clearance["after"]
    k = coarse["stride"]
    assert full["stride"] == 1 and k > 1 and coarse["frames"] == full["frames"]
    pf, pc = full["pairs"]["A|B"], coarse["pairs"]["A|B"]
    assert len(pc["distance_m"]) == -(-full["frames"] // k)
    assert pc["distance_m"] == pf["distance_m"][::k]
    assert [s["index"] for s in pf["segments"]] == [s["index"] for s in pc["segments"]]
    for sf, sc in zip(pf["segments"], pc["segments"], strict=True):
        covered = {f for a, b in sc["overlap_frames"] for f in range(a, b + 1)}
        sampled = {f for a, b in sf["overlap_frames"] for f in range(a, b + 1) if f % k == 0}
        assert sampled <= covered


@pytest.mark.parametrize(("depths", "said"), [([0.2, 0.0, 0.0, 0.0], "output frame 0 "),
                                               ([0.2, 0.2, 0.0, 0.2], "output frames 0-1, 3 ")])
def test_overlap_warning_names_its_output_frames(depths, said):
    """The overlap warning's frame ranges are the measured ones, in the singular for one."""
    from types import SimpleNamespace

    from kinesync.summary import overlap_warnings

    pair = {"max_depth_m": max(depths), "torso_max_depth_m": 0.0, "between": ["A", "B"],
            "distance_m": [-d if d else 0.5 for d in depths],
            "segments": [{"index": 1, "max_depth_m": max(depths)}]}
    res = SimpleNamespace(
        clearance={"after": {"pairs": {"A|B": pair}, "stride": 1, "frames": len(depths)},
                   "apart": {}},
        scene=SimpleNamespace(clearance=SimpleNamespace(warn_depth=0.05),
                              path_params=SimpleNamespace(clearance=True)))
    (w,) = overlap_warnings(res)
    assert said in w["message"]
    assert w["output_frames"] == ([[0, 0]] if said.startswith("output frame ") else
                                  [[0, 1], [3, 3]])


def test_the_measure_reports_parts_and_keyframes(tmp_path):
    """The walk-through without clearance: report.json's pair has the overlap per part
    class (their torsos the deepest, as deep as the torso measure) per pair and segment,
    and the overlap at every keyframe (none: the relations stand them apart)."""
    res = compose(load_scene(_crossing_scene(tmp_path, False)))
    pair = res.clearance["after"]["pairs"]["A|B"]
    parts = pair["parts_depth_m"]
    assert max(parts, key=parts.get) == "torso|torso"
    assert parts["torso|torso"] == pytest.approx(pair["torso_max_depth_m"], abs=1e-5)
    assert max(parts.values()) == pytest.approx(pair["max_depth_m"], abs=1e-5)
    assert {"leg|torso", "torso|leg"} <= set(parts)
    assert segment(pair, 2)["parts_depth_m"] == parts
    assert not segment(pair, 1)["parts_depth_m"]
    assert pair["keyframes"] == []     # a keyframe is listed where its bodies overlap
    assert res.clearance["after"]["n_segments"] == 3


def _warned(parts: dict[str, float], keys: list[dict], on: bool = True, pinned: int = 0):
    """overlap_warnings of a hand-made report: one pair, segment 2 of 3 overlapping with
    ``parts``, keyframes ``keys``."""
    from types import SimpleNamespace

    from kinesync.summary import overlap_warnings

    deep = max(parts.values())
    seg = {"index": 2, "max_depth_m": deep, "parts_depth_m": parts}
    pair = {"max_depth_m": deep, "torso_max_depth_m": parts.get("torso|torso", 0.0),
            "between": ["A", "B"], "distance_m": [0.3, -deep, -deep, 0.3],
            "segments": [{"index": 1, "max_depth_m": 0.0}, seg,
                         {"index": 3, "max_depth_m": 0.0}],
            "keyframes": keys}
    res = SimpleNamespace(
        clearance={"after": {"pairs": {"A|B": pair}, "stride": 1, "frames": 4},
                   "apart": {"pinned_frames": {"A": pinned, "B": 0}} if on else None},
        scene=SimpleNamespace(clearance=SimpleNamespace(warn_depth=0.05),
                              path_params=SimpleNamespace(clearance=on)))
    (w,) = overlap_warnings(res)
    return w


def test_the_overlap_warning_names_each_part_with_its_depth():
    """A's arm 19 cm into B's torso while their torsos overlap 8 cm: the warning says both,
    each with its own depth, the deepest first, and the parts shallower than warn_depth
    not; no keyframe relation overlaps them: it names the two keyframes around the
    overlap."""
    keys = [{"index": k, "max_depth_m": 0.0, "parts_depth_m": {}} for k in (1, 2, 3)]
    w = _warned({"arm|torso": 0.19, "torso|torso": 0.08, "arm|arm": 0.03}, keys)
    assert ("A and B overlap: A's arm into B's torso by 19 cm, their torsos by 8 cm, in "
            "segment 2, output frames 1-2") in w["message"]
    assert "arm|arm" not in w["parts_depth_m"] and "arms" not in w["message"]
    assert w["keyframes"] == [2, 3] and "between keyframes 2 and 3" in w["message"]
    assert "add a keyframe between keyframes 2 and 3" in w["hint"]
    w = _warned({"torso|arm": 0.1}, keys, on=False)
    assert "B's arm into A's torso by 10 cm" in w["message"]
    assert "clearance = true" in w["hint"]
    w = _warned({"leg|leg": 0.07}, keys)
    assert "their legs by 7 cm" in w["message"] and "limbs may touch" in w["hint"]
    w = _warned({"torso|torso": 0.07}, keys, pinned=4)
    assert "planted" in w["message"]


def test_the_overlap_warning_names_the_keyframes_whose_relations_put_them_there():
    """The relation at keyframe 3 itself puts A's hand 9 cm into B's torso: the warning
    names keyframe 3 with the part and its depth, and that a relation wins."""
    keys = [{"index": 1, "max_depth_m": 0.0, "parts_depth_m": {}},
            {"index": 2, "max_depth_m": 0.02, "parts_depth_m": {"arm|torso": 0.02}},
            {"index": 3, "max_depth_m": 0.09, "parts_depth_m": {"arm|torso": 0.09}}]
    w = _warned({"arm|torso": 0.12}, keys)
    assert w["keyframes"] == [3]
    assert ("the relation at keyframe 3 (A's arm into B's torso by 9 cm) puts them there, "
            "and a relation wins over the clearance") in w["message"]
    assert "offset apart at keyframe 3" in w["hint"]


def test_in_a_crowd_the_overlap_warning_names_the_pair_s_own_moments():
    """Five events cut the scene; C and D overlap in segment 3, whose bounds are events of
    A and B only: the warning names the moments of C's and D's own events around it
    (the start, and their meeting after it), not the others'."""
    from types import SimpleNamespace

    from kinesync.scene import Event
    from kinesync.summary import overlap_warnings

    events = [Event(at=(("A", 10), ("B", 10)), label="A meets B"),
              Event(at=(("A", 20), ("B", 20)), label="A leaves B"),
              Event(at=(("C", 30), ("D", 30)), label="C meets D")]
    tm = np.array([1.0, 2.0, 3.0])
    seg = {"index": 3, "max_depth_m": 0.2, "parts_depth_m": {"torso|torso": 0.2}}
    pair = {"max_depth_m": 0.2, "torso_max_depth_m": 0.2, "between": ["C", "D"],
            "distance_m": [0.3, -0.2, -0.2, 0.3],
            "segments": [seg], "keyframes": [{"index": 1, "max_depth_m": 0.0}]}
    res = SimpleNamespace(
        clearance={"after": {"pairs": {"C|D": pair}, "stride": 1, "frames": 4,
                             "n_segments": 4}, "apart": {"pinned_frames": {}}},
        scene=SimpleNamespace(clearance=SimpleNamespace(warn_depth=0.05), all_events=events,
                              path_params=SimpleNamespace(clearance=True)),
        timing=SimpleNamespace(event_times=tm))
    (w,) = overlap_warnings(res)
    assert w["keyframes"] == [1, 4]
    assert "between the start and C meets D, whose relations bring them there" in w["message"]
    assert "A leaves B" not in w["message"] and "A meets B" not in w["message"]
