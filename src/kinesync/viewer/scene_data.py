"""A composition (:class:`kinesync.composition.Composition`) as what the viewer page needs.

One page builder, :func:`view_of`, for a result folder read and for a result in memory;
nothing of the method is recomputed. All
positions sent to the page are metres in the viewer's axes (three.js, **Y-up**): a Z-up result
is turned with ``(x, y, z) -> (x, z, -y)``.

Frame budget: a skeleton's joint positions go inline (float32, base64) when one take has at
most :data:`INLINE_FLOATS` floats (frames x joints x 3, i.e. 2e6 floats = 8 MB, about 27 000
frames of a 24-joint skeleton), and all of them together at most :data:`PAGE_FLOATS` (a
crowd: each take its share). Above it the server streams chunks of :data:`CHUNK_FLOATS`
floats on demand, and the static export keeps every k-th frame so that the take fits the
budget (the page shows the nearest kept frame, and says so).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinesync import layout
from kinesync.composition import Composition, Performance
from kinesync.errors import InputError
from kinesync.geometry import box as geometry_box
from kinesync.result_folder import MeshTimeline
from kinesync.style import performer_colour
from kinesync.viewer.meshframe import to_view_axes

__all__ = [
    "CHUNK_FLOATS",
    "INLINE_FLOATS",
    "MeshFiles",
    "SceneArrays",
    "load_view",
    "view_of",
    "load_scene_data",
    "mesh_box",
    "mesh_payload",
    "to_view_axes",
]

INLINE_FLOATS = 2_000_000
CHUNK_FLOATS = 250_000
#: The skeleton positions a page holds inline, all performers and both views together: what
#: two performers may hold (float32: 32 MB). A crowd shares it, each take inline up to its
#: share (:func:`take_budget`), streamed above it (the live viewer, the studio) or kept at
#: every k-th frame (an export, which says so on the page).
PAGE_FLOATS = 4 * INLINE_FLOATS


def take_budget(n_takes: int) -> int:
    """The floats one take (one performer's view) may put inline when ``n_takes`` share the
    page: :data:`INLINE_FLOATS`, or its share of :data:`PAGE_FLOATS` in a crowd."""
    return min(INLINE_FLOATS, PAGE_FLOATS // max(1, n_takes))


def thinned_note(performers: list[dict[str, Any]]) -> str | None:
    """What the page says when an export keeps some skeletons at every k-th frame (None
    when it keeps every frame)."""
    strides = [e.get("stride", 1) for p in performers if p.get("skeleton")
               for e in (p["skeleton"]["after"], p["skeleton"]["before"])]
    worst = max(strides, default=1)
    if worst <= 1:
        return None
    n = sum(1 for p in performers if p.get("skeleton")
            and max(p["skeleton"]["after"].get("stride", 1),
                    p["skeleton"]["before"].get("stride", 1)) > 1)
    nth = {1: "st", 2: "nd", 3: "rd"}.get(worst % 10 if worst % 100 not in (11, 12, 13)
                                         else 0, "th")
    return (f"{n} of {len(performers)} performers' skeletons keep every {worst}{nth} frame at "
            f"most, so that the page stays within {PAGE_FLOATS * 4 // 10**6} MB; the page "
            "shows the nearest kept frame ('kinesync view' of the folder streams every frame)")
#: performer colours, in order (legend, bones, paths); saturated so they read on grey.

def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


@dataclass(frozen=True)
class MeshFiles:
    """What the server keeps of a mesh performer: which file each frame the page asks for
    is and how it is placed (:func:`kinesync.viewer.frames.mesh_file`).

    ``sources`` the input frames (absolute; ``source`` and ``before`` read them); of a
    result folder only through its checked ``timeline`` (:meth:`MeshTimeline.source`: the
    file the edit read, by its BLAKE3), of a composition in memory (``timeline`` None) the
    take's own. ``file_of`` source frame -> the file ``after`` shows: the folder's rewritten
    frame, or in memory the source frame under ``after_transform`` (source frame ->
    (shift, yaw in degrees)). ``before_offset_m`` and ``before_yaw_deg`` the unedited
    scene's one rigid transform; ``after_offset_m`` (source frame -> shift) and
    ``after_yaw_deg`` the folder's edit."""

    sources: list[str]
    metres_per_unit: float
    format: str = "obj"
    file_of: dict[int, Path] = field(default_factory=dict)
    timeline: MeshTimeline | None = None
    before_offset_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    before_yaw_deg: float = 0.0
    after_offset_m: dict[int, list[float]] = field(default_factory=dict)
    after_yaw_deg: float = 0.0
    after_transform: dict[int, tuple[list[float], float]] | None = None


@dataclass
class SceneArrays:
    """What the server keeps beside the JSON: full position arrays and mesh file lists."""

    root: Path
    up: str
    positions: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)  # (name, mode)
    chunk_frames: dict[tuple[str, str], int] = field(default_factory=dict)
    mesh: dict[str, MeshFiles] = field(default_factory=dict)  # name -> its files
    sound: dict[str, Path] = field(default_factory=dict)  # "after"/"before" -> the mix file


def _positions_entry(arr: np.ndarray, key: tuple[str, str], arrays: SceneArrays,
                     export: bool, budget: int = INLINE_FLOATS) -> dict[str, Any]:
    """Inline a (N, J, 3) take within the frame budget (``budget`` floats,
    :func:`take_budget`); else chunk (server) or decimate."""
    n, j = arr.shape[:2]
    per_frame = j * 3
    entry: dict[str, Any] = {"n": int(n), "joints": int(j), "stride": 1, "chunked": False,
                             "chunk_frames": None, "data": None}
    if n * per_frame <= budget:
        entry["data"] = _b64(arr)
    elif export:
        stride = math.ceil(n / max(1, budget // per_frame))
        entry.update(stride=stride, data=_b64(arr[::stride]))
    else:
        cf = max(1, CHUNK_FLOATS // per_frame)
        arrays.positions[key] = arr.astype("<f4")
        arrays.chunk_frames[key] = cf
        entry.update(chunked=True, chunk_frames=cf)
    return entry


def _skeleton(p: Performance, up: str, arrays: SceneArrays, export: bool,
              budget: int = INLINE_FLOATS) -> dict[str, Any]:
    """The page's skeleton of one performer: bones, node names, each view's positions
    (inline within ``budget``, else chunked or thinned) and their box."""
    assert p.skeleton is not None
    out: dict[str, Any] = {"bones": p.skeleton.bones, "node_names": list(p.skeleton.node_names)}
    lo, hi = [], []
    for mode in ("after", "before"):
        pos = to_view_axes(p.skeleton.view(mode).positions, up)
        out[mode] = _positions_entry(pos, (p.name, mode), arrays, export, budget)
        p_lo, p_hi = geometry_box(pos)
        lo.append(p_lo)
        hi.append(p_hi)
    out["extent"] = [np.min(lo, axis=0).tolist(), np.max(hi, axis=0).tolist()]
    return out


def _mesh(name: str, tl: MeshTimeline, n_out: int, check: bool = True,
          transform: dict[int, tuple[list[float], float]] | None = None
          ) -> tuple[dict, MeshFiles, list[str]]:
    """Mesh performer: the page's frame map and the server's file map from its checked
    timeline (:class:`kinesync.result_folder.MeshTimeline`).

    The edited frame shown at output frame j is the file of source frame ``tl.after[j]``
    (a sped-up take skips source frames, a slowed one repeats them): ``file_of`` maps
    source frame -> resolved file inside the result folder. ``check`` false: the files are
    not looked at (a composition in memory, whose takes were just checked; ``transform``
    its source frames' rigid maps).
    """
    file_of = tl.file_of
    shown = tl.after[tl.after >= 0]
    missing = [] if not check else [
        f for f in dict.fromkeys(file_of[int(s)] for s in shown) if not f.is_file()]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise InputError(f"edited mesh frame of performer '{name}' is missing{more}",
                         file=missing[0], hint="the result folder was moved or some of its "
                         "files were deleted; re-run 'kinesync edit' to write it again")
    warnings = []
    gone = [s for s in tl.sources if not Path(s).is_file()] if check else []
    if gone:
        warnings.append(f"performer '{name}': {len(gone)} source mesh frame(s) of the "
                        f"unedited (before) scene are missing, e.g. {gone[0]}; the before "
                        f"view shows no mesh for them")
    n_src = max([len(tl.sources), *(s + 1 for s in file_of)], default=0)
    info = MeshFiles(sources=tl.sources, metres_per_unit=tl.metres_per_unit,
                     format=tl.format, file_of=file_of, timeline=tl if check else None,
                     before_offset_m=tl.before_offset_m, before_yaw_deg=tl.before_yaw_deg,
                     after_offset_m=tl.displacement_of, after_yaw_deg=tl.yaw_deg,
                     after_transform=transform)
    after = [None if s < 0 else int(s) for s in tl.after[:n_out]]
    after += [None] * (n_out - len(after))
    shown_at = np.flatnonzero(tl.after >= 0)
    page = {
        "format": tl.format,
        "n_sources": n_src,
        "after": after,
        "after_n": int(shown_at[-1]) + 1 if len(shown_at) else 0,
        "before": [None if s < 0 else int(s) for s in tl.before],
        "files": {str(s): f.name for s, f in sorted(file_of.items())},
        "inline": None,
        "splat": tl.is_splat(),   # drawn with Spark from /api/splat/ (viewer/frames.py)
    }
    return page, info, warnings


def _body_extent(entry: dict, roots: dict[str, np.ndarray], mesh: MeshFiles | None,
                 up: str) -> np.ndarray | None:
    """(2, 3) view-axes box of one performer over the take: its joints, or its root path
    grown by the size of its first shown mesh frame (whole mesh performers, feet to head)."""
    boxes = []
    if entry.get("skeleton"):
        boxes.append(np.asarray(entry["skeleton"]["extent"], dtype=np.float64))
    if mesh is not None and mesh.file_of:
        path = next(iter(mesh.file_of.values()))
        box = mesh_box(path, mesh.metres_per_unit, up)
        if box is not None:
            lo, hi = box
            for r in roots.values():
                r = r[~np.isnan(r).any(axis=1)]
                if len(r):
                    r_lo, r_hi = geometry_box(r)
                    boxes.append(np.stack([r_lo + lo, r_hi + hi]))
    if not boxes:
        return None
    return np.stack([np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)])


#: mesh files' boxes about their centroid, by (path, size, mtime, scale, axes)
_BOXES: dict[tuple, tuple[np.ndarray, np.ndarray] | None] = {}


def mesh_box(path: Path, metres_per_unit: float, up: str
             ) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) of one mesh file about its centroid (metres, view axes), None when it cannot
    be read. Remembered while the file's size and mtime stay, so a compose that shows the
    same take again reads no frame (the page's default camera needs only a body's size)."""
    try:
        st = Path(path).stat()
    except OSError:
        return None
    key = (str(path), st.st_size, st.st_mtime_ns, float(metres_per_unit), up)
    if key not in _BOXES:
        from kinesync.io.mesh import read_mesh

        try:
            v = to_view_axes(read_mesh(path).positions * metres_per_unit, up)
        except (OSError, InputError):
            v = None
        box = None
        if v is not None and len(v):
            centre = v.mean(axis=0)
            v_lo, v_hi = geometry_box(v)
            box = (v_lo - centre, v_hi - centre)
        if len(_BOXES) >= 256:
            _BOXES.clear()
        _BOXES[key] = box
    return _BOXES[key]


def _bounds(extents: list[np.ndarray], floor: float, up: str) -> dict[str, list[float]] | None:
    if not extents:
        return None
    lo = np.min([e[0] for e in extents], axis=0)
    hi = np.max([e[1] for e in extents], axis=0)
    lo[1] = min(lo[1], floor)
    return {"min": [float(x) for x in lo], "max": [float(x) for x in hi]}


def load_view(result_dir: Path, *, export: bool = False) -> tuple[dict[str, Any], SceneArrays]:
    """The page data and the server-side arrays of a result folder (see
    :func:`load_scene_data`): :func:`view_of` its :meth:`Composition.read`."""
    return view_of(Composition.read(result_dir), export=export)


def view_of(comp: Composition, *, export: bool = False) -> tuple[dict[str, Any], SceneArrays]:
    """The page data and the server-side arrays of a composition, the one page builder:
    of a result folder (:meth:`Composition.read`: ``kinesync view``, an export) or of a
    result in memory (:meth:`Composition.of_result`: the studio's compose), which gives
    the page that the folder it would write gives. A 3D-video performer held in memory
    shows its *source* frames, which the page places by each frame's rigid transform
    (``mesh.transform``, :attr:`kinesync.composition.MeshFrames.transform`)."""
    rep = comp.report
    up = comp.up
    fps = comp.output_fps
    names = comp.names
    times = comp.times
    src_after = {p.name: [None if math.isnan(v) else float(v) for v in p.frames["after"]]
                 for p in comp.performers}
    arrays = SceneArrays(root=comp.path if not comp.in_memory or comp.path.is_dir()
                         else comp.path.parent, up=up)
    warnings: list[str] = []
    performers = []
    extents: list[np.ndarray] = []
    n_mode = {"after": len(times), "before": 0}  # output frames each view was computed for
    budget = take_budget(2 * sum(1 for p in comp.performers if p.skeleton is not None))
    for i, p in enumerate(comp.performers):
        name = p.name
        entry: dict[str, Any] = {
            "name": name, "kind": p.kind, "color": performer_colour(i),
            "source_fps": p.source_fps, "source_frames": p.source_frames,
            "skeleton": None, "mesh": None,
        }
        if comp.in_memory:
            n_mode["before"] = max(n_mode["before"], int(np.isfinite(p.frames["before"]).sum()))
        if p.skeleton is not None:
            entry["skeleton"] = _skeleton(p, up, arrays, export, budget)
            n_mode["after"] = max(n_mode["after"], entry["skeleton"]["after"]["n"])
            n_mode["before"] = max(n_mode["before"], entry["skeleton"]["before"]["n"])
        if p.mesh is not None:
            tl = p.mesh.timeline
            page, info, w = _mesh(name, tl, len(times), check=p.mesh.checked,
                                  transform=p.mesh.transform)
            if p.mesh.transform is not None:
                tr = p.mesh.transform
                frames = sorted(tr)
                # the page draws the untransformed source frames (GET .../source/<frame>,
                # the same bytes for every compose) under these rigid maps (input axes; the
                # page turns them into the viewer's): after, per source frame shown; before,
                # one
                page["transform"] = {
                    "up": up, "frames": frames,
                    "yaw_deg": [tr[s][1] for s in frames],
                    "shift_m": [tr[s][0] for s in frames],
                    "before": {"yaw_deg": tl.before_yaw_deg, "shift_m": tl.before_offset_m}}
            entry["mesh"] = page
            arrays.mesh[name] = info
            warnings += w
            n_mode["before"] = max(n_mode["before"], len(page["before"]))
        roots = {m: to_view_axes(r, up) for m, r in p.roots.items() if r is not None}
        if not roots:
            raise InputError(f"performer '{name}' has neither a skeleton nor a mesh sequence "
                             f"in this result", file=comp.path / layout.REPORT,
                             where=f"performers[{i}].files")
        entry["paths"] = {m: _b64(r[~np.isnan(r).any(axis=1)]) for m, r in roots.items()}
        lo_hi = _body_extent(entry, roots, arrays.mesh.get(name), up)
        if lo_hi is not None:
            extents.append(lo_hi)
        entry["after_n_source"] = sum(1 for s in src_after[name] if s is not None)
        performers.append(entry)

    note = thinned_note(performers)
    data = _page(rep, up, fps, names, times, src_after, performers, extents, n_mode,
                 warnings + ([note] if note else []), str(comp.path))
    if comp.sound is not None:
        if comp.sound.files is not None and not comp.in_memory:
            arrays.sound = {"after": comp.sound.files.mix, "before": comp.sound.files.before}
        # in memory: made when the page asks (the studio)
        data["sound"] = sound_page(rep, {m: f"./api/sound/{m}" for m in ("after", "before")})
    return data, arrays


def sound_page(rep: Mapping[str, Any], urls: dict[str, str]) -> dict[str, Any]:
    """The page's ``sound``: where each view's mix is (``after``: the composition, ``before``:
    the takes as captured), what it holds and its level; the page plays it in step with
    the scrubber (viewer.js ``SoundPlayer``)."""
    snd = rep.get("sound") or {}
    mix = snd.get("mix") or {}
    return {"after": {"url": urls["after"]}, "before": {"url": urls["before"]},
            "performers": sorted(snd.get("performers") or {}),
            "music": bool(snd.get("music")), "gain_db": mix.get("gain_db"),
            "sample_rate": mix.get("sample_rate")}


def _page(rep: Mapping[str, Any], up: str, fps: float, names: list[str], times: np.ndarray,
          src_after: dict[str, list], performers: list[dict[str, Any]],
          extents: list[np.ndarray], n_mode: dict[str, int], warnings: list[str],
          result_dir: str) -> dict[str, Any]:
    """The page's JSON: the performers' entries and the report's segments, keyframes,
    relations and metrics on the output clock."""
    # the scene's segments on the output clock (report.json gives their start and end)
    segs = []
    for s in rep["segments"]:
        t0 = float(s.get("start_s", 0.0))
        segs.append({"index": int(s["index"]), "kind": s.get("kind", "inner"),
                     "start_s": t0, "end_s": float(s.get("end_s", t0 + s.get("duration_s", 0))),
                     "performers": {n: {"speed": v.get("speed"), "fps": v.get("fps"),
                                        "airborne": bool(v.get("airborne", False)),
                                        "frames": v.get("frames")}
                                    for n, v in (s.get("performers") or {}).items()}})

    keys = []
    for k in rep["events"]:
        t = float(k.get("time_s", 0.0))
        per = k.get("performers") or {}
        entry = {"index": int(k["index"]), "title": str(k.get("title") or f"event {k['index']}"),
                 "time_s": t, "frame": int(round(t * fps)),
                 "roots": {n: to_view_axes(v["root"], up).tolist()
                           for n, v in per.items() if "root" in v},
                 "source_frames": {n: v.get("frame") for n, v in per.items()}}
        arrows, marks = [], []
        for rel in k.get("relations") or []:
            if len(rel.get("between", [])) == 2 and rel["between"][0] in per:
                a = np.asarray(per[rel["between"][0]]["root"], dtype=np.float64)
                off = np.asarray(rel["offset"], dtype=np.float64)
                arrows.append({"between": list(rel["between"]), "kind": rel.get("kind"),
                               "offset": [float(v) for v in rel["offset"]],
                               "from": to_view_axes(a, up).tolist(),
                               "to": to_view_axes(a + off, up).tolist()})
            c = rel.get("contact")
            if isinstance(c, dict) and isinstance(c.get("points"), dict):
                marks.append({"between": list(rel["between"]), "joints": list(c["joints"]),
                              "gap_m": c.get("gap_m", 0.0),
                              "distance_cm": c.get("distance_cm"),
                              "points": {w: [to_view_axes(x, up).tolist() for x in pts]
                                         for w, pts in c["points"].items()}})
        entry["relations"] = arrows
        entry["contacts"] = marks
        keys.append(entry)

    n_frames = max(n_mode.values())  # the slider: the longer of the two views
    floors = [float(p["floor_m"]) for p in rep["performers"]
              if isinstance(p.get("floor_m"), (int, float))]
    data = {
        "format": "kinesync-viewer/1",
        "result_dir": result_dir,
        "up": up,
        "output_fps": fps,
        "n_frames": int(n_frames),
        # per view: the frames it holds (the edited timeline; the unedited takes at the
        # output rate); the slider runs over both, and a view past its end shows nothing
        "n_frames_mode": {k: int(v or n_frames) for k, v in n_mode.items()},
        "names": names,
        "floor_y": float(np.mean(floors)) if floors else 0.0,
        # box holding every performer whole over the take (both modes): the default camera
        "bounds": _bounds(extents, float(np.mean(floors)) if floors else 0.0, up),
        "timeline": {"n": len(times), "time_s": times.tolist(), "source_frame": src_after},
        "segments": segs,
        "events": keys,
        "l": rep.get("l"),
        "metrics": rep.get("metrics"),
        "performers": performers,
        "warnings": warnings,
        "overlaps": _overlaps(rep.get("clearance")),
        "frame_budget": {"inline_floats_per_take": INLINE_FLOATS,
                         "page_floats": PAGE_FLOATS, "chunk_floats": CHUNK_FLOATS},
    }
    return data


def _overlaps(clearance: Any) -> dict[str, Any] | None:
    """The timeline's overlap marks from report.json's ``clearance``
    (method/clearance.py): per view (``after``, ``before``) and pair, the output-frame ranges
    [first, last] where the bodies overlap (``frames``), where they overlap deeper than
    ``warn_depth`` (``deep``) and where torsos overlap (``torso``), and the deepest overlap."""
    from kinesync.method.clearance import TOUCH, output_runs

    if not isinstance(clearance, dict):
        return None
    warn = float(clearance.get("after", {}).get("warn_depth_m", 0.05))
    out: dict[str, Any] = {"warn_depth_m": warn}
    for mode in ("after", "before"):
        view = clearance.get(mode)
        pairs = []
        for pair in (view or {}).get("pairs", {}).values():
            d = np.array([np.nan if x is None else x for x in pair.get("distance_m", [])],
                         dtype=float)
            dt = np.array([np.nan if x is None else x
                           for x in pair.get("torso_distance_m", [])], dtype=float)
            depth = np.nan_to_num(-d, nan=0.0)
            k, n = (view or {}).get("stride", 1), (view or {}).get("frames")

            def spans(flags: np.ndarray) -> list[list[int]]:
                return output_runs(flags, k, n)  # noqa: B023 - used at once

            pairs.append({"between": pair.get("between"),
                          "max_depth_m": pair.get("max_depth_m"),
                          "frames": spans(depth > TOUCH), "deep": spans(depth > warn),
                          "torso": spans(np.nan_to_num(-dt, nan=0.0) > TOUCH)})
        out[mode] = pairs
    return out


def load_scene_data(result_dir: Path) -> dict[str, Any]:
    """Everything the viewer page needs from a result folder, JSON-serialisable.

    Raises :class:`~kinesync.errors.InputError` naming the file for a folder that is not a
    kinesync result (no or wrong report.json) or whose BVH / mesh files were moved or deleted.
    """
    return load_view(result_dir)[0]


# ----------------------------------------------------------------------------- meshes
def mesh_payload(path: Path, fmt: str, metres_per_unit: float, offset_m, up: str,
                 yaw_deg: float = 0.0, topology: int | None = None) -> bytes:
    """One mesh file as the page's binary frame (:mod:`kinesync.viewer.meshframe`, KMF1):
    quantised positions in metres, viewer axes; faces inline unless ``topology`` is given.
    Raises FileNotFoundError / InputError."""
    from .meshframe import encode, frame_arrays

    v, c, t = frame_arrays(path, metres_per_unit, offset_m, up, yaw_deg)
    return encode(v, c, t, topology)
