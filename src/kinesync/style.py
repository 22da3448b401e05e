"""One look for every output: the colour of each performer, the same in the report, the
terminal and the viewer (performer i gets ``performer_colour(i)``)."""

from __future__ import annotations

__all__ = ["PERFORMER_COLOURS", "performer_colour"]

#: Performer colours in scene order (matplotlib's tab10, colour-blind distinguishable first).
PERFORMER_COLOURS: tuple[str, ...] = (
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#8c564b",
)


def performer_colour(i: int) -> str:
    """Hex colour of the performer at position ``i`` of the scene."""
    return PERFORMER_COLOURS[i % len(PERFORMER_COLOURS)]
