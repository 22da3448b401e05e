"""Length units: every length is converted to metres on input (spec, "Terms: Units").
(Up axes and the ground plane: :mod:`kinesync.geometry`.)"""

from __future__ import annotations

#: Metres per unit of the named length units. CMU's ASF/BVH unit is 1/0.45 inch.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "in": 0.0254,
    "ft": 0.3048,
    "dm": 0.1,
    "cmu": 0.0254 / 0.45,
}


def metres_per_unit(value: object) -> float:
    """Metres per input unit from a unit name or a positive number; ValueError otherwise."""
    if isinstance(value, bool):
        raise ValueError(f"unknown unit {value!r}")
    if isinstance(value, int | float):
        from .limits import number_problem, short

        if number_problem(value) or value <= 0:
            raise ValueError("a numeric unit must be a positive number of metres, got "
                             f"{short(value)}")
        return float(value)
    if isinstance(value, str) and value.strip().lower() in UNITS:
        return UNITS[value.strip().lower()]
    raise ValueError(
        f"unknown unit {value!r}; use one of {', '.join(sorted(UNITS))} "
        "or a number of metres per unit"
    )
