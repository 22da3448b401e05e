"""The README's first walk, as a newcomer pastes it: two takes (CMU 18_01/19_01 copied to
takes/A.bvh and takes/B.bvh) to a starter scene (`new`), composed (`edit`), watched
(`view`, ended by Ctrl-C)."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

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
