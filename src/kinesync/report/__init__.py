"""Human report of a Result: ``report.html`` (self-contained, opens from disk) and the PNG
figures beside it. Every number printed comes from ``result.summary``
(``summary.report_dict``, which holds ``result.metrics``), i.e. from ``report.json``;
nothing is recomputed here."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import layout

if TYPE_CHECKING:
    from ..result import Result


def write_report(result: Result, out_dir: Path, rep: Mapping[str, Any] | None = None
                 ) -> Path:
    """Write ``out_dir/report.html``, ``out_dir/scene.png``, one
    ``out_dir/performer_<name>.png`` per performer (of a crowd, ten:
    :func:`kinesync.report.plots.figure_performers`) and ``out_dir/clearance.png``; returns
    the HTML path. ``rep``: the report dict as written to report.json (by default
    ``result.summary``; the writer's adds what it wrote, the sound's mix)."""
    from . import html, plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if rep is None:
        rep = result.summary
    n = len(result.performers)
    figures = [("Composed scene from above" if n <= plots.CROWD else
                f"A crowd of {n} from above", layout.SCENE_PNG, plots.scene_figure(result))]
    drawn = plots.figure_performers(result, rep.get("warnings"))
    for i in drawn:
        p = result.performers[i]
        figures.append((f"Performer {p.name}, {p.take.label} (paper Fig. 6)"
                        + (f" ({len(drawn)} of {n} performers drawn: those the warnings "
                           "name first; every one's numbers are in the tables)"
                           if len(drawn) < n else ""),
                        layout.performer_png(p.name),
                        plots.performer_figure(result, i)))
    clear = plots.clearance_figure(result)
    if clear is not None:
        shown = len(plots.clearance_pairs(result))
        near = len((result.clearance or {})["after"]["pairs"])
        figures.append(("Clearance between performers" + (
            f" ({shown} of the {near} pairs that came near: the deepest overlaps)"
            if shown < near else ""), layout.CLEARANCE_PNG, clear))
    for _, fname, png in figures:
        (out / fname).write_bytes(png)
    path = out / layout.REPORT_HTML
    path.write_text(html.render(rep, figures), encoding="utf-8")
    return path


__all__ = ["write_report"]
