"""The studio's state: the scene file being authored, the scene held in memory, and what
the page asks of it (validate, compose, save).

The scene is held as the TOML's tables and keys (plain JSON types). Validation is the CLI's
own: :func:`kinesync.scene.parse_scene` and :func:`kinesync.take.load_take` (takes are read
once and cached by everything that is not a keyframe), so a scene the studio accepts is one
``kinesync edit`` accepts, with the same message when it does not. Compose is
:func:`kinesync.compose` on the held scene; Save writes the held scene into the file's own
``tomlkit`` document, so comments and layout stay, atomically.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import threading
import time
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomlkit

from .. import limits
from ..compose import compose
from ..errors import InputError, OutputError
from ..io.files import check_output_file
from ..result import Result
from ..scene import Scene, check_files, parse_scene
from ..take import Take, load_take, place
from ..tools import scene_file

__all__ = ["Session", "warnings_of"]

#: Source-take positions sent to the page per performer, at most (floats); above it every
#: k-th frame is sent and the page shows the nearest kept one.
TAKE_FLOATS = 2_000_000


#: The edit history keeps at most this many accepted scenes, and at most this many bytes
#: of them (as JSON): the oldest steps go first.
HISTORY_STEPS = 200
HISTORY_BYTES = 64 << 20

_INT64 = 1 << 63


def toml_plain(data: Any, path: Path) -> dict[str, Any]:
    """``data`` (parsed JSON) as the tables and values a TOML file of it reads back: a copy,
    made in one pass (no recursion: its depth is bounded by the request's anyway), of
    tables with string keys, arrays, strings (UTF-8 encodable), booleans, 64-bit integers
    and floats. InputError for anything TOML cannot hold (null, a lone surrogate, an
    integer beyond 64 bits), naming where it is."""
    if not isinstance(data, dict):
        raise InputError("the scene must be a table of tables and keys", file=path)
    out: dict[str, Any] = {}
    stack: list[tuple[Any, Any, str]] = [(data, out, "")]
    while stack:
        src, dst, where = stack.pop()
        items = src.items() if isinstance(src, dict) else enumerate(src)
        for k, v in items:
            at = f"{where}.{k}" if isinstance(src, dict) and where else (
                str(k) if isinstance(src, dict) else f"{where}[{k}]")
            if isinstance(v, dict):
                new: Any = {}
                stack.append((v, new, at))
            elif isinstance(v, list):
                new = []
                stack.append((v, new, at))
            elif isinstance(v, str):
                try:
                    v.encode("utf-8")
                except UnicodeEncodeError:
                    raise InputError("a string TOML cannot hold (a lone surrogate)",
                                     file=path, where=f"key '{at}'") from None
                new = v
            elif isinstance(v, bool | float) or (isinstance(v, int) and -_INT64 <= v < _INT64):
                new = v
            else:
                what = "an integer beyond 64 bits" if isinstance(v, int) else (
                    "null" if v is None else type(v).__name__)
                raise InputError(f"not representable as TOML: {what}", file=path,
                                 where=f"key '{at}'")
            if isinstance(dst, dict):
                dst[k] = new
            else:
                dst.append(new)
    return out


def warnings_of(report: Mapping[str, Any]) -> list[str]:
    """The warnings of ``report`` (report.json's ``warnings``) in the words the terminal
    prints after ``kinesync edit``."""
    out = []
    for w in report.get("warnings") or []:
        if isinstance(w, dict):
            text = str(w.get("message", ""))
            if w.get("hint"):
                text += f". What to do: {w['hint']}."
            out.append(text)
        else:
            out.append(str(w))
    return out


class Session:
    """One scene file being authored. Thread-safe: one lock around the held state (a scene
    is validated outside it, the take cache has its own)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).resolve()
        # the same read and TOML errors as the CLI (not found, not UTF-8, not TOML)
        load_scene_text = self._read(self.path)
        self.disk_text = load_scene_text      # what the file held when last read or saved
        self.doc = tomlkit.parse(load_scene_text)
        self.data: dict[str, Any] = tomllib.loads(load_scene_text)
        self.lock = threading.RLock()
        # the take cache's own lock: a scene is validated without the session's lock (a
        # large PUT holds no other request), its takes are loaded once under this one
        self._take_lock = threading.RLock()
        self._takes: dict[Any, Take] = {}
        self._sources_read: dict[Any, Any] = {}    # take files read (kinesync.take.Source)
        self.arrays: Any = None
        self._suggest: dict[str, Any] | None = None
        self.result: Result | None = None     # the last compose (what the page shows)
        self.composes = 0                     # composes so far (the sound's URLs name it)
        self._heard: tuple[Result, dict[str, bytes]] | None = None  # its mixes, as WAV
        self._sources: tuple[Scene, Any] | None = None
        self.disk_data: Any = tomllib.loads(load_scene_text)   # what Save compares with
        # the edit history: the scenes accepted (held) in turn, at most HISTORY_STEPS of
        # them and HISTORY_BYTES of JSON (the oldest dropped first); pos: the one held.
        # Held here so that it survives a reload of the page. ``refused``: the page's last
        # PUT was refused (it shows a scene the server does not hold: undo returns to the
        # held one)
        self.history: list[dict[str, Any]] = []
        self._sizes: list[int] = []
        self.hpos = -1
        self.refused = False
        self.error: str | None = None
        self.scene: Scene | None = None
        try:
            self.scene, self.data = self.validate(self.data)
            self._record(self.data)
        except InputError as e:
            self.error = str(e)

    @staticmethod
    def _read(path: Path) -> str:
        """The scene file's text: a regular file of bounded size (a FIFO refused at once,
        never waited on), UTF-8, TOML; InputError as the CLI's otherwise."""
        from ..io.files import read_bytes

        try:
            text = read_bytes(path, "scene", "scene").decode("utf-8")
        except UnicodeDecodeError as e:
            raise InputError(f"cannot read the scene file: {e}", file=path) from None
        try:
            tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"not valid TOML: {e}", file=path,
                             hint="see the scene format in the README") from None
        return text

    # ----------------------------------------------------------------- validation
    def _take(self, spec: Any, up: int, base: Path) -> Take:
        """``load_take`` with a cache keyed by everything but the keyframes; the take files
        themselves are read once for every performer that plays them
        (:func:`kinesync.take.source_key`)."""
        from ..take import placed_take, read_source, source_key

        key = (dataclasses.replace(spec, keyframes=(0,)), up, base)
        t = self._takes.get(key)
        if t is None:
            bare = dataclasses.replace(spec, keyframes=(0, 1))
            skey = (source_key(spec, base), up)
            src = self._sources_read.get(skey)
            if src is None:
                src = read_source(bare, up, base)
                self._sources_read[skey] = src
            t = placed_take(bare, src, up)
            self._takes[key] = t
        if spec.keyframes and spec.keyframes[-1] > t.n_frames - 1:
            load_take(spec, up, base)   # raises the CLI's message for this keyframe
        return dataclasses.replace(t, keyframes=np.asarray(spec.keyframes, dtype=np.int64))

    def takes(self, scene: Scene) -> list[Take]:
        with self._take_lock:
            return [self._take(s, scene.up, scene.base_dir) for s in scene.performers]

    def _no_scene(self) -> InputError:
        """The error of a session that holds no valid scene: the scene's own message (which
        names the file already), or that none is held."""
        if self.error:
            return InputError(self.error)
        return InputError("no valid scene is held", file=self.path)

    def validate(self, data: Any) -> tuple[Scene, dict[str, Any]]:
        """The scene ``data`` (TOML tables and keys) as the CLI would load it from this file,
        and ``data`` as a saved file reads back; raises InputError with the CLI's message."""
        if not isinstance(data, dict):
            raise InputError("the scene must be a table of tables and keys", file=self.path)
        # what a saved file would give, in time linear in its size (a tomlkit round trip
        # took minutes for a scene of 1 MB: its arrays reindex on every append)
        plain = toml_plain(data, self.path)
        scene = parse_scene(plain, self.path)
        check_files(scene)   # as `kinesync edit` does: what the studio holds, edit composes
        self.takes(scene)
        return scene, plain

    def put(self, data: Any, record: bool = True) -> Scene:
        """Validate ``data`` (without the session's lock: in time linear in its size) and
        hold it; InputError keeps the held scene. With ``record`` the scene becomes the
        newest step of the history (the redo steps after the one held are dropped); a
        refused scene never enters it."""
        try:
            scene, plain = self.validate(data)
        except InputError:
            with self.lock:
                self.refused = record
            raise
        with self.lock:
            self.data = plain
            self.scene = scene
            self.error = None
            self.refused = False
            if record:
                self._record(plain)
            return scene

    def _record(self, plain: dict[str, Any]) -> None:
        """``plain`` (a scene just accepted; never changed in place afterwards) as the
        newest history step, within HISTORY_STEPS and HISTORY_BYTES."""
        del self.history[self.hpos + 1:]
        del self._sizes[self.hpos + 1:]
        self.history.append(plain)
        self._sizes.append(len(json.dumps(plain, default=str)))
        while len(self.history) > 1 and (len(self.history) > HISTORY_STEPS
                                         or sum(self._sizes) > HISTORY_BYTES):
            del self.history[0]
            del self._sizes[0]
        self.hpos = len(self.history) - 1

    def history_json(self) -> dict[str, Any]:
        """Where the history stands: ``pos`` (0-based step held) of ``length``."""
        with self.lock:
            return {"pos": self.hpos, "length": len(self.history)}

    def travel(self, step: int) -> dict[str, Any]:
        """Undo (``step`` -1) or redo (+1): the scene of that history step is held (every
        step was accepted; one whose takes changed on disk since is reported, the held
        scene kept); returns ``scene`` (the step, as the page edits it), ``error`` (None
        when it holds) and ``history``. After a refused PUT, undo returns to the scene held.
        At either end nothing moves."""
        with self.lock:
            if not 0 <= self.hpos < len(self.history):
                raise InputError("the studio holds no edit history", file=self.path)
            i = self.hpos if (step < 0 and self.refused) else self.hpos + int(step)
            self.refused = False
            if not 0 <= i < len(self.history):
                return {"scene": copy.deepcopy(self.data), "error": None,
                        "history": self.history_json()}
            want = self.history[i]
        error = None
        try:
            scene, plain = self.validate(want)
        except InputError as e:
            error = str(e)
        with self.lock:
            if error is None:
                self.hpos, self.data, self.scene, self.error = i, plain, scene, None
            return {"scene": copy.deepcopy(want), "error": error,
                    "history": self.history_json()}

    def saved(self) -> bool:
        """Whether the held scene is the one the file holds (as read or last saved)."""
        with self.lock:
            return scene_file.same(self.data, self.disk_data)

    # ----------------------------------------------------------------- compose
    def compose(self) -> tuple[Result, dict[str, Any]]:
        """Compose the held scene in memory: the Result and the JSON the page gets
        (``report`` with what report.json would hold, ``view`` the viewer's scene data,
        ``warnings``). Nothing is written: the view is built from the result
        (:func:`kinesync.viewer.scene_data.view_of` of
        :meth:`kinesync.composition.Composition.of_result`), and a 3D-video performer's
        frames are its source frames under each frame's rigid transform."""
        from ..composition import Composition
        from ..sound import attach
        from ..viewer.scene_data import view_of

        with self.lock:
            if self.scene is None:      # a file the scene names may be there by now
                try:
                    self.scene, self.data = self.validate(self.data)
                    self.error = None
                except InputError as e:
                    self.error = str(e)
                    raise self._no_scene() from None
            t0 = time.perf_counter()
            # the sound is read with the takes (a bad file: the CLI's message); it is
            # retimed when the page asks for it (sound_wav)
            result = attach(compose(self.scene, takes=self.takes(self.scene)))
            t1 = time.perf_counter()
            comp = Composition.of_result(result)
            report = comp.report
            view, arrays = view_of(comp)
            self.composes += 1
            if "sound" in view:   # a new compose, new sound: the page fetches it anew
                for m in ("after", "before"):
                    view["sound"][m]["url"] += f"?compose={self.composes}"
            self.arrays = arrays
            self.result = result
            body = {"report": report, "view": view, "warnings": warnings_of(report),
                    "seconds": {"compose": t1 - t0, "total": time.perf_counter() - t0}}
            return result, body

    def sound_wav(self, mode: str) -> bytes:
        """The WAV of the last compose's mix (``after``: the composition, ``before``: the
        takes as captured), made on the first request after each compose
        (:func:`kinesync.sound.render`) and kept until the next."""
        from ..io.sound import encode
        from ..sound import render
        from ..web import HTTPError

        with self.lock:
            result = self.result
            if result is None:
                raise HTTPError(404, "nothing composed; press Compose first")
            if result.sound is None:
                raise HTTPError(404, "the scene has no sound (a performer's audio, music)")
            if self._heard is None or self._heard[0] is not result:
                r = render(result)
                assert r is not None
                self._heard = (result, {m: encode(getattr(r, m), r.rate, deep=r.deep)
                                        for m in ("after", "before")})
            return self._heard[1][mode]

    # ----------------------------------------------------------------- save
    def save(self) -> Path:
        """Write the held scene into the file's own document (comments and layout kept),
        atomically. Raises InputError when no valid scene is held."""
        with self.lock:
            if self.scene is None:
                raise self._no_scene()
            try:  # never waits on a FIFO put where the scene was (refused below)
                now: str | None = self._read(self.path)
            except InputError:
                now = None
            if now is not None and now != self.disk_text:
                raise InputError("the file was changed by another program since the studio "
                                 "read it; not overwritten", file=self.path,
                                 hint="restart 'kinesync studio' on it to take up that "
                                      "version, or move it away and Save again")
            text = scene_file.merged_text(self.doc, self.data)
            try:  # refusals (a folder, a read-only file) are the user's to fix: 400
                check_output_file(self.path, replace=True, where="Save")
            except OutputError as e:
                raise InputError(str(e), hint="the scene file is not replaced") from None
            scene_file.write_text(self.path, text, replace=True, where="Save")
            self.disk_text = text
            self.disk_data = tomllib.loads(text)
            return self.path

    # ----------------------------------------------------------------- page data
    def scene_json(self) -> dict[str, Any]:
        with self.lock:
            return {"file": self.path.name, "folder": str(self.path.parent),
                    "scene": copy.deepcopy(self.data), "error": self.error,
                    "saved": self.saved(), "history": self.history_json()}

    def takes_json(self) -> dict[str, Any]:
        """Each performer's own take for its timeline (placed as the scene places it, metres,
        the viewer's Y-up axes) and the suggested keyframes (``kinesync suggest``)."""
        from ..joints import bones_of
        from ..style import performer_colour
        from ..viewer.scene_data import to_view_axes

        with self.lock:
            if self.scene is None:
                raise self._no_scene()
            scene = self.scene
            takes = self.takes(scene)
            up = "z" if scene.up == 2 else "y"
            from ..viewer.scene_data import take_budget

            budget = take_budget(len(takes))
            out = []
            for i, (spec, t) in enumerate(zip(scene.performers, takes, strict=True)):
                if t.skeleton is not None:
                    pos = place(t.skeleton.positions, spec.place, scene.up)
                    bones = bones_of(t.skeleton)
                    joint_names = list(t.skeleton.node_names)
                else:
                    pos = t.root[:, None, :]
                    bones = []
                    joint_names = []
                pos = to_view_axes(pos, up)
                n, j = pos.shape[:2]
                # a crowd's takes share the page's budget (viewer/scene_data.take_budget)
                stride = max(1, math.ceil(n * j * 3 / min(TAKE_FLOATS, budget)))
                out.append({
                    "name": spec.name, "kind": t.kind, "color": performer_colour(i),
                    "fps": t.fps, "n_frames": n, "joints": j, "bones": bones,
                    "joint_names": joint_names,       # a contact's joints are picked by name
                    "floor_m": float(_floor(scene, spec, t)),
                    "positions": {"n": n, "joints": j, "stride": stride, "chunked": False,
                                  "chunk_frames": None,
                                  "data": _b64(pos[::stride])},
                    "roots": _b64(to_view_axes(t.root, up)),
                    # a 3D video: its source frames (GET /api/mesh/<name>/source/<frame>,
                    # 3D Gaussian splats: /api/splat/...) drawn under the scene's place
                    # transform (input axes, degrees, metres)
                    "mesh": None if not t.mesh_paths else {
                        "n_sources": len(t.mesh_paths), "format": t.mesh_paths[0].suffix[1:],
                        "splat": t.splat,
                        "place": {"up": up, "yaw_deg": float(spec.place.yaw_deg),
                                  "shift_m": [float(x) for x in spec.place.translate]}},
                })
            return {"up": up, "performers": out, "suggestions": self._suggestions(scene, takes)}

    def _suggestions(self, scene: Scene, takes: list[Take]) -> dict[str, Any]:
        """``kinesync suggest``'s pairs (they depend on the takes only, not the keyframes)."""
        if self._suggest is not None:
            return self._suggest
        if len(takes) != 2:
            self._suggest = {"pairs": [], "note": "suggestions need exactly two performers"}
            return self._suggest
        from ..tools import suggest as sg

        sug = sg.suggest(scene, takes=takes)
        a, b = sug.names
        pairs = []
        for (ea, eb), off, sim in zip(sug.pairs, sug.offsets, sug.similarity, strict=True):
            pairs.append({"frames": {a: ea.frame, b: eb.frame},
                          "reasons": {a: ea.reason, b: eb.reason},
                          "offset": [float(x) for x in off], "score": sim,
                          "between": [a, b]})
        self._suggest = {"pairs": pairs, "note": None}
        return self._suggest

    def relation(self, frames: dict[str, Any]) -> dict[str, Any]:
        """The relations a keyframe at source ``frames`` ({performer: frame}) gets when
        accepted as the scene stands: for each pair the page fills in (each performer after
        the first with the one before it), ``after-root(B) - after-root(A)`` at those source
        frames in the last compose (placement, fitted turn and eq. 4's shift included;
        vertical 0), or in a compose of the held scene when none was made yet (or the
        performers were renamed since). Returns
        ``offsets`` [{between, offset}] and ``source`` ("last compose" | "compose of the
        current scene")."""
        with self.lock:
            source = "last compose"
            held = [q.name for q in self.scene.performers] if self.scene is not None else []
            if self.result is None or [q.take.name for q in self.result.performers] != held:
                self.compose()   # none yet, or its performers are not the scene's any more
                source = "compose of the current scene"
            result = self.result
            assert result is not None
            by_name = {p.take.name: p for p in result.performers}
            names = [p.take.name for p in result.performers]
            roots = {}
            for n in names:
                if n not in frames:
                    raise InputError(f"no frame given for performer '{n}'", file=self.path,
                                     where="POST /api/relation frames")
                f = frames[n]
                if limits.number_problem(f):   # NaN, a 309-digit integer: refused
                    raise InputError(f"the frame of performer '{n}' must be a number",
                                     file=self.path, where="POST /api/relation frames")
                p = by_name[n]
                i = int(np.clip(round(f), 0, p.take.n_frames - 1))
                roots[n] = p.take.root[i] + p.after.displacement[i]
            up = result.scene.up
            out = []
            for j in range(1, len(names)):
                a, b = names[j - 1], names[j]
                off = np.asarray(roots[b] - roots[a], dtype=np.float64)
                off[up] = 0.0
                out.append({"between": [a, b],
                            "offset": [round(float(x), 6) for x in off]})
            return {"offsets": out, "source": source}

    def source_arrays(self) -> Any:
        """The held scene's mesh frames as the frame stream's ``source`` route reads them
        (:class:`kinesync.viewer.scene_data.SceneArrays` of its takes' files; None without a
        valid scene), so a 3D-video performer is drawn on its own timeline before any
        compose."""
        from ..viewer.scene_data import MeshFiles, SceneArrays

        with self.lock:
            scene = self.scene
            if scene is None:
                return None
            if self._sources is None or self._sources[0] is not scene:
                arrays = SceneArrays(root=self.path.parent, up="z" if scene.up == 2 else "y")
                for t in self.takes(scene):
                    if t.mesh_paths:
                        arrays.mesh[t.name] = MeshFiles(
                            sources=[str(q) for q in t.mesh_paths],
                            metres_per_unit=float(t.metres_per_unit))
                self._sources = (scene, arrays)
            return self._sources[1]

    def close(self) -> None:
        """Forget the last composition (nothing of it is on disk)."""
        self.arrays = None
        self.result = None


def _floor(scene: Scene, spec: Any, take: Take) -> float:
    """The performer's floor as compose uses it (given, or estimated from the take)."""
    from ..method.contacts import estimate_floor

    fl = spec.floor if spec.floor is not None else scene.floor
    return float(estimate_floor(take.bottom) if fl is None else fl)


def _b64(a: np.ndarray) -> str:
    import base64

    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def dumps(obj: Any) -> bytes:
    return json.dumps(obj, allow_nan=False).encode("utf-8")
