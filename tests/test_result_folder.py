"""The result folder (kinesync.result_folder, kinesync.layout): written, read back, equal;
each cross-field check of the reader refuses its tampered case, naming the field."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from kinesync import layout
from kinesync.errors import InputError
from kinesync.meshout import nearest_frames
from kinesync.pipeline import edit
from kinesync.result_folder import SCHEMA, read_report, read_result

SRC = Path(__file__).resolve().parents[1] / "src" / "kinesync"


@pytest.fixture(scope="module")
def written(demo_session, tmp_path_factory):
    """The demo edited in memory and into a folder: (result, folder)."""
    out = tmp_path_factory.mktemp("rf") / "out"
    result = edit(demo_session / "input" / "scene.toml", out)
    return result, out


def test_write_then_read_is_the_result(written):
    result, out = written
    folder = read_result(out)
    rep = folder.report
    # the report: the summary, plus what the writer added
    writer_only = {"schema", "provenance"}
    assert rep["schema"] == SCHEMA and set(rep) - set(result.summary) == writer_only
    for key, value in result.summary.items():
        if key == "performers":
            for got, want in zip(rep[key], value, strict=True):
                assert {k: v for k, v in got.items() if k != "files"} == \
                    {k: v for k, v in want.items() if k != "files"}
                assert want["files"].items() <= got["files"].items()
        elif key == "sound":
            assert {k: v for k, v in rep[key].items() if k != "mix"} == \
                {k: v for k, v in value.items() if k != "mix"}
        else:
            assert rep[key] == value, key
    # the timeline (timeline.csv, each root CSV) as composed, to the text's precision
    after = result.timeline("after")
    assert np.allclose(folder.times, after.times, atol=1e-9)
    for i, p in enumerate(folder.performers):
        sf = after.source_frames[i]
        got = folder.source_frames[p.name]
        assert np.array_equal(np.isnan(got), np.isnan(sf))
        assert np.allclose(got[~np.isnan(sf)], sf[~np.isnan(sf)], atol=1e-6)
        assert p.root_csv == out / layout.root_csv(p.name)
        assert p.bvh == out / layout.bvh(p.name) and p.bvh.is_file()
        assert p.audio == out / layout.audio(p.name)
    # the mesh timeline: which source frame each output frame shows
    b = next(p for p in folder.performers if p.mesh is not None)
    k = result.names.index(b.name)
    assert np.array_equal(b.mesh.after, nearest_frames(after.source_frames[k]))
    assert b.mesh.path == out / layout.mesh_timeline(b.name)
    assert folder.sound is not None and folder.sound.mix == out / layout.MIX
    assert folder.sound.before == out / layout.MIX_BEFORE


def test_a_folder_read_twice_is_the_same(written):
    _, out = written
    a, b = read_result(out), read_result(out)
    assert a.report == b.report and np.array_equal(a.times, b.times)


def _tampered(out: Path, tmp_path: Path, change) -> Path:
    d = tmp_path / "t"
    shutil.copytree(out, d)
    rep = json.loads((d / layout.REPORT).read_text())
    change(rep)
    (d / layout.REPORT).write_text(json.dumps(rep))
    return d


@pytest.mark.parametrize(("change", "where", "what"), [
    (lambda r: r.__setitem__("names", ["B", "A"]), "names", "the performers' names"),
    (lambda r: r["events"][1]["performers"]["A"].__setitem__("frame", 100_000),
     "events[1].performers.A.frame", "a frame of performer 'A'"),
    (lambda r: r["events"][1]["performers"].__setitem__(
        "C", r["events"][1]["performers"]["A"]), "events[1].performers.C.frame",
     "tables of the performers"),
    (lambda r: r["events"][1]["relations"][0].__setitem__("between", ["A", "Z"]),
     "events[1].relations[0].between", "two of the performers"),
    (lambda r: r["segments"][0]["performers"]["B"].__setitem__("frames", [0, 99_999]),
     "segments[0].performers.B.frames", "a frame of performer 'B'"),
    (lambda r: r["performers"][0].__setitem__("flights", [[0, 99_999]]),
     "performers[0].flights[0]", "frames of the take"),
    # the schema's
    (lambda r: r.pop("schema"), "schema", "layout version None"),
    (lambda r: r.__setitem__("output_fps", "60"), "output_fps", "must be of type number"),
    (lambda r: r["performers"][1].__setitem__("kind", "video"), "performers[1].kind",
     "must be one of"),
])
def test_a_tampered_report_is_refused_naming_the_field(written, tmp_path, change, where,
                                                       what):
    d = _tampered(written[1], tmp_path, change)
    with pytest.raises(InputError) as e:
        read_report(d)
    assert e.value.where == where and what in str(e.value), str(e.value)
    assert str(d / layout.REPORT) in str(e.value)


def test_a_tampered_mesh_timeline_is_refused_naming_the_field(written, tmp_path):
    d = tmp_path / "t"
    shutil.copytree(written[1], d)
    path = d / layout.mesh_timeline("B")
    tl = json.loads(path.read_text())
    tl["frames"][2]["displacement_m"] = [0.0, "x", 0.0]
    path.write_text(json.dumps(tl))
    with pytest.raises(InputError) as e:
        read_result(d)
    assert e.value.where == "frames[2].displacement_m[1]"
    assert "must be of type number" in str(e.value) and "timeline.json" in str(e.value)


def test_the_folders_file_names_are_spelled_in_layout_only():
    """Every other module asks kinesync.layout for a file of the result folder."""
    names = [v for k, v in vars(layout).items() if k.isupper() and isinstance(v, str)
             and "." in v]   # "frames" (MATERIALIZED) is every module's word
    assert len(names) >= 10
    spelled = re.compile("|".join(re.escape(f'"{n}"') for n in names)
                         + r'|/ f"\{[^}]+\}\.(?:wav|bvh)"|f"\{[^}]+\}(?:_root\.csv|_before\.bvh)"'
                         r'|f"performer_\{')
    inputs = {"layout.py", "benchmark.py"}   # benchmark.py names the takes it generates
    found = [f"{p.relative_to(SRC)}:{i}" for p in SRC.rglob("*.py") if p.name not in inputs
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if spelled.search(line) and not line.lstrip().startswith(("#", "kinesync."))]
    assert not found, found


def test_the_reader_never_imports_the_writer():
    """result_folder (the one reader) stands without result_writer (the one writer): a tool
    that reads results loads no writing code."""
    import ast

    tree = ast.parse((SRC / "result_folder.py").read_text())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any("result_writer" in n for n in names), names
