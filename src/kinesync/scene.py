"""Scene file (TOML) -> validated :class:`Scene`.

Every error names the scene file and the key (``performers[2].keyframes``) and says what to
do. Paths in the scene are relative to the scene file. See the README for the format.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

from . import limits
from .errors import InputError
from .geometry import up_index
from .method.clearance import CONTACT, RADII, WARN_DEPTH, ClearanceParams
from .method.contacts import MIN_FLIGHT_S
from .method.orientation import MAX_TURN_DEG, MAX_TURN_RATE_DEG_S
from .method.path import PathParams
from .options import POLICIES, PRESETS, ROOT_MODES, Policy, Preset, RootMode, check_choice
from .units import metres_per_unit

#: Contact-hold weight of the default preset (bench/real_pairs.py chose it).
DEFAULT_HOLD = 3.0
#: Rate ramp half-width (s) of the default preset: the rate changes smoothly over this
#: much output time on each side of a keyframe instead of jumping (0 = the paper).
DEFAULT_RAMP_S = 0.1

_KEYS: dict[str, set[str]] = {
    "": {"scene", "timing", "path", "placement", "performers", "relations", "evaluation",
         "clearance"},
    "placement": {"orient", "vary", "max_turn_rate", "max_turn_deg"},
    "scene": {"up", "output_fps", "preset", "floor"},
    "timing": {"policy", "airborne_height", "round_rates", "ramp_s", "max_speed_change",
               "min_flight_s"},
    "path": {"gamma", "alpha", "v_k", "hold", "clearance"},
    "clearance": {"radii", "warn_depth", "contact"},
    "radii": set(RADII),
    "performer": {"name", "bvh", "mesh", "fps", "units", "keyframes", "place", "feet", "root",
                  "floor", "trim_first", "splat"},
    "place": {"yaw_deg", "translate"},
    "relation": {"keyframe", "offset", "between"},
    "evaluation": {"reference"},
}


@dataclass(frozen=True)
class Placement:
    """Initial placement of a take in the world (paper Fig. 2): a yaw about the up axis
    through the origin, then a translation (metres)."""

    yaw_deg: float = 0.0
    translate: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PerformerSpec:
    name: str
    keyframes: tuple[int, ...]
    metres_per_unit: float
    bvh: Path | None = None
    mesh: str | None = None
    fps: float | None = None
    place: Placement = field(default_factory=Placement)
    feet: tuple[str, ...] | None = None
    root: RootMode = "skeleton"
    floor: float | None = None
    trim_first: int = 0      # leading source frames dropped (keyframes count after them)
    splat: bool | None = None  # mesh frames are 3D Gaussian splats (None: by their properties)

    def __post_init__(self) -> None:
        # the scene file is checked key by key in load_scene; this keeps a spec made or
        # changed in Python (dataclasses.replace) just as valid
        where = f"performer {self.name!r}"
        problem = name_problem(self.name) if isinstance(self.name, str) else "not a string"
        if problem:
            raise InputError(f"name: {problem}", where=where)
        _check_range(self.metres_per_unit, limits.MIN_METRES_PER_UNIT,
                     limits.MAX_METRES_PER_UNIT, f"{where}: metres_per_unit")
        if self.fps is not None:
            _check_range(self.fps, limits.MIN_FPS, limits.MAX_FPS, f"{where}: fps")


def _check_range(v: object, lo: float, hi: float, where: str) -> None:
    """InputError unless ``v`` is a real number in [lo, hi] (:func:`limits.number_problem`)."""
    if limits.number_problem(v, lo, hi):
        raise InputError(f"must be a number in [{lo:g}, {hi:g}], got {_short(v)}",
                         where=where)


@dataclass(frozen=True)
class Relation:
    """Desired root(second) - root(first) at keyframe ``keyframe`` (1-based, >= 2)."""

    keyframe: int
    offset: tuple[float, float, float]
    between: tuple[str, str]


@dataclass(frozen=True)
class TimingParams:
    policy: Policy = "paper"
    airborne_height: float = 0.10
    round_rates: bool = False
    ramp_s: float = 0.0
    max_speed_change: float | None = None
    min_flight_s: float = MIN_FLIGHT_S   # shortest flight (s); shorter lifts are blips


@dataclass(frozen=True)
class Scene:
    path: Path
    up: int
    output_fps: float
    performers: tuple[PerformerSpec, ...]
    relations: tuple[Relation, ...]
    timing: TimingParams = field(default_factory=TimingParams)
    path_params: PathParams = field(default_factory=PathParams)
    preset: Preset = "default"
    floor: float | None = None
    reference: dict[str, Path] | None = None
    orient: bool = False
    vary: bool = False
    max_turn_rate: float = MAX_TURN_RATE_DEG_S  # deg/s, the varying turn's added angular speed
    max_turn_deg: float = MAX_TURN_DEG  # bound on the fitted rigid turn (method/orientation.py)
    clearance: ClearanceParams = field(default_factory=ClearanceParams)  # capsules, warning

    def __post_init__(self) -> None:
        # invalid scenes are unconstructible: dataclasses.replace(scene, output_fps=-5)
        # fails here as load_scene would
        _check_range(self.output_fps, limits.MIN_OUTPUT_FPS, limits.MAX_OUTPUT_FPS,
                     "Scene.output_fps")
        if self.up not in (1, 2):
            raise InputError(f"must be 1 (y) or 2 (z), got {self.up!r}", where="Scene.up")
        if len(self.performers) < 2:
            raise InputError("a scene needs at least two performers", where="Scene.performers")
        names = [p.name for p in self.performers]
        if len(set(names)) != len(names):
            raise InputError(f"two performers share a name: {names}", where="Scene.performers")
        clash = output_name_clash(names)
        if clash:
            raise InputError(f"performers {names[clash[0]]!r} and {names[clash[1]]!r} would "
                             f"both write {clash[2]!r}", where="Scene.performers")
        n_key = {len(p.keyframes) for p in self.performers}
        if len(n_key) != 1:
            raise InputError("performers have different keyframe counts",
                             where="Scene.performers")
        _check_range(self.max_turn_rate, 0.0, 360.0, "Scene.max_turn_rate")
        if self.timing.policy not in POLICIES:
            raise InputError(f"unknown policy {self.timing.policy!r}", where="Scene.timing")
        _check_range(self.timing.airborne_height, 1e-9, limits.MAX_COORD_M,
                     "Scene.timing.airborne_height")
        _check_range(self.timing.ramp_s, 0.0, 10.0, "Scene.timing.ramp_s")
        pp = self.path_params
        _check_range(pp.gamma, 1e-9, 1.0, "Scene.path_params.gamma")
        _check_range(pp.alpha, 0.0, 1e3, "Scene.path_params.alpha")
        _check_range(pp.v_k, 0.0, 100.0, "Scene.path_params.v_k")
        _check_range(pp.hold, 0.0, 1e6, "Scene.path_params.hold")
        _check_range(self.clearance.warn_depth, 0.0, 1.0, "Scene.clearance.warn_depth")
        _check_range(self.clearance.contact, 0.0, 1.0, "Scene.clearance.contact")
        for part, rad in self.clearance.radii.items():
            if part not in RADII:
                raise InputError(f"unknown body part {part!r}", where="Scene.clearance.radii")
            _check_range(rad, 0.0, 1.0, f"Scene.clearance.radii.{part}")

    @property
    def base_dir(self) -> Path:
        return self.path.parent

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.performers)


_NAME = re.compile(r"[A-Za-z0-9_-]+")
#: Files of a result folder that no performer may write (``output.write_result``).
RESULT_FILES = ("timeline.csv", "report.json", "report.html", "scene.png", ".kinesync-result")


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a performer (its output files), or None: letters, digits,
    '_' and '-' only, at most ``limits.MAX_NAME_CHARS`` characters."""
    if not _NAME.fullmatch(name):
        return (f"{_short(name)} must use only letters, digits, '_' and '-' "
                "(no spaces, dots or slashes)")
    if len(name) > limits.MAX_NAME_CHARS:
        return f"{_short(name)} is longer than {limits.MAX_NAME_CHARS} characters"
    return None


def performer_outputs(name: str) -> tuple[str, ...]:
    """The names a performer's outputs take in the result folder."""
    return (f"{name}.bvh", f"{name}_before.bvh", f"{name}_root.csv", name,
            f"performer_{name}.png")


def output_name_clash(names: list[str] | tuple[str, ...]) -> tuple[int, int, str] | None:
    """(i, j, file) when performers i < j would write the same file of the result folder
    (compared ignoring case, as on case-insensitive file systems), else None; j == i when
    a performer's output is a reserved file of the result."""
    owner: dict[str, int] = {}
    for j, n in enumerate(names):
        for f in performer_outputs(n):
            key = f.casefold()
            if key in {r.casefold() for r in RESULT_FILES}:
                return j, j, f
            i = owner.get(key)
            if i is not None and i != j:
                return i, j, f
            owner[key] = j
    return None


class _Reader:
    """Typed access to the parsed TOML with errors that name file and key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str, hint: str | None = None) -> InputError:
        return InputError(message, file=self.path, where=f"key '{key}'", hint=hint)

    def check_keys(self, table: dict[str, Any], kind: str, key: str) -> None:
        for k in table:
            if k not in _KEYS[kind]:
                close = [c for c in sorted(_KEYS[kind]) if _similar(k, c)]
                hint = f"did you mean '{close[0]}'?" if close else (
                    f"known keys: {', '.join(sorted(_KEYS[kind]))}")
                raise self.fail(f"{key}.{k}" if key else k, "unknown key", hint)

    @overload
    def number(self, table: dict, key: str, full: str, default: float, positive: bool = ...,
               lo: float | None = ..., hi: float | None = ...) -> float: ...

    @overload
    def number(self, table: dict, key: str, full: str, default: None = ...,
               positive: bool = ..., lo: float | None = ..., hi: float | None = ...,
               ) -> float | None: ...

    def number(self, table: dict, key: str, full: str, default: float | None = None,
               positive: bool = False, lo: float | None = None, hi: float | None = None,
               ) -> float | None:
        """The number at ``table[key]`` (named ``full`` in errors), checked, else ``default``."""
        if key not in table:
            return default
        v = table[key]
        problem = limits.number_problem(v)   # the one number check (huge integers too)
        if problem:
            raise self.fail(full, f"must be a finite number, got {_short(v)}"
                            + ("" if problem in ("is not a number", "is not finite")
                               else f": it {problem}"))
        if positive and v <= 0:
            raise self.fail(full, f"must be positive, got {_short(v)}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            if hi is None:
                raise self.fail(full, f"must be at least {lo:g}, got {_short(v)}")
            if lo is None:
                raise self.fail(full, f"must be at most {hi:g}, got {_short(v)}")
            raise self.fail(full, f"must be in [{lo:g}, {hi:g}], got {_short(v)}")
        return float(v)

    def vec3(self, v: Any, full: str) -> tuple[float, float, float]:
        if not isinstance(v, list) or any(limits.number_problem(x) for x in v):
            raise self.fail(full, f"must be a list of 3 finite numbers, got {_short(v)}")
        if len(v) != 3:
            # two numbers would silently fill the wrong axes (the second one into the
            # vertical of a Y-up scene): every vector is written in full, world axes
            raise self.fail(full, f"must be exactly 3 numbers [x, y, z], got {len(v)}: "
                            f"{_short(v)}",
                            "write all three world components; the vertical one is ignored")
        if any(abs(x) > limits.MAX_COORD_M for x in v):
            raise self.fail(full, f"{_short(v)}: a coordinate beyond "
                            f"{limits.MAX_COORD_M:g} m is not plausible", "metres")
        return (float(v[0]), float(v[1]), float(v[2]))

    def table(self, data: dict, key: str, kind: str, full: str) -> dict:
        """``data[key]`` as a table (empty when absent), its keys checked."""
        t = data.get(key, {})
        if not isinstance(t, dict):
            raise self.fail(full, f"must be a table [{full}], got {_short(t)}")
        self.check_keys(t, kind, full)
        return t

    def path_string(self, v: Any, full: str) -> str:
        """A non-empty path string of plausible length without NUL bytes."""
        if not isinstance(v, str) or not v.strip():
            raise self.fail(full, f"must be a non-empty path string, got {_short(v)}")
        if len(v) > limits.MAX_PATH_CHARS or "\0" in v:
            raise self.fail(full, f"is not a usable path ({len(v)} characters"
                            + (", a NUL byte" if "\0" in v else "") + ")",
                            f"at most {limits.MAX_PATH_CHARS} characters")
        return v


def _short(v: Any) -> str:
    """repr of a value, cut to 60 characters for a message."""
    return limits.short(v)


def _similar(a: str, b: str) -> bool:
    """Cheap typo test: same letters give or take one edit."""
    a, b = a.lower(), b.lower()
    if abs(len(a) - len(b)) > 2:
        return False
    import difflib

    return difflib.SequenceMatcher(None, a, b).ratio() >= 0.75


def check_files(scene: Scene) -> None:
    """Refuse (InputError) a performer whose ``bvh`` file, or ``mesh`` file or folder, does
    not exist, naming the scene key (``performers[2].bvh``), the path it resolved to and
    that paths are relative to the scene file's folder. A mesh pattern (``*``, ``%``) is
    checked by its folder; :func:`kinesync.io.meshseq.resolve_sequence` checks its frames."""
    base = scene.base_dir
    where = (f"paths in a scene are relative to the folder of the scene file "
             f"({base.resolve()}); give the path from there, or an absolute path")
    for i, spec in enumerate(scene.performers, 1):
        if spec.bvh is not None and not os.path.lexists(spec.bvh):
            raise InputError(f"the BVH file {str(spec.bvh.resolve())!r} does not exist",
                             file=scene.path, where=f"performers[{i}].bvh", hint=where)
        if spec.mesh is not None:
            from .io.meshseq import sequence_folder

            target = sequence_folder(spec.mesh, base)   # B/**/*.obj: the folder B
            if not os.path.lexists(target):
                raise InputError(f"the mesh path {str(target.resolve())!r} does not exist",
                                 file=scene.path, where=f"performers[{i}].mesh", hint=where)


def load_scene(path: str | Path, preset: str | None = None) -> Scene:
    """Read and validate a scene file. ``preset`` overrides ``scene.preset``."""
    return parse_scene(read_tables(path), Path(path), preset)


def read_tables(path: str | Path) -> dict[str, Any]:
    """A scene file's tables as TOML gives them (UTF-8 and TOML checked, nothing else)."""
    from .io.files import read_bytes

    path = Path(path)
    data = read_bytes(path, "scene", "scene")  # a regular file of bounded size
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise InputError(f"not UTF-8 text: byte {data[e.start]:#04x} at column {col} "
                         "cannot be decoded", file=path, where=f"line {line}",
                         hint="save the scene file as UTF-8") from None
    try:
        tables = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"not valid TOML: {e}", file=path,
                         hint="see the scene format in the README") from None
    return tables


def parse_scene(data: dict[str, Any], path: Path, preset: str | None = None) -> Scene:
    """Validate a parsed scene dictionary (as from TOML) read from ``path``."""
    r = _Reader(path)
    r.check_keys(data, "", "")
    sc = r.table(data, "scene", "scene", "scene")
    try:
        up = up_index(sc.get("up", "y"))
    except ValueError as e:
        raise r.fail("scene.up", str(e)) from None
    output_fps = r.number(sc, "output_fps", "scene.output_fps", 60.0, positive=True,
                          lo=limits.MIN_OUTPUT_FPS, hi=limits.MAX_OUTPUT_FPS)
    floor = r.number(sc, "floor", "scene.floor", lo=-limits.MAX_COORD_M,
                     hi=limits.MAX_COORD_M)
    preset_name = check_choice(preset or sc.get("preset", "default"), PRESETS)
    if preset_name is None:
        raise r.fail("scene.preset", f"unknown preset {(preset or sc.get('preset'))!r}",
                     f"use one of {', '.join(PRESETS)}")

    tm = r.table(data, "timing", "timing", "timing")
    policy = check_choice(tm.get("policy", TimingParams.policy), POLICIES)
    if policy is None:
        raise r.fail("timing.policy", f"unknown policy {tm.get('policy')!r}",
                     f"use one of {', '.join(POLICIES)}")
    round_rates = tm.get("round_rates", preset_name == "paper")
    if not isinstance(round_rates, bool):
        raise r.fail("timing.round_rates", "must be true or false")
    timing = TimingParams(
        policy=policy,
        airborne_height=r.number(tm, "airborne_height", "timing.airborne_height",
                                 TimingParams.airborne_height,
                                 positive=True),
        round_rates=round_rates,
        ramp_s=r.number(tm, "ramp_s", "timing.ramp_s",
                        DEFAULT_RAMP_S if preset_name == "default" else 0.0, lo=0.0, hi=10.0),
        max_speed_change=r.number(tm, "max_speed_change", "timing.max_speed_change", None,
                                  lo=1e-6, hi=10.0),
        min_flight_s=r.number(tm, "min_flight_s", "timing.min_flight_s", MIN_FLIGHT_S,
                              lo=0.0, hi=10.0),
    )

    pl = r.table(data, "placement", "placement", "placement")
    # beyond the paper, on in the default preset (bench/real_pairs.py), off in "paper"
    orient = pl.get("orient", preset_name == "default")
    if not isinstance(orient, bool):
        raise r.fail("placement.orient", "must be true or false")
    vary = pl.get("vary", False)
    if not isinstance(vary, bool):
        raise r.fail("placement.vary", "must be true or false")
    if vary and not orient:
        raise r.fail("placement.vary", "a varying turn refines the rigid one",
                     "set orient = true as well")
    max_turn_rate = r.number(pl, "max_turn_rate", "placement.max_turn_rate",
                             MAX_TURN_RATE_DEG_S, lo=0.0,
                             hi=360.0)
    max_turn_deg = r.number(pl, "max_turn_deg", "placement.max_turn_deg", MAX_TURN_DEG,
                            lo=0.0, hi=180.0)

    pt = r.table(data, "path", "path", "path")
    params = PathParams(
        gamma=r.number(pt, "gamma", "path.gamma", PathParams.gamma, lo=1e-9, hi=1.0),
        alpha=r.number(pt, "alpha", "path.alpha", PathParams.alpha, lo=0.0, hi=1e3),
        v_k=r.number(pt, "v_k", "path.v_k", PathParams.v_k, lo=0.0, hi=100.0),
        # beyond the paper, on in the default preset: hold the displacement while a foot
        # is planted (see method/path.hold_weights)
        hold=r.number(pt, "hold", "path.hold", DEFAULT_HOLD if preset_name == "default"
                      else 0.0, lo=0.0, hi=1e6),
        # beyond the paper, on in the default preset: keep torsos apart between keyframes
        # (method/clearance.keep_apart)
        clearance=_flag(r, pt, "clearance", "path.clearance", preset_name == "default"),
    )
    ct = r.table(data, "clearance", "clearance", "clearance")
    radii = dict(RADII)
    if "radii" in ct:
        rt = r.table(ct, "radii", "radii", "clearance.radii")
        for part in rt:
            radii[part] = r.number(rt, part, f"clearance.radii.{part}", RADII[part], lo=0.0,
                                   hi=1.0)
    clear = ClearanceParams(radii=radii, warn_depth=r.number(
        ct, "warn_depth", "clearance.warn_depth", WARN_DEPTH, lo=0.0, hi=1.0),
        contact=r.number(ct, "contact", "clearance.contact", CONTACT, lo=0.0, hi=1.0))

    perf_list = data.get("performers")
    if not isinstance(perf_list, list) or len(perf_list) < 2:
        raise r.fail("performers", "a scene needs at least two [[performers]]")
    performers = tuple(_performer(r, p, i, path.parent) for i, p in enumerate(perf_list))
    names = [p.name for p in performers]
    first: dict[str, int] = {}
    for i, n in enumerate(names):   # a set, not names[:i]: linear in the performers
        if first.setdefault(n, i) != i:
            raise r.fail(f"performers[{i + 1}].name", f"two performers are named {n!r}",
                         "give every performer its own name")
    clash = output_name_clash(names)
    if clash:
        i, j, fname = clash
        raise r.fail(f"performers[{j + 1}].name",
                     f"performers {names[i]!r} and {names[j]!r} would both write "
                     f"{fname!r} in the result folder", "rename one of them")
    counts = {p.name: len(p.keyframes) for p in performers}
    if len(set(counts.values())) != 1:
        raise r.fail("performers.keyframes",
                     "performers have different keyframe counts: "
                     + ", ".join(f"{k} has {v}" for k, v in counts.items()),
                     "keyframe k of every performer goes with keyframe k of the others; "
                     "give each the same number")
    n_key = len(performers[0].keyframes)
    relations = _relations(r, data.get("relations", []), names, n_key)

    reference = None
    if "evaluation" in data:
        ev = r.table(data, "evaluation", "evaluation", "evaluation")
        ref = ev.get("reference")
        if not isinstance(ref, dict) or len(ref) != 2:
            raise r.fail("evaluation.reference",
                         "must name two together-captured BVH files, e.g. "
                         "{ A = \"a_together.bvh\", B = \"b_together.bvh\" }")
        for k in ref:
            if k not in names[:2]:
                raise r.fail(f"evaluation.reference.{k}",
                             f"{k!r} is not one of the first two performers {names[:2]}")
        reference = {k: path.parent / r.path_string(v, f"evaluation.reference.{k}")
                     for k, v in ref.items()}

    scene = Scene(path=path, up=up, output_fps=float(output_fps), performers=performers,
                  relations=relations, timing=timing, path_params=params,
                  preset=preset_name, floor=floor, reference=reference, orient=orient, vary=vary,
                  max_turn_rate=float(max_turn_rate), max_turn_deg=float(max_turn_deg),
                  clearance=clear)
    return scene


def _flag(r: _Reader, table: dict, key: str, full: str, default: bool) -> bool:
    """The true/false at ``table[key]`` (named ``full`` in errors), else ``default``."""
    v = table.get(key, default)
    if not isinstance(v, bool):
        raise r.fail(full, f"must be true or false, got {_short(v)}")
    return v


def _performer(r: _Reader, p: Any, i: int, base: Path) -> PerformerSpec:
    key = f"performers[{i + 1}]"
    if not isinstance(p, dict):
        raise r.fail(key, "must be a table")
    r.check_keys(p, "performer", key)
    name = p.get("name")
    if not isinstance(name, str) or not name.strip():
        raise r.fail(f"{key}.name", "every performer needs a name")
    problem = name_problem(name)
    if problem:
        raise r.fail(f"{key}.name", problem, "the name names the output files")
    bvh = p.get("bvh")
    mesh = p.get("mesh")
    if bvh is None and mesh is None:
        raise r.fail(f"{key}", f"performer {name!r} needs a 'bvh' or a 'mesh'")
    for k, v in (("bvh", bvh), ("mesh", mesh)):
        if v is not None:
            r.path_string(v, f"{key}.{k}")
    if "units" not in p:
        raise r.fail(f"{key}.units", "missing: the length unit of the input",
                     "\"m\", \"cm\", \"mm\", \"inch\" or a number of metres per unit "
                     "(CMU BVH: 0.05644)")
    try:
        mpu = metres_per_unit(p["units"])
    except ValueError as e:
        raise r.fail(f"{key}.units", str(e)) from None
    if not limits.MIN_METRES_PER_UNIT <= mpu <= limits.MAX_METRES_PER_UNIT:
        raise r.fail(f"{key}.units", f"{mpu:g} metres per unit is not plausible",
                     f"give {limits.MIN_METRES_PER_UNIT:g} to "
                     f"{limits.MAX_METRES_PER_UNIT:g} metres per unit, or a unit name")
    fps = r.number(p, "fps", f"{key}.fps", None, positive=True, lo=limits.MIN_FPS,
                   hi=limits.MAX_FPS)
    if bvh is None and fps is None:
        raise r.fail(f"{key}.fps", f"mesh-only performer {name!r} needs its frame rate")
    kf = p.get("keyframes")
    if (not isinstance(kf, list) or any(
            limits.number_problem(x, 0, limits.MAX_SOURCE_FRAMES, whole=True) for x in kf)):
        raise r.fail(f"{key}.keyframes", f"must be a list of source frame indices "
                     f"(0 to {limits.MAX_SOURCE_FRAMES}), got {_short(kf)}")
    if len(kf) < 2:
        raise r.fail(f"{key}.keyframes", "needs at least two keyframes (the first is frame 0)")
    if kf[0] != 0:
        raise r.fail(f"{key}.keyframes", f"the first keyframe must be frame 0, got {kf[0]}",
                     "the first frame of every take is keyframe 1 by definition")
    for j in range(1, len(kf)):
        if kf[j] == kf[j - 1]:
            raise r.fail(f"{key}.keyframes",
                         f"keyframes {j} and {j + 1} are both frame {kf[j]}: a segment of "
                         "zero length", "keyframes must be strictly increasing")
        if kf[j] < kf[j - 1]:
            raise r.fail(f"{key}.keyframes",
                         f"not increasing: keyframe {j + 1} (frame {kf[j]}) comes before "
                         f"keyframe {j} (frame {kf[j - 1]})",
                         "list keyframes in time order")
    place = Placement()
    if "place" in p:
        pl = p["place"]
        if not isinstance(pl, dict):
            raise r.fail(f"{key}.place", "must be a table { yaw_deg = .., translate = [..] }")
        r.check_keys(pl, "place", f"{key}.place")
        place = Placement(
            yaw_deg=r.number(pl, "yaw_deg", f"{key}.place.yaw_deg", 0.0, lo=-3600.0,
                             hi=3600.0),
            translate=r.vec3(pl.get("translate", [0, 0, 0]), f"{key}.place.translate"),
        )
    feet = p.get("feet")
    if feet is not None and (not isinstance(feet, list) or len(feet) < 1
                             or not all(isinstance(x, str) for x in feet)):
        raise r.fail(f"{key}.feet", "must be a list of joint names, e.g. [\"LeftToe\", "
                     "\"RightToe\"]")
    root = check_choice(p.get("root", "skeleton" if bvh else "centroid"), ROOT_MODES)
    if root is None:
        raise r.fail(f"{key}.root", f"unknown root {p.get('root')!r}",
                     "use " + ", ".join(f'"{m}"' for m in ROOT_MODES))
    if root == "skeleton" and bvh is None:
        raise r.fail(f"{key}.root", "root = \"skeleton\" needs a bvh")
    return PerformerSpec(
        name=name, keyframes=tuple(kf), metres_per_unit=mpu,
        bvh=(base / bvh) if bvh else None, mesh=mesh, fps=fps, place=place,
        feet=tuple(feet) if feet else None, root=root,
        floor=r.number(p, "floor", f"{key}.floor", lo=-limits.MAX_COORD_M,
                       hi=limits.MAX_COORD_M),
        trim_first=_trim_first(r, p, key),
        splat=_splat(r, p, key, mesh),
    )


def _splat(r: _Reader, p: dict, key: str, mesh: str | None) -> bool | None:
    """``splat``: the mesh frames are 3D Gaussian splats (true) or plain point clouds and
    meshes (false); absent: recognised from each frame's PLY properties."""
    v = p.get("splat")
    if v is None:
        return None
    if not isinstance(v, bool):
        raise r.fail(f"{key}.splat", f"must be true or false, got {v!r}",
                     "leave it out to recognise splat frames from their PLY properties")
    if mesh is None:
        raise r.fail(f"{key}.splat", "splat needs a mesh sequence (the splat PLY frames)")
    return v


def _trim_first(r: _Reader, p: dict, key: str) -> int:
    """``trim_first``: leading source frames to drop (a whole number, 0 by default)."""
    v = p.get("trim_first", 0)
    if limits.number_problem(v, 0, limits.MAX_SOURCE_FRAMES, whole=True):
        raise r.fail(f"{key}.trim_first", f"must be a whole number of frames >= 0, got "
                     f"{_short(v)}",
                     "e.g. trim_first = 1 drops the T-pose frame 0 of CMU 18_01")
    return v


def _components(names: list[str], edges: list[tuple[str, str]]) -> list[list[str]]:
    """Connected groups of performers under the relation edges (union-find)."""
    parent = {n: n for n in names}

    def find(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        parent[find(a)] = find(b)
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(find(n), []).append(n)
    return list(groups.values())


def _relations(r: _Reader, rel: Any, names: list[str], n_key: int) -> tuple[Relation, ...]:
    if not isinstance(rel, list):
        raise r.fail("relations", "must be an array of tables [[relations]]")
    out: list[Relation] = []
    seen: set[tuple[int, str, str]] = set()
    for i, x in enumerate(rel):
        key = f"relations[{i + 1}]"
        if not isinstance(x, dict):
            raise r.fail(key, "must be a table")
        r.check_keys(x, "relation", key)
        k = x.get("keyframe")
        if not isinstance(k, int) or isinstance(k, bool) or not 2 <= k <= n_key:
            raise r.fail(f"{key}.keyframe",
                         f"must be a keyframe number from 2 to {n_key}, got {_short(k)}",
                         "keyframe 1 (the first frame) has no relation")
        between = x.get("between", names[:2])
        if (not isinstance(between, list) or len(between) != 2
                or any(b not in names for b in between) or between[0] == between[1]):
            raise r.fail(f"{key}.between", f"must name two different performers of {names}")
        if "offset" not in x:
            raise r.fail(f"{key}.offset", "missing: the desired root(B) - root(A) in metres")
        tag = (k, between[0], between[1])
        if tag in seen or (k, between[1], between[0]) in seen:
            raise r.fail(f"{key}", f"a second relation for keyframe {k} between "
                         f"{between[0]} and {between[1]}")
        seen.add(tag)
        out.append(Relation(keyframe=k, offset=r.vec3(x["offset"], f"{key}.offset"),
                            between=(between[0], between[1])))
    if len(names) == 2:
        have = {t[0] for t in seen}
        missing = [k for k in range(2, n_key + 1) if k not in have]
        if missing:
            raise r.fail("relations", "no relation for keyframe"
                         + ("s " if len(missing) > 1 else " ")
                         + ", ".join(str(k) for k in missing),
                         "add a [[relations]] table with keyframe and offset for every "
                         "keyframe from 2 on")
    else:
        edges: dict[int, list[tuple[str, str]]] = {}   # by keyframe once: linear in them
        for kk, a, b in seen:
            edges.setdefault(kk, []).append((a, b))
        for k in range(2, n_key + 1):
            groups = _components(names, edges.get(k, []))
            if len(groups) > 1:
                raise r.fail("relations",
                             f"the relations of keyframe {k} do not connect every performer: "
                             + " | ".join(", ".join(g) for g in groups),
                             "give relations (with 'between') that link all performers at "
                             "every keyframe from 2 on, e.g. a chain A-B, B-C")
    return tuple(sorted(out, key=lambda x: x.keyframe))
