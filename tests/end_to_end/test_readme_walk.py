"""The README's first walk, as a newcomer pastes it: two takes (CMU 18_01/19_01 copied to
takes/A.bvh and takes/B.bvh) to a starter scene (`new`), composed (`edit`), watched
(`view`, ended by Ctrl-C)."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from kinesync.cli import main

from ..inputs import CMU_PAIR

README = Path(__file__).resolve().parents[2] / "README.md"


def _walk() -> list[list[str]]:
    text = README.read_text(encoding="utf-8")
    part = text.split("## From two takes to a scene", 1)[1]
    block = re.search(r"```sh\n(.*?)```", part, re.S)
    assert block, "the walk's commands"
    out = []
    for line in block.group(1).splitlines():
        words = shlex.split(line.split("#", 1)[0])
        if words:
            assert words[0] == ".venv/bin/kinesync", line
            out.append(words[1:])
    return out


def test_the_readme_walk_from_two_takes_to_a_composed_scene(tmp_path, monkeypatch, capsys,
                                                           data_dir):
    from kinesync.viewer import server

    takes = tmp_path / "takes"
    takes.mkdir()
    shutil.copy(CMU_PAIR / "18_01.bvh", takes / "A.bvh")
    shutil.copy(CMU_PAIR / "19_01.bvh", takes / "B.bvh")
    monkeypatch.chdir(tmp_path)

    def ctrl_c():
        raise KeyboardInterrupt

    monkeypatch.setattr(server, "_block", ctrl_c)
    commands = _walk()
    assert [c[0] for c in commands] == ["new", "edit", "view"]
    for args in commands:
        want = 130 if args[0] == "view" else 0
        assert main(args) == want, args
    assert (tmp_path / "result" / "report.json").is_file()
    out = capsys.readouterr().out
    assert "starter scene written to scene.toml" in out


def test_the_readme_walk_of_a_couple_holding_hands(tmp_path, monkeypatch, capsys, data_dir):
    """"Moments between bodies": the salsa couple, the follow placed as if captured alone,
    three contact events from the README's scene file; every contact holds (8 cm apart, to
    a millimetre) after the fitted turn, and the report lists them before and after."""
    import gzip
    import json

    from kinesync.viewer import server

    salsa = data_dir / "cmu" / "salsa_60_61"
    part = README.read_text(encoding="utf-8").split("## Moments between bodies", 1)[1]
    part = part.split("\n## ", 1)[0]
    toml = re.search(r"```toml\n(.*?)```", part, re.S)
    sh = re.search(r"```sh\n(.*?)```", part, re.S)
    assert toml and sh
    (tmp_path / "takes").mkdir()
    for n in ("60_01", "61_01"):
        with gzip.open(salsa / f"{n}_scaled.bvh.gz", "rb") as f:
            (tmp_path / "takes" / f"{n}.bvh").write_bytes(f.read())
    (tmp_path / "salsa.toml").write_text(toml.group(1))
    monkeypatch.chdir(tmp_path)

    def ctrl_c():
        raise KeyboardInterrupt

    monkeypatch.setattr(server, "_block", ctrl_c)
    commands = [shlex.split(line.split("#", 1)[0])[1:] for line in sh.group(1).splitlines()
                if line.strip()]
    assert [c[0] for c in commands] == ["edit", "view"]
    for args in commands:
        assert main(args) == (130 if args[0] == "view" else 0), args
    rep = json.loads((tmp_path / "salsa" / "report.json").read_text())
    contacts = [r["contact"] for e in rep["events"] for r in e["relations"]]
    assert len(contacts) == 3
    for c in contacts:
        assert c["distance_cm"]["after"] == pytest.approx(8.0, abs=0.1)
    assert max(c["distance_cm"]["before"] for c in contacts) > 20.0
    assert rep["orientation"]["follow"]["yaw_deg"] == pytest.approx(-27.7, abs=0.2)
    assert "-27.7°" in part and "turned -27.7°" in capsys.readouterr().out
