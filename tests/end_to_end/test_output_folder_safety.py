"""The output folder is safe: a bad ``--out`` is refused before any work (under a file, a
dangling link, too long a name, /proc, a read-only parent), a failed edit removes the
folders it made, and ``--force`` replaces only an earlier result, never another folder."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import pytest

from kinesync.cli import main
from kinesync.errors import OutputError
from kinesync.result_writer import MARKER, check_out_path

compose_mod = importlib.import_module("kinesync.compose")


def run(scene: Path, out: Path, *extra: str) -> int:
    return main(["edit", str(scene), "--out", str(out), "--no-report", *extra])


# ---------------------------------------------------------------- --out


@pytest.fixture
def no_compose(monkeypatch):
    """--out problems are found before any work: compose must not run."""
    def fail(*a, **k):
        raise AssertionError("compose ran before --out was checked")

    monkeypatch.setattr(compose_mod, "compose", fail)


def _out_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    f = tmp_path / "file.txt"
    f.write_text("x")
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    return {
        "under a file": (f / "out", "is a file, not a folder"),
        "deep under a file": (f / "a" / "b", "is a file, not a folder"),
        "dangling symlink": (dangling, "symbolic link"),
        "under a dangling symlink": (dangling / "x", "broken symbolic link"),
        "300-character name": (tmp_path / ("o" * 300), "300 bytes long"),
        "long path": (tmp_path / "/".join(["d" * 200] * 20), "give a shorter path"),
    }


@pytest.mark.parametrize("case", ["under a file", "deep under a file", "dangling symlink",
                                  "under a dangling symlink", "300-character name",
                                  "long path"])
def test_bad_out_refused_up_front(tmp_path: Path, tiny_inputs: Path, case: str, no_compose,
                                  capsys) -> None:
    out, message = _out_cases(tmp_path)[case]
    assert run(tiny_inputs, out) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs /proc and /sys")
@pytest.mark.parametrize("out", ["/proc/kinesync_out", "/sys/kinesync_out",
                                 "/proc/self/kinesync_out"])
def test_out_in_proc_or_sys(tiny_inputs: Path, out: str, no_compose, capsys) -> None:
    assert run(tiny_inputs, Path(out)) == 2
    assert "cannot create a folder in" in capsys.readouterr().err


def test_read_only_parent_refused(tmp_path: Path, tiny_inputs: Path, no_compose) -> None:
    if os.geteuid() == 0:
        pytest.skip("root may write anywhere")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    with pytest.raises(OutputError, match="cannot create a folder"):
        check_out_path(ro / "out", False)


def test_new_parents_removed_on_failure(tmp_path: Path, tiny_inputs: Path, monkeypatch) -> None:
    import kinesync.result_writer as output

    def boom(*a, **k):
        raise OutputError("disk full")

    monkeypatch.setattr(output, "_write_into", boom)
    assert run(tiny_inputs, tmp_path / "new" / "deeper" / "out") == 2
    assert not (tmp_path / "new").exists()


# ---------------------------------------------------------------- --force


def test_force_refuses_a_folder_that_is_not_a_result(tmp_path: Path, tiny_inputs: Path,
                                                     no_compose, capsys) -> None:
    out = tmp_path / "photos"
    out.mkdir()
    (out / "holiday.jpg").write_bytes(b"\xff\xd8 precious")
    assert run(tiny_inputs, out, "--force") == 2
    assert "not a kinesync result folder" in capsys.readouterr().err
    assert (out / "holiday.jpg").read_bytes() == b"\xff\xd8 precious"
    # a report.json that kinesync did not write is no signature either
    (out / "report.json").write_text('{"something": "else"}')
    assert run(tiny_inputs, out, "--force") == 2


def test_force_replaces_an_earlier_result(tmp_path: Path, tiny_inputs: Path) -> None:
    out = tmp_path / "out"
    assert run(tiny_inputs, out) == 0
    (out / "stale.txt").write_text("old")
    assert run(tiny_inputs, out, "--force") == 0
    assert not (out / "stale.txt").exists()
    # an older result without the marker: its report.json's signature is enough
    (out / MARKER).unlink()
    assert run(tiny_inputs, out, "--force") == 0
    assert (out / MARKER).is_file()
    # an empty folder holds nothing to lose
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run(tiny_inputs, empty, "--force") == 0


def test_without_force_existing_refused(tmp_path: Path, tiny_inputs: Path, no_compose,
                                        capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    assert run(tiny_inputs, out) == 2
    assert "pass --force" in capsys.readouterr().err
