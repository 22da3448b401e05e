"""The result as a published contract (kinesync.contract): the committed JSON Schemas are
the ones generated from the types, real reports and timelines satisfy them, and a report
with a wrong type, a number out of range or no ``schema`` key does not."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from kinesync import compose, contract, load_scene
from kinesync.cli import main as cli

from .inputs import tiny_bvh

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kind", sorted(contract.SCHEMA_FILES))
def test_the_committed_schema_is_the_generated_one(kind):
    """Change a type of kinesync.contract and this fails until ``python -m
    kinesync.contract`` writes the schemas again."""
    committed = (contract.SCHEMA_DIR / contract.SCHEMA_FILES[kind]).read_text()
    assert committed == contract.schema_text(kind)
    # where the docs say it is, and a valid draft 2020-12 schema
    docs = ROOT / "docs" / "schema" / contract.SCHEMA_FILES[kind]
    assert docs.read_text() == committed
    doc = json.loads(committed)
    assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(doc)


def _demo_report(demo_session: Path) -> dict:
    return json.loads((demo_session / "result" / "report.json").read_text())


def test_a_real_report_and_timeline_satisfy_their_schemas(demo_session):
    rep = _demo_report(demo_session)
    assert contract.problem(rep, "report") is None
    Draft202012Validator(contract.published("report")).validate(rep)   # any validator
    tl = json.loads((demo_session / "result" / "B" / "timeline.json").read_text())
    assert contract.problem(tl, "timeline") is None


def test_a_report_without_its_schema_key_or_of_another_version_does_not(demo_session):
    rep = _demo_report(demo_session)
    rep.pop("schema")
    assert contract.problem(rep, "report") == ("(the whole file)", "'schema' is missing")
    for v in (1, 3, True, "2"):
        rep["schema"] = v
        assert contract.problem(rep, "report")[0] == "schema"


def _numbers(doc, path=()):
    """(path, value) of every number of ``doc`` (not true/false)."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _numbers(v, (*path, k))
    elif isinstance(doc, list):
        for k, v in enumerate(doc):
            yield from _numbers(v, (*path, k))
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        yield path, doc


def _set(doc, path, value):
    doc = copy.deepcopy(doc)
    o = doc
    for k in path[:-1]:
        o = o[k]
    o[path[-1]] = value
    return doc


def _where(path) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


#: the parts of report.json whose every number is typed (the open tables of measures take
#: any bounded value: a text there is allowed)
TYPED = ("performers", "events", "segments", "orientation", "translations", "l", "output_fps")


def test_every_typed_number_is_checked(demo_session):
    """Each number of the typed parts, replaced by a text or by 1e300, makes the report
    fail at that very field; 1e300 anywhere (the measures too) fails."""
    rep = _demo_report(demo_session)
    leaves = list(_numbers(rep))
    typed = [(p, v) for p, v in leaves if p[0] in TYPED]
    assert len(typed) > 100
    for path, _v in typed:
        assert contract.problem(_set(rep, path, "x"), "report") is not None, path
        found = contract.problem(_set(rep, path, 1e300), "report")
        assert found is not None and found[0] == _where(path), (path, found)
    for path, _v in leaves[::7]:
        assert contract.problem(_set(rep, path, 1e300), "report") is not None, path


def test_what_the_reader_is_told(demo_session):
    rep = _demo_report(demo_session)
    cases = [
        (("performers", 1, "metres_per_unit"), 0,
         ("performers[1].metres_per_unit", "must be >= 1e-06, not 0")),
        (("events", 0, "index"), "x", ("events[0].index", "must be of type integer, not 'x'")),
        (("up",), "x", ("up", 'must be one of "y", "z", not \'x\'')),
        (("orientation", "B", "shift_m"), [1, 2],
         ("orientation.B.shift_m", "[1, 2] is too short")),
    ]
    for path, value, want in cases:
        assert contract.problem(_set(rep, path, value), "report") == want
    del rep["events"][0]["performers"]
    assert contract.problem(rep, "report") == ("events[0]", "'performers' is missing")


@pytest.fixture(scope="module")
def crowd_of_contacts(tmp_path_factory):
    """A scene of six performers meeting in pairs (events of any pair, distances) from
    two generated takes, composed in memory."""
    d = tmp_path_factory.mktemp("contract")
    (d / "a.bvh").write_text(tiny_bvh(n=90, speed=0.6))
    (d / "b.bvh").write_text(tiny_bvh(n=80, seed=1, speed=0.4))
    out = d / "crowd.toml"
    assert cli(["new", str(d / "a.bvh"), str(d / "b.bvh"), "--units", "m", "--crowd", "6",
                "--out", str(out)]) == 0
    return compose(load_scene(out))


def test_a_crowds_summary_satisfies_the_schema(crowd_of_contacts):
    rep = {**crowd_of_contacts.summary, "schema": contract.SCHEMA}
    assert len(rep["performers"]) == 6 and len(rep["events"]) > 3
    assert contract.problem(rep, "report") is None


def test_a_contact_summary_satisfies_the_schema(tmp_path):
    """A contact relation (joints, gap, the joints' points in both views) is in the
    schema's words."""
    (tmp_path / "a.bvh").write_text(tiny_bvh(n=90, speed=0.6))
    (tmp_path / "b.bvh").write_text(tiny_bvh(n=90, seed=1, speed=0.4))
    scene = tmp_path / "scene.toml"
    scene.write_text(f"""
[scene]
up = "y"
[[performers]]
name = "A"
bvh = "{tmp_path / 'a.bvh'}"
units = "m"
[[performers]]
name = "B"
bvh = "{tmp_path / 'b.bvh'}"
units = "m"
[[events]]
at = {{ A = 0, B = 0 }}
[[events]]
at = {{ A = 60, B = 60 }}
[[events.relations]]
between = ["A", "B"]
contact = ["RightFoot", "LeftFoot"]
gap = 0.05
""")
    result = compose(load_scene(scene))
    rep = {**result.summary, "schema": contract.SCHEMA}
    rel = rep["events"][1]["relations"][0]
    assert rel["kind"] == "contact" and rel["contact"]["gap_m"] == 0.05
    assert contract.problem(rep, "report") is None
    bad = _set(rep, ("events", 1, "relations", 0, "contact", "joints"), ["RightFoot"])
    assert contract.problem(bad, "report")[0] == "events[1].relations[0].contact.joints"


def test_kinesync_check_and_schema(demo_session, tmp_path, capsys):
    """``kinesync check`` says a folder holds; exit 2 naming the field when it does not;
    ``kinesync schema`` prints the published schema."""
    result = demo_session / "result"
    assert cli(["check", str(result), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert said["ok"] and said["performers"] == ["A", "B"] and said["mesh_timelines"] == 1
    d = tmp_path / "r"
    import shutil

    shutil.copytree(result, d)
    rep = json.loads((d / "report.json").read_text())
    rep["performers"][0]["height_m"] = "tall"
    (d / "report.json").write_text(json.dumps(rep))
    assert cli(["check", str(d)]) == 2
    assert "performers[0].height_m" in capsys.readouterr().err
    assert cli(["schema", "timeline"]) == 0
    assert json.loads(capsys.readouterr().out) == contract.published("timeline")
    assert cli(["schema", "--out", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text()) == contract.published("report")
