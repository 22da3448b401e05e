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

``GET /api/splat/<name>/<after|before|source>/<source frame>``: a 3D Gaussian splat frame
for Spark (:func:`splat_frame`, KSP1): its PLY file as stored, after a small JSON header with
the matrix that puts it in the scene (file units and axes -> metres, the viewer's axes, the
mode's rigid map where the file is not already moved) and its opacity-weighted root.
"""

from __future__ import annotations

import secrets
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import numpy as np

from kinesync.errors import InputError
from kinesync.viewer.meshframe import encode, face_bytes, frame_parts, with_faces
from kinesync.viewer.scene_data import MeshFiles, SceneArrays, mesh_payload
from kinesync.web import HTTPError, Request, Response, Route

__all__ = ["MAX_HAVE", "FrameStream", "MeshCache", "Topologies", "encode_frame", "frame_body",
           "decode_splat_head", "frame_index", "held_topologies", "mesh_file", "mesh_parts",
           "splat_frame"]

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
    Raises KeyError for a frame the mode does not show; an input frame of a result folder
    that is not the one the edit read is an InputError (FileNotFoundError when gone).
    """
    info = arrays.mesh[name]
    if mode == "source":
        if not 0 <= frame < len(info.sources):
            raise KeyError(frame)
        return _source(info, frame), [0.0, 0.0, 0.0], 0.0
    if mode == "after":
        moved = info.after_transform  # a composition in memory: source frames
        if moved is not None:
            off, yaw = moved[frame]
            return info.file_of[frame], off, yaw
        return info.file_of[frame], [0.0, 0.0, 0.0], 0.0
    if not 0 <= frame < len(info.sources):
        raise KeyError(frame)
    return _source(info, frame), info.before_offset_m, info.before_yaw_deg


def _source(info: MeshFiles, frame: int) -> Path:
    """Input frame ``frame``: of a result folder only when it is the file the edit read
    (:meth:`kinesync.result_folder.MeshTimeline.source`; InputError otherwise: the viewer
    reads nothing else outside the folder), of a composition in memory (the studio) the
    take's own frame."""
    if info.timeline is not None:
        return info.timeline.source(frame)
    return Path(info.sources[frame])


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
    f = frame_parts(path, info.metres_per_unit, off, arrays.up, yaw)
    tid = topologies.id_of(f.topology)
    bare = encode(f.positions, f.colours, f.faces, tid, faces_inline=False)
    return bare, face_bytes(f.faces, len(f.positions)), tid


#: the magic of a splat frame for the page (then uint32 LE JSON length, JSON, PLY bytes)
SPLAT_MAGIC = b"KSP1"


def splat_frame(path: Path, metres_per_unit: float, offset_m, up: str,
                yaw_deg: float = 0.0) -> bytes:
    """One splat PLY as the page's KSP1 frame: ``KSP1``, the JSON length (uint32 LE), the
    JSON ``{"matrix": 16 numbers (column-major, three.js order), "root": [x, y, z]}``, the
    file's bytes unchanged. The matrix maps the file's points to the viewer's metres and Y-up
    axes and applies the rigid map (a turn ``yaw_deg`` about the up axis, then
    ``offset_m``, input axes) as the page's ``placed`` does; ``root`` is the opacity-weighted
    centroid, placed. Raises FileNotFoundError / InputError."""
    import json
    import math

    from kinesync.io.files import read_bytes
    from kinesync.io.ply import read_ply_columns
    from kinesync.io.splat import splat_stats

    # the header first, checked against the file (a count of 10^9 over a short body is
    # refused before anything is read for it); then the file, a regular one, bounded
    cols = read_ply_columns(Path(path), ("x", "y", "z", "opacity"))
    data = read_bytes(Path(path), "splat frame")
    root = splat_stats(cols[:, :3], cols[:, 3])[0]
    axes = np.eye(3) if up != "z" else np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    c, s_ = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    turn = np.array([[c, 0, s_], [0, 1.0, 0], [-s_, 0, c]])  # about the view's Y
    m = np.eye(4)
    m[:3, :3] = turn @ axes * metres_per_unit
    m[:3, 3] = axes @ np.asarray(offset_m, dtype=np.float64)
    head = json.dumps({"matrix": m.T.ravel().tolist(),
                       "root": (m[:3, :3] @ root + m[:3, 3]).tolist()}).encode()
    head += b" " * (-len(head) % 4)
    return SPLAT_MAGIC + len(head).to_bytes(4, "little") + head + data


def decode_splat_head(body: bytes) -> tuple[dict[str, Any], bytes]:
    """(the JSON header, the PLY bytes) of a KSP1 frame (:func:`splat_frame`)."""
    import json

    if body[:4] != SPLAT_MAGIC:
        raise ValueError("not a kinesync splat frame (KSP1)")
    n = int.from_bytes(body[4:8], "little")
    return json.loads(body[8:8 + n]), body[8 + n:]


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
                Route("GET", "/api/mesh/", self.mesh, prefix=True),
                Route("GET", "/api/splat/", self.splat, prefix=True)]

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

    def _frame(self, req: Request, what: str
               ) -> tuple[SceneArrays, str, str, int, tuple[Path, list, float]]:
        """The request ``<name>/<mode>/<frame>`` of a ``what`` (mesh, splat) frame: the
        arrays it reads, the performer, the mode, the source frame and its file with its
        placement (:func:`mesh_file`); 404 for anything the scene does not show."""
        parts = req.tail.split("/")
        arrays = self._arrays(req, source=len(parts) == 3 and parts[1] == "source")
        if len(parts) != 3 or parts[0] not in arrays.mesh or parts[1] not in (
                "after", "before", "source"):
            raise HTTPError(404, f"no {what} performer / mode at {req.tail[:200]}")
        name, mode = parts[0], parts[1]
        frame = frame_index(parts[2])
        try:
            if frame is None:
                raise KeyError(parts[2])
            return arrays, name, mode, frame, mesh_file(arrays, name, mode, frame)
        except KeyError:
            raise HTTPError(404, f"performer '{name}' has no {mode} {what} frame "
                                 f"{parts[2][:40]!r}") from None
        except FileNotFoundError:
            raise HTTPError(404, f"the input frame {parts[2][:40]} of performer '{name}' is "
                                 "missing; the result's inputs were moved or deleted") from None

    def mesh(self, req: Request) -> Response:
        """One mesh frame (KMF1; its faces left out when the page holds them)."""
        arrays, name, mode, frame, (path, _off, _yaw) = self._frame(req, "mesh")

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
                    (str(path), stamp, float(info.metres_per_unit), arrays.up), make)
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

    def splat(self, req: Request) -> Response:
        """One 3D Gaussian splat frame for Spark (:func:`splat_frame`, KSP1)."""
        arrays, name, mode, frame, (path, off, yaw) = self._frame(req, "splat")
        info = arrays.mesh[name]
        try:
            body = self.cache.for_owner(
                arrays, ("splat", name, mode, frame),
                lambda: splat_frame(path, float(info.metres_per_unit), off, arrays.up,
                                    float(yaw)))
        except FileNotFoundError:
            raise HTTPError(404, f"splat frame file is missing: {path} (performer "
                                 f"'{name}', {mode}, source frame {frame})") from None
        except InputError as e:
            raise HTTPError(400, str(e)[:600]) from None
        return Response(200, body, headers={"X-Kinesync-File": path.name})
