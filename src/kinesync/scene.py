"""Scene file (TOML) -> validated :class:`Scene`.

Every error names the scene file and the key (``performers[2].keyframes``) and says what to
do. Paths in the scene are relative to the scene file. See the README for the format.
"""

from __future__ import annotations

import functools
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

from . import layout, limits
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
    "": {"scene", "timing", "path", "placement", "performers", "relations", "events",
         "evaluation", "clearance"},
    "placement": {"orient", "vary", "max_turn_rate", "max_turn_deg"},
    "scene": {"up", "output_fps", "preset", "floor", "music"},
    "timing": {"policy", "airborne_height", "round_rates", "ramp_s", "max_speed_change",
               "min_flight_s"},
    "path": {"gamma", "alpha", "v_k", "hold", "clearance"},
    "clearance": {"radii", "warn_depth", "contact"},
    "radii": set(RADII),
    "performer": {"name", "bvh", "mesh", "fps", "units", "keyframes", "place", "feet", "root",
                  "floor", "trim_first", "splat", "audio", "audio_offset_s", "audio_gain_db"},
    "place": {"yaw_deg", "translate"},
    "relation": {"keyframe", "offset", "between", "contact", "distance", "gap"},
    "event": {"at", "offset", "contact", "distance", "gap", "relations", "label"},
    "event_relation": {"between", "offset", "contact", "distance", "gap"},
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
    audio: Path | None = None  # the take's sound (kinesync.sound): from the capture's frame 0
    audio_offset_s: float = 0.0  # take time (s) at which the sound's first sample plays
    audio_gain_db: float = 0.0   # level of the sound in the mix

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


#: The kinds of relation between two performers at an event (spec "Keyframe placement",
#: beyond the paper: ``contact`` and ``distance``; method/relations.py resolves them).
RELATION_KINDS = ("offset", "contact", "distance")


@dataclass(frozen=True)
class Relation:
    """What two performers ``between = (p, q)`` are to each other at one moment, one of:
    ``offset`` root(q) - root(p) (metres, world axes, the vertical ignored); ``contact``
    a joint of p and a joint of q meet on the floor (``gap`` metres apart along the line
    between the roots); ``distance`` the roots this far apart on the floor, in the
    direction the scene's placement gives. ``keyframe``: the shared keyframe (1-based) of
    a ``[[relations]]`` table, None for an event's own."""

    keyframe: int | None
    offset: tuple[float, float, float] | None
    between: tuple[str, str]
    contact: tuple[str, str] | None = None
    gap: float = 0.0
    distance: float | None = None

    def __post_init__(self) -> None:
        given = [self.offset is not None, self.contact is not None, self.distance is not None]
        if sum(given) != 1:
            raise InputError("a relation is exactly one of offset, contact or distance",
                             where=f"relation between {self.between}")
        if self.between[0] == self.between[1]:
            raise InputError("a relation is between two different performers",
                             where=f"relation between {self.between}")
        if self.gap and self.contact is None:
            raise InputError("gap goes with a contact", where=f"relation between {self.between}")
        _check_range(self.gap, 0.0, limits.MAX_COORD_M, "Relation.gap")
        if self.distance is not None:
            _check_range(self.distance, 0.0, limits.MAX_COORD_M, "Relation.distance")

    @property
    def kind(self) -> str:
        """"offset", "contact" or "distance"."""
        return ("offset" if self.offset is not None else
                "contact" if self.contact is not None else "distance")


@dataclass(frozen=True)
class Event:
    """One moment of the scene: the performers in it and each one's source frame
    (``at``, in the order written), and the relations that hold between them then (none:
    a moment in time only, they play these frames at the same instant). ``keyframe``: the
    shared keyframe (1-based) it stands for, when it comes from the performers'
    ``keyframes``; ``where``: the scene key that gave it, for messages."""

    at: tuple[tuple[str, int], ...]
    relations: tuple[Relation, ...] = ()
    label: str | None = None
    keyframe: int | None = None
    where: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.at)

    def frame(self, name: str) -> int:
        return dict(self.at)[name]

    @property
    def title(self) -> str:
        """How a person names the event: its label, else "keyframe k" or its scene key."""
        if self.label:
            return self.label
        return f"keyframe {self.keyframe}" if self.keyframe is not None else self.where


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
    events: tuple[Event, ...] = ()   # the [[events]] tables (beyond the shared keyframes)
    music: Path | None = None  # played unchanged under the composed timeline (kinesync.sound)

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
            raise InputError("performers have different keyframe counts"
                             if 0 not in n_key else
                             "some performers have keyframes and some do not",
                             where="Scene.performers")
        check_events(self.all_events, names, lambda w, m, h: InputError(m, where=w, hint=h))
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

    @functools.cached_property
    def all_events(self) -> tuple[Event, ...]:
        """Every moment of the scene: the shared keyframes as events of every performer
        (keyframe 1, the first frames, without a relation; keyframe k >= 2 with its
        ``[[relations]]``), then the ``[[events]]`` tables in file order. An event's index
        in this tuple (1-based) is its number in the report."""
        return _shorthand(self.performers, self.relations) + self.events

    @property
    def shared_keyframes(self) -> bool:
        """Does the scene give shared keyframes (the paper's form) rather than events only?"""
        return bool(self.performers[0].keyframes)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.performers)


_NAME = re.compile(r"[A-Za-z0-9_-]+")
#: Files of a result folder that no performer may write (:mod:`kinesync.layout`).
RESULT_FILES = layout.RESULT_FILES
#: The scene's own sound files in a result folder (kinesync.sound): the mix, the unedited
#: mix, the music; a performer with a sound writes ``<name>.wav`` beside them.
SOUND_FILES = layout.SOUND_FILES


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
    return layout.performer_outputs(name)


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
        if spec.audio is not None and not os.path.lexists(spec.audio):
            raise InputError(f"the sound file {str(spec.audio.resolve())!r} does not exist",
                             file=scene.path, where=f"performers[{i}].audio", hint=where)
        if spec.mesh is not None:
            from .io.meshseq import sequence_folder

            target = sequence_folder(spec.mesh, base)   # B/**/*.obj: the folder B
            if not os.path.lexists(target):
                raise InputError(f"the mesh path {str(target.resolve())!r} does not exist",
                                 file=scene.path, where=f"performers[{i}].mesh", hint=where)
    if scene.music is not None and not os.path.lexists(scene.music):
        raise InputError(f"the sound file {str(scene.music.resolve())!r} does not exist",
                         file=scene.path, where="scene.music", hint=where)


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
    music = (path.parent / r.path_string(sc["music"], "scene.music")) if "music" in sc \
        else None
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
    for i, p in enumerate(performers):
        if p.audio is not None and layout.audio(p.name).casefold() in SOUND_FILES:
            raise r.fail(f"performers[{i + 1}].name",
                         f"performer {p.name!r} has a sound, which would be written as "
                         f"{p.name}.wav, a file of the scene's own sound",
                         "rename the performer")
    counts = {p.name: len(p.keyframes) for p in performers}
    lacking = [n for n, c in counts.items() if not c]
    if lacking and len(lacking) < len(names):
        j = names.index(lacking[0])
        raise r.fail(f"performers[{j + 1}].keyframes",
                     f"{', '.join(n for n in names if counts[n])} have keyframes and "
                     f"{', '.join(lacking)} not: shared keyframes name a frame of every "
                     "performer", f"give {lacking[0]} keyframes too, or write the moments as "
                     "[[events]] (each names its own performers)")
    if len(set(counts.values())) != 1:
        raise r.fail("performers.keyframes",
                     "performers have different keyframe counts: "
                     + ", ".join(f"{k} has {v}" for k, v in counts.items()),
                     "keyframe k of every performer goes with keyframe k of the others; "
                     "give each the same number, or write the moments as [[events]]")
    n_key = len(performers[0].keyframes)
    relations = _relations(r, data.get("relations", []), names, n_key)
    events = _events(r, data.get("events", []), names)
    if not n_key and not events:
        raise r.fail("events", "the scene has no keyframes and no [[events]]",
                     "give every performer keyframes = [0, ...] with [[relations]], or add "
                     "[[events]] tables: at = { A = 412, B = 430 } and a relation")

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

    check_events(_shorthand(performers, relations) + events, names,
                 lambda w, m, h: InputError(m, file=path, where=w if w.startswith("keyframe")
                                            else f"key '{w}'", hint=h))
    scene = Scene(path=path, up=up, output_fps=float(output_fps), performers=performers,
                  relations=relations, timing=timing, path_params=params,
                  preset=preset_name, floor=floor, reference=reference, orient=orient, vary=vary,
                  max_turn_rate=float(max_turn_rate), max_turn_deg=float(max_turn_deg),
                  clearance=clear, events=events, music=music)
    return scene


def _shorthand(performers: tuple[PerformerSpec, ...], relations: tuple[Relation, ...]
               ) -> tuple[Event, ...]:
    """The shared keyframes as events of every performer: keyframe 1 (the first frames)
    without a relation, keyframe k >= 2 with the ``[[relations]]`` of keyframe k."""
    n = len(performers[0].keyframes)
    at: dict[int, list[Relation]] = {}
    for r in relations:            # grouped once: linear in the relations
        at.setdefault(r.keyframe or 0, []).append(r)
    return tuple(Event(at=tuple((p.name, p.keyframes[k - 1]) for p in performers),
                       relations=tuple(at.get(k, ())),
                       keyframe=k, where=f"keyframe {k}") for k in range(1, n + 1))


def check_events(events: tuple[Event, ...], names: list[str] | tuple[str, ...],
                 fail: Any) -> None:
    """The events of a scene as a whole (method/events.py): every event names at least two
    known performers, its relations are between them and link them all (unless it has
    none: a moment in time only); no performer is in two events at one frame; the events
    come in one order in every take; and every performer meets every other, directly or
    through others. ``fail(where, message, hint)`` makes the exception raised."""
    from .method import events as ev

    idx = {n: i for i, n in enumerate(names)}
    for e in events:
        who = e.names
        if len(who) < 2 or len(set(who)) != len(who) or any(n not in idx for n in who):
            raise fail(e.where, f"an event names two or more different performers of "
                       f"{list(names)}, got {list(who)}", None)
        local = {n: i for i, n in enumerate(who)}
        for r in e.relations:
            if any(n not in local for n in r.between):
                raise fail(e.where, f"a relation between {r.between[0]} and {r.between[1]}, "
                           f"but the event is of {', '.join(who)} only",
                           "name both performers of the relation in the event's `at`"
                           if e.keyframe is None else None)
        if e.relations:
            comps = ev.pair_components(len(who), [(local[r.between[0]], local[r.between[1]])
                                                  for r in e.relations])
            if len(comps) > 1:
                raise fail(e.where, "the relations do not link every performer of the "
                           "event: " + " | ".join(", ".join(who[i] for i in c) for c in comps),
                           "give relations (with 'between') that link all of them, e.g. a "
                           "chain A-B, B-C")
        seen: set[frozenset[str]] = set()
        for r in e.relations:
            pair = frozenset(r.between)
            if pair in seen:
                raise fail(e.where, f"a second relation between {r.between[0]} and "
                           f"{r.between[1]}", "one relation per pair and moment")
            seen.add(pair)
    at = [{idx[n]: f for n, f in e.at} for e in events]
    try:
        knots = ev.performer_knots(at, len(names))
        ev.event_order(knots, len(events))
    except ev.EventError as x:
        a, b = (events[i] for i in x.events)
        who = tuple(names[p] for p in x.performers)
        if len(who) == 1:
            raise fail(f"{a.where}, {b.where}", f"{who[0]} is at frame "
                       f"{a.frame(who[0])} in both {a.title} and {b.title}",
                       "one moment of a take is one event: write its relations together "
                       "(relations = [...])") from None
        raise fail(f"{a.where}, {b.where}", f"{a.title} and {b.title} come in opposite "
                   f"orders: {who[0]} plays {a.title} first ({who[0]} frames "
                   f"{a.frame(who[0])}, {b.frame(who[0])}), {who[1]} plays {b.title} first "
                   f"({who[1]} frames {a.frame(who[1])}, {b.frame(who[1])})",
                   "an event cannot come before another in one take and after it in "
                   "another: check the frames in `at`") from None
    parts = ev.groups(at, len(names))
    if len(parts) > 1:
        raise fail("events", "the performers fall into groups that never meet: "
                   + " | ".join(", ".join(names[i] for i in g) for g in parts),
                   "add an event with a performer of each group (with a relation, or only "
                   "`at` to play those frames at one moment)")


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
    kf = p.get("keyframes", [])
    if "keyframes" not in p:
        pass   # events only: the [[events]] name this performer's frames
    elif (not isinstance(kf, list) or any(
            limits.number_problem(x, 0, limits.MAX_SOURCE_FRAMES, whole=True) for x in kf)):
        raise r.fail(f"{key}.keyframes", f"must be a list of source frame indices "
                     f"(0 to {limits.MAX_SOURCE_FRAMES}), got {_short(kf)}")
    elif len(kf) < 2:
        raise r.fail(f"{key}.keyframes", "needs at least two keyframes (the first is frame 0)")
    elif kf[0] != 0:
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
        **_audio(r, p, key, base),
    )


#: Largest ``audio_offset_s`` (s) either way, and the range of ``audio_gain_db``.
MAX_AUDIO_OFFSET_S = 86_400.0
AUDIO_GAIN_DB = (-60.0, 24.0)


def _audio(r: _Reader, p: dict, key: str, base: Path) -> dict[str, Any]:
    """``audio`` (the take's sound, relative to the scene file), ``audio_offset_s`` and
    ``audio_gain_db`` of a performer; the two numbers need the sound."""
    audio = p.get("audio")
    if audio is None:
        for k in ("audio_offset_s", "audio_gain_db"):
            if k in p:
                raise r.fail(f"{key}.{k}", f"{k} needs a sound",
                             f"add {key}.audio = \"<the take's sound file>\" or leave {k} out")
        return {}
    return {
        "audio": base / r.path_string(audio, f"{key}.audio"),
        "audio_offset_s": r.number(p, "audio_offset_s", f"{key}.audio_offset_s", 0.0,
                                   lo=-MAX_AUDIO_OFFSET_S, hi=MAX_AUDIO_OFFSET_S),
        "audio_gain_db": r.number(p, "audio_gain_db", f"{key}.audio_gain_db", 0.0,
                                  lo=AUDIO_GAIN_DB[0], hi=AUDIO_GAIN_DB[1]),
    }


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


def _relation_value(r: _Reader, x: dict, key: str, between: tuple[str, str],
                    keyframe: int | None) -> Relation:
    """The relation of table ``x`` (named ``key`` in errors) between the pair ``between``:
    exactly one of ``offset`` [x, y, z], ``contact`` (two joint names in the pair's order,
    or a table keyed by the pair's names) with an optional ``gap``, or ``distance``."""
    kinds = [k for k in RELATION_KINDS if k in x]
    if len(kinds) != 1:
        raise r.fail(key, ("missing: " if not kinds else "more than one of ")
                     + "offset, contact or distance",
                     "offset = [x, y, z] (root of the second minus root of the first, metres), "
                     f"contact = {{ {between[0]} = \"rHand\", {between[1]} = \"lHand\" }} "
                     "(joints that meet), or distance = 1.2 (metres between the roots)")
    if "gap" in x and kinds[0] != "contact":
        raise r.fail(f"{key}.gap", "gap goes with a contact",
                     "the joints of a contact are kept this far apart (metres)")
    gap = r.number(x, "gap", f"{key}.gap", 0.0, lo=0.0, hi=10.0)
    if kinds[0] == "offset":
        return Relation(keyframe=keyframe, offset=r.vec3(x["offset"], f"{key}.offset"),
                        between=between)
    if kinds[0] == "distance":
        d = r.number(x, "distance", f"{key}.distance", lo=0.0, hi=limits.MAX_COORD_M)
        return Relation(keyframe=keyframe, offset=None, between=between, distance=d)
    c = x["contact"]
    if isinstance(c, dict):
        if set(c) != set(between) or len(c) != 2:
            raise r.fail(f"{key}.contact", f"must name a joint of {between[0]} and one of "
                         f"{between[1]}, got {_short(c)}",
                         f"contact = {{ {between[0]} = \"rHand\", {between[1]} = \"lHand\" }}")
        joints = [c[between[0]], c[between[1]]]
    elif isinstance(c, list) and len(c) == 2:
        joints = list(c)
    else:
        raise r.fail(f"{key}.contact", f"must be two joint names, got {_short(c)}",
                     f"contact = [\"rHand\", \"lHand\"]: a joint of {between[0]}, then one of "
                     f"{between[1]}")
    for j in joints:
        if not isinstance(j, str) or not j.strip() or len(j) > limits.MAX_NAME_CHARS:
            raise r.fail(f"{key}.contact", f"a joint name must be a non-empty string of at most "
                         f"{limits.MAX_NAME_CHARS} characters, got {_short(j)}",
                         "\"root\" is the root of any performer")
    return Relation(keyframe=keyframe, offset=None, between=between,
                    contact=(joints[0], joints[1]), gap=gap)


def _relations(r: _Reader, rel: Any, names: list[str], n_key: int) -> tuple[Relation, ...]:
    if not isinstance(rel, list):
        raise r.fail("relations", "must be an array of tables [[relations]]")
    if rel and not n_key:
        raise r.fail("relations", "[[relations]] belong to the shared keyframes, and no "
                     "performer has keyframes",
                     "write each moment as an [[events]] table with `at` and its relation")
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
        if not any(kind in x for kind in RELATION_KINDS):
            raise r.fail(f"{key}.offset", "missing: the desired root(B) - root(A) in metres",
                         "or contact = [\"rHand\", \"lHand\"] (joints that meet), or "
                         "distance = 1.2 (metres between the roots)")
        tag = (k, between[0], between[1])
        if tag in seen or (k, between[1], between[0]) in seen:
            raise r.fail(f"{key}", f"a second relation for keyframe {k} between "
                         f"{between[0]} and {between[1]}")
        seen.add(tag)
        out.append(_relation_value(r, x, key, (between[0], between[1]), k))
    if not n_key:
        return ()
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
    return tuple(sorted(out, key=lambda x: x.keyframe or 0))


def _events(r: _Reader, ev: Any, names: list[str]) -> tuple[Event, ...]:
    """The ``[[events]]`` tables: ``at = { A = 412, B = 430 }`` (each performer's source
    frame, the order written is the pair's), then one relation (``offset``, ``contact``,
    ``distance``), or ``relations = [{ between = [..], ... }, ...]`` (three or more
    performers), or none (a moment in time only); an optional ``label``."""
    if not isinstance(ev, list):
        raise r.fail("events", "must be an array of tables [[events]]")
    out = []
    for i, x in enumerate(ev):
        key = f"events[{i + 1}]"
        if not isinstance(x, dict):
            raise r.fail(key, "must be a table")
        r.check_keys(x, "event", key)
        at = x.get("at")
        if not isinstance(at, dict) or len(at) < 2:
            raise r.fail(f"{key}.at", f"must be a table of two or more performers and their "
                         f"source frames, got {_short(at)}", "at = { A = 412, B = 430 }")
        for n, f in at.items():
            if n not in names:
                close = difflib_close(n, names)
                raise r.fail(f"{key}.at.{n}", f"{n!r} is not a performer of the scene "
                             f"{names}", f"did you mean {close!r}?" if close else None)
            if (isinstance(f, bool) or not isinstance(f, int) or f < 0
                    or f >= limits.MAX_SOURCE_FRAMES):
                raise r.fail(f"{key}.at.{n}", f"must be a source frame (a whole number >= 0), "
                             f"got {_short(f)}", "frames are 0-based, counted after trim_first")
        who = list(at)
        label = x.get("label")
        if label is not None and (not isinstance(label, str) or len(label) > 200):
            raise r.fail(f"{key}.label", "must be a short text (at most 200 characters)")
        top = [k for k in RELATION_KINDS if k in x]
        rels: list[Relation] = []
        if top and "relations" in x:
            raise r.fail(key, "give one relation (offset, contact or distance) or "
                         "relations = [...], not both")
        if top or "gap" in x:
            if len(who) != 2:
                raise r.fail(key, f"an event of {len(who)} performers names the pair of each "
                             "relation", "relations = [{ between = [\"A\", \"B\"], "
                             "offset = [0.8, 0, 0] }, ...]")
            rels.append(_relation_value(r, x, key, (who[0], who[1]), None))
        elif "relations" in x:
            lst = x["relations"]
            if not isinstance(lst, list) or not lst:
                raise r.fail(f"{key}.relations", "must be a list of relation tables",
                             "relations = [{ between = [\"A\", \"B\"], offset = [0.8, 0, 0] }]")
            for j, y in enumerate(lst):
                rk = f"{key}.relations[{j + 1}]"
                if not isinstance(y, dict):
                    raise r.fail(rk, "must be a table { between = [..], offset = [..] }")
                r.check_keys(y, "event_relation", rk)
                between = y.get("between", who if len(who) == 2 else None)
                if (not isinstance(between, list) or len(between) != 2
                        or any(b not in who for b in between) or between[0] == between[1]):
                    raise r.fail(f"{rk}.between", f"must name two different performers of the "
                                 f"event ({', '.join(who)})")
                rels.append(_relation_value(r, y, rk, (between[0], between[1]), None))
        out.append(Event(at=tuple((n, int(f)) for n, f in at.items()), relations=tuple(rels),
                         label=label, where=key))
    return tuple(out)


def difflib_close(name: str, options: list[str] | tuple[str, ...]) -> str | None:
    """The option closest to ``name`` (a typo), or None."""
    import difflib

    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return close[0] if close else None
