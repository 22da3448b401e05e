"""The result as a published contract: the types of ``report.json`` and of each mesh
performer's ``timeline.json``, and their JSON Schemas (draft 2020-12).

The records below are ``TypedDict``s: what :func:`kinesync.summary.report_dict` builds and
what every reader of a result folder gets back, checked by mypy in the code and, for a file,
by the JSON Schema generated from these same types (:func:`generate`; pydantic's
``TypeAdapter`` turns them into draft 2020-12). The generated schemas are committed in
``src/kinesync/schema/`` (``docs/schema/`` links there), so a downstream tool (a
pipeline's next step, an asset manager) validates a folder with any JSON Schema validator
and without kinesync; the reader (:func:`problem`: ``jsonschema-rs`` checks, ``jsonschema``
words what it found) refuses a file that does not satisfy its schema before any field is
used, naming the file and the field.

A schema states the types, the keys a reader relies on and each number's range (finite
numbers only: JSON has no NaN, and a magnitude beyond the bounds is damage that would
overflow a reader's conversions); what relates fields to each other (the performers'
names, frames within a take, files inside the folder) is checked by the reader
(:mod:`kinesync.result_folder`). Keys a reader does not rely on may be added by later
versions without a new ``schema`` number (every record takes extra keys of bounded values:
:data:`Value`); a change to what is there makes a new one.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, NotRequired

from annotated_types import Interval, MaxLen, MinLen
from typing_extensions import TypeAliasType, TypedDict  # pydantic reads these on 3.11

from . import limits

if TYPE_CHECKING:
    from jsonschema.protocols import Validator

#: The version of the result folder's layout, written as report.json's ``schema``: a folder
#: of another version is refused with a clear message instead of being half understood.
SCHEMA = 2

#: Where the generated schemas are (package data; ``docs/schema`` is a link to it).
SCHEMA_DIR = Path(__file__).with_name("schema")
SCHEMA_FILES = {"report": "report.schema.json", "timeline": "timeline.schema.json"}
#: The schemas' public names (``$id``): stable addresses a downstream tool can refer to.
SCHEMA_ID = "https://kinesync.dev/schema/{kind}.schema.json"

# ------------------------------------------------------------------------ the numbers

#: Largest magnitude of a position, time or angle (metres, seconds, degrees, rates).
MAX_REAL = 1e9
#: Largest magnitude of a measure (a metric, a parameter): generous, finite.
MAX_MEASURE = 1e15

Real = Annotated[float, Interval(ge=-MAX_REAL, le=MAX_REAL)]
Measure = Annotated[float, Interval(ge=-MAX_MEASURE, le=MAX_MEASURE)]
Seconds = Annotated[float, Interval(ge=0.0, le=1e7)]
Positive = Annotated[float, Interval(gt=0.0, le=MAX_REAL)]
Fps = Annotated[float, Interval(ge=limits.MIN_FPS, le=limits.MAX_FPS)]
MetresPerUnit = Annotated[float, Interval(ge=limits.MIN_METRES_PER_UNIT,
                                          le=limits.MAX_METRES_PER_UNIT)]
Frame = Annotated[int, Interval(ge=0, le=limits.MAX_SOURCE_FRAMES)]
Count = Annotated[int, Interval(ge=0, le=10**9)]
Index = Annotated[int, Interval(ge=1, le=10**6)]     # events and segments count from 1
Vec3 = Annotated[list[Real], MinLen(3), MaxLen(3)]                 # x, y, z
FramePair = Annotated[list[Frame], MinLen(2), MaxLen(2)]           # [first, last], inclusive
Name = Annotated[str, MinLen(1), MaxLen(limits.MAX_NAME_CHARS)]
JointName = Annotated[str, MinLen(1), MaxLen(200)]
FileName = Annotated[str, MinLen(1), MaxLen(limits.MAX_PATH_CHARS)]
Text = Annotated[str, MaxLen(300)]
Hex64 = Annotated[str, MinLen(64), MaxLen(64)]
#: a value of an open table of measures: a bounded number, a text, true/false, null, or a
#: list or table of them (recursive)
Value = TypeAliasType(
    "Value", "Measure | bool | str | None | list[Value] | dict[str, Value]")
#: an open table of measures (metrics, parameters, provenance): every number in it bounded.
#: Its readers in the code index it freely (Any); the schema bounds what it holds (Value).
if TYPE_CHECKING:
    Measures = dict[str, Any]
else:
    Measures = dict[str, Value]

# ----------------------------------------------------------------------- report.json

#: a skeleton, a 3D video, a 3D video with a fitted skeleton (:attr:`kinesync.take.Take.kind`)
Kind = Literal["bvh", "mesh", "mesh+bvh"]


class Source(TypedDict):
    """The performer's input files as the scene named them (absolute)."""

    bvh: FileName | None
    mesh: FileName | None


class Placement(TypedDict):
    """Where the scene's ``place`` put the take: a turn about the up axis, a shift."""

    yaw_deg: Real
    translate: Vec3


class Durations(TypedDict):
    """The performer's duration on the output timeline, as captured and as composed."""

    before: Seconds
    after: Seconds


class OwnSegment(TypedDict):
    """One segment between two of the performer's own events (eq. 1-3)."""

    from_event: Index
    to_event: Index
    frames: FramePair
    fps: Positive
    speed: Positive
    airborne: bool
    asked_duration_s: Seconds
    duration_s: Seconds


class OwnTiming(TypedDict):
    """The performer's own timing: when it starts and ends, its events, its segments."""

    start_s: Real
    end_s: Real
    events: list[Index]
    segments: list[OwnSegment]


class PerformerFiles(TypedDict):
    """The performer's files, relative to the result folder (:mod:`kinesync.layout`)."""

    root_csv: FileName
    bvh: NotRequired[FileName]
    bvh_before: NotRequired[FileName]
    mesh_dir: NotRequired[FileName]
    audio: NotRequired[FileName]


class Performer(TypedDict):
    """One performer: its take (kind, frame rate, frames, units), where the scene placed
    it, its floor and feet, its flights, its durations, its timing and its files."""

    name: Name
    kind: Kind
    label: Text
    source_fps: Fps
    frames: Annotated[int, Interval(ge=1, le=limits.MAX_SOURCE_FRAMES)]
    trim_first: Frame
    source: Source
    metres_per_unit: MetresPerUnit
    placement: Placement
    floor_m: Real | None
    feet: list[JointName]
    height_m: Real | None
    airborne_frames: Count
    flights: list[FramePair]
    ignored_lifts: list[FramePair]
    duration_s: Durations
    timing: OwnTiming
    files: PerformerFiles


class Parameters(TypedDict):
    """The settings the scene was composed with (the scene file's tables)."""

    timing: Measures
    path: Measures
    clearance: Measures
    floor: Real | None
    placement: Measures


class Orientation(TypedDict):
    """The fitted turn of a performer (:mod:`kinesync.method.orientation`): the yaw and
    the shift applied, and how well the keyframes determine it."""

    yaw_deg: Real
    shift_m: Vec3
    fitted_yaw_deg: NotRequired[Real]
    max_turn_deg: NotRequired[Real]
    bound_hit: NotRequired[bool]
    uncertainty_deg: NotRequired[Real | None]
    scene_size_m: NotRequired[Real]
    uncertainty_m: NotRequired[Real | None]
    residual_m: NotRequired[Real]
    spread_m: NotRequired[Real]
    well_determined: NotRequired[bool]


class Warning(TypedDict):
    """Something the user must know about the result: a code, the performer (or pair) it
    concerns, a message and what to do; codes add their own keys (a speed, segments)."""

    code: Annotated[str, MaxLen(40)]
    performer: NotRequired[str | None]
    message: str
    hint: NotRequired[str | None]


class SegmentPerformer(TypedDict):
    """A performer in a segment of the scene: its rate and speed there, its frames."""

    fps: Positive
    source_fps: Fps
    speed: Positive
    airborne: bool
    frames: FramePair
    flight_frames: list[FramePair]
    source_duration_s: Seconds
    own_segment: Count
    planted_share: NotRequired[Measure]
    unavoidable_slide_cm: NotRequired[Measure]


class Segment(TypedDict):
    """A segment of the composed scene, between two consecutive event times (the paper's
    Table 2 row): ``head`` before the first event, ``tail`` after the last."""

    index: Index
    kind: Literal["head", "inner", "tail"]
    start_s: Seconds
    end_s: Seconds
    duration_s: Seconds
    performers: dict[str, SegmentPerformer]


class EventPerformer(TypedDict):
    """A performer at an event: its frame, its output time, its edited and source roots,
    its speed before and after."""

    frame: Frame
    time_s: Seconds
    root: Vec3 | None
    source_root: Vec3 | None
    speed_before: Positive
    speed_after: Positive


class Contact(TypedDict):
    """A contact relation: the two joints, the gap kept between them, where they are at
    the event (``points``: per view, the two joints in world axes, metres) and their
    distance (cm) before and after."""

    joints: Annotated[list[JointName], MinLen(2), MaxLen(2)]
    gap_m: Annotated[float, Interval(ge=0.0, le=1e5)]
    points: dict[Literal["before", "after"], Annotated[list[Vec3], MinLen(2), MaxLen(2)]]
    distance_cm: NotRequired[dict[str, Measure | None]]


class Relation(TypedDict):
    """A relation of an event: between two performers, its kind, the root offset it asks
    (``offset``; a contact or a distance resolved to one), what was given, its residual."""

    between: Annotated[list[Name], MinLen(2), MaxLen(2)]
    kind: Literal["offset", "contact", "distance"]
    offset: Vec3
    given_offset: NotRequired[Vec3]
    contact: NotRequired[Contact]
    distance_m: NotRequired[Annotated[float, Interval(ge=0.0, le=1e5)]]
    residual_cm: NotRequired[dict[str, Measure | None]]


class Event(TypedDict):
    """A moment of the scene: its output time, each performer's frame there and its
    relations, with the timing and relation residuals."""

    index: Index
    title: Text
    label: Text | None
    keyframe: Index | None
    where: Text
    time_s: Seconds
    performers: dict[str, EventPerformer]
    relations: list[Relation]
    timing_residual_ms: Measure
    relation_residual_cm: NotRequired[Measure]


class ClearancePair(TypedDict):
    """How near two performers come: the smallest distance between their bodies' capsules
    (negative: overlap), the deepest overlap, per segment, and the series per frame
    (``null`` where a body is absent)."""

    between: Annotated[list[Name], MinLen(2), MaxLen(2)]
    min_distance_m: Measure | None
    max_depth_m: Measure
    distance_m: NotRequired[list[Measure | None]]
    torso_distance_m: NotRequired[list[Measure | None]]


class ClearanceView(TypedDict):
    """The clearance of one view (the composition, the takes as captured)."""

    pairs: dict[str, ClearancePair]


class Clearance(TypedDict):
    """:func:`kinesync.method.clearance.measure` of both views and what the pull did."""

    after: NotRequired[ClearanceView]
    before: NotRequired[ClearanceView]
    apart: NotRequired[Measures | None]


class SoundMix(TypedDict):
    """The sound files the writer made and the one level applied to the mix."""

    file: FileName
    before: FileName
    music: FileName | None
    tracks: dict[str, FileName]
    sample_rate: Annotated[int, Interval(ge=1, le=10**6)]
    channels: Annotated[int, Interval(ge=1, le=64)]
    bits: Annotated[int, Interval(ge=8, le=32)]
    gain_db: Real
    peak_dbfs: Real
    levels: str


class Sound(TypedDict):
    """The scene's sound (:mod:`kinesync.sound`): how it was retimed, each performer's
    sound and its segments, the music, and (once written) the mix."""

    method: str
    warn_stretch: Measure
    peak_dbfs: Measure
    performers: dict[str, Measures]
    music: Measures | None
    mix: NotRequired[SoundMix | None]


class Summary(TypedDict):
    """What :func:`kinesync.summary.report_dict` computes of a result (``report.json``
    less what the writer adds, :class:`Report`). ``performers`` and ``names`` in the
    scene's order; ``l`` eq. 4's translation of the first performer, ``translations``
    every performer's; ``segments`` the scene's (Table 2), ``events`` its moments,
    ``metrics`` what the evaluation measured (Table 3 is ``relative_error_cm``),
    ``clearance`` how near the bodies come."""

    kinesync: Annotated[str, MaxLen(40)]
    scene: FileName
    preset: Text
    up: Literal["y", "z"]
    output_fps: Annotated[float, Interval(ge=limits.MIN_OUTPUT_FPS,
                                          le=limits.MAX_OUTPUT_FPS)]
    parameters: Parameters
    performers: Annotated[list[Performer], MinLen(1)]
    names: list[Name]
    l: Vec3  # noqa: E741 - the paper's name
    translations: dict[str, Vec3]
    orientation: dict[str, Orientation]
    warnings: list[Warning]
    segments: list[Segment]
    events: list[Event]
    metrics: Measures
    clearance: Clearance | None
    sound: NotRequired[Sound]


class Report(Summary):
    """``report.json``: the composition's serialisation, its :class:`Summary` with what
    the writer adds: ``schema`` the layout version (:data:`SCHEMA`), ``provenance`` what
    the result was made from (:mod:`kinesync.provenance`), the sound's ``mix`` and each
    performer's ``files.audio``."""

    schema: Literal[2]
    provenance: NotRequired[Measures]


# --------------------------------------------------------------------- timeline.json


class MeshFrame(TypedDict):
    """A rewritten frame: its source frame, its file (in the performer's folder) and the
    displacement applied to it."""

    source_frame: Frame
    file: FileName
    displacement_m: Vec3


class OutputFrame(TypedDict):
    """Which source frame an output frame shows (at ``time_s``)."""

    output_frame: Annotated[int, Interval(ge=0, le=limits.MAX_OUTPUT_FRAMES)]
    time_s: NotRequired[Seconds]
    source_frame: Frame


class MeshBefore(TypedDict):
    """The unedited scene: which input frame each of its output frames shows, the input
    frames (absolute) with their BLAKE3, and the one rigid transform of the whole take."""

    output: list[OutputFrame]
    sources: list[FileName]
    digests: NotRequired[list[Hex64]]
    yaw_deg: Real
    offset_m: Vec3


class MeshTimeline(TypedDict):
    """``<name>/timeline.json`` of a mesh performer: the rewritten frames, which one each
    output frame shows, and the unedited scene (:class:`MeshBefore`)."""

    name: Name
    format: Literal["obj", "ply"]
    metres_per_unit: MetresPerUnit
    source_fps: Fps
    output_fps: Annotated[float, Interval(ge=limits.MIN_OUTPUT_FPS,
                                          le=limits.MAX_OUTPUT_FPS)]
    yaw_deg: Real
    splat: NotRequired[bool | None]   # absent: the folder does not say (read the frames)
    frames: list[MeshFrame]
    output: list[OutputFrame]
    before: MeshBefore


_TYPES: dict[str, Any] = {"report": Report, "timeline": MeshTimeline}

# -------------------------------------------------------------------- the schemas


def generate(kind: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``kind`` (``report`` or ``timeline``) generated
    from its types with pydantic (a test and maintainer dependency: the reader only reads
    the committed file); pydantic's field titles are left out (the names say it), and each
    record takes extra keys of bounded values (:data:`Value`)."""
    from pydantic import TypeAdapter

    doc = TypeAdapter(_TYPES[kind]).json_schema()
    doc.setdefault("$defs", {}).update(TypeAdapter(Measures).json_schema()["$defs"])

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            out = {k: plain(x) for k, x in v.items() if k != "title" or not isinstance(x, str)}
            if "properties" in out and "additionalProperties" not in out:
                out["additionalProperties"] = {"$ref": "#/$defs/Value"}   # a later key
            return out
        if isinstance(v, list):
            return [plain(x) for x in v]
        return v

    body = plain(doc)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": SCHEMA_ID.format(kind=kind), "title": _TYPES[kind].__name__, **body}


def schema_text(kind: str) -> str:
    """The committed file's text of :func:`generate` (sorted keys, two-space indent)."""
    return json.dumps(generate(kind), indent=2, sort_keys=True) + "\n"


def write_schemas(folder: Path = SCHEMA_DIR) -> list[Path]:
    """Write every schema into ``folder`` (``python -m kinesync.contract``)."""
    out = []
    for kind, name in SCHEMA_FILES.items():
        path = folder / name
        path.write_text(schema_text(kind), encoding="utf-8")
        out.append(path)
    return out


def published(kind: str) -> dict[str, Any]:
    """The committed schema of ``kind`` (package data), as a downstream tool reads it."""
    return json.loads((SCHEMA_DIR / SCHEMA_FILES[kind]).read_text(encoding="utf-8"))


@cache
def validator(kind: str) -> Validator:
    """The reference validator (``jsonschema``) of the committed schema of ``kind``: it
    words what is wrong (the deepest failing field) once the fast one found a problem."""
    from jsonschema import Draft202012Validator

    return Draft202012Validator(published(kind))


@cache
def fast_validator(kind: str) -> Any:
    """The compiled validator (``jsonschema-rs``, Rust) of the committed schema of
    ``kind``: 0.7 s for the 18 MB report of a hundred performers where the reference one
    takes 12 s (its clearance series are millions of numbers)."""
    import jsonschema_rs

    return jsonschema_rs.Draft202012Validator(published(kind))


def problem(doc: Any, kind: str) -> tuple[str, str] | None:
    """``(where, what)`` of the first way ``doc`` does not satisfy the schema of ``kind``
    (``where`` a path such as ``performers[1].metres_per_unit``), or None."""
    if fast_validator(kind).is_valid(doc):
        return None
    from jsonschema.exceptions import best_match

    err = best_match(validator(kind).iter_errors(doc))
    if err is None:   # the two validators disagree: say so rather than pass the file
        return "(the whole file)", "does not satisfy its schema"
    where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path)
    return where.lstrip(".") or "(the whole file)", _words(err)


def _words(err: Any) -> str:
    """A schema error in the reader's words (the value shown short)."""
    from .limits import short

    v = short(err.instance, 40)
    if err.validator == "type":
        return f"must be of type {err.validator_value}, not {v}"
    if err.validator == "anyOf":
        kinds = [str(a.get("type") or a.get("$ref", "?").rsplit("/", 1)[-1])
                 for a in err.validator_value]
        return f"must be of type {' or '.join(kinds)}, not {v}"
    if err.validator == "required":
        return err.message.replace("is a required property", "is missing")
    if err.validator in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        bound = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">",
                 "exclusiveMaximum": "<"}[err.validator]
        return f"must be {bound} {err.validator_value:g}, not {v}"
    if err.validator in ("enum", "const"):
        allowed = err.validator_value if err.validator == "enum" else [err.validator_value]
        return f"must be one of {', '.join(json.dumps(a) for a in allowed)}, not {v}"
    return err.message[:200]


if __name__ == "__main__":   # regenerate the committed schemas
    for p in write_schemas():
        print(f"wrote {p}")
