"""The viewer's compact binary form of one mesh frame ("KMF1", little endian).

======  ======================================================================================
bytes   content
======  ======================================================================================
0-47    ``uint32`` magic ``KMF1``, flags (1 colours, 2 faces inline, 4 uint32 indices),
        n_vertices, n_triangles, ``uint32`` topology id (``0xFFFFFFFF``: none), ``uint32`` 0;
        ``float32`` lo[3], hi[3]: the frame's box (metres, viewer axes, Y-up)
...     positions: ``uint16`` x 3 per vertex, ``lo + q / 65535 * (hi - lo)`` (a step of at
        most 1/65535 of the box: 0.03 mm on a 2 m person); padded to 4 bytes
...     colours (flag 1): ``uint8`` RGB per vertex, padded to 4 bytes
...     faces (flag 2): triangle indices, ``uint16`` (fewer than 65 536 vertices) or
        ``uint32`` (flag 4), padded to 4 bytes
======  ======================================================================================

Topology shared when it repeats: a topology is a face list (and the UVs, when the file has
them), named by a content hash (:func:`topology_key`); the sender numbers each distinct one
(the frame's topology id). A frame carries its faces inline the first time (flag 2 and the id:
the page keeps them under that id) and afterwards only the id (flag 2 clear), so a tracked
template mesh (samba: 19 938 triangles in every frame) sends its faces once and a re-meshed
3D video, whose faces change every frame, sends each frame's own. The live server leaves the
faces out when the page says it holds that id (``?have=``); the export stores each distinct
face list once beside the frames and deflates everything (the browser inflates with its own
``DecompressionStream``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.geometry import box

__all__ = ["HEADER", "MAGIC", "NO_TOPOLOGY", "FrameParts", "decode", "delta_faces", "encode",
           "face_bytes", "frame_arrays", "frame_parts", "topology_key", "undelta_faces",
           "with_faces"]

MAGIC = 0x31464D4B  # b"KMF1" little endian
HEADER = 48
NO_TOPOLOGY = 0xFFFFFFFF
_COLOURS, _FACES, _U32 = 1, 2, 4


def to_view_axes(a: np.ndarray, up: str) -> np.ndarray:
    """Points (..., 3) in the result's axes -> the viewer's Y-up axes (float64 copy)."""
    a = np.asarray(a, dtype=np.float64)
    if up == "z":
        return np.stack([a[..., 0], a[..., 2], -a[..., 1]], axis=-1)
    return a.copy()


def _pad(b: bytes) -> bytes:
    return b + b"\0" * (-len(b) % 4)


@dataclass(frozen=True)
class FrameParts:
    """One mesh file as the scene shows it: positions (V, 3) metres in viewer axes, colours
    (V, 3) uint8 or None, faces (T, 3) int32, UVs (V, 2) or None."""

    positions: np.ndarray
    colours: np.ndarray | None
    faces: np.ndarray
    uvs: np.ndarray | None

    @property
    def topology(self) -> str:
        """Content hash of the faces and UVs (:func:`topology_key`)."""
        return topology_key(self.faces, len(self.positions), self.uvs)


def frame_parts(path: Path, metres_per_unit: float, offset_m, up: str, yaw_deg: float = 0.0
                ) -> FrameParts:
    """Read one mesh file and place it (turned by ``yaw_deg`` about the up axis, then moved
    by ``offset_m``, then in viewer axes). Raises FileNotFoundError / InputError (naming
    the file)."""
    from kinesync.io.mesh import read_mesh

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(str(path))
    m = read_mesh(path)
    if not len(m.positions):
        from kinesync.errors import InputError

        raise InputError("not a mesh: no vertices", file=path)
    v = m.positions * metres_per_unit
    if yaw_deg:  # the source frame as placed in the unedited scene (a turned take)
        from kinesync.geometry import up_index, yaw_matrix

        v = v @ yaw_matrix(np.radians(yaw_deg), up_index(up)).T
    v = to_view_axes(v + np.asarray(offset_m, dtype=np.float64), up)
    c = None
    if m.colours is not None:
        c = np.clip(np.rint(np.asarray(m.colours, dtype=np.float64) * 255.0), 0, 255
                    ).astype(np.uint8)
    return FrameParts(v, c, np.asarray(m.faces, dtype=np.int32).reshape(-1, 3), m.uvs)


def frame_arrays(path: Path, metres_per_unit: float, offset_m, up: str, yaw_deg: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(positions, colours, faces) of :func:`frame_parts`."""
    f = frame_parts(path, metres_per_unit, offset_m, up, yaw_deg)
    return f.positions, f.colours, f.faces


def face_bytes(faces: np.ndarray, n_vertices: int) -> bytes:
    """Triangle indices as the frame stores them (uint16 when they fit, else uint32)."""
    dt = "<u2" if n_vertices < 65536 else "<u4"
    return _pad(np.ascontiguousarray(faces, dtype=dt).tobytes())


def delta_faces(faces: np.ndarray, n_vertices: int) -> bytes:
    """The face list as the export stores it: each index minus the one before it, modulo
    the index width (re-meshed frames number neighbouring vertices close together, so the
    differences are small and deflate to about 2/3); :func:`undelta_faces` inverts it."""
    dt = "<u2" if n_vertices < 65536 else "<u4"
    flat = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1)
    mod = 1 << (16 if dt == "<u2" else 32)
    return _pad((np.diff(flat, prepend=0) % mod).astype(dt).tobytes())


def undelta_faces(buf: bytes, n_vertices: int) -> bytes:
    """Inverse of :func:`delta_faces` (the page does the same running sum)."""
    dt = "<u2" if n_vertices < 65536 else "<u4"
    d = np.frombuffer(buf, dtype=dt)
    mod = 1 << (16 if dt == "<u2" else 32)
    return (np.cumsum(d.astype(np.int64)) % mod).astype(dt).tobytes()


def topology_key(faces: np.ndarray, n_vertices: int, uvs: np.ndarray | None = None) -> str:
    """Content hash of a face list and its UVs (frames with the same key share a topology:
    the same triangles over the same vertex numbering, the same texture coordinates)."""
    h = hashlib.blake2b(face_bytes(faces, n_vertices), digest_size=16)
    if uvs is not None:
        h.update(b"uv")
        h.update(np.ascontiguousarray(uvs, dtype="<f8").tobytes())
    return h.hexdigest()


def encode(positions: np.ndarray, colours: np.ndarray | None, faces: np.ndarray,
           topology: int | None = None, faces_inline: bool | None = None) -> bytes:
    """One frame in KMF1. ``topology``: the id of its face list (None: none); the faces are
    inline unless ``faces_inline`` is False (default: inline only without an id)."""
    v = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    nv, nt = len(v), len(faces)
    inline = topology is None if faces_inline is None else bool(faces_inline)
    if topology is None and not inline:
        raise ValueError("a frame without its faces must name its topology")
    lo, hi = box(v) if nv else (np.zeros(3), np.zeros(3))
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    span = hi32.astype(np.float64) - lo32.astype(np.float64)
    scale = np.where(span > 0, 65535.0 / np.where(span > 0, span, 1.0), 0.0)
    q = np.clip(np.rint((v - lo32.astype(np.float64)) * scale), 0, 65535).astype("<u2")
    flags = (_COLOURS if colours is not None else 0) | (_FACES if inline else 0) | (
        _U32 if nv >= 65536 else 0)
    topo_field = NO_TOPOLOGY if topology is None else int(topology)
    parts = [np.array([MAGIC, flags, nv, nt, topo_field, 0], dtype="<u4").tobytes(),
             np.concatenate([lo32, hi32]).astype("<f4").tobytes(), _pad(q.tobytes())]
    if colours is not None:
        parts.append(_pad(np.ascontiguousarray(colours, dtype=np.uint8).tobytes()))
    if inline:
        parts.append(face_bytes(faces, nv))
    return b"".join(parts)


def with_faces(bare: bytes, faces: bytes) -> bytes:
    """A frame encoded without its faces (``faces_inline=False``) with them inline: flag 2
    set, ``faces`` (:func:`face_bytes`) appended; the topology id stays."""
    h = np.frombuffer(bare, dtype="<u4", count=2)
    if h[0] != MAGIC or h[1] & _FACES:
        raise ValueError("not a KMF1 frame without its faces")
    return bare[:4] + np.array([h[1] | _FACES], dtype="<u4").tobytes() + bare[8:] + faces


def decode(buf: bytes, topologies: dict[int, bytes] | None = None
           ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """KMF1 -> (positions (V, 3) float64, colours or None, faces (T, 3) int64): what the page
    draws (the tests' reference decoder; the page's is ``decodeMesh`` in viewer.js). A frame
    without its faces takes them from ``topologies`` (id -> :func:`face_bytes`); a frame with
    them inline and an id adds them there (as the page keeps them)."""
    h = np.frombuffer(buf, dtype="<u4", count=6)
    if h[0] != MAGIC:
        raise ValueError("not a KMF1 mesh frame")
    flags, nv, nt, topo = int(h[1]), int(h[2]), int(h[3]), int(h[4])
    box = np.frombuffer(buf, dtype="<f4", count=6, offset=24).astype(np.float64)
    off = HEADER
    q = np.frombuffer(buf, dtype="<u2", count=nv * 3, offset=off).reshape(nv, 3)
    off += (nv * 6 + 3) // 4 * 4
    v = box[:3] + q / 65535.0 * (box[3:] - box[:3])
    c = None
    if flags & _COLOURS:
        c = np.frombuffer(buf, dtype=np.uint8, count=nv * 3, offset=off).reshape(nv, 3)
        off += (nv * 3 + 3) // 4 * 4
    dt = "<u4" if flags & _U32 else "<u2"
    if flags & _FACES:
        f = np.frombuffer(buf, dtype=dt, count=nt * 3, offset=off)
        if topologies is not None and topo != NO_TOPOLOGY:
            topologies[topo] = bytes(buf[off:off + (nt * 3 * f.itemsize + 3) // 4 * 4])
    else:
        if topologies is None or topo not in topologies:
            raise KeyError(f"mesh topology {topo} is missing")
        f = np.frombuffer(topologies[topo], dtype=dt, count=nt * 3)
    return v, c, f.reshape(nt, 3).astype(np.int64)


def after_to_before(yaw_after_deg: float, offset_after_m, yaw_before_deg: float,
                    offset_before_m, up: str) -> np.ndarray:
    """(3, 4) rigid map, viewer axes, from an edited frame to the same source frame as the
    unedited scene places it: the edited file is ``R_a p + O_a`` and the unedited frame
    ``R_b p + O_b`` of the same source points p (turns about the up axis through the file's
    origin), so ``before = R_b R_a^T (after - O_a) + O_b``. The export sends such a frame
    once and the page moves it (half the size when both modes show the same frames)."""
    from kinesync.geometry import up_index, yaw_matrix

    u = up_index(up)
    r = yaw_matrix(np.radians(yaw_before_deg), u) @ yaw_matrix(np.radians(yaw_after_deg), u).T
    t = np.asarray(offset_before_m, dtype=np.float64) - r @ np.asarray(offset_after_m,
                                                                      dtype=np.float64)
    p = to_view_axes(np.eye(3), up).T  # columns: the file axes in viewer axes
    return np.concatenate([p @ r @ p.T, (p @ t)[:, None]], axis=1)
