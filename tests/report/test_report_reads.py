"""Report figures and tables a director can read."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinesync.report import html, plots


def test_lowpass_acceleration_recovers_the_motion_under_mocap_noise():
    """Raw second differences of 120 fps positions with 0.5 mm noise are ±100 m/s²; the
    stated low-pass gives back the acceleration of the motion itself."""
    fps = 120.0
    t = np.arange(int(6 * fps)) / fps
    rng = np.random.default_rng(0)
    true = np.zeros((len(t), 3))
    true[:, 0] = 0.4 * np.sin(2 * math.pi * 0.5 * t)
    true[:, 2] = 0.1 * t
    noisy = true + rng.normal(scale=0.0005, size=true.shape)
    from kinesync.metrics import accelerations

    raw = accelerations(noisy, t)
    assert np.nanstd(raw[:, 0]) > 10.0                 # noise, not motion
    tu, acc = plots.lowpass_acceleration(noisy, t)
    want = -0.4 * (2 * math.pi * 0.5) ** 2 * np.sin(2 * math.pi * 0.5 * tu)
    inner = (tu > 1.0) & (tu < 5.0)
    assert np.abs(acc[inner, 0] - want[inner]).max() < 0.15     # m/s², of a 3.9 m/s² swing
    assert np.abs(acc[inner, 2]).max() < 0.15
    assert "Butterworth" in plots.LOWPASS_TEXT and f"{plots.LOWPASS_HZ:g} Hz" in plots.LOWPASS_TEXT


def test_lowpass_handles_retimed_tracks():
    """After the edit the frame times are not uniform: resampled before filtering."""
    fps = 120.0
    src_t = np.arange(600) / fps
    times = src_t ** 1.1                              # monotone, non-uniform
    x = np.zeros((600, 3))
    x[:, 0] = times ** 2                              # a = 2 in output time
    tu, acc = plots.lowpass_acceleration(x, times)
    assert np.all(np.diff(tu) > 0)
    inner = (tu > 1.0) & (tu < tu[-1] - 1.0)           # away from the filter's ends
    assert acc[inner, 0] == pytest.approx(2.0, abs=0.05)


def test_residual_table_names_the_pair_with_three_performers():
    kr = {"events": [2, 2, 3], "between": [["A", "B"], ["A", "C"], ["B", "C"]],
          "before": {"time_ms": [1.0, 2.0, 3.0], "position_cm": [4.0, 5.0, 6.0],
                     "max_time_ms": 3.0, "max_position_cm": 6.0},
          "after": {"time_ms": [0.0, 0.0, 0.0], "position_cm": [0.0, 0.0, 0.0],
                    "max_time_ms": 0.0, "max_position_cm": 0.0}}
    three = html.residual_table(kr, ["A", "B", "C"])
    assert "pair" in three and "A–C" in three and "B–C" in three
    two = html.residual_table({**kr, "events": [2], "between": [["A", "B"]],
                               "before": {**kr["before"], "time_ms": [1.0],
                                          "position_cm": [4.0]},
                               "after": {**kr["after"], "time_ms": [0.0],
                                         "position_cm": [0.0]}}, ["A", "B"])
    assert "pair" not in two


@pytest.fixture(scope="module")
def turned_result(turned_pair_scene):
    """19_01 turned 100° (and shifted) with the true relations, the bound opened to 180°."""
    from kinesync.compose import compose
    from kinesync.scene import load_scene

    return compose(load_scene(turned_pair_scene(placement={"max_turn_deg": 180})))


def test_turned_performer_drawn_in_the_metrics_frame(turned_result):
    """The per-performer figure draws "before" turned as fitted (the naturalness metrics'
    frame), not the unturned take, which lies metres away and looks mirrored."""
    r = turned_result
    p = r.performers[1]
    assert abs(r.orientation["B"].yaw_deg + 100.0) < 0.1
    tr = plots.performer_tracks(r, 1)
    g = [0, 2]
    drawn = np.linalg.norm((tr["before"] - tr["after"])[:, g], axis=1)
    unturned = np.linalg.norm(((p.take.root + p.before.displacement)
                               - tr["after"])[:, g], axis=1)
    assert drawn.max() < 0.05          # the true relations: the path edit is tiny
    assert unturned.max() > 0.5
    assert tr["before_times"] == pytest.approx(p.unedited.frame_times)
    assert "turned" in tr["before_label"] and "-100" in tr["before_label"]


def test_mesh_and_skeleton_performer_is_a_3d_video(demo_composed):
    """The demo's B is a mesh sequence with a fitted skeleton: a 3D video, not "bvh"."""
    from kinesync.summary import report_dict

    rep = report_dict(demo_composed)
    b = next(p for p in rep["performers"] if p["name"] == "B")
    a = next(p for p in rep["performers"] if p["name"] == "A")
    assert b["kind"] == "mesh+bvh" and b["label"] == "3D video with skeleton"
    assert a["kind"] == "bvh" and a["label"] == "skeleton"
    page = html.render(rep, [])
    assert "3D video with skeleton" in page


def test_only_performers_in_performer_colours(demo_composed, monkeypatch):
    """The per-performer figure draws the feet (and a mesh's bottom) in grey: a performer
    colour (kinesync.style) marks that performer only, never a foot of A or B."""
    from matplotlib.colors import to_hex

    from kinesync.style import PERFORMER_COLOURS, performer_colour

    figs = []
    monkeypatch.setattr(plots, "_png", lambda fig: figs.append(fig) or b"")
    for i in range(len(demo_composed.performers)):
        plots.performer_figure(demo_composed, i)
        ax_h = figs[-1].axes[4]                      # foot height (row 3, left)
        assert ax_h.get_title() == "foot height"
        own = performer_colour(i)
        for line in ax_h.get_lines():
            c = to_hex(line.get_color())
            assert c not in PERFORMER_COLOURS or c == own, (line.get_label(), c)
        feet = [ln for ln in ax_h.get_lines() if not ln.get_label().startswith("_")
                and "threshold" not in ln.get_label() and "contact" not in ln.get_label()]
        assert feet and all(to_hex(ln.get_color()) not in PERFORMER_COLOURS for ln in feet)


def test_the_grids_of_plots_fit_their_figures(demo_composed, monkeypatch):
    """The per-performer and clearance figures have fixed margins (no constrained layout,
    which took half of each figure's time): every title, label and tick label lies inside
    the figure and no two axes' boxes (with their labels) overlap."""
    figs = []
    monkeypatch.setattr(plots, "_png", lambda fig: figs.append(fig) or b"")
    for i in range(len(demo_composed.performers)):
        plots.performer_figure(demo_composed, i)
    plots.clearance_figure(demo_composed)
    assert len(figs) == len(demo_composed.performers) + 1
    for fig in figs:
        r = fig.canvas.get_renderer()
        w, h = fig.bbox.width, fig.bbox.height
        boxes = [ax.get_tightbbox(r) for ax in fig.axes]
        for b in boxes:
            assert b.x0 >= -1 and b.y0 >= -1 and b.x1 <= w + 1 and b.y1 <= h + 1, b
        for k, a in enumerate(boxes):
            for b in boxes[k + 1:]:
                ox = min(a.x1, b.x1) - max(a.x0, b.x0)
                oy = min(a.y1, b.y1) - max(a.y0, b.y0)
                assert ox <= 1 or oy <= 1, (a, b)
        title = fig._suptitle
        if title is not None:
            e = title.get_window_extent(r)
            assert e.y1 <= h + 1 and all(e.y0 > b.y1 - 1 for b in boxes[:2])
