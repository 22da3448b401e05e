"""The summary (report.json's numbers) is computed once per edit: the writer, the report,
the CLI's tables and the USD stage read ``Result.summary``."""

from __future__ import annotations

import json

import kinesync.summary as summary
from kinesync.cli import main
from kinesync.pipeline import edit


def _counting(monkeypatch) -> list[int]:
    calls: list[int] = []
    real = summary.report_dict

    def counted(result):
        calls.append(1)
        return real(result)

    monkeypatch.setattr(summary, "report_dict", counted)
    return calls


def test_one_summary_per_edit(demo_scene, tmp_path, monkeypatch):
    calls = _counting(monkeypatch)
    result = edit(demo_scene, tmp_path / "out", usd=tmp_path / "out" / "scene.usdc")
    assert len(calls) == 1
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["segments"] == result.summary["segments"]
    assert rep["performers"][0]["name"] == result.summary["performers"][0]["name"]
    assert len(calls) == 1


def test_the_writer_never_changes_the_summary(demo_scene, tmp_path, monkeypatch):
    result = edit(demo_scene, tmp_path / "out")
    assert "provenance" not in result.summary and "schema" not in result.summary
    assert all("audio" not in p["files"] for p in result.summary["performers"])
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert "provenance" in rep and any("audio" in p["files"] for p in rep["performers"])


def test_one_summary_per_cli_edit(demo_scene, tmp_path, monkeypatch, capsys):
    calls = _counting(monkeypatch)
    assert main(["edit", str(demo_scene), "--out", str(tmp_path / "out")]) == 0
    assert len(calls) == 1
    assert "Table 2" in capsys.readouterr().out
