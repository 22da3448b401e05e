"""A crowd: `kinesync new --crowd` writes a ring or a grid of meetings from a few
takes; a 30-performer scene of events composes with every relation held, each take file
read once, and its clearance report is the exhaustive one on the pairs that came near."""

from __future__ import annotations

import importlib
import tomllib

import numpy as np
import pytest

from kinesync import compose, load_scene
from kinesync.cli import main as cli
from kinesync.method import clearance as cl
from kinesync.method import events as evm
from kinesync.tools import crowd

from .inputs import tiny_bvh


@pytest.fixture
def takes(tmp_path):
    (tmp_path / "a.bvh").write_text(tiny_bvh(n=90, speed=0.6))
    (tmp_path / "b.bvh").write_text(tiny_bvh(n=80, seed=1, speed=0.4))
    return tmp_path


def _crowd(folder, n: int, *more: str):
    out = folder / f"crowd{n}.toml"
    assert cli(["new", str(folder / "a.bvh"), str(folder / "b.bvh"), "--units", "m",
                "--crowd", str(n), "--out", str(out), "--force", *more]) == 0
    return out


@pytest.mark.parametrize("layout", ["ring", "grid"])
def test_neighbours_meet_in_rounds_and_every_performer_is_reached(layout):
    """Every round pairs each performer at most once, the pairs are neighbours, and the
    meetings link every performer (one group)."""
    for n in (2, 3, 7, 16, 30, 101):
        rounds = crowd.rounds_pairs(n, layout, 4)
        xy, _ = crowd.sites(n, layout, 2.0)
        for pairs in rounds:
            who = [p for pair in pairs for p in pair]
            assert len(who) == len(set(who))
            for i, j in pairs:
                assert np.linalg.norm(xy[i] - xy[j]) <= 2.0 + 1e-9
        events = [{i: 0, j: 0} for pairs in rounds for i, j in pairs]
        assert len(evm.groups(events, n)) == 1, (layout, n)


def test_a_30_performer_crowd_holds_every_relation(takes, monkeypatch):
    """30 performers from two takes on a ring: every meeting puts the two roots at the
    meeting distance (1 mm) at one output time, each take file is read once, and the
    clearance report names the pairs that never came near."""
    import kinesync.take as take_module

    path = _crowd(takes, 30, "--meet", "1.5")
    scene = load_scene(path)
    assert len(scene.performers) == 30 and len(scene.events) == 60
    reads = []
    real = take_module.read_source
    monkeypatch.setattr(take_module, "read_source",
                        lambda spec, *a, **k: reads.append(spec.bvh) or real(spec, *a, **k))
    res = compose(scene)
    assert len(reads) == 2                       # two take files for thirty performers
    idx = {n: i for i, n in enumerate(scene.names)}
    tm = res.timing
    for e, ev in enumerate(scene.all_events):
        (p, fp), (q, fq) = ev.at
        a, b = res.performers[idx[p]], res.performers[idx[q]]
        gap = (b.edited_root[fq] - a.edited_root[fp])[[0, 2]]
        assert abs(np.linalg.norm(gap) - 1.5) < 1e-3, ev.title
        assert a.after.frame_times[fp] == pytest.approx(tm.event_times[e], abs=1e-9)
        assert b.after.frame_times[fq] == pytest.approx(tm.event_times[e], abs=1e-9)
    after = res.clearance["after"]
    assert len(after["pairs"]) + len(after["never_near"]) == 30 * 29 // 2
    assert 29 <= len(after["pairs"]) < 30 * 29 // 4      # neighbours, not everyone
    for pair in after["pairs"].values():
        assert pair["min_distance_m"] is None or pair["min_distance_m"] < 10.0


def test_the_crowd_s_report_is_the_exhaustive_report_on_the_pairs_that_came_near(
        takes, monkeypatch):
    """The composed 30-performer crowd measured pair by pair (every one of the 435) gives
    the same numbers on the pairs the broad phase kept, and every other pair stayed farther
    apart than ``near_m``; the path's pull is the same."""
    comp = importlib.import_module("kinesync.compose")
    scene = load_scene(_crowd(takes, 30, "--meet", "1.5"))
    res = compose(scene)
    real = cl.measure
    monkeypatch.setattr(comp.clearance, "measure",
                        lambda *a, **k: real(*a, **{**k, "exhaustive": True}))
    full = compose(scene)
    for a, b in zip(res.performers, full.performers, strict=True):
        assert np.array_equal(a.after.displacement, b.after.displacement)
    for view in ("after", "before"):
        got, want = res.clearance[view], full.clearance[view]
        assert len(want["pairs"]) == 435 and not want["never_near"]
        for key, pair in want["pairs"].items():
            if key in got["pairs"]:
                assert got["pairs"][key] == pair
            else:
                assert key in got["never_near"]
                assert pair["min_distance_m"] is None or pair["min_distance_m"] >= cl.NEAR_M


def test_a_grid_and_shared_keyframes(takes):
    """A grid of 12 composes; the shared form writes keyframes for everyone and a relation
    of every performer to the first (their places), which hold."""
    res = compose(load_scene(_crowd(takes, 12, "--layout", "grid")))
    assert len(res.performers) == 12
    path = _crowd(takes, 9, "--shared", "--rounds", "2")
    data = tomllib.loads(path.read_text())
    assert all(len(p["keyframes"]) == 3 for p in data["performers"])
    assert {tuple(r["between"])[0] for r in data["relations"]} == {"A1"}
    res = compose(load_scene(path))
    a = res.performers[0]
    for r in data["relations"]:
        b = next(p for p in res.performers if p.take.name == r["between"][1])
        k = r["keyframe"] - 1
        off = b.edited_root[b.take.keyframes[k]] - a.edited_root[a.take.keyframes[k]]
        assert np.allclose(off[[0, 2]], np.array(r["offset"])[[0, 2]], atol=1e-6)


@pytest.mark.parametrize(("args", "said"), [
    (["--crowd", "12", "--layout", "grid", "--rounds", "2"], "--rounds: a grid needs at least 4"),
    (["--crowd", "1"], "--crowd: a crowd has 2 to"),
    (["--crowd", "4", "--contact", "rHand"], "--contact: two joints"),
    (["--crowd", "4", "--spacing", "0"], "--spacing: the spacing must be positive")])
def test_crowd_errors_name_the_option(takes, capsys, args, said):
    out = takes / "c.toml"
    assert cli(["new", str(takes / "a.bvh"), "--units", "m", "--out", str(out), *args]) == 2
    assert said in capsys.readouterr().err
    assert not out.exists()


def test_one_take_needs_a_crowd(takes, capsys):
    """`new` with one take is a crowd of it; without --crowd it asks for two takes."""
    out = takes / "c.toml"
    assert cli(["new", str(takes / "a.bvh"), "--units", "m", "--out", str(out)]) == 2
    assert "two or more takes" in capsys.readouterr().err
    assert cli(["new", str(takes / "a.bvh"), "--units", "m", "--out", str(out),
                "--crowd", "5"]) == 0
    assert len(load_scene(out).performers) == 5


@pytest.fixture(scope="module")
def crowd_result(tmp_path_factory):
    """A 30-performer ring edited to a result folder (report.html, the viewer's export, a
    USD stage)."""
    folder = tmp_path_factory.mktemp("crowd")
    (folder / "a.bvh").write_text(tiny_bvh(n=90, speed=0.6))
    (folder / "b.bvh").write_text(tiny_bvh(n=80, seed=1, speed=0.4))
    scene = _crowd(folder, 30, "--meet", "1.5")
    out = folder / "res"
    assert cli(["edit", str(scene), "--out", str(out)]) == 0
    return out


def test_a_crowd_s_report_folds_and_shows_the_crowd(crowd_result):
    """report.html of a crowd: its per-performer tables fold, its timing is each
    performer's own, its figures are the crowd from above, ten performers' own and the
    deepest pairs' clearance; report.json names the pairs never near."""
    import json

    page = (crowd_result / "report.html").read_text()
    assert "A crowd of 30 performers" in page and page.count("<details") >= 30
    assert "Timing of each performer" in page and "a crowd of 30 from above" not in page
    assert "A crowd of 30 from above" in page
    assert len(list(crowd_result.glob("performer_*.png"))) == 10
    assert "10 of 30 performers drawn" in page
    rep = json.loads((crowd_result / "report.json").read_text())
    after = rep["clearance"]["after"]
    assert len(after["pairs"]) + len(after["never_near"]) == 435
    came = sum(1 for q in after["pairs"].values()
               if q["min_distance_m"] is not None and q["min_distance_m"] < after["near_m"])
    assert (f"{came} pairs came within 0.50 m of each other ({len(after['pairs'])} pairs "
            "measured, the others never came that near") in page
    assert after["n_segments"] == len(rep["segments"])


def test_a_crowd_s_page_and_stage(crowd_result, tmp_path):
    """The viewer's page data: thirty colours of their own, the page budget shared; the USD
    stage has one prim per performer under /World, named as the performer."""
    from pxr import Usd

    from kinesync.export.usd import ROOT, export_usd
    from kinesync.viewer import load_scene_data

    data = load_scene_data(crowd_result)
    colours = [p["color"] for p in data["performers"]]
    assert len(set(colours)) == 30
    assert data["frame_budget"]["page_floats"] > 0
    stage = Usd.Stage.Open(str(export_usd(crowd_result, tmp_path / "crowd.usda")))
    names = [c.GetName() for c in stage.GetPrimAtPath(ROOT).GetChildren()
             if c.GetTypeName() == "Xform"]
    assert sorted(names) == sorted(p["name"] for p in data["performers"])


def test_an_export_past_the_page_budget_thins_and_says_so(crowd_result, tmp_path,
                                                         monkeypatch):
    """With a page budget too small for thirty skeletons, the export keeps every k-th
    frame of each and the page says so; the live page streams them instead."""
    from kinesync.viewer import scene_data

    monkeypatch.setattr(scene_data, "PAGE_FLOATS", 30 * 2 * 60 * 9 * 3 // 2)
    data, _ = scene_data.load_view(crowd_result, export=True)
    strides = {p["skeleton"]["after"]["stride"] for p in data["performers"]}
    assert min(strides) >= 2
    assert any("keep every" in w and "30 of 30 performers" in w and "-th" not in w
               for w in data["warnings"])
    live, arrays = scene_data.load_view(crowd_result)
    assert all(p["skeleton"]["after"]["chunked"] for p in live["performers"])
    assert not any("keep every" in w for w in live["warnings"])


@pytest.mark.browser
def test_the_crowd_s_legend_folds_and_filters(browser, crowd_result, tmp_path):
    """In the exported page of thirty performers the legend and the performer table are a
    folded list with a filter; a box hides its performer (bodies and path), "none" and
    "all" act on the performers the filter shows."""
    from kinesync.viewer import export_html

    out = export_html(crowd_result, tmp_path / "crowd.html")
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    logs: list[str] = []
    page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
    page.goto(out.as_uri())
    page.wait_for_function("window.kinesync && window.kinesync.ready", timeout=90_000)
    assert page.locator("#crowd summary").inner_text().startswith("30 performers")
    assert not page.locator("#legend").is_visible()           # folded
    page.locator("#crowd summary").click()
    page.fill("#crowd-filter", "A1")
    shown = [d for d in page.locator("#legend > div").all() if d.is_visible()]
    assert [d.locator("b").inner_text() for d in shown] == [f"A{k}" for k in range(10, 16)]
    page.locator("#crowd-none").click()
    still = set(page.evaluate("window.kinesync.shown()"))
    assert "A12" not in still and "A01" in still and len(still) == 30 - 6
    page.fill("#crowd-filter", "")
    page.locator("#crowd-all").click()
    assert len(page.evaluate("window.kinesync.shown()")) == 30
    page.locator("#legend input[data-performer='B03']").uncheck()
    assert "B03" not in page.evaluate("window.kinesync.shown()")
    assert "30 performers (29 shown)" in page.locator("#crowd summary").inner_text()
    assert logs == [] and page.evaluate("window.kinesync.errors") == []
    page.close()


def test_a_pairs_clearance_plot_marks_its_own_events(takes):
    """The clearance figure marks on a pair's plot the events either of the two plays (a
    ring of 12 has 24 meetings, each performer 4), all of them for shared keyframes."""
    from kinesync.report import plots

    res = compose(load_scene(_crowd(takes, 12)))
    events = res.scene.all_events
    for a, b in (("A1", "B1"), ("A1", "A6")):
        got = plots._pair_event_times(res, [a, b])
        want = [res.timing.event_times[k] for k, e in enumerate(events)
                if {a, b} & set(e.names)]
        assert np.array_equal(got, want) and 0 < len(got) < len(events)
    shared = compose(load_scene(_crowd(takes, 4, "--shared", "--rounds", "2")))
    assert np.array_equal(plots._pair_event_times(shared, ["A1", "B2"]),
                          shared.timing.event_times)
