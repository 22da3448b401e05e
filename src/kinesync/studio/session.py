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
from pathlib import Path
from typing import Any

import numpy as np
import tomlkit

from ..compose import compose
from ..errors import InputError, OutputError
from ..io.files import check_output_file
from ..result import Result
from ..scene import Scene, parse_scene
from ..take import Take, load_take, place
from ..tools import scene_file

__all__ = ["Session", "warnings_of"]

#: Source-take positions sent to the page per performer, at most (floats); above it every
#: k-th frame is sent and the page shows the nearest kept one.
TAKE_FLOATS = 2_000_000


def warnings_of(report: dict[str, Any]) -> list[str]:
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
    """One scene file being authored. Thread-safe (one lock around every operation)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).resolve()
        # the same read and TOML errors as the CLI (not found, not UTF-8, not TOML)
        load_scene_text = self._read(self.path)
        self.disk_text = load_scene_text      # what the file held when last read or saved
        self.doc = tomlkit.parse(load_scene_text)
        self.data: dict[str, Any] = tomllib.loads(load_scene_text)
        self.lock = threading.RLock()
        self._takes: dict[Any, Take] = {}
        self._sources_read: dict[Any, Any] = {}    # take files read (kinesync.take.Source)
        self.arrays: Any = None
        self._suggest: dict[str, Any] | None = None
        self.result: Result | None = None     # the last compose (what the page shows)
        self._sources: tuple[Scene, Any] | None = None
        # the edit history (every scene the page sent, valid or not; pos: the one shown):
        # held here so that it survives a reload of the page
        self.history: list[dict[str, Any]] = [copy.deepcopy(self.data)]
        self.hpos = 0
        self.error: str | None = None
        self.scene: Scene | None = None
        try:
            self.scene, self.data = self.validate(self.data)
        except InputError as e:
            self.error = str(e)

    @staticmethod
    def _read(path: Path) -> str:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError("scene file not found", file=path) from None
        except (OSError, UnicodeDecodeError) as e:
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
        return [self._take(s, scene.up, scene.base_dir) for s in scene.performers]

    def validate(self, data: Any) -> tuple[Scene, dict[str, Any]]:
        """The scene ``data`` (TOML tables and keys) as the CLI would load it from this file,
        and ``data`` as a saved file reads back; raises InputError with the CLI's message."""
        if not isinstance(data, dict):
            raise InputError("the scene must be a table of tables and keys", file=self.path)
        # a TOML round trip, so that what is held is what a saved file would give
        try:
            text = tomlkit.dumps(data)
            plain = tomllib.loads(text)
        except (TypeError, ValueError, tomllib.TOMLDecodeError) as e:
            raise InputError(f"not representable as TOML: {e}", file=self.path) from None
        scene = parse_scene(plain, self.path)
        with self.lock:
            self.takes(scene)
        return scene, plain

    def put(self, data: Any, record: bool = True) -> Scene:
        """Validate and hold ``data`` (raises InputError and keeps the held scene). With
        ``record`` the scene becomes the newest step of the history (the redo steps after
        the one shown are dropped), valid or not, as the page's undo steps over both."""
        with self.lock:
            if record and isinstance(data, dict):
                del self.history[self.hpos + 1:]
                self.history.append(copy.deepcopy(data))
                self.hpos = len(self.history) - 1
            scene, plain = self.validate(data)
            self.data = plain
            self.scene = scene
            self.error = None
            return scene

    def history_json(self) -> dict[str, Any]:
        """Where the history stands: ``pos`` (0-based step shown) of ``length``."""
        with self.lock:
            return {"pos": self.hpos, "length": len(self.history)}

    def travel(self, step: int) -> dict[str, Any]:
        """Undo (``step`` -1) or redo (+1): the scene of that history step is held when it
        is valid; returns ``scene`` (that step, as the page edits it), ``error`` (its
        InputError message, None when valid) and ``history``. At either end nothing moves."""
        with self.lock:
            i = self.hpos + int(step)
            error = None
            if 0 <= i < len(self.history):
                self.hpos = i
                try:
                    self.put(copy.deepcopy(self.history[i]), record=False)
                except InputError as e:
                    error = str(e)
            elif not 0 <= self.hpos < len(self.history):
                raise InputError("the studio holds no edit history", file=self.path)
            return {"scene": copy.deepcopy(self.history[self.hpos]), "error": error,
                    "history": self.history_json()}

    # ----------------------------------------------------------------- compose
    def compose(self) -> tuple[Result, dict[str, Any]]:
        """Compose the held scene in memory: the Result and the JSON the page gets
        (``report`` with what report.json would hold, ``view`` the viewer's scene data,
        ``warnings``). Nothing is written: the view is built from the result
        (:func:`kinesync.viewer.scene_data.view_of_result`), and a 3D-video performer's
        frames are its source frames under each frame's rigid transform."""
        from ..viewer.scene_data import view_of_result

        with self.lock:
            if self.scene is None:
                raise InputError(self.error or "no valid scene is held", file=self.path)
            t0 = time.perf_counter()
            result = compose(self.scene, takes=self.takes(self.scene))
            t1 = time.perf_counter()
            report = _report_of(result)
            view, arrays = view_of_result(result, report=report)
            self.arrays = arrays
            self.result = result
            body = {"report": report, "view": view, "warnings": warnings_of(report),
                    "seconds": {"compose": t1 - t0, "total": time.perf_counter() - t0}}
            return result, body

    # ----------------------------------------------------------------- save
    def save(self) -> Path:
        """Write the held scene into the file's own document (comments and layout kept),
        atomically. Raises InputError when no valid scene is held."""
        with self.lock:
            if self.scene is None:
                raise InputError(self.error or "no valid scene is held", file=self.path)
            try:
                now = self.path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError):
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
            return self.path

    # ----------------------------------------------------------------- page data
    def scene_json(self) -> dict[str, Any]:
        with self.lock:
            return {"file": self.path.name, "folder": str(self.path.parent),
                    "scene": copy.deepcopy(self.data), "error": self.error,
                    "history": self.history_json()}

    def takes_json(self) -> dict[str, Any]:
        """Each performer's own take for its timeline (placed as the scene places it, metres,
        the viewer's Y-up axes) and the suggested keyframes (``kinesync suggest``)."""
        from ..style import performer_colour
        from ..viewer.scene_data import _bones, to_view_axes

        with self.lock:
            if self.scene is None:
                raise InputError(self.error or "no valid scene is held", file=self.path)
            scene = self.scene
            takes = self.takes(scene)
            up = "z" if scene.up == 2 else "y"
            out = []
            for i, (spec, t) in enumerate(zip(scene.performers, takes, strict=True)):
                if t.skeleton is not None:
                    pos = place(t.skeleton.positions, spec.place, scene.up)
                    bones = _bones(t.skeleton)
                else:
                    pos = t.root[:, None, :]
                    bones = []
                pos = to_view_axes(pos, up)
                n, j = pos.shape[:2]
                stride = max(1, math.ceil(n * j * 3 / TAKE_FLOATS))
                out.append({
                    "name": spec.name, "kind": t.kind, "color": performer_colour(i),
                    "fps": t.fps, "n_frames": n, "joints": j, "bones": bones,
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
                if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f):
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
        from ..viewer.scene_data import SceneArrays

        with self.lock:
            scene = self.scene
            if scene is None:
                return None
            if self._sources is None or self._sources[0] is not scene:
                arrays = SceneArrays(root=self.path.parent, up="z" if scene.up == 2 else "y")
                for t in self.takes(scene):
                    if t.mesh_paths:
                        arrays.mesh[t.name] = {"sources": [str(q) for q in t.mesh_paths],
                                               "metres_per_unit": float(t.metres_per_unit)}
                self._sources = (scene, arrays)
            return self._sources[1]

    def close(self) -> None:
        """Forget the last composition (nothing of it is on disk)."""
        self.arrays = None
        self.result = None


def _report_of(result: Result) -> dict[str, Any]:
    """What report.json would hold for ``result`` (plain JSON values: its text's round trip,
    without the file's indentation)."""
    from ..result_folder import _json_default
    from ..summary import report_dict

    return json.loads(json.dumps(report_dict(result), allow_nan=False, default=_json_default))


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
