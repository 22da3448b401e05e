"""Streamed frames of a composed view, as the viewer's and the studio's servers send them.

``GET /api/pos/<name>/<after|before>/<chunk>``: float32 joint positions of one chunk of
frames (takes above the inline frame budget). ``GET /api/mesh/<name>/<after|before>/<source
frame>``: one mesh frame (binary KMF1, :mod:`~kinesync.viewer.meshframe`); with
``?session=S&have=3,7`` (``S`` the server's :attr:`FrameStream.session`, which the scene
data carries as ``topology_session``) its faces are left out when its topology id is one the
page says it holds, so a fixed-topology sequence sends its faces once. Both servers route
these through one :class:`FrameStream`.

``GET /api/mesh/<name>/source/<frame>``: source frame ``frame`` as read (metres, viewer
axes, not moved): a composition held in memory (the studio) sends its page each shown
frame's rigid transform and the page places the frame on the GPU, so these bytes are the
same for every compose and stay cached across composes.
"""

from __future__ import annotations

import secrets
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from kinesync.errors import InputError
from kinesync.viewer.meshframe import encode, face_bytes, frame_parts, with_faces
from kinesync.viewer.scene_data import SceneArrays, mesh_payload
from kinesync.web import HTTPError, Request, Response, Route

__all__ = ["MAX_HAVE", "FrameStream", "MeshCache", "Topologies", "encode_frame", "frame_body",
           "frame_index", "held_topologies", "mesh_file", "mesh_parts"]

#: topology ids a request may say the page holds (``?have=``)
MAX_HAVE = 64


class MeshCache:
    """The last ``size`` encoded mesh frames a live server sent, by key (least recently
    used out first); thread-safe. :meth:`for_owner` empties it when the frames' owner (the
    composed arrays) changes, as each compose of the studio does."""

    def __init__(self, size: int = 96) -> None:
        self.size = size
        self.items: OrderedDict[tuple, Any] = OrderedDict()
        self.lock = threading.Lock()
        self._owner: object = None

    def get(self, key: tuple, make: Callable[[], Any]) -> Any:
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        val = make()
        with self.lock:
            self.items[key] = val
            while len(self.items) > self.size:
                self.items.popitem(last=False)
        return val

    def for_owner(self, owner: object, key: tuple, make: Callable[[], Any]) -> Any:
        """:meth:`get` of the frames of ``owner`` (e.g. one compose's arrays): the cache is
        emptied when the owner changes, and ``id(owner)`` is part of the key, so a frame
        made for the last owner while the owner changed is never served for the new one."""
        with self.lock:
            if self._owner is not owner:
                self.items.clear()
                self._owner = owner
        return self.get((id(owner), *key), make)


class Topologies:
    """Ids of the distinct topologies (content hash of faces and UVs) one server has sent,
    numbered in the order first seen; a page holds faces under these ids."""

    def __init__(self) -> None:
        self.ids: dict[str, int] = {}
        self.lock = threading.Lock()

    def id_of(self, key: str) -> int:
        with self.lock:
            return self.ids.setdefault(key, len(self.ids))


def mesh_file(arrays: SceneArrays, name: str, mode: str, frame: int
              ) -> tuple[Path, list, float]:
    """The file shown for ``frame`` (a source frame number) and its placement in the scene.

    After: the result's file that timeline.json names for that source frame (resolved and
    checked inside the result folder at load), or, for a composition held in memory (the
    studio), the source frame under its edit's rigid transform; before: the input frame,
    placed as loaded; source: the input frame, not moved (the page places it).
    Raises KeyError for a frame the mode does not show.
    """
    info = arrays.mesh[name]
    if mode == "source":
        if not 0 <= frame < len(info["sources"]):
            raise KeyError(frame)
        return Path(info["sources"][frame]), [0.0, 0.0, 0.0], 0.0
    if mode == "after":
        moved = info.get("after_transform")  # a composition in memory: source frames
        if moved is not None:
            off, yaw = moved[frame]
            return info["file_of"][frame], off, yaw
        return info["file_of"][frame], [0.0, 0.0, 0.0], 0.0
    if not 0 <= frame < len(info["sources"]):
        raise KeyError(frame)
    return Path(info["sources"][frame]), info["offset_m"], info.get("yaw_deg", 0.0)


def encode_frame(path: Path, fmt: str, metres_per_unit: float, offset_m, up: str,
                 yaw_deg: float = 0.0) -> bytes:
    """The bytes the page gets for one mesh file (see :func:`mesh_payload`)."""
    return mesh_payload(path, fmt, metres_per_unit, offset_m, up, yaw_deg)


def mesh_parts(arrays: SceneArrays, name: str, mode: str, frame: int,
               topologies: Topologies) -> tuple[bytes, bytes, int]:
    """(the frame without its faces, its faces, its topology id) for a live server:
    :func:`frame_body` gives a request its bytes."""
    info = arrays.mesh[name]
    path, off, yaw = mesh_file(arrays, name, mode, frame)
    f = frame_parts(path, info["metres_per_unit"], off, arrays.up, yaw)
    tid = topologies.id_of(f.topology)
    bare = encode(f.positions, f.colours, f.faces, tid, faces_inline=False)
    return bare, face_bytes(f.faces, len(f.positions)), tid


def held_topologies(query: str, session: str) -> set[int]:
    """The topology ids a mesh request says the page holds: ``have`` of a request whose
    ``session`` is this server's (a page of an earlier server run numbers them otherwise)."""
    try:
        q = parse_qs(query, max_num_fields=4)
    except ValueError:  # more fields than a page sends: as if it held none
        return set()
    if q.get("session", [""])[0] != session:
        return set()
    ids = q.get("have", [""])[0].split(",")[:MAX_HAVE]
    return {int(t) for t in ids if t.isascii() and t.isdigit() and len(t) <= 9}


def frame_body(parts: tuple[bytes, bytes, int], query: str, session: str) -> bytes:
    """A frame of :func:`mesh_parts` as a request gets it: without its faces when the
    request says the page holds its topology (:func:`held_topologies`)."""
    bare, faces, tid = parts
    return bare if tid in held_topologies(query, session) else with_faces(bare, faces)


def frame_index(text: str) -> int | None:
    """A frame / chunk index of a URL (decimal digits, at most 9, ``.bin`` allowed), else
    None."""
    t = text.removesuffix(".bin")
    return int(t) if t.isascii() and t.isdigit() and len(t) <= 9 else None


class FrameStream:
    """The ``/api/pos/`` and ``/api/mesh/`` routes of one server (:meth:`routes`) over the
    arrays ``arrays_of()`` gives at each request (None: nothing to stream yet, 404 with
    ``nothing``). Topology ids, the session naming them and the frame cache last as long as
    the server; the cache is emptied when the arrays change."""

    def __init__(self, arrays_of: Callable[[], SceneArrays | None],
                 nothing: str = "nothing to stream",
                 sources_of: Callable[[], SceneArrays | None] | None = None) -> None:
        self.arrays_of = arrays_of
        self.nothing = nothing
        #: the arrays whose ``sources`` the ``source`` frames come from (default: arrays_of;
        #: the studio's: the held scene's takes, so they stream before any compose)
        self.sources_of = sources_of or arrays_of
        self.session = secrets.token_hex(8)
        self.topologies = Topologies()
        self.cache = MeshCache()
        # source frames do not change with a compose: cached by file, across composes
        self.source_cache = MeshCache()

    def routes(self) -> list[Route]:
        return [Route("GET", "/api/pos/", self.positions, prefix=True),
                Route("GET", "/api/mesh/", self.mesh, prefix=True)]

    def _arrays(self, req: Request, source: bool = False) -> SceneArrays:
        arrays = self.sources_of() if source else self.arrays_of()
        if arrays is None:
            raise HTTPError(404, f"{self.nothing} at {req.path[:200]}")
        return arrays

    def positions(self, req: Request) -> Response:
        """One chunk of a streamed skeleton's joint positions (float32)."""
        arrays = self._arrays(req)
        parts = req.tail.split("/")
        if len(parts) != 3 or (parts[0], parts[1]) not in arrays.positions:
            raise HTTPError(404, f"no streamed positions at {req.tail[:200]}")
        key = (parts[0], parts[1])
        cf = arrays.chunk_frames[key]
        c = frame_index(parts[2])
        if c is None or c * cf >= len(arrays.positions[key]):
            raise HTTPError(404, f"no chunk {parts[2][:40]!r}")
        return Response(200, arrays.positions[key][c * cf:(c + 1) * cf].tobytes())

    def mesh(self, req: Request) -> Response:
        """One mesh frame (KMF1; its faces left out when the page holds them)."""
        parts = req.tail.split("/")
        arrays = self._arrays(req, source=len(parts) == 3 and parts[1] == "source")
        if len(parts) != 3 or parts[0] not in arrays.mesh or parts[1] not in (
                "after", "before", "source"):
            raise HTTPError(404, f"no mesh performer / mode at {req.tail[:200]}")
        name, mode = parts[0], parts[1]
        frame = frame_index(parts[2])
        try:
            if frame is None:
                raise KeyError(parts[2])
            path = mesh_file(arrays, name, mode, frame)[0]
        except KeyError:
            raise HTTPError(404, f"performer '{name}' has no {mode} mesh frame "
                                 f"{parts[2][:40]!r}") from None

        def make() -> tuple[bytes, bytes, int]:
            return mesh_parts(arrays, name, mode, frame, self.topologies)

        try:
            if mode == "source":
                info = arrays.mesh[name]
                try:  # a file rewritten in place is read again
                    stamp = path.stat().st_mtime_ns
                except OSError:
                    stamp = None
                made = self.source_cache.get(
                    (str(path), stamp, float(info["metres_per_unit"]), arrays.up), make)
            else:
                made = self.cache.for_owner(arrays, (name, mode, frame), make)
        except FileNotFoundError:
            raise HTTPError(404, f"mesh frame file is missing: {path} (performer '{name}', "
                                 f"{mode}, source frame {frame}); the result or its input "
                                 f"was moved or deleted") from None
        except InputError as e:  # names the file and what is wrong, never its content
            raise HTTPError(400, str(e)[:600]) from None
        return Response(200, frame_body(made, req.query, self.session),
                        headers={"X-Kinesync-File": path.name})
