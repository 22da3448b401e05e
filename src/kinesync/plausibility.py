"""Is each take what the scene says it is? Checks of one performer's take that name the
likely mistake in the scene file: the wrong ``units`` or the wrong ``up`` axis.

A wrong unit or up axis does not fail: the method runs and composes nonsense (a 17.9 m
tall performer airborne in every segment, spec §2.3.2's airborne test reading noise as
flight). Each check is a pure function of a loaded take (roots, lowest points, the
skeleton's joints) and its airborne test, returning warnings as ``summary.warnings``
lists them (``{"code", "performer", "message", "hint", ...}``):

- ``units``: the standing height (the tallest 10 % of frames' vertical extent of the
  skeleton's joints; a 3D video: twice the root's height above the floor) outside
  :data:`HEIGHT_M`, or the root's fast horizontal speed beyond :data:`MAX_SPEED`; the
  hint names the unit that makes the performer about :data:`TYPICAL_M` tall.
- ``up``: the skeleton is longest along a ground axis (the body lies on the floor), or the
  performer is airborne in most frames (:data:`MAX_AIRBORNE_SHARE`) or in every segment.
- ``floor``: a given ``floor`` leaves the lowest point below it in many frames.
- ``heights``: two performers' standing heights differ by more than :data:`HEIGHT_RATIO`
  (a scene-wide check: one of them is likely in other units).

At most one warning per performer: the first mistake found, since one wrong setting
makes the others look wrong too.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from .geometry import UP_AXES
from .units import UNITS

#: Plausible standing height of a person (metres): a child to a tall adult.
HEIGHT_M = (0.9, 2.4)
#: The height a unit is chosen to give (metres).
TYPICAL_M = 1.7
#: Fastest plausible horizontal root speed (m/s, the 99th percentile of the take): a
#: sprinter reaches about 12 m/s.
MAX_SPEED = 12.0
#: Share of airborne frames beyond which the airborne test is reading something else
#: (a dancer's jumps keep both feet up in well under half of the frames).
MAX_AIRBORNE_SHARE = 0.5
#: Share of frames more than :data:`BELOW_M` under a given floor that is flagged.
BELOW_SHARE = 0.2
BELOW_M = 0.10
#: A ground axis this many times longer than the up axis means the body lies along it.
LYING = 1.5

#: The units a capture is commonly written in (the candidates of :func:`likely_unit`).
LIKELY_UNITS = ("m", "cm", "mm", "inch", "ft", "cmu")

_AXIS = {v: k for k, v in UP_AXES.items()}


#: Frames :func:`axis_extents` looks at, evenly spread over a longer take (a percentile
#: over them is as good a measure and costs a long take nothing).
EXTENT_FRAMES = 4096


#: :func:`axis_extents` of the arrays it last measured (by identity, while they live): a
#: take's positions are measured once however many performers play it and however many
#: times the report asks (the warnings, the heights; every Compose of the studio).
_EXTENTS: dict[int, tuple[weakref.ref, np.ndarray]] = {}


def axis_extents(positions: np.ndarray) -> np.ndarray:
    """(3,) the body's extent along each axis: per frame max - min over the joints, then
    the 90th percentile over frames (the standing frames; at most :data:`EXTENT_FRAMES`
    of them, evenly spread). ``positions`` (N, J, 3)."""
    got = _EXTENTS.get(id(positions))
    if got is not None and got[0]() is positions:
        return got[1].copy()
    out = _axis_extents(positions)
    try:
        ref = weakref.ref(positions)
    except TypeError:             # not an array that takes a weak reference: not kept
        return out
    for k in [k for k, (r, _) in _EXTENTS.items() if r() is None]:
        del _EXTENTS[k]
    _EXTENTS[id(positions)] = (ref, out)
    return out.copy()


def _axis_extents(positions: np.ndarray) -> np.ndarray:
    n = len(positions)
    if n > EXTENT_FRAMES:
        positions = positions[np.linspace(0, n - 1, EXTENT_FRAMES).astype(np.int64)]
    ext = positions.max(axis=1) - positions.min(axis=1)
    return np.asarray(np.percentile(ext, 90.0, axis=0), dtype=float)


def standing_height(take: Any, floor: float) -> tuple[float, str]:
    """The performer's standing height in metres and how it was measured: the skeleton's
    vertical joint extent (:func:`axis_extents`), else twice the root's median height over
    ``floor`` (a mesh's centroid sits about half way up the body)."""
    sk = getattr(take, "skeleton", None)
    if sk is not None and np.asarray(sk.positions).ndim == 3:
        return float(axis_extents(np.asarray(sk.positions))[take.up]), "joints"
    root = np.asarray(take.root, dtype=float)
    return float(2.0 * np.median(root[:, take.up] - floor)), "root"


def root_speed(take: Any) -> float:
    """The 99th percentile of the root's horizontal speed (m/s)."""
    root = np.asarray(take.root, dtype=float)
    if len(root) < 2:
        return 0.0
    step = np.diff(root, axis=0)
    step[:, take.up] = 0.0
    return float(np.percentile(np.linalg.norm(step, axis=1) * take.fps, 99.0))


def likely_unit(height_m: float, metres_per_unit: float) -> str | None:
    """The common unit (:data:`LIKELY_UNITS`) that brings ``height_m`` (measured with
    ``metres_per_unit``) closest to :data:`TYPICAL_M` within :data:`HEIGHT_M`; None if
    none does."""
    if not np.isfinite(height_m) or height_m <= 0:
        return None
    best, err = None, np.inf
    for name, mpu in UNITS.items():
        if name not in LIKELY_UNITS:
            continue
        h = height_m * mpu / metres_per_unit
        e = abs(np.log(h / TYPICAL_M))
        if HEIGHT_M[0] <= h <= HEIGHT_M[1] and e < err:
            best, err = name, e
    return best


def check_take(take: Any, floor: float, flight: np.ndarray, segments_airborne: np.ndarray,
               *, floor_given: bool = False) -> list[dict[str, Any]]:
    """The plausibility warnings of one performer (module docstring): ``take`` a
    :class:`kinesync.take.Take`, ``floor`` its floor (metres), ``flight`` (N,) its airborne
    frames, ``segments_airborne`` (n-1,) its airborne inner segments; ``floor_given``: the
    scene sets the floor (else it was estimated and cannot be wrong this way)."""
    name = take.name
    up_name = _AXIS.get(int(take.up), str(take.up))
    mpu = float(take.metres_per_unit)
    height, _how = standing_height(take, floor)
    sk = getattr(take, "skeleton", None)
    if sk is not None:
        ext = axis_extents(np.asarray(sk.positions))
        a = max((i for i in range(3) if i != take.up), key=lambda i: ext[i])
        if ext[a] > LYING * max(ext[take.up], 1e-9):
            return [_up(name, up_name, _AXIS.get(a),
                        f"{name} is {ext[take.up]:.2f} m tall along {up_name} but "
                        f"{ext[a]:.2f} m long along {_AXIS.get(a)}: is `up` right?")]
    if not HEIGHT_M[0] <= height <= HEIGHT_M[1]:
        unit = likely_unit(height, mpu)
        return [{
            "code": "units", "performer": name, "height_m": height,
            "metres_per_unit": mpu, "likely_units": unit,
            "message": f"{name} stands {height:.3g} m tall with units = {_unit_name(mpu)}: "
                       + (f"are the units `{unit}`?" if unit else "are the units right?"),
            "hint": (f"set units = \"{unit}\" for {name} (it would stand "
                     f"{height * UNITS[unit] / mpu:.2f} m tall)" if unit else
                     f"give {name}'s units as metres per file unit") + "; a person stands "
                    f"{HEIGHT_M[0]:g}-{HEIGHT_M[1]:g} m tall"}]
    speed = root_speed(take)
    if speed > MAX_SPEED:
        unit = likely_unit(height * MAX_SPEED / speed, mpu)
        return [{
            "code": "units", "performer": name, "speed_m_s": speed,
            "metres_per_unit": mpu, "likely_units": unit,
            "message": f"{name}'s root moves at {speed:.3g} m/s (faster than a sprinter, "
                       f"{MAX_SPEED:g} m/s): are the units "
                       + (f"`{unit}`?" if unit else "right?"),
            "hint": f"check {name}'s units (metres per file unit) and its frame rate"}]
    flight = np.asarray(flight, dtype=bool)
    share = float(flight.mean()) if flight.size else 0.0
    seg = np.asarray(segments_airborne, dtype=bool)
    if share > MAX_AIRBORNE_SHARE or (seg.size >= 2 and seg.all()):
        where = ("every segment" if seg.size and seg.all()
                 else f"{share * 100:.0f} % of its frames")
        return [_up(name, up_name, None,
                    f"{name} is airborne in {where}: is `up` right?",
                    share=share)]
    if floor_given:
        below = float(np.mean(np.asarray(take.bottom) < floor - BELOW_M))
        if below > BELOW_SHARE:
            return [{
                "code": "floor", "performer": name, "floor_m": floor, "share": below,
                "message": f"{name}'s lowest point is more than {BELOW_M * 100:.0f} cm "
                           f"below the floor ({floor:.3f} m) in {below * 100:.0f} % of its "
                           "frames: is `floor` right?",
                "hint": "leave floor out to estimate it from the take, or give the height "
                        "its feet stand at (metres, after units)"}]
    return []


def _up(name: str, up_name: str, better: str | None, message: str,
        **extra: Any) -> dict[str, Any]:
    hint = (f"set [scene] up = \"{better}\" if {name}'s capture has {better} up"
            if better and better in UP_AXES else
            f"[scene] up is \"{up_name}\": check the capture's up axis (y or z), its units "
            f"and [timing] airborne_height")
    return {"code": "up", "performer": name, "up": up_name, "likely_up": better,
            "message": message, "hint": hint, **extra}


def _unit_name(mpu: float) -> str:
    for k, v in UNITS.items():
        if abs(v - mpu) <= 1e-12 * v:
            return f"\"{k}\""
    return f"{mpu:g}"


def warnings(result: Any) -> list[dict[str, Any]]:
    """:func:`check_take` for every performer of a :class:`kinesync.result.Result`."""
    out: list[dict[str, Any]] = []
    specs = {s.name: s for s in result.scene.performers}
    for i, p in enumerate(result.performers):
        spec = specs.get(p.name)
        given = (getattr(spec, "floor", None) is not None
                 or getattr(result.scene, "floor", None) is not None)
        out += check_take(p.take, float(p.floor), p.flight, result.timing.performers[i].airborne,
                          floor_given=given)
    if not any(w["code"] == "units" for w in out):     # one wrong unit is said once
        h = heights(result)
        note = height_note(h, {p.name: p.take.metres_per_unit for p in result.performers})
        if note:
            lo, hi = min(h, key=h.get), max(h, key=h.get)  # type: ignore[arg-type]
            out.append({"code": "heights", "performer": lo, "between": [lo, hi],
                        "heights_m": h, "ratio": h[hi] / h[lo], "threshold": HEIGHT_RATIO,
                        "message": note.split(": check", 1)[0],
                        "hint": "check the units of the one that looks wrong (a skeleton's "
                                "joints stop below the top of the head: it reads a little "
                                "shorter than a 3D video of the same person)"})
    return out


#: Two performers whose standing heights differ by more than this factor are warned about:
#: one is likely in other units (people of one scene differ by well under 25 %).
HEIGHT_RATIO = 1.25


def heights(result: Any) -> dict[str, float]:
    """Each performer's standing height in metres (:func:`standing_height`)."""
    return {p.name: standing_height(p.take, float(p.floor))[0] for p in result.performers}


def height_note(heights_m: dict[str, float], metres_per_unit: dict[str, float]) -> str | None:
    """A line when the tallest performer stands more than :data:`HEIGHT_RATIO` times the
    shortest, naming both heights and units; None otherwise."""
    if len(heights_m) < 2:
        return None
    lo = min(heights_m, key=lambda n: heights_m[n])
    hi = max(heights_m, key=lambda n: heights_m[n])
    if not heights_m[lo] > 0 or heights_m[hi] <= HEIGHT_RATIO * heights_m[lo]:
        return None
    return (f"{lo} stands {heights_m[lo]:.2f} m tall beside {hi}'s {heights_m[hi]:.2f} m "
            f"(units: {lo} {_unit_name(metres_per_unit[lo])}, {hi} "
            f"{_unit_name(metres_per_unit[hi])}): check the units of the one that looks "
            "wrong")


def height_line(heights_m: dict[str, float]) -> str:
    """Each performer's standing height, as the terminal prints it."""
    return "standing heights: " + ", ".join(f"{n} {h:.2f} m" for n, h in heights_m.items())
