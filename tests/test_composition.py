"""One typed composition: :meth:`Composition.of_result` (in memory) and
:meth:`Composition.read` (the result folder that result writes) hold the same composition:
every field both hold is equal (within the text precision of the folder's CSVs and BVHs:
1e-9 for times and source frames, 1e-6 for positions and angles)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from kinesync.composition import Composition
from kinesync.errors import InputError


@pytest.fixture(scope="module")
def both(demo_session, demo_composed):
    from kinesync.sound import attach

    # the demo's folder was written with its sound read (kinesync.edit)
    return (Composition.of_result(attach(demo_composed)),
            Composition.read(demo_session / "result"))


def _nan_close(a: np.ndarray, b: np.ndarray, tol: float, rel: float = 0.0) -> None:
    """Equal NaN rows; elsewhere within ``tol`` plus ``rel`` times the value (timeline.csv
    holds 9 significant digits)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    assert (np.abs(a[ok] - b[ok]) <= tol + rel * np.abs(b[ok])).all()


def test_scene_fields(both):
    mem, disk = both
    assert mem.in_memory and not disk.in_memory
    assert mem.names == disk.names == ["A", "B"]
    assert mem.up == disk.up and mem.output_fps == disk.output_fps
    _nan_close(mem.times, disk.times, 1e-9, 1e-8)
    _nan_close(mem.before_times, disk.before_times, 1e-12)   # computed alike
    assert (mem.sound is None) == (disk.sound is None)
    assert disk.sound is not None and disk.sound.files is not None
    assert mem.sound is not None and mem.sound.files is None and mem.sound.scene is not None


def test_report_is_report_json_less_what_the_writer_adds(both):
    mem, disk = both
    written = copy.deepcopy(disk.report)
    for key in ("provenance", "schema"):
        written.pop(key)
    written["sound"].pop("mix")
    for p in written["performers"]:
        p["files"].pop("audio", None)
    assert written == mem.report
    for name in ("events", "segments", "metrics", "warnings", "clearance", "relations"):
        assert getattr(mem, name) == getattr(disk, name), name
    assert mem.relations and mem.events


def test_performers(both):
    mem, disk = both
    for pm, pd in zip(mem.performers, disk.performers, strict=True):
        assert (pm.name, pm.kind, pm.index, pm.source_frames) == (
            pd.name, pd.kind, pd.index, pd.source_frames)
        assert pm.source_fps == pd.source_fps
        assert pm.metres_per_unit == pd.metres_per_unit
        for mode in ("after", "before"):
            _nan_close(pm.frames[mode], pd.frames[mode], 1e-9, 1e-8)
        _nan_close(pm.roots["after"], pd.roots["after"], 1e-6)   # the root CSV's text
        assert (pm.skeleton is None) == (pd.skeleton is None)
        assert (pm.mesh is None) == (pd.mesh is None)
        assert (pm.audio is None) and pd.audio is not None and pd.audio.name == f"{pm.name}.wav"


def test_skeletons(both):
    mem, disk = both
    for pm, pd in zip(mem.performers, disk.performers, strict=True):
        if pm.skeleton is None:
            continue
        assert pd.skeleton is not None
        assert pm.skeleton.node_names == pd.skeleton.node_names
        assert pm.skeleton.bones == pd.skeleton.bones
        # the unedited root: the BVH's %.6f rows
        _nan_close(pm.roots["before"], pd.roots["before"], 1e-6)
        for mode in ("after", "before"):
            vm, vd = pm.skeleton.view(mode), pd.skeleton.view(mode)
            assert vm.channels.shape == vd.channels.shape
            assert np.abs(vm.channels - vd.channels).max() < 1e-6   # "%.6f" rows
            assert np.abs(vm.posed - vd.posed).max() < 1e-6
            # memory blends the source poses between frames, the BVH slerps: millimetres
            assert vm.positions.shape == vd.positions.shape
            assert np.abs(vm.positions - vd.positions).max() < 1e-2


def test_mesh_frames(both):
    mem, disk = both
    pm = next(p for p in mem.performers if p.mesh is not None)
    pd = next(p for p in disk.performers if p.name == pm.name)
    assert pd.mesh is not None and pm.mesh is not None
    tm, td = pm.mesh.timeline, pd.mesh.timeline
    assert np.array_equal(tm.after, td.after) and np.array_equal(tm.before, td.before)
    assert tm.format == td.format and tm.metres_per_unit == td.metres_per_unit
    assert {s: f.name for s, f in tm.file_of.items()} == {s: f.name for s, f in td.file_of.items()}
    assert tm.sources == td.sources
    assert tm.before_yaw_deg == pytest.approx(td.before_yaw_deg, abs=1e-9)
    assert tm.before_offset_m == pytest.approx(td.before_offset_m, abs=1e-9)
    for s, d in td.displacement_of.items():   # rounded to 1e-6 file units when written
        assert tm.displacement_of[s] == pytest.approx(d, abs=1e-6)
    # the real difference, as data: memory shows the source frames under a transform, the
    # folder its rewritten frames
    assert pd.mesh.transform is None and pd.mesh.checked
    assert pm.mesh.transform is not None and not pm.mesh.checked
    assert sorted(pm.mesh.transform) == sorted(tm.file_of)
    assert all(f.parent == td.dir for f in td.file_of.values())
    for s in td.displacement_of:
        np.testing.assert_allclose(pm.rigid["after"].shift[s], pd.rigid["after"].shift[s],
                                   atol=1e-6)


def test_a_folder_reads_its_skeletons_when_asked(demo_session):
    comp = Composition.read(demo_session / "result")
    view = comp.performers[0].skeleton.after
    assert "rig" not in vars(view) and "positions" not in vars(view)
    assert view.positions.shape[0] == np.isfinite(comp.performers[0].frames["after"]).sum()
    assert "positions" in vars(view) and view.rig.n_frames == view.positions.shape[0]


def test_read_keeps_the_folder_checks(demo, tmp_path):
    (demo / "result" / "timeline.csv").write_text("nonsense\n")
    with pytest.raises(InputError, match="timeline.csv"):
        Composition.read(demo / "result")
    with pytest.raises(InputError):
        Composition.read(tmp_path)
