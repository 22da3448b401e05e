"""Human report of a Result: ``report.html`` (self-contained, opens from disk) and the PNG
figures beside it. Every number printed comes from ``summary.report_dict(result)`` (which
holds ``result.metrics``), i.e. from ``report.json``; nothing is recomputed here."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..result import Result


def write_report(result: Result, out_dir: Path, rep: dict[str, Any] | None = None) -> Path:
    """Write ``out_dir/report.html``, ``out_dir/scene.png``, one
    ``out_dir/performer_<name>.png`` per performer and ``out_dir/clearance.png``; returns the
    HTML path. ``rep``: the report dict as written to report.json (by default
    ``summary.report_dict(result)``; the writer's adds what it wrote, the sound's mix)."""
    from ..summary import report_dict
    from . import html, plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if rep is None:
        rep = report_dict(result)
    figures = [("Composed scene from above", "scene.png", plots.scene_figure(result))]
    for i, p in enumerate(result.performers):
        figures.append((f"Performer {p.name}, {p.take.label} (paper Fig. 6)",
                        f"performer_{p.name}.png",
                        plots.performer_figure(result, i)))
    clear = plots.clearance_figure(result)
    if clear is not None:
        figures.append(("Clearance between performers", "clearance.png", clear))
    for _, fname, png in figures:
        (out / fname).write_bytes(png)
    path = out / "report.html"
    path.write_text(html.render(rep, figures), encoding="utf-8")
    return path


__all__ = ["write_report"]
