"""What a result was made from: recorded in ``report.json`` → ``provenance`` at edit time
and checked by ``kinesync evaluate`` before it touches a result folder.

A result is the scene's *settings* (everything that changes the composition: performers,
keyframes, relations, timing, path and placement keys, the preset's defaults) applied to
its *inputs* (the BVH and mesh files). :func:`fingerprint` hashes both: the settings as
the validated :class:`~kinesync.scene.Scene` without its file paths (so comments,
formatting and the scene file's location do not count) and without the ``[evaluation]``
reference (which only the metrics read), by SHA-256; every BVH's bytes by SHA-256; a mesh
sequence by one SHA-256 over its frames' BLAKE3 digests (:data:`MESH_SCHEME`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import threading
from collections.abc import Iterable
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import InputError
from .scene import Scene

if TYPE_CHECKING:
    from .run import Run
    from .take import Take

_CHUNK = 1 << 20


def file_sha256(path: Path, h: Any | None = None, what: str = "frame",
                kind: str = "frame") -> str:
    """SHA-256 of a file's bytes (streamed); with ``h`` the bytes go into that hash. Only a
    regular file within the size limit of ``kind`` is opened (``files.open_input``: a FIFO
    or a device is refused at once, never waited on). A digest that :func:`hash_ahead`
    worked out for the file as it is now (the same inode, size and modification time) is
    taken as it is."""
    if h is None:
        ahead = _AHEAD.get(_stat_key(path))
        if ahead is not None:
            return ahead.result()
    own = h is None
    h = hashlib.sha256() if h is None else h
    _stream(path, h, what, kind)
    return h.hexdigest() if own else ""


#: Digests being worked out by :func:`hash_ahead`, by :func:`_stat_key`.
_AHEAD: dict[tuple[object, ...] | None, Future[str]] = {}


def _stat_key(path: Path) -> tuple[object, ...] | None:
    from .io.files import file_identity

    try:
        st = os.stat(path)
    except OSError:
        return None
    return (os.path.realpath(path), *file_identity(st))


def hash_ahead(scene: Scene, after: threading.Event | None = None) -> None:
    """Start the SHA-256 of the scene's skeleton and sound files (what :func:`fingerprint`
    records) in a thread of their own, beside the work that comes before the writing (the
    compose runs on one core; the two 90 MB BVHs of a 120 000-frame edit took 0.2 s to hash
    after it), once ``after`` is set (:attr:`kinesync.run.Run.loaded`: the take loads keep
    every core busy, and a hash beside them costs them 0.1 s). A file that fails is
    hashed again, and its problem reported, when asked for."""

    paths = [(p, kind) for spec in scene.performers
             for p, kind in ((spec.bvh, "bvh"), (spec.audio, "sound")) if p is not None]
    if scene.music is not None:
        paths.append((scene.music, "sound"))
    todo: list[tuple[Path, str, Future[str]]] = []
    for p, kind in paths:
        key = _stat_key(p)
        if key is not None and key not in _AHEAD:
            fut: Future[str] = Future()
            _AHEAD[key] = fut
            todo.append((p, kind, fut))

    def work() -> None:
        if after is not None:
            after.wait()
        for p, kind, fut in todo:
            h = hashlib.sha256()
            try:
                _stream(p, h, kind, kind)
            except Exception as e:   # noqa: BLE001 - asked for again, file_sha256 words it
                fut.set_exception(e)
                for k, v in list(_AHEAD.items()):
                    if v is fut:
                        del _AHEAD[k]
                continue
            fut.set_result(h.hexdigest())

    if todo:
        threading.Thread(target=work, name="kinesync-hash-ahead", daemon=True).start()


def _stream(path: Path, h: Any, what: str, kind: str) -> None:
    """Feed a file's bytes into hash ``h``, 1 MiB at a time (``files.open_input``)."""
    from .io.files import open_input

    with open_input(path, what, kind) as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)


def _settings_text(scene: Scene) -> str:
    d = dataclasses.asdict(scene)
    for k in ("path", "reference", "music"):   # the music is hashed by content
        d.pop(k, None)
    for p in d.get("performers", []):
        p.pop("bvh", None)
        p.pop("mesh", None)
        p.pop("audio", None)                   # hashed by content (inputs)
        for k in ("audio_offset_s", "audio_gain_db"):   # recorded only when set
            if not p.get(k):
                p.pop(k, None)
    return json.dumps(d, sort_keys=True, default=str)


def settings_sha256(scene: Scene) -> str:
    """Hash of every setting that shapes the composition (file paths and the evaluation
    reference left out; the inputs are hashed by content instead)."""
    return hashlib.sha256(_settings_text(scene).encode("utf-8")).hexdigest()


def settings(scene: Scene) -> dict[str, Any]:
    """The settings :func:`settings_sha256` hashes, as plain JSON values (recorded in
    ``provenance.settings`` so that ``evaluate`` can name a setting that differs)."""
    out: dict[str, Any] = json.loads(_settings_text(scene))
    return out


def flat_settings(d: Any, prefix: str = "") -> dict[str, Any]:
    """``{"timing.policy": ..., "performers[2].keyframes": [...]}``: every leaf of a
    settings dictionary by its dotted key (lists of tables indexed from 1, as the scene's
    error messages name them; a list of plain values is one leaf)."""
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flat_settings(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        out = {}
        for i, v in enumerate(d, 1):
            out.update(flat_settings(v, f"{prefix}[{i}]"))
        return out
    return {prefix: d}


def settings_difference(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``key: old -> new`` for every setting that differs (sorted by key; a key only one
    side has shows ``(none)`` on the other)."""
    a, b = flat_settings(old), flat_settings(new)
    miss = "(none)"
    return [f"{k}: {json.dumps(a.get(k, miss))} in the result, {json.dumps(b.get(k, miss))} "
            "in the scene" for k in sorted(set(a) | set(b)) if a.get(k, miss) != b.get(k, miss)]


#: How a mesh sequence's ``sha256`` is made (``report.json`` → provenance → inputs →
#: ``mesh.sha256_of``): one SHA-256 over ``name NUL hex-digest LF`` of every frame in frame
#: order, each frame's digest its BLAKE3 (:func:`kinesync.io.files.frame_digest`, computed by
#: the root-track read while the frame is in memory). Older results name
#: :data:`SHA256_FRAMES` (each frame's digest its SHA-256) or nothing (one SHA-256 over every
#: frame's name and bytes); ``evaluate`` recomputes whichever a result records.
MESH_SCHEME = "frame blake3 digests"
SHA256_FRAMES = "frame digests"
MESH_SCHEMES = (MESH_SCHEME, SHA256_FRAMES)

#: Digests (hex) of files already hashed in this run by :data:`MESH_SCHEME`'s frame hash, by
#: absolute path: the root-track read hashes each OBJ frame while its bytes are in memory
#: (``Take.mesh``, :meth:`kinesync.io.meshseq.MeshSequence.known_digests`).
Known = dict[str, str]


def file_blake3(path: Path) -> str:
    """BLAKE3 (hex) of a file's bytes, streamed; only a regular file within the frame size
    limit is opened (as :func:`file_sha256`)."""
    import blake3

    h = blake3.blake3()
    _stream(path, h, "frame", "frame")
    return h.hexdigest()


def frame_digests(paths: list[Path], known: Known | None = None,
                  scheme: str = MESH_SCHEME, *, run: Run | None = None) -> list[str]:
    """Each file's digest under ``scheme`` (:data:`MESH_SCHEMES`): taken from ``known``
    (:data:`MESH_SCHEME` only) where it has the file, the others hashed in parallel threads
    (``run``'s local workers; both hashes release the GIL on big reads)."""
    from .parallel import map_jobs

    digest = file_blake3 if scheme == MESH_SCHEME else file_sha256
    known = (known or {}) if scheme == MESH_SCHEME else {}
    out = [known.get(os.path.abspath(p)) for p in paths]
    todo = [p for p, d in zip(paths, out, strict=True) if d is None]
    fresh = map_jobs(digest, todo, None if run is None else run.local(), what="digests")
    it = iter(fresh)
    return [d if d is not None else next(it) for d in out]


def known_digests(takes: Iterable[Take]) -> Known:
    """:data:`Known` from loaded takes (the digests their mesh sequences hold)."""
    known: Known = {}
    for t in takes:
        if t.mesh is not None:
            known.update(t.mesh.known_digests())
    return known


def mesh_sha256(paths: list[Path], scheme: str | None = MESH_SCHEME,
                known: Known | None = None) -> str:
    """The sequence's hash under ``scheme`` (:data:`MESH_SCHEMES`, or None: the oldest hash
    over every frame's name and bytes, read in order); ``known``: digests of frames already
    hashed (:data:`MESH_SCHEME` only)."""
    h = hashlib.sha256()
    if scheme is None:
        for p in paths:
            h.update(p.name.encode("utf-8") + b"\0")
            file_sha256(p, h)
        return h.hexdigest()
    if scheme not in MESH_SCHEMES:
        raise ValueError(f"unknown mesh hash scheme {scheme!r}")
    for p, d in zip(paths, frame_digests(paths, known, scheme), strict=True):
        h.update(p.name.encode("utf-8") + b"\0" + d.encode("ascii") + b"\n")
    return h.hexdigest()


def inputs(scene: Scene, schemes: dict[str, str | None] | None = None,
           known: Known | None = None) -> dict[str, dict[str, Any]]:
    """Per performer: its BVH (name, SHA-256) and mesh sequence (frame count, one SHA-256
    over the frames, :func:`mesh_sha256`; ``schemes`` per performer name: the scheme a
    recorded result used, default :data:`MESH_SCHEME`; ``known``: frames hashed already)."""
    from .io import meshseq

    out: dict[str, dict[str, Any]] = {}
    for spec in scene.performers:
        entry: dict[str, Any] = {}
        if spec.bvh is not None:
            entry["bvh"] = {"file": spec.bvh.name,
                            "sha256": file_sha256(spec.bvh, what="BVH", kind="bvh")}
        if spec.audio is not None:
            entry["audio"] = {"file": spec.audio.name,
                              "sha256": file_sha256(spec.audio, what="sound", kind="sound")}
        if spec.mesh is not None:
            paths = meshseq.resolve_sequence(spec.mesh, scene.base_dir)
            scheme = (schemes or {}).get(spec.name, MESH_SCHEME)
            entry["mesh"] = {"pattern": spec.mesh, "files": len(paths),
                             "sha256": mesh_sha256(paths, scheme, known)}
            if scheme is not None:
                entry["mesh"]["sha256_of"] = scheme
        out[spec.name] = entry
    return out


def fingerprint(scene: Scene, schemes: dict[str, str | None] | None = None,
                known: Known | None = None) -> dict[str, Any]:
    """``report.json`` → ``provenance``: preset, settings hash and input hashes
    (``known``: BLAKE3 of frames the run hashed as it read them, :func:`known_digests`)."""
    out = {"preset": scene.preset, "settings_sha256": settings_sha256(scene),
           "settings": settings(scene), "inputs": inputs(scene, schemes, known)}
    if scene.music is not None:
        out["music"] = {"file": scene.music.name,
                        "sha256": file_sha256(scene.music, what="sound", kind="sound")}
    return out


def check_same(recorded: dict[str, Any] | None, scene: Scene, report: Path) -> dict[str, Any]:
    """Refuse (InputError, exit 2) unless ``scene`` is what the result in ``report`` was
    made from: the same preset, settings and input files. Returns the fingerprint."""
    redo = "run `kinesync edit` to compose it again"
    if not recorded:
        raise InputError("the result records no provenance (made by an older kinesync), so "
                         "its files cannot be matched to a scene", file=report, hint=redo)
    if recorded.get("preset") != scene.preset:
        raise InputError(
            f"the result was made with preset {recorded.get('preset')!r}, not "
            f"{scene.preset!r}; evaluate measures the result as it was made",
            file=report, where="provenance.preset",
            hint=f"leave --preset out, or {redo} with --preset {scene.preset}")
    old_inputs = recorded.get("inputs") or {}
    schemes: dict[str, str | None] = {}
    for name, entry in old_inputs.items():
        mesh = entry.get("mesh") if isinstance(entry, dict) else None
        if isinstance(mesh, dict):
            scheme = mesh.get("sha256_of")
            schemes[name] = scheme if scheme in MESH_SCHEMES else None
    now = fingerprint(scene, schemes)
    if set(old_inputs) != set(now["inputs"]):
        raise InputError(
            f"the result's performers are {', '.join(sorted(old_inputs))}, the scene's "
            f"{', '.join(sorted(now['inputs']))}", file=scene.path,
            hint=f"give the scene this result was made from, or {redo}")
    for name, entry in now["inputs"].items():
        had = old_inputs.get(name)
        had = had if isinstance(had, dict) else {}     # a damaged record names nothing
        gone = [k for k in had if k == "audio" and k not in entry]
        if gone:
            raise InputError(f"the result was made with a sound for performer {name!r}; the "
                             "scene names none", file=scene.path,
                             where=f"performer {name!r}", hint=redo)
        for kind, v in entry.items():
            old = had.get(kind)
            if not isinstance(old, dict) or old.get("sha256") != v["sha256"]:
                what = v.get("file") or v.get("pattern")
                raise InputError(
                    f"the {kind} input of performer {name!r} ({what}) changed since the "
                    "result was made", file=scene.path, where=f"performer {name!r}",
                    hint=redo)
    music = recorded.get("music")
    if (music if isinstance(music, dict) else {}).get("sha256") != \
            (now.get("music") or {}).get("sha256"):
        raise InputError("the scene's music changed since the result was made (or was "
                         "added or removed)", file=scene.path, where="scene.music", hint=redo)
    if recorded.get("settings_sha256") != now["settings_sha256"]:
        old_settings = recorded.get("settings")
        diff = (settings_difference(old_settings, now["settings"])
                if isinstance(old_settings, dict) else [])
        if diff:
            more = f" (and {len(diff) - 3} more)" if len(diff) > 3 else ""
            raise InputError(
                "the scene's settings differ from those the result was made from: "
                + "; ".join(diff[:3]) + more, file=scene.path,
                where=diff[0].split(":", 1)[0],
                hint=f"give the scene this result was made from, or {redo}")
        raise InputError(
            "the scene's settings differ from those the result was made from (keyframes, "
            "relations, timing, path or placement keys)", file=scene.path,
            hint=f"give the scene this result was made from, or {redo}")
    return now
