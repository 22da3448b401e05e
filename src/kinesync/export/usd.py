"""USD export of a composition: one stage for the whole composed scene.

Built with Pixar's ``usd-core`` (module ``pxr``); the design is in docs/decisions/usd.md.
The stage is written from a :class:`kinesync.composition.Composition`: ``kinesync export``
reads the result folder into one (report.json, timeline.csv, the edited BVHs,
``<name>/timeline.json`` and the rewritten frames: no scene file needed, exactly what
``kinesync edit`` wrote); ``kinesync edit --usd`` passes the one it holds in memory (the
skeletons' channels as the BVH writer computes them, a 3D video's source frames under
each frame's rigid transform: nothing is read back). Lengths are metres
(``metersPerUnit = 1``), the up axis is the scene's, time code t is output frame t
(``timeCodesPerSecond`` = the output fps).

Layout::

    /World                      Xform, defaultPrim
      /<performer>              Xform, named after the performer
        /<performer>            SkelRoot (a performer with a BVH; <performer>_rig when it
                                also has a 3D video)
          /<performer>_skeleton Skeleton: the BVH's joints, rest pose = zero channels
          /<performer>_anim     SkelAnimation: joint rotations, root translation per time
        /<performer>            Mesh (a 3D video; <performer>_mesh beside a skeleton):
                                points per time, topology once or per time; or a
                                UsdVol.ParticleField3DGaussianSplat (a 3D Gaussian splat
                                performer): positions, orientations, scales, opacities
                                and SH radiance per time
        /Looks/Material         UsdPreviewSurface (+ UsdUVTexture where frames are textured)
      /Guides                   purpose = guide: one line per relation (off in renders)
      /Sound                    a scene with sound: one UsdMedia.SpatialAudio per performer
        /<performer>            (its <name>.wav, at its root frame by frame), /Music (the
                                music, non-spatial)

The prims under a performer's Xform carry its name (:func:`prim_paths`): Blender's USD
importer merges an Xform that has a single child into that child, so the child's name is
what its outliner shows (``A``, not ``Skel``/``Mesh``); a performer with a skeleton and a
3D video keeps its Xform (two children) and names them ``A_rig`` and ``A_mesh``.

customLayerData["kinesync"] holds the events as named time markers. Frames are read with
the io stack's :func:`kinesync.io.mesh.read_mesh` (triangles, per-vertex colours and UVs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import layout
from .._version import __version__
from ..composition import Composition, Performance, Skeletons
from ..errors import InputError, OutputError
from ..geometry import box
from ..io.files import OutputTarget, check_output_file, is_within, place_output, read_bytes
from ..joints import parent_indices
from ..result_folder import MeshTimeline

USD_SUFFIXES = (".usd", ".usda", ".usdc")
CHUNK_FRAMES = 120  # output frames per value-clip layer (docs/decisions/usd.md)
ROOT = "/World"
Progress = Callable[[str, int, int], None]


# ------------------------------------------------------------------------------------------
# one frame's mesh: the io stack's read_mesh, plus the diffuse texture it refers to


@dataclass(frozen=True)
class FrameMesh:
    """One frame: ``points`` (V, 3) file units; faces as ``counts`` (F,) and ``indices``
    (sum counts,) (triangles from :func:`kinesync.io.mesh.read_mesh`); ``colours`` (V, 3) in
    [0, 1], ``uv`` (V, 2) per vertex, ``texture`` the diffuse map, each None if absent."""

    points: np.ndarray
    counts: np.ndarray
    indices: np.ndarray
    colours: np.ndarray | None = None
    uv: np.ndarray | None = None
    texture: Path | None = None


_MTLLIB = re.compile(rb"(?m)^mtllib[ \t]+([^\r\n]*)")
_USEMTL = re.compile(rb"(?m)^usemtl[ \t]+([^\r\n]*)")


def _mtl_diffuse(mtl: Path, material: str | None) -> Path | None:
    """The ``map_Kd`` file of ``material`` (the first material with one if None)."""
    from ..io.files import read_bytes

    try:  # a regular file of bounded size, never a FIFO waited on
        text = read_bytes(mtl, "material", "sidecar").decode("utf-8", errors="replace")
    except InputError:
        return None
    current = None
    for line in text.splitlines():
        parts = line.strip().split()
        if not parts:
            continue
        if parts[0] == "newmtl":
            current = " ".join(parts[1:])
        elif parts[0].lower() == "map_kd" and len(parts) > 1 and (
                material is None or current == material):
            return mtl.parent / parts[-1]  # options (-s 1 1 1 ...) come before the name
    return None


def _texture(path: Path) -> Path | None:
    """The diffuse texture a frame refers to: OBJ ``mtllib``/``usemtl`` -> ``map_Kd``
    (the first material used), PLY ``comment TextureFile``."""
    if path.suffix.lower() == ".ply":
        from ..io.ply import read_ply_header

        names = read_ply_header(path).texture_files
        return path.parent / names[0] if names else None
    data = read_bytes(path)
    lib = _MTLLIB.search(data)
    if lib is None:
        return None
    use = _USEMTL.search(data)
    return _mtl_diffuse(path.parent / lib.group(1).strip().decode("utf-8", "replace"),
                        use.group(1).strip().decode("utf-8", "replace") if use else None)


def placed_frame(path: Path, shift_m: Any, yaw_deg: float, mpu: float, up: int) -> FrameMesh:
    """Source frame ``path`` placed as the mesh writer places it
    (:func:`kinesync.meshout.write_mesh_frames`): turned by ``yaw_deg`` about axis ``up``
    through the file's origin, then moved by ``shift_m`` rounded to 1e-6 file units."""
    import math

    from ..geometry import yaw_matrix
    from ..io.rigid import turn_axes, turn_pair

    m = read_frame(path)
    off = np.round(np.asarray(shift_m, dtype=np.float64)[:3] / mpu, 6)
    pts = np.array(m.points, dtype=np.float64)
    a, b = turn_axes(up)
    if yaw_deg != 0.0:
        pts[:, a], pts[:, b] = turn_pair(yaw_matrix(math.radians(yaw_deg), up), up,
                                         pts[:, a].copy(), pts[:, b].copy())
    pts += off
    return FrameMesh(pts, m.counts, m.indices, m.colours, m.uv, m.texture)


def read_frame(path: Path) -> FrameMesh:
    """One OBJ or PLY frame as whole arrays (InputError naming the file when unreadable)."""
    from ..io.mesh import read_mesh

    path = Path(path)
    if not path.is_file():
        raise InputError("frame file not found", file=path,
                         hint="the result folder is incomplete; run `kinesync edit` again")
    m = read_mesh(path)
    faces = np.ascontiguousarray(m.faces, dtype=np.int32)
    return FrameMesh(m.positions, np.full(len(faces), 3, dtype=np.int32), faces.ravel(),
                     m.colours, m.uvs, _texture(path) if m.uvs is not None else None)


# ------------------------------------------------------------------------------------------
# the composition's performers, as the stage needs them


def prim_paths(prim: str, *, bvh: bool, mesh: bool) -> dict[str, str]:
    """The paths of one performer's prims (module docstring): ``xform`` always,
    ``skel_root``, ``skeleton``, ``anim`` with a BVH, ``mesh`` (a Mesh or splats) with a
    3D video; ``prim`` the performer's prim name."""
    base = f"{ROOT}/{prim}"
    both = bvh and mesh
    out = {"xform": base}
    if bvh:
        rig = f"{base}/{prim}_rig" if both else f"{base}/{prim}"
        out.update(skel_root=rig, skeleton=f"{rig}/{prim}_skeleton", anim=f"{rig}/{prim}_anim")
    if mesh:
        out["mesh"] = f"{base}/{prim}_mesh" if both else f"{base}/{prim}"
    return out


@dataclass(frozen=True)
class _Performer:
    name: str
    prim: str                      # a valid, unique prim name
    metres_per_unit: float
    source_frames: np.ndarray      # (M,) per output frame, NaN where the take has ended
    skeleton: Skeletons | None
    mesh: MeshTimeline | None
    of: Performance                # the composition's performer (its root, its placement)
    up: int = 1                    # the scene's up axis (a source frame's turn)
    audio: Path | None = None      # its sound on the output timeline (<name>.wav)

    def frame(self, s: int) -> FrameMesh:
        """Shown frame ``s``: the rewritten file (a folder), or the source frame placed by
        its rigid transform (a composition in memory)."""
        assert self.mesh is not None and self.of.mesh is not None
        tr = self.of.mesh.transform
        if tr is None:
            return read_frame(self.mesh.file_of[s])
        shift, yaw = tr[s]
        src = self.mesh.file_of[s]
        m = placed_frame(src, shift, yaw, self.mesh.metres_per_unit, self.up)
        there = self.of.mesh.sidecars
        if m.texture is not None and there is not None:   # the result folder's copy
            try:
                copy = there / m.texture.relative_to(src.parent)
            except ValueError:
                copy = None
            if copy is not None and copy.is_file():
                m = dataclasses.replace(m, texture=copy)
        return m

    def turn(self, s: int) -> tuple[list[float], float] | None:
        """Frame ``s``'s (shift_m, yaw_deg) still to apply (None: its file is placed)."""
        tr = None if self.of.mesh is None else self.of.mesh.transform
        return None if tr is None else tr[s]


def _prim_names(names: list[str]) -> list[str]:
    from pxr import Tf

    out: list[str] = []
    for n in names:
        base = Tf.MakeValidIdentifier(n) if n else "performer"
        name, k = base, 1
        while name in out or name in ("Guides", "Sound"):
            k += 1
            name = f"{base}_{k}"
        out.append(name)
    return out


def _performers(comp: Composition) -> tuple[list[_Performer], Path | None]:
    """The composition's performers as the stage needs them, and the music as played
    (``music.wav``) when the scene has one and it was written."""
    prims = _prim_names(comp.names)
    up = "xyz".index(comp.up.lower()) if comp.up.lower() in ("x", "y", "z") else 1
    perf = []
    for p, prim in zip(comp.performers, prims, strict=True):
        tl = None if p.mesh is None else p.mesh.timeline
        if tl is not None and not comp.in_memory and not tl.path.exists():
            raise InputError("file of the result not found", file=tl.path,
                             hint="the result folder is incomplete; run `kinesync edit` again")
        perf.append(_Performer(p.name, prim, p.metres_per_unit, p.frames["after"],
                               p.skeleton, tl, p, up, p.audio))
    files = None if comp.sound is None else comp.sound.files
    return perf, None if files is None else files.music


# ------------------------------------------------------------------------------------------
# the stage


def _f3(a: np.ndarray):  # returns a pxr Vt array
    from pxr import Vt

    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32))


def _extent(p: np.ndarray):
    return _f3(np.stack(box(p)) if len(p) else np.zeros((2, 3)))


def _skeleton(stage, path: str, perf: _Performer, frames: np.ndarray) -> None:
    """SkelRoot + Skeleton (joints, rest pose) + SkelAnimation of the edited skeleton (the
    composition's :class:`~kinesync.composition.SkeletonView` ``after``: its hierarchy and
    MOTION rows); row j is shown at output frame ``frames[j]``."""
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt
    from scipy.spatial.transform import Rotation

    from ..io.bvh import channel_layout

    assert perf.skeleton is not None
    view = perf.skeleton.after
    take = view.rig
    layout = channel_layout(take)
    raw = view.channels
    n_rows = int(raw.shape[0])
    mpu = perf.metres_per_unit
    nodes = [nd for nd in take.bvh.nodes if not nd.is_end_site()]
    if n_rows != len(frames):
        raise InputError(f"the edited BVH has {n_rows} frames, timeline.csv shows "
                         f"{perf.name} in {len(frames)}", file=take.path,
                         hint="the result folder is inconsistent; run `kinesync edit` again")
    tokens: list[str] = []
    from pxr import Tf

    index = {id(nd): i for i, nd in enumerate(nodes)}
    used: set[str] = set()
    for nd in nodes:
        base = Tf.MakeValidIdentifier(nd.name)
        name, k = base, 1
        parent = "" if nd.parent is None else tokens[index[id(nd.parent)]] + "/"
        while parent + name in used:
            k += 1
            name = f"{base}_{k}"
        tokens.append(parent + name)
        used.add(parent + name)
    offsets = np.array([nd.offset for nd in nodes], dtype=np.float64) * mpu
    parents = parent_indices(nodes)
    world_rest = offsets.copy()
    for j, pj in enumerate(parents):
        if pj >= 0:
            world_rest[j] += world_rest[pj]

    def mat(t: np.ndarray) -> Any:
        m = Gf.Matrix4d(1.0)
        m.SetTranslateOnly(Gf.Vec3d(*map(float, t)))
        return m

    root = UsdSkel.Root.Define(stage, path)
    skel = UsdSkel.Skeleton.Define(stage, f"{path}/{perf.prim}_skeleton")
    anim = UsdSkel.Animation.Define(stage, f"{path}/{perf.prim}_anim")
    jt = Vt.TokenArray(tokens)
    skel.CreateJointsAttr(jt)
    skel.CreateJointNamesAttr(Vt.TokenArray([nd.name for nd in nodes]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([mat(o) for o in offsets]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([mat(o) for o in world_rest]))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    anim.CreateJointsAttr(jt)
    anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((len(nodes), 3), np.float16)))
    # local rotations of every joint and frame, quaternions (x, y, z, w) -> USD (i, j, k, r)
    quats = np.empty((n_rows, len(nodes), 4))
    for j, (order, cols) in enumerate(zip(layout.orders, layout.rot_cols, strict=True)):
        quats[:, j] = Rotation.from_euler(order.upper(), raw[:, list(cols)],
                                          degrees=True).as_quat()
    trans = np.broadcast_to(offsets, (n_rows, len(nodes), 3)).copy()
    # the root is where its position channels put it (pybvh's and our writer's reading: a
    # root OFFSET is not added), which is what <name>_root.csv holds
    trans[:, 0] = raw[:, list(layout.root_pos_cols)] * mpu
    t_attr = anim.CreateTranslationsAttr().GetPath()
    r_attr = anim.CreateRotationsAttr().GetPath()
    layer = stage.GetRootLayer()
    q32 = quats.astype(np.float32)
    with Sdf.ChangeBlock():
        for j, tc in enumerate(frames.tolist()):
            layer.SetTimeSample(t_attr, tc, _f3(trans[j]))
            layer.SetTimeSample(r_attr, tc, Vt.QuatfArray.FromNumpy(q32[j]))
    # the world extent covers the whole motion (points of the joints' rest offsets + path)
    posed = view.posed
    lo, hi = box(posed)
    UsdGeom.Boundable(root.GetPrim()).CreateExtentAttr(_f3(np.stack([lo, hi])))


def _material(stage, path: str, textured: bool, coloured: bool):
    from pxr import Sdf, UsdShade

    mat = UsdShade.Material.Define(stage, path)
    surf = UsdShade.Shader.Define(stage, f"{path}/PreviewSurface")
    surf.CreateIdAttr("UsdPreviewSurface")
    surf.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.8)
    mat.CreateSurfaceOutput().ConnectToSource(surf.ConnectableAPI(), "surface")
    tex = None
    if textured:
        st = UsdShade.Shader.Define(stage, f"{path}/stReader")
        st.CreateIdAttr("UsdPrimvarReader_float2")
        st.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        st.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        tex = UsdShade.Shader.Define(stage, f"{path}/Texture")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            st.ConnectableAPI(), "result")
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("repeat")
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("repeat")
        tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        surf.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
            tex.ConnectableAPI(), "rgb")
    elif coloured:
        rd = UsdShade.Shader.Define(stage, f"{path}/ColourReader")
        rd.CreateIdAttr("UsdPrimvarReader_float3")
        rd.CreateInput("varname", Sdf.ValueTypeNames.String).Set("displayColor")
        rd.CreateOutput("result", Sdf.ValueTypeNames.Float3)
        surf.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
            rd.ConnectableAPI(), "result")
    return mat, tex


class _Prefetch:
    """Frames read ahead on threads (the io stack's numba kernels release the GIL), handed
    out in ``order``; the last one is kept (a run can span two clip layers)."""

    def __init__(self, order: list[int], read: Callable[[int], FrameMesh]) -> None:
        import concurrent.futures as cf

        self._workers = max(1, min(4, os.cpu_count() or 1))
        self._pool = cf.ThreadPoolExecutor(self._workers, thread_name_prefix="usd-read")
        self._read = read
        self._todo = list(order)
        self._next = 0
        self._pending: dict[int, Any] = {}
        self._last: tuple[int, FrameMesh] | None = None

    def _fill(self) -> None:
        while self._next < len(self._todo) and len(self._pending) < 2 * self._workers:
            f = self._todo[self._next]
            self._next += 1
            self._pending[f] = self._pool.submit(self._read, f)

    def get(self, f: int) -> FrameMesh:
        if self._last is not None and self._last[0] == f:
            return self._last[1]
        self._fill()
        fut = self._pending.pop(f, None)
        if fut is None:  # not in order: read it here
            m = self._read(f)
        else:
            m = fut.result()
        self._last = (f, m)
        self._fill()
        return m

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _runs(shown: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last output frame of each run of equal shown frames (shown >= 0)."""
    j = np.flatnonzero(shown >= 0)
    if j.size == 0:
        return j, j
    brk = np.flatnonzero((np.diff(j) != 1) | (np.diff(shown[j]) != 0))
    return j[np.r_[0, brk + 1]], j[np.r_[brk, j.size - 1]]


def _asset(target: Path, file: Path) -> str:
    """Asset path of ``file`` as the stage at ``target`` refers to it (relative if it can)."""
    try:
        rel = os.path.relpath(file.resolve(), target.resolve().parent)
    except ValueError:
        return file.resolve().as_posix()
    return "./" + Path(rel).as_posix()


def _mesh(stage, path: str, perf: _Performer, n_out: int, target: Path, clips_dir: Path,
          clips_name: str, chunk: int, progress: Progress,
          clips: dict[str, Any]) -> list[Path]:
    """The 3D video as one Mesh; returns the clip layers written (empty without clips) and
    puts their metadata into ``clips``."""
    assert perf.mesh is not None
    tl_path = perf.mesh.path
    files = perf.mesh.file_of
    shown = perf.mesh.after
    mpu = perf.mesh.metres_per_unit
    missing = sorted(set(shown[shown >= 0].tolist()) - set(files))
    if missing:
        raise InputError(f"output shows source frame {missing[0]} but it lists no file for it",
                         file=tl_path)
    firsts, lasts = _runs(shown)
    needed = sorted(set(shown[firsts].tolist()))
    for f in needed:  # fail before writing anything
        if not files[f].is_file():
            raise InputError("frame file not found", file=files[f],
                             hint="the result folder is incomplete; run `kinesync edit` again")
    order = [int(shown[a]) for a in firsts]  # output order; each source frame once
    if not order:
        raise InputError(f"{perf.name}'s timeline.json shows no frame at any output instant",
                         file=tl_path, where="output",
                         hint="the result folder is damaged; run `kinesync edit` again")
    reader = _Prefetch(order, perf.frame)

    def frame(f: int) -> FrameMesh:
        m = reader.get(f)
        if (m.colours is None) != (first.colours is None) or (m.uv is None) != (
                first.uv is None):
            raise InputError(
                f"its vertex colours / texture coordinates differ from those of "
                f"{files[order[0]].name} (one has them, the other not)", file=files[f],
                hint="every frame of a sequence must carry the same attributes")
        return m

    # one pass: the first frame decides what the stage carries (later frames must match);
    # topology is time-sampled where it changes and made a single value at the end when it
    # never did
    try:
        first = reader.get(order[0])
        return _mesh_write(stage, path, perf, n_out, target, clips_dir, clips_name, chunk,
                           progress, clips, shown, firsts, lasts, mpu, first, frame)
    finally:
        reader.close()


def _chunk_layers(stage, attr_paths: dict[str, Any], n_out: int, chunk: int,
                  clips_dir: Path, prim: str,
                  write: Callable[[Any, int, int], None]) -> list[tuple[int, Path]]:
    """Write a prim's time samples: ``write(layer, c0, c1)`` sets those of output frames
    c0..c1-1 into ``layer``. Longer than ``chunk`` frames (``chunk`` > 0), one value-clip
    layer a chunk (``clips_dir/<prim>_NNNN.usdc``, holding overs of ``attr_paths``),
    returned with its first output frame; a chunk with no sample (the performer not shown
    then) gets no layer, so that the clip before it (or after it, at the start) holds its
    value there as one layer would. Without clips the stage's root layer (none returned)."""
    from pxr import Sdf

    root_layer = stage.GetRootLayer()
    if not (chunk > 0 and n_out > chunk):
        with Sdf.ChangeBlock():
            write(root_layer, 0, n_out)
        return []
    layers: list[tuple[int, Path]] = []
    for ci, c0 in enumerate(range(0, n_out, chunk)):
        layer = Sdf.Layer.CreateAnonymous(".usdc")
        for ap in attr_paths.values():
            prim_spec = (layer.GetPrimAtPath(ap.GetPrimPath())
                         or Sdf.CreatePrimInLayer(layer, ap.GetPrimPath()))
            prim_spec.specifier = Sdf.SpecifierOver
            Sdf.AttributeSpec(prim_spec, ap.name, root_layer.GetAttributeAtPath(ap).typeName)
        with Sdf.ChangeBlock():
            write(layer, c0, min(n_out, c0 + chunk))
        if not any(layer.GetNumTimeSamplesForPath(ap) for ap in attr_paths.values()):
            continue
        clip_file = clips_dir / f"{prim}_{ci:04d}.usdc"
        layer.Export(str(clip_file))
        layers.append((c0, clip_file))
    return layers


def _clip_metadata(prim_path: Any, layers: list[tuple[int, Path]], n_out: int,
                   clips_dir: Path, clips_name: str, prim: str,
                   clips: dict[str, Any]) -> list[Path]:
    """The value-clip metadata of a prim written in ``layers`` (:func:`_chunk_layers`: each
    active from its first output frame) into ``clips``, and its manifest beside them; the
    files written (the layers and the manifest; none without layers)."""
    if not layers:
        return []
    from pxr import Sdf, Usd, Vt

    files = [q for _, q in layers]
    opened = [Sdf.Layer.FindOrOpen(str(q)) for q in files]
    manifest = Usd.ClipsAPI.GenerateClipManifestFromLayers(opened, prim_path)
    man_file = clips_dir / f"{prim}_manifest.usda"
    manifest.Export(str(man_file))
    rel = f"./{clips_name}/"
    clips[str(prim_path)] = {"default": {
        "assetPaths": Sdf.AssetPathArray([rel + q.name for q in files]),
        "primPath": str(prim_path),
        "active": Vt.Vec2dArray([(float(c0), float(i)) for i, (c0, _) in enumerate(layers)]),
        "times": Vt.Vec2dArray([(0.0, 0.0), (float(n_out - 1), float(n_out - 1))]),
        "manifestAssetPath": Sdf.AssetPath(rel + man_file.name),
    }}
    return [*files, man_file]


def _mesh_write(stage, path: str, perf: _Performer, n_out: int, target: Path,
                clips_dir: Path, clips_name: str, chunk: int, progress: Progress,
                clips: dict[str, Any], shown: np.ndarray, firsts: np.ndarray,
                lasts: np.ndarray, mpu: float, first: FrameMesh,
                frame: Callable[[int], FrameMesh]) -> list[Path]:
    from pxr import Sdf, UsdGeom, UsdShade, Vt

    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    pv = UsdGeom.PrimvarsAPI(mesh)
    coloured = first.colours is not None
    has_uv = first.uv is not None
    textured = has_uv and first.texture is not None
    points_attr = mesh.CreatePointsAttr()
    extent_attr = mesh.CreateExtentAttr()
    counts_attr = mesh.CreateFaceVertexCountsAttr()
    idx_attr = mesh.CreateFaceVertexIndicesAttr()
    col = pv.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray,
                           UsdGeom.Tokens.vertex) if coloured else None
    st = pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                          UsdGeom.Tokens.vertex) if has_uv else None
    tex = None
    if coloured or textured:
        mat, tex = _material(stage, path.rsplit("/", 1)[0] + "/Looks/Material", textured,
                             coloured)
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(mat)
    # time samples: each run of one shown frame gets its first and last output frame (so
    # linear interpolation never blends two frames inside a run); topology where it changes
    times = np.stack([firsts, lasts], axis=1)
    root_layer = stage.GetRootLayer()
    attr_paths = {"points": points_attr.GetPath(), "extent": extent_attr.GetPath(),
                  "counts": counts_attr.GetPath(), "indices": idx_attr.GetPath()}
    if col is not None:
        attr_paths["colours"] = col.GetAttr().GetPath()
    if st is not None:
        attr_paths["st"] = st.GetAttr().GetPath()
    topo_names = ["counts", "indices"]
    tex_path = (tex.CreateInput("file", Sdf.ValueTypeNames.Asset).GetAttr().GetPath()
                if tex is not None else None)
    topologies: set[bytes] = set()
    prev_texture: list[Path | None] = [None]

    def write(layer, c0: int, c1: int) -> None:
        prev_topology: bytes | None = None
        for row, (a, b) in enumerate(times.tolist()):
            lo, hi = max(a, c0), min(b, c1 - 1)
            if lo > hi:
                continue
            f = int(shown[a])
            progress(f"meshes of {perf.name}", row, len(times))
            m = frame(f)
            pts = _f3(m.points * mpu)
            ext = _extent(m.points * mpu)
            colours = _f3(m.colours) if m.colours is not None and col is not None else None
            uv = (Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(m.uv, dtype=np.float32))
                  if st is not None else None)
            for tc in sorted({lo, hi}):
                layer.SetTimeSample(attr_paths["points"], tc, pts)
                layer.SetTimeSample(attr_paths["extent"], tc, ext)
                if colours is not None:
                    layer.SetTimeSample(attr_paths["colours"], tc, colours)
                if uv is not None:
                    layer.SetTimeSample(attr_paths["st"], tc, uv)
            key = hashlib.blake2b(m.counts.tobytes() + m.indices.tobytes()).digest()
            topologies.add(key)
            if key != prev_topology:  # each layer starts with its topology
                layer.SetTimeSample(attr_paths["counts"], lo, Vt.IntArray.FromNumpy(m.counts))
                layer.SetTimeSample(attr_paths["indices"], lo,
                                    Vt.IntArray.FromNumpy(m.indices))
                prev_topology = key
            if tex_path is not None and m.texture is not None and m.texture != prev_texture[0]:
                root_layer.SetTimeSample(tex_path, lo, Sdf.AssetPath(_asset(target, m.texture)))
                prev_texture[0] = m.texture

    layers = _chunk_layers(stage, attr_paths, n_out, chunk, clips_dir, perf.prim, write)
    if len(topologies) == 1:  # it repeats: one value instead of time samples
        for lay in [Sdf.Layer.FindOrOpen(str(q)) for _, q in layers] or [root_layer]:
            for k in topo_names:
                spec = lay.GetAttributeAtPath(attr_paths[k])
                if layers:
                    spec.owner.RemoveProperty(spec)
                else:
                    spec.ClearInfo("timeSamples")
            if layers:
                lay.Save()
        counts_attr.Set(Vt.IntArray.FromNumpy(first.counts))
        idx_attr.Set(Vt.IntArray.FromNumpy(first.indices))
    # the clip layers hold only time samples; the manifest declares what they hold
    return _clip_metadata(mesh.GetPath(), layers, n_out, clips_dir, clips_name, perf.prim,
                          clips)


def _splat_values(path: Path, mpu: float, turn: tuple[list[float], float] | None = None,
                  up: int = 1) -> dict[str, Any]:
    """One rewritten splat frame as the schema's values: positions (metres), unit
    orientations, linear scales (exp of the stored log), opacities (sigmoid of the stored
    logit), and the (d+1)^2 SH coefficients a splat, RGB each, in the 3DGS basis. ``turn``
    (shift_m, yaw_deg): ``path`` is a source frame, placed as the splat writer places it
    (positions turned and moved, orientations and SH coefficients turned)."""
    from pxr import Vt

    from ..io.ply import read_ply_columns, read_ply_header
    from ..io.splat import ROT, sh_degree, sigmoid, turn_splat_columns

    v = read_ply_header(path).element("vertex")
    assert v is not None
    names = [p.name for p in v.properties]
    degree = sh_degree(names) or 0
    per = (degree + 1) ** 2 - 1
    rest = [f"f_rest_{c * per + k}" for k in range(per) for c in range(3)]
    want = ("x", "y", "z", "scale_0", "scale_1", "scale_2", "opacity", *ROT,
            "f_dc_0", "f_dc_1", "f_dc_2", *rest)
    a = read_ply_columns(path, want)
    if turn is not None:
        a = _turned_splats(a, want, names, turn, mpu, up, turn_splat_columns)
    n = len(a)
    norm = np.linalg.norm(a[:, 7:11], axis=1, keepdims=True)
    if not np.isfinite(a[:, :11]).all() or (n and norm.min() <= 1e-30):
        bad = int(np.flatnonzero(~np.isfinite(a[:, :11]).all(axis=1) | (norm[:, 0] <= 1e-30))[0])
        raise InputError(f"splat {bad} has a position, scale, opacity or rotation that is not "
                         "finite, or a zero rotation; not written into the stage", file=path,
                         hint="the result folder was changed after the edit: run "
                              "'kinesync edit' again")
    q = a[:, 7:11] / norm
    sh = a[:, 11:].reshape(n * (per + 1), 3)
    pos = a[:, :3] * mpu
    return {
        "positions": _f3(pos),
        "extent": _extent(pos),
        "orientations": Vt.QuatfArray.FromNumpy(
            np.ascontiguousarray(q[:, [1, 2, 3, 0]], dtype=np.float32)),   # i j k, real
        "scales": _f3(np.exp(a[:, 3:6]) * mpu),
        "opacities": Vt.FloatArray.FromNumpy(np.ascontiguousarray(sigmoid(a[:, 6]),
                                                                  dtype=np.float32)),
        "sh": _f3(sh),
        "degree": degree,
    }


def _turned_splats(a: np.ndarray, names: tuple[str, ...], props: list[str],
                   turn: tuple[list[float], float], mpu: float, up: int,
                   turn_columns: Callable[..., dict[str, np.ndarray]]) -> np.ndarray:
    """Columns ``a`` (n, len(names)) of a source splat frame under its rigid transform;
    ``props`` the frame's vertex property names in file order (its SH degree)."""
    import math

    from ..geometry import yaw_matrix
    from ..io.rigid import turn_axes, turn_pair

    shift, yaw_deg = turn
    out = np.array(a, dtype=np.float64)
    col = {n: i for i, n in enumerate(names)}
    r = yaw_matrix(math.radians(yaw_deg), up)
    ax, bx = turn_axes(up)
    xyz = out[:, :3]
    if yaw_deg != 0.0:
        xyz[:, ax], xyz[:, bx] = turn_pair(r, up, xyz[:, ax].copy(), xyz[:, bx].copy())
        for n, v in turn_columns(lambda k: a[:, col[k]].astype(np.float32), props, r).items():
            if n in col:
                out[:, col[n]] = v
    xyz += np.round(np.asarray(shift, dtype=np.float64)[:3] / mpu, 6)
    return out


def _splats(stage, path: str, perf: _Performer, n_out: int, clips_dir: Path,
            clips_name: str, chunk: int, progress: Progress,
            clips: dict[str, Any]) -> list[Path]:
    """A 3D Gaussian splat performer as one ``UsdVol.ParticleField3DGaussianSplat``, time
    sampled at the first and last output frame of each run of one shown frame, in value
    clips of ``chunk`` output frames as the Mesh (:func:`_chunk_layers`); returns the clip
    layers and manifest written (none for one layer)."""
    from pxr import Sdf, UsdVol

    assert perf.mesh is not None
    shown, files, mpu = perf.mesh.after, perf.mesh.file_of, perf.mesh.metres_per_unit
    firsts, lasts = _runs(shown)
    for f in sorted(set(shown[firsts].tolist())):
        if f not in files or not files[f].is_file():
            raise InputError(f"output shows source frame {f} but its file is missing",
                             file=perf.mesh.path,
                             hint="the result folder is incomplete; run `kinesync edit` again")
    field = UsdVol.ParticleField3DGaussianSplat.Define(stage, path)
    attrs = {"positions": field.CreatePositionsAttr(), "extent": field.CreateExtentAttr(),
             "orientations": field.CreateOrientationsAttr(), "scales": field.CreateScalesAttr(),
             "opacities": field.CreateOpacitiesAttr(),
             "sh": field.CreateRadianceSphericalHarmonicsCoefficientsAttr()}
    attr_paths = {k: a.GetPath() for k, a in attrs.items()}
    first = (_splat_values(files[int(shown[firsts[0]])], mpu, perf.turn(int(shown[firsts[0]])),
                           perf.up) if len(firsts) else None)
    degree = None if first is None else first["degree"]
    if degree is not None:
        field.CreateRadianceSphericalHarmonicsDegreeAttr().Set(degree)
    last: dict[str, Any] = {"frame": int(shown[firsts[0]]) if first else None, "values": first}

    def values(f: int) -> dict[str, Any]:
        """Frame ``f``'s values (the last one kept: a run that crosses a chunk boundary is
        read once)."""
        if last["frame"] != f:
            vals = _splat_values(files[f], mpu, perf.turn(f), perf.up)
            if vals["degree"] != degree:
                raise InputError(f"its SH degree {vals['degree']} differs from the first "
                                 f"frame's ({degree})", file=files[f],
                                 hint="every frame of a splat sequence must have one SH degree")
            last.update(frame=f, values=vals)
        return last["values"]

    def write(layer: Sdf.Layer, c0: int, c1: int) -> None:
        for row, (a, b) in enumerate(zip(firsts.tolist(), lasts.tolist(), strict=True)):
            lo, hi = max(a, c0), min(b, c1 - 1)
            if lo > hi:
                continue
            progress(f"splats of {perf.name}", row, len(firsts))
            vals = values(int(shown[a]))
            for tc in sorted({lo, hi}):
                for k, ap in attr_paths.items():
                    layer.SetTimeSample(ap, float(tc), vals[k])

    layers = _chunk_layers(stage, attr_paths, n_out, chunk, clips_dir, perf.prim, write)
    return _clip_metadata(field.GetPath(), layers, n_out, clips_dir, clips_name, perf.prim,
                          clips)


def _set_clips(layer_path: Path, clips: dict[str, dict[str, Any]]) -> None:
    """Author the value-clip metadata on the saved root layer (with no stage open, so
    nothing tries to open the clips before they are renamed into place)."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(layer_path))
    for prim_path, info in clips.items():
        layer.GetPrimAtPath(prim_path).SetInfo("clips", info)
    layer.Save()


def _guides(stage, rep: Mapping[str, Any], prims: dict[str, str], fps: float) -> None:
    """One line per relation at its event: from the first performer's root to where the
    relation asks the second to be (purpose = guide: hidden in renders)."""
    from pxr import UsdGeom, Vt

    kfs = [k for k in rep.get("events", []) if k.get("relations")]
    if not kfs:
        return
    scope = UsdGeom.Scope.Define(stage, f"{ROOT}/Guides")
    scope.CreatePurposeAttr(UsdGeom.Tokens.guide)
    up = "xyz".index(str(rep["up"]).lower())
    for k in kfs:
        for i, r in enumerate(k["relations"]):
            a, b = (str(x) for x in r["between"])
            roots = k["performers"]
            if a not in roots or b not in prims:
                continue
            p0 = np.asarray(roots[a]["root"], dtype=float)
            off = np.asarray(r["offset"], dtype=float)
            off[up] = 0.0  # the vertical component of a relation is ignored
            name = f"event_{int(k['index'])}_{prims[a]}_{prims[b]}" + (f"_{i}" if i else "")
            curve = UsdGeom.BasisCurves.Define(stage, f"{ROOT}/Guides/{name}")
            curve.CreateTypeAttr(UsdGeom.Tokens.linear)
            curve.CreateCurveVertexCountsAttr(Vt.IntArray([2]))
            pts = np.stack([p0, p0 + off])
            curve.CreatePointsAttr(_f3(pts))
            curve.CreateExtentAttr(_extent(pts))
            curve.CreatePurposeAttr(UsdGeom.Tokens.guide)
            prim = curve.GetPrim()
            prim.SetCustomDataByKey("kinesync:event", int(k["index"]))
            prim.SetCustomDataByKey("kinesync:timeCode", float(k["time_s"]) * fps)
            prim.SetCustomDataByKey("kinesync:between", Vt.StringArray([a, b]))
            prim.SetCustomDataByKey("kinesync:offset_m", Vt.DoubleArray(
                [float(x) for x in r["offset"]]))


SOUND = f"{ROOT}/Sound"


def _sounds(stage, perf: list[_Performer], music: Path | None, target: Path) -> None:
    """``/World/Sound``: one ``UsdMedia.SpatialAudio`` per performer with a sound (its
    ``<name>.wav``, on the output timeline from time code 0) at its root, frame by frame
    (the root CSV's positions as time samples of its translate), and the music, heard
    everywhere (``nonSpatial``). Their levels are the mix's (``gain`` 1): together they
    are ``scene.wav``. Beside the performers, not under them, so a DCC that merges an Xform
    with its only child still names each performer as before."""
    from pxr import Gf, Sdf, UsdGeom, UsdMedia

    heard = [p for p in perf if p.audio is not None]
    if not heard and music is None:
        return
    UsdGeom.Scope.Define(stage, SOUND)

    def audio(path: str, file: Path, spatial: bool):
        a = UsdMedia.SpatialAudio.Define(stage, path)
        a.CreateFilePathAttr(Sdf.AssetPath(_asset(target, file)))
        a.CreateAuralModeAttr(UsdMedia.Tokens.spatial if spatial else UsdMedia.Tokens.nonSpatial)
        a.CreatePlaybackModeAttr(UsdMedia.Tokens.onceFromStart)
        a.CreateStartTimeAttr(Sdf.TimeCode(0.0))
        a.CreateMediaOffsetAttr(0.0)
        a.CreateGainAttr(1.0)
        return a

    for p in heard:
        assert p.audio is not None
        a = audio(f"{SOUND}/{p.prim}", p.audio, True)
        a.GetPrim().SetCustomDataByKey("kinesync:name", p.name)
        root = p.of.roots["after"]
        if root is not None:
            op = a.AddTranslateOp()
            ok = np.flatnonzero(np.isfinite(root).all(axis=1))
            for j in ok:
                op.Set(Gf.Vec3d(*map(float, root[j])), float(j))
    if music is not None:
        audio(f"{SOUND}/Music", music, False)


def _check_target(out: Path, force: bool, in_new_folder: bool = False,
                  inputs: tuple[Path, ...] = ()) -> OutputTarget | None:
    if out.suffix.lower() not in USD_SUFFIXES:
        raise InputError(f"'{out.name}' is not a USD file name", where="--usd",
                         hint="end it in .usdc (binary), .usda (text) or .usd")
    if in_new_folder:  # inside the result folder about to be written
        return None
    if out.is_dir():
        raise OutputError(f"{out} is a folder; --usd takes a file name such as scene.usdc")
    target = check_output_file(out, force=force, inputs=inputs, where="--usd")
    clips = clips_folder(target.path)
    if clips.exists() or clips.is_symlink():
        if not force:
            raise OutputError(f"{clips} (the value clips of a stage named {out.stem}) already "
                              "exists; pass --force to replace it")
        if not is_clips_folder(clips):
            raise OutputError(f"{clips} is not a folder of value clips kinesync wrote; --force "
                              "replaces only those: remove it yourself, or name another stage")
        for src in inputs:
            if is_within(clips, src):
                raise OutputError(f"{clips} is inside the input {src}; name another stage")
    return target


#: Marks a ``<stem>_<ext>_clips/`` folder as written by :func:`export_usd` (``--force`` replaces
#: only such a folder, and only when it holds nothing but the clip layers it wrote).
CLIPS_MARKER = ".kinesync-clips"
_CLIP_FILE = re.compile(r"[A-Za-z0-9_]+_(?:\d{4}\.usdc|manifest\.usda)")


def is_clips_folder(folder: Path) -> bool:
    """Whether ``folder`` is a value-clip folder kinesync wrote: a real folder (not a link)
    holding its :data:`CLIPS_MARKER` and only regular files named as its clip layers."""
    if folder.is_symlink() or not folder.is_dir():
        return False
    names = set()
    for entry in os.scandir(folder):
        if not entry.is_file(follow_symlinks=False):
            return False
        names.add(entry.name)
    return CLIPS_MARKER in names and all(
        n == CLIPS_MARKER or _CLIP_FILE.fullmatch(n) for n in names)


def clips_folder(out: Path) -> Path:
    """Where the value-clip layers of the stage ``out`` go: ``<stem>_<ext>_clips/`` beside
    it (``scene_usdc_clips/``: the suffix is part of the name, so two stages of one stem,
    ``s.usdc`` and ``s.usda``, never share their clips)."""
    return out.with_name(f"{out.stem}_{out.suffix.lstrip('.')}_clips")


def check_target(out: str | Path, force: bool = False, *, in_new_folder: bool = False
                 ) -> None:
    """Refuse a USD target that cannot be written, before any work is done;
    ``in_new_folder``: the stage goes into the result folder about to be written (only
    its name is checked now)."""
    _check_target(Path(out), force, in_new_folder)


def export_usd(composition: Composition | str | Path, out: str | Path, *, force: bool = False,
               chunk_frames: int = CHUNK_FRAMES, progress: Progress | None = None) -> Path:
    """Write the stage of ``composition`` to ``out`` (.usdc, .usda, .usd): a
    :class:`~kinesync.composition.Composition` (in memory, or a folder read), or a result
    folder's path (read with :meth:`Composition.read`). A composition only in memory (no
    folder written for it) has no sound files: its stage has no ``/World/Sound``.

    Mesh performers longer than ``chunk_frames`` output frames are written as one value-clip
    layer per chunk in :func:`clips_folder` beside ``out`` (0: never). Everything is written
    to temporary names beside the target and renamed at the end: no partial file is left.
    """
    from pxr import Tf, Usd, UsdGeom

    out = Path(out)
    if not (isinstance(chunk_frames, int) and chunk_frames >= 0):
        raise InputError(f"must be a whole number >= 0, got {chunk_frames!r}",
                         where="--chunk-frames", hint="0 writes one layer")
    # the stage may go into the result folder itself (``edit --usd result/scene.usdc``); an
    # existing file there is replaced only with --force, as anywhere
    target = _check_target(out, force)
    assert target is not None
    out = target.path
    tick = progress or (lambda _w, _i, _n: None)
    comp = (composition if isinstance(composition, Composition)
            else Composition.read(composition))
    folder, rep, n_out = comp.path, comp.report, len(comp.times)
    perf, music = _performers(comp)
    for p in perf:  # the stage may sit in the result folder, never among a take's frames
        if p.mesh is None:   # (the rewritten ones, or the input frames they were made from)
            continue
        for frames in (p.mesh.dir, *(Path(q).parent for q in p.mesh.sources[:1])):
            if is_within(out, frames) or is_within(clips_folder(out), frames):
                raise OutputError(f"{out} is inside the frames of performer '{p.name}' "
                                  f"({frames}); name a stage outside them")
    fps = float(rep["output_fps"])
    up = str(rep["up"]).lower()
    if up not in ("y", "z"):
        raise InputError(f"up axis '{up}' cannot be written to USD (Y or Z)",
                         file=folder / layout.REPORT, where="up")
    clips_final = clips_folder(out)
    # the stage and its clips are written in a new private folder beside the target (made
    # exclusively: nothing placed there beforehand is written through), under their final
    # names (clip layers are referred to as ./<stem>_<ext>_clips/...), and moved out at the end
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".tmp",
                                        dir=out.parent if str(out.parent) else "."))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write ({exc.strerror or exc})") from exc
    tmp = staging / out.name
    clips_tmp = staging / clips_final.name
    try:
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up == "y" else UsdGeom.Tokens.z)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(float(max(n_out - 1, 0)))
        world = UsdGeom.Xform.Define(stage, ROOT)
        stage.SetDefaultPrim(world.GetPrim())
        clips_tmp.mkdir()
        (clips_tmp / CLIPS_MARKER).write_bytes(b"value clips written by kinesync export\n")
        written: list[Path] = []
        clips: dict[str, Any] = {}
        prims = {p.name: p.prim for p in perf}
        for p in perf:
            base = f"{ROOT}/{p.prim}"
            xf = UsdGeom.Xform.Define(stage, base)
            xf.GetPrim().SetCustomDataByKey("kinesync:name", p.name)
            ok = np.flatnonzero(np.isfinite(p.source_frames))
            paths = prim_paths(p.prim, bvh=p.skeleton is not None, mesh=p.mesh is not None)
            if p.skeleton is not None:
                _skeleton(stage, paths["skel_root"], p, ok.astype(float))
            if p.mesh is not None and p.mesh.is_splat():
                written += _splats(stage, paths["mesh"], p, n_out, clips_tmp,
                                   clips_final.name, chunk_frames, tick, clips)
            elif p.mesh is not None:
                written += _mesh(stage, paths["mesh"], p, n_out, out, clips_tmp,
                                 clips_final.name, chunk_frames, tick, clips)
            if ok.size and (ok[0] > 0 or ok[-1] < n_out - 1):  # shown only while it plays
                vis = xf.CreateVisibilityAttr()
                if ok[0] > 0:
                    vis.Set(UsdGeom.Tokens.invisible, 0.0)
                vis.Set(UsdGeom.Tokens.inherited, float(ok[0]))
                if ok[-1] < n_out - 1:
                    vis.Set(UsdGeom.Tokens.invisible, float(ok[-1] + 1))
        _guides(stage, rep, prims, fps)
        _sounds(stage, perf, music, out)
        markers = {f"event_{int(k['index'])}": float(k["time_s"]) * fps
                   for k in rep.get("events", [])}
        stage.GetRootLayer().customLayerData = {"kinesync": {
            "version": __version__,
            "result": str(folder.resolve()),
            "timeMarkers": markers,
            "events": {f"event_{int(k['index'])}": {
                "title": str(k.get("title") or ""),
                "timeCode": float(k["time_s"]) * fps, "time_s": float(k["time_s"]),
                "sourceFrames": {prims.get(n, n): int(v["frame"])
                                 for n, v in k.get("performers", {}).items()}}
                for k in rep.get("events", [])},
            "performers": {p.prim: p.name for p in perf},
        }}
        stage.GetRootLayer().comment = "composed by kinesync (kinesync export)"
        stage.GetRootLayer().Save()
        del stage
        if clips:
            _set_clips(tmp, clips)
        if clips_final.exists() or clips_final.is_symlink():
            # the previous stage's clips (allowed by --force): only a folder kinesync wrote
            if not is_clips_folder(clips_final):
                raise OutputError(f"{clips_final} is not a folder of value clips kinesync "
                                  "wrote; not replaced")
            os.replace(clips_final, staging / "old_clips")
        if written:
            os.replace(clips_tmp, clips_final)
        place_output(tmp, target)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write ({exc.strerror or exc})") from exc
    except Tf.ErrorException as exc:
        raise OutputError(f"{out}: USD could not write the stage ({exc})") from exc
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # our own new folder: what is left in it
    return out
