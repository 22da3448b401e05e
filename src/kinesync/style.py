"""One look for every output: the colour of each performer, the same in the report, the
terminal and the viewer (performer i gets ``performer_colour(i)``)."""

from __future__ import annotations

import colorsys
import functools

__all__ = ["PERFORMER_COLOURS", "performer_colour"]

#: Performer colours in scene order (matplotlib's tab10, colour-blind distinguishable first).
PERFORMER_COLOURS: tuple[str, ...] = (
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#8c564b",
)

#: The hue step of the colours past :data:`PERFORMER_COLOURS` (the golden angle: each new
#: hue falls in the widest gap left by the ones before).
_GOLDEN = 0.381966011250105


def performer_colour(i: int) -> str:
    """Hex colour of the performer at position ``i`` of the scene: the palette's, then a
    colour of its own for every performer after it (a crowd): hues a golden angle apart, in
    three lightnesses and two saturations, so that neighbours in the scene never look alike
    and no two of the first few hundred are the same."""
    if 0 <= i < len(PERFORMER_COLOURS):
        return PERFORMER_COLOURS[i]
    return _crowd_colour(i - len(PERFORMER_COLOURS))


@functools.lru_cache(maxsize=4096)
def _crowd_colour(k: int) -> str:
    hue = (0.07 + k * _GOLDEN) % 1.0
    light = (0.42, 0.56, 0.34)[k % 3]
    sat = (0.72, 0.55)[(k // 3) % 2]
    r, g, b = colorsys.hls_to_rgb(hue, light, sat)
    return f"#{round(r * 255):02x}{round(g * 255):02x}{round(b * 255):02x}"
