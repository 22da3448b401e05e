"""The one writer of scene files: ``kinesync new`` and ``suggest``, the studio's Save, the
demo, make-benchmark, the benches and the tests build and write their ``scene.toml`` here
instead of formatting TOML text by hand.

The document follows the README's layout: ``[scene]``, ``[timing]``, ``[placement]``,
``[path]``, ``[clearance]``, one ``[[performers]]`` table per performer, one
``[[relations]]`` table per relation, one ``[[events]]`` table per event, ``[evaluation]``;
each value written as a person
writes it (``60``, ``0.1``, ``[0, 130, 260]``,
``place = { yaw_deg = 180.0, translate = [2.0, 0.0, 0.0] }``). Values are not checked:
:func:`kinesync.scene.load_scene` does that, so a test can write a bad scene on purpose (a
performer given as a mapping is written key by key, whatever its keys are).

    from kinesync.tools.scene_file import Performer, relations_at, write_scene

    write_scene("scene.toml",
                [Performer(name="A", bvh="a.bvh", units="cm", keyframes=[0, 130, 260]),
                 Performer(name="B", bvh="b.bvh", units="cm", keyframes=[0, 100, 240])],
                relations_at([[0.9, 0.0, 0.1], [0.8, 0.0, 0.0]]))

A scene file that a person edited is rewritten by :func:`merged_text` (the studio's Save):
the held tables merged into the file's own document, so comments and layout stay.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.items import AoT, InlineTable, Item, Table
from tomlkit.toml_document import TOMLDocument

#: The order of a performer's keys in the file (the README's).
PERFORMER_KEYS = ("name", "bvh", "mesh", "fps", "units", "root", "keyframes", "trim_first",
                  "place", "feet", "floor", "splat", "audio", "audio_offset_s", "audio_gain_db")


@dataclass(frozen=True, kw_only=True)
class Performer:
    """One ``[[performers]]`` table; a field left at None is not written. ``comment`` goes
    after the value of ``name`` (``name = "B"  # a 3D video``)."""

    name: str
    units: str | float
    keyframes: Sequence[int] | None = None
    bvh: str | os.PathLike[str] | None = None
    mesh: str | os.PathLike[str] | None = None
    fps: float | None = None
    root: str | None = None
    trim_first: int | None = None
    place: Mapping[str, Any] | None = None
    feet: Sequence[str] | None = None
    floor: float | None = None
    splat: bool | None = None
    audio: str | os.PathLike[str] | None = None
    audio_offset_s: float | None = None
    audio_gain_db: float | None = None
    comment: str | None = None

    def table(self) -> dict[str, Any]:
        """The performer's keys and values in the file's order (and its ``comment``), None
        left out."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {k: values[k] for k in (*PERFORMER_KEYS, "comment") if values[k] is not None}


PerformerLike = Performer | Mapping[str, Any]


def relations_at(offsets: Iterable[Sequence[float]], *, first: int = 2,
                 between: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """``[[relations]]`` tables for consecutive keyframes: ``offsets[i]`` (metres, world axes)
    at keyframe ``first + i``; with ``between`` each names its two performers."""
    out = []
    for i, off in enumerate(offsets):
        rel: dict[str, Any] = {"keyframe": first + i}
        if between is not None:
            rel["between"] = list(between)
        rel["offset"] = off
        out.append(rel)
    return out


def scene_document(performers: Iterable[PerformerLike],
                   relations: Iterable[Mapping[str, Any]] = (), *,
                   events: Iterable[Mapping[str, Any]] = (),
                   up: str | None = "y", output_fps: float | None = 60,
                   preset: str | None = None, floor: float | None = None,
                   music: str | os.PathLike[str] | None = None,
                   timing: Mapping[str, Any] | None = None,
                   placement: Mapping[str, Any] | None = None,
                   path: Mapping[str, Any] | None = None,
                   clearance: Mapping[str, Any] | None = None,
                   evaluation: Mapping[str, Any] | None = None,
                   comment: str | None = None) -> TOMLDocument:
    """The scene as a tomlkit document (change it further, or write it with
    :func:`write_document`). A table left at None is not written, nor a ``[scene]`` key;
    ``comment`` (lines) heads the file; a mapping inside a table (``place``,
    ``evaluation.reference``, an event's ``at`` and ``contact``) is written inline, and a
    list of mappings (an event's ``relations``) as a list of inline tables; a table's
    ``comment`` goes after its first value."""
    doc = tomlkit.document()
    if comment:
        for line in comment.splitlines():
            doc.add(tomlkit.comment(line) if line.strip() else tomlkit.nl())
        doc.add(tomlkit.nl())
    scene = {"up": up, "output_fps": output_fps, "preset": preset, "floor": floor,
             "music": music}
    tables: list[tuple[str, Mapping[str, Any] | None]] = [
        ("scene", {k: v for k, v in scene.items() if v is not None}),
        ("timing", timing), ("placement", placement), ("path", path),
        ("clearance", clearance)]
    for name, values in tables:
        if values is not None:
            doc.add(name, _table(values))
    doc.add("performers", _array_of_tables(
        p.table() if isinstance(p, Performer) else p for p in performers))
    rels = list(relations)
    if rels:
        doc.add("relations", _array_of_tables(rels))
    evs = list(events)
    if evs:
        doc.add("events", _array_of_tables(evs))
    if evaluation is not None:
        doc.add("evaluation", _table(evaluation))
    return doc


def write_document(file: str | os.PathLike[str], doc: TOMLDocument, *, force: bool = True,
                   inputs: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """Write ``doc`` to ``file`` (:func:`write_text`). Returns the path."""
    return write_text(file, scene_text(doc), force=force, inputs=inputs)


def write_text(file: str | os.PathLike[str], text: str, *, force: bool = True,
               replace: bool = False, inputs: Sequence[str | os.PathLike[str]] = (),
               where: str = "--out") -> Path:
    """Write a scene file's ``text`` to ``file`` through the one checked writer
    (:func:`kinesync.io.files.write_output`: atomic, never onto a folder, a FIFO or a device,
    nor into ``inputs``; an existing file only with ``force``, or ``replace`` for the file
    being edited); its folder must exist. Returns the path."""
    from ..io.files import write_output

    file = Path(file)
    write_output(file, text.encode("utf-8"), force=force, replace=replace, inputs=inputs,
                 where=where)
    return file


def merged_text(doc: TOMLDocument, data: dict[str, Any]) -> str:
    """The text of a scene file ``doc`` (as parsed by tomlkit, comments and layout kept)
    that holds the scene ``data`` (plain tables and keys): ``data`` merged into ``doc``
    (:func:`merge_into`; offsets rounded, :func:`rounded_offsets`), a blank line before
    each table header; checked to read back as ``data``. ``doc`` is changed in place."""
    data = rounded_offsets(data)
    merge_into(doc, data)
    text = blank_before_tables(tomlkit.dumps(doc))
    if not _same(tomllib.loads(text), tomllib.loads(tomlkit.dumps(data))):
        raise RuntimeError("the saved text does not read back as the held scene")
    return text


def scene_text(doc: TOMLDocument) -> str:
    """The text of ``doc`` as written to a file (ending in a newline)."""
    text = tomlkit.dumps(doc)
    return text if text.endswith("\n") else text + "\n"


def write_scene(file: str | os.PathLike[str], /, performers: Iterable[PerformerLike],
                relations: Iterable[Mapping[str, Any]] = (), **options: Any) -> Path:
    """:func:`scene_document` written to ``file`` atomically; returns the path. ``file``
    is positional, so that ``path=`` is the ``[path]`` table as in :func:`scene_document`."""
    return write_document(file, scene_document(performers, relations, **options))


# ------------------------------------------------------------------------------------------
# merging into a document a person wrote (the studio's Save)


def _unwrap(v: Any) -> Any:
    """A tomlkit item (or plain value) as plain Python (dict, list, str, int, float, bool)."""
    return v.unwrap() if hasattr(v, "unwrap") else v


def _same(a: Any, b: Any) -> bool:
    """Equal as scene values: numbers by value (1 == 1.0, JSON has no int/float tag), but a
    bool is not a number."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def same(a: Any, b: Any) -> bool:
    """Are two scenes' tables the same values (numbers by value, a bool no number)?"""
    return _same(a, b)


def _like(new: Any, old: Any) -> Any:
    """``new`` with the number types of ``old`` where they agree in value (a float stays a
    float when the page sends 2 for 2.0)."""
    if isinstance(new, int) and not isinstance(new, bool) and isinstance(old, float):
        return float(new)
    if isinstance(new, list) and isinstance(old, list) and len(new) == len(old):
        return [_like(x, y) for x, y in zip(new, old, strict=True)]
    return new


def merge_into(container: Any, new: dict[str, Any]) -> None:
    """Make the tomlkit table/document ``container`` hold ``new`` while touching only what
    changed: unchanged keys keep their comments, order and formatting; a changed value is
    replaced in place (its trailing comment stays); arrays of tables merge table by table."""
    for k in list(container.keys()):
        if k not in new:
            del container[k]
    for k, v in new.items():
        if k not in container:
            if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                container[k] = tomlkit.aot()
                for x in v:
                    container[k].append(x)
            else:
                container[k] = v
            continue
        old = container[k]
        if isinstance(v, dict) and isinstance(old, Table | InlineTable):
            merge_into(old, v)
        elif isinstance(v, list) and isinstance(old, AoT) and all(isinstance(x, dict) for x in v):
            _merge_tables(old, v)
        elif not _same(_unwrap(old), v):
            container[k] = _like(v, _unwrap(old))


def _norm(v: Any) -> Any:
    """A value for comparing tables: numbers as floats (JSON has no int/float tag)."""
    if isinstance(v, bool) or not isinstance(v, int | float | dict | list):
        return v
    if isinstance(v, dict):
        return {k: _norm(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_norm(x) for x in v]
    return float(v)


def _signature(t: Any) -> str:
    """What identifies a table of an array of tables across an edit: its content without the
    keyframe numbers (deleting keyframe 2 renumbers every later relation)."""
    plain = _unwrap(t)
    return json.dumps({k: _norm(x) for k, x in plain.items() if k not in ("keyframe", "keyframes")},
                      sort_keys=True, default=str)


def _merge_tables(old: AoT, new: list[dict[str, Any]]) -> None:
    """Merge an array of tables so that each table keeps its comments when others are
    inserted or deleted: old and new tables are aligned by content (difflib), matched ones
    merged in place, the others deleted or inserted where they belong."""
    ops = difflib.SequenceMatcher(None, [_signature(t) for t in old],
                                  [_signature(t) for t in new], autojunk=False).get_opcodes()
    for _tag, i1, i2, j1, j2 in reversed(ops):   # from the end: earlier indices stay valid
        n = min(i2 - i1, j2 - j1)
        for k in range(n):
            merge_into(old[i1 + k], new[j1 + k])
        for i in range(i2 - 1, i1 + n - 1, -1):
            del old[i]
        for k, j in enumerate(range(j1 + n, j2)):
            old.insert(i1 + n + k, new[j])


#: Decimals a relation's offset is saved with (metres): 0.1 mm, far below what a relation
#: between two people can mean, and a number a person reads (1.4443, not 1.444315855114386).
OFFSET_DECIMALS = 4

_HEADER = re.compile(r"^\[\[?\s*[A-Za-z0-9_\"'.-]+\s*\]\]?\s*(#.*)?$")


def rounded_offsets(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a scene's tables) with every relation's offset (``[[relations]]`` and
    ``[[events]]``, their ``relations = [...]`` too) rounded to :data:`OFFSET_DECIMALS` (a
    number already that short is kept as it is)."""
    def one(r: Any) -> Any:
        if not isinstance(r, dict):
            return r
        out = dict(r)
        if isinstance(r.get("offset"), list):
            out["offset"] = [round(x, OFFSET_DECIMALS) if isinstance(x, float) else x
                             for x in r["offset"]]
        if isinstance(r.get("relations"), list):
            out["relations"] = [one(x) for x in r["relations"]]
        return out

    out = dict(data)
    for key in ("relations", "events"):
        if isinstance(data.get(key), list):
            out[key] = [one(r) for r in data[key]]
    return out


def blank_before_tables(text: str) -> str:
    """``text`` with a blank line before every table header (``[evaluation]``,
    ``[[relations]]``) that follows a value directly, as the README's layout has them; a
    header after a comment or a blank line is left as it is."""
    lines = text.split("\n")
    out: list[str] = []
    for line in lines:
        if _HEADER.match(line) and out and out[-1].strip() and not \
                out[-1].lstrip().startswith("#"):
            out.append("")
        out.append(line)
    return "\n".join(out)


# ------------------------------------------------------------------------------------------


def _array_of_tables(rows: Iterable[Mapping[str, Any]]) -> Any:
    aot = tomlkit.aot()
    for row in rows:
        aot.append(_table(row))
    return aot


def _table(values: Mapping[str, Any]) -> Any:
    """A ``[table]``: its plain values, its mappings inline; a performer's ``comment``
    after its ``name``."""
    table = tomlkit.table()
    note = values.get("comment") if isinstance(values, Mapping) else None
    first = True
    for key, value in values.items():
        if key == "comment" and isinstance(value, str):
            continue
        item = _item(value)
        if note and (key == "name" or (first and "name" not in values)):
            item.comment(note)
            item.trivia.comment_ws = "  "
        first = False
        table.add(key, item)
    return table


def _item(value: Any) -> Item:
    """A value as a person writes it: numbers as short as they read back exactly, arrays on
    one line, a mapping as an inline table with a space inside its braces."""
    if isinstance(value, Item):
        return value
    if isinstance(value, Mapping):
        return tomlkit.parse(f"v = {_inline(value)}")["v"]
    if (isinstance(value, list | tuple) and value
            and all(isinstance(v, Mapping) for v in value)):   # a list of inline tables
        return tomlkit.parse("v = [" + ", ".join(_inline(v) for v in value) + "]")["v"]
    return tomlkit.item(_plain(value))


def inline(value: Mapping[str, Any]) -> Item:
    """``value`` as an inline table written as a person writes it (``{ A = 412, B = 430 }``),
    an item that can take a comment."""
    return _item(value)


def _inline(value: Mapping[str, Any]) -> str:
    """An inline table's text, with a space inside its braces."""
    body = ", ".join(f"{tomlkit.key(str(k)).as_string()} = {_item(v).as_string()}"
                     for k, v in value.items())
    return f"{{ {body} }}" if body else "{}"


def _plain(value: Any) -> Any:
    """numpy numbers and arrays, tuples and paths as the TOML types they stand for."""
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):
        value = value.tolist()   # numpy scalar or array
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
