"""Bounds on what kinesync accepts as plausible input (docs/usage.md, the scene file's limits).

Values outside these bounds are refused with an InputError before any large array is
allocated: a typo such as ``Frame Time: 100`` or ``output_fps = 1e7`` would otherwise run
for minutes and end out of memory. File-size limits are in ``io.files.MAX_BYTES``.
"""

from __future__ import annotations

import math

#: Source frame rates (BVH ``Frame Time``, a mesh performer's ``fps``), frames per second.
MIN_FPS = 1.0
MAX_FPS = 10_000.0
#: ``scene.output_fps``, frames per second.
MIN_OUTPUT_FPS = 1.0
MAX_OUTPUT_FPS = 1_000.0
#: Output frames a scene may imply (duration x output fps): about 55 min at 60 fps.
MAX_OUTPUT_FRAMES = 200_000
#: Source frames of one take.
MAX_SOURCE_FRAMES = 1_000_000
#: Metres per input unit (``units``).
MIN_METRES_PER_UNIT = 1e-6
MAX_METRES_PER_UNIT = 1e3
#: Largest coordinate (metres) of a position, offset or translation: 100 km.
MAX_COORD_M = 1e5
#: Performer names: letters, digits, '_' and '-', at most this many characters.
MAX_NAME_CHARS = 64
#: A path given in the scene file, characters.
MAX_PATH_CHARS = 4096


def number_problem(v: object, lo: float | None = None, hi: float | None = None, *,
                   whole: bool = False) -> str | None:
    """The one check of a number read from a file or a request (a scene value, a result
    folder's field, a studio request): what is wrong with ``v`` in words ("is not a
    number", "is not finite", "is beyond what a float holds", "must be at least ..."), or
    None. A bool is not a number; NaN and the infinities are refused; an integer of 309
    digits or more (TOML and JSON read any) is refused without the OverflowError that
    ``math.isfinite`` or ``float`` raise for it; ``whole``: an integer; ``lo`` / ``hi``
    inclusive bounds (compared exactly, an integer too)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return "is not a number"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "is not finite"
        if whole:
            return "is not a whole number"
    else:
        try:
            float(v)
        except OverflowError:
            return "is beyond what a float holds"
    if lo is not None and v < lo:
        return f"must be at least {lo:g}" if hi is None else f"must be in [{lo:g}, {hi:g}]"
    if hi is not None and v > hi:
        return f"must be at most {hi:g}" if lo is None else f"must be in [{lo:g}, {hi:g}]"
    return None


def short(v: object, n: int = 60) -> str:
    """``repr(v)`` cut to ``n`` characters for a message (an integer of thousands of
    digits too: Python refuses to print one past 4300 digits)."""
    try:
        text = repr(v)
    except ValueError:
        text = f"<an integer of more than {4300} digits>"
    return text if len(text) <= n else text[:n - 3] + "..."
