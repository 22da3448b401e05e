"""Scene files written from Python: the demo, make-benchmark, the benches and the tests build
their ``scene.toml`` here instead of formatting TOML text by hand.

The document follows the README's layout: ``[scene]``, ``[timing]``, ``[placement]``,
``[path]``, ``[clearance]``, one ``[[performers]]`` table per performer, one
``[[relations]]`` table per relation, ``[evaluation]``; each value written as a person
writes it (``60``, ``0.1``, ``[0, 130, 260]``,
``place = { yaw_deg = 180.0, translate = [2.0, 0.0, 0.0] }``). Values are not checked:
:func:`kinesync.scene.load_scene` does that, so a test can write a bad scene on purpose (a
performer given as a mapping is written key by key, whatever its keys are).

    from kinesync.tools.scene_file import Performer, relations_at, write_scene

    write_scene("scene.toml",
                [Performer(name="A", bvh="a.bvh", units="cm", keyframes=[0, 130, 260]),
                 Performer(name="B", bvh="b.bvh", units="cm", keyframes=[0, 100, 240])],
                relations_at([[0.9, 0.0, 0.1], [0.8, 0.0, 0.0]]))
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.items import Item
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
    keyframes: Sequence[int]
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
    ``evaluation.reference``) is written inline."""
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
    if evaluation is not None:
        doc.add("evaluation", _table(evaluation))
    return doc


def write_document(file: str | os.PathLike[str], doc: TOMLDocument, *, force: bool = True,
                   inputs: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """Write ``doc`` to ``file`` through the one checked writer
    (:func:`kinesync.io.files.write_output`: atomic, never onto a folder, a FIFO or a device,
    nor into ``inputs``; an existing file only with ``force``); its folder must exist.
    Returns the path."""
    from ..io.files import write_output

    file = Path(file)
    write_output(file, scene_text(doc).encode("utf-8"), force=force, inputs=inputs,
                 where="--out")
    return file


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
    for key, value in values.items():
        if key == "comment" and isinstance(value, str):
            continue
        item = _item(value)
        if key == "name" and note:
            item.comment(note)
            item.trivia.comment_ws = "  "
        table.add(key, item)
    return table


def _item(value: Any) -> Item:
    """A value as a person writes it: numbers as short as they read back exactly, arrays on
    one line, a mapping as an inline table with a space inside its braces."""
    if isinstance(value, Item):
        return value
    if isinstance(value, Mapping):
        body = ", ".join(f"{tomlkit.key(str(k)).as_string()} = {_item(v).as_string()}"
                         for k, v in value.items())
        return tomlkit.parse(f"v = {{ {body} }}" if body else "v = {}")["v"]
    return tomlkit.item(_plain(value))


def _plain(value: Any) -> Any:
    """numpy numbers and arrays, tuples and paths as the TOML types they stand for."""
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):
        value = value.tolist()   # numpy scalar or array
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
