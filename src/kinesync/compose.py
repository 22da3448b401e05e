"""Scene -> Result: runs the method's steps in order (spec pipeline §2.2.2), nothing else.

1. takes are loaded and placed (``take``), optionally turned to fit the relations
(``method.orientation``, beyond the paper), 2. keyframes come from the scene, 3. timing
and retiming (``method.timing``, Table 1), 4. placement (``method.placement``, eq. 4-7,
any number of performers), 5. path per segment (``method.path``, eq. 8-14, with the
contact hold), 6. the edit per source frame (``timeline.Edit``) that the writers apply to
skeletons and meshes; plus evaluation (``evaluate``, ``metrics``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from . import limits
from .errors import InputError
from .evaluate import measure
from .geometry import ground_axes, horizontal, yaw_matrices
from .joints import parent_indices
from .method import clearance, contacts, orientation, path, placement, timing
from .result import PerformerResult, Result
from .scene import PerformerSpec, Placement, Scene
from .take import Take, load_take, turned, turned_varying
from .timeline import Edit

#: The performer that eq. 4 keeps in place (the paper translates A and keeps B).
ANCHOR = 1


def relation_layouts(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Relative positions (n, P, 3) of every performer to the anchor per keyframe from the
    scene's relations (row 0, keyframe 1, is zero: it has no relation), horizontal only,
    and the largest relation residual per keyframe (n,), nonzero only for inconsistent
    over-determined relations."""
    names = scene.names
    idx = {n: i for i, n in enumerate(names)}
    n = len(scene.performers[0].keyframes)
    layout = np.zeros((n, len(names), 3))
    residual = np.zeros(n)
    for k in range(2, n + 1):
        edges = [(idx[r.between[0]], idx[r.between[1]], horizontal(np.asarray(r.offset), scene.up))
                 for r in scene.relations if r.keyframe == k]
        layout[k - 1], residual[k - 1] = placement.relative_layout(edges, len(names), ANCHOR)
    return layout, residual


def orient_takes(takes: list[Take], layout: np.ndarray, up: int, vary: bool = False,
                 max_turn_rate_deg: float = orientation.MAX_TURN_RATE_DEG_S,
                 max_turn_deg: float = orientation.MAX_TURN_DEG,
                 ) -> tuple[list[Take], dict[str, orientation.Orientation]]:
    """Beyond the paper: turn and shift every performer after the first so its keyframe
    roots 2..n best land on the first performer's roots plus the relations (least squares,
    closed form, ``method.orientation.fit_turn``: a prior toward the placed orientation,
    the turn bounded by ``max_turn_deg``); a mesh performer's frames turn with it (vertices
    and normals, ``io.meshseq``). ``layout`` as from :func:`relation_layouts`."""
    a = takes[0]
    ax = list(orientation.yaw_plane(up))
    out: list[Take] = [a]
    fitted: dict[str, orientation.Orientation] = {}
    for p, t in enumerate(takes[1:], start=1):
        rel = layout[:, p] - layout[:, 0]
        src = t.root[t.keyframes[1:]][:, ax]
        dst = (a.root[a.keyframes[1:]] + rel[1:])[:, ax]
        fit = orientation.fit_turn(src, dst, max_turn=np.radians(max_turn_deg),
                                   prior_turn=orientation.PRIOR_TURN_RAD)
        theta = fit.theta
        shift = np.zeros(3)
        shift[ax] = fit.shift
        t2 = turned(t, theta, shift)
        # how well the turn is determined: an error of σ in the turn moves a frame at
        # distance r from the keyframes' centroid (the fit's pivot) by σ·r; the largest r
        # over the take is the scene size that matters
        centre = src.mean(axis=0)
        spread = float(np.sqrt(((src - centre) ** 2).sum(axis=1).mean()))
        size = float(np.linalg.norm(t.root[:, ax] - centre, axis=1).max())
        visible = fit.sigma * size
        fitted[t.name] = orientation.Orientation(
            yaw_deg=float(np.degrees(theta)), shift_m=(shift[0], shift[1], shift[2]),
            fitted_yaw_deg=float(np.degrees(fit.theta_free)), max_turn_deg=float(max_turn_deg),
            bound_hit=bool(fit.bound_hit), uncertainty_deg=float(np.degrees(fit.sigma)),
            scene_size_m=size, uncertainty_m=float(visible), residual_m=float(fit.residual_m),
            spread_m=spread, well_determined=bool(visible < orientation.VISIBLE_M))
        if vary and t2.skeleton is not None and not t2.mesh_paths:
            # slowly varying turn on top of the rigid one, then the rigid fit again so the
            # whole take still sits where the relations ask
            k = t2.keyframes
            phi = orientation.fit_varying_turn(
                t2.root[k][:, ax], np.vstack([dst[:1], dst]), k / t2.fps,
                max_rate=np.radians(max_turn_rate_deg))
            t3 = turned_varying(t2, phi)
            src3 = t3.root[k[1:]][:, ax]
            th2, s3 = orientation.fit_yaw_shift(src3, dst)
            b = float(np.radians(max_turn_deg))   # the whole rigid turn stays in the bound
            if abs(theta + th2) > b:
                th2 = float(np.clip(theta + th2, -b, b)) - theta
                c2, s2 = np.cos(th2), np.sin(th2)
                s3 = dst.mean(axis=0) - np.array([[c2, -s2], [s2, c2]]) @ src3.mean(axis=0)
                fitted[t.name] = dataclasses.replace(fitted[t.name], bound_hit=True)
            shift3 = np.zeros(3)
            shift3[ax] = s3
            t2 = turned(t3, th2, shift3)
            fitted[t.name] = dataclasses.replace(
                fitted[t.name], yaw_deg=float(np.degrees(theta + th2)),
                keyframe_yaw_deg=tuple(float(x) for x in np.degrees(phi)),
                max_turn_rate_deg_s=float(max_turn_rate_deg))
        out.append(t2)
    return out, fitted


def edit_paths(take: Take, shift: np.ndarray, placed: np.ndarray,
               params: path.PathParams, up: int, planted: np.ndarray | None = None,
               pull: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Step 5: the displacement (N, 3) of every source frame: ``shift`` (eq. 4) plus the
    optimal path of each inner segment between its placed keyframes (eq. 8-13), and a
    constant displacement on the tail. ``planted`` (N-1,) marks the steps where a foot is
    planted, for the contact-hold term (``params.hold``, beyond the paper). ``pull`` =
    (weight (N,), target displacement (N, 3)): the clearance pull of
    ``method.clearance.keep_apart`` (docs/method.md eq. 19), which may not change the
    displacement on a planted step (``tied``: the planted foot stays put)."""
    ground = ground_axes(up)
    c = (take.root + shift)[:, ground]
    target = placed[:, ground]
    k = take.keyframes
    cbar = np.empty_like(c)
    if pull is not None:    # targets for the solve's D (the path's part, without eq. 4's shift)
        pull = (pull[0], (pull[1] - horizontal(shift, up))[:, ground])
    for j in range(len(k) - 1):                      # one banded solve per segment
        seg = c[k[j]: k[j + 1] + 1]
        w = path.velocity_weights(seg, take.fps, params)
        hold = path.hold_weights(None if planted is None else planted[k[j]: k[j + 1]],
                                 params.hold)
        sl = slice(k[j], k[j + 1] + 1)
        cbar[sl] = path.solve_segment(seg, target[j], target[j + 1], w, params.gamma, hold,
                                      None if pull is None else (pull[0][sl], pull[1][sl]),
                                      None if planted is None else planted[k[j]: k[j + 1]])
    cbar[k[-1]:] = path.tail_path(c[k[-1]:], target[-1])
    d = np.zeros_like(take.root)
    d[:, ground] = cbar - c
    return d + horizontal(shift, up)


def airborne_test(scene: Scene, takes: Sequence[Take]
                  ) -> tuple[list[float], list[np.ndarray], np.ndarray, list[np.ndarray]]:
    """§2.3.2: floor per performer (given, or estimated), flight frames (N,) per performer
    (runs shorter than ``[timing] min_flight_s`` dropped: marker blips), the airborne flag
    per performer and inner segment (P, n-1), and the lifted frames (N,) before the
    minimum duration (what the report shows as ignored)."""
    floors, flights, lifted = [], [], []
    for t, spec in zip(takes, scene.performers, strict=True):
        fl = spec.floor if spec.floor is not None else scene.floor
        if fl is None:
            fl = contacts.estimate_floor(t.bottom)
        floors.append(float(fl))
        raw = contacts.airborne_frames(t.bottom, fl, scene.timing.airborne_height)
        lifted.append(raw)
        flights.append(contacts.drop_short_flights(
            raw, contacts.min_flight_frames(scene.timing.min_flight_s, t.fps)))
    airborne = np.stack([contacts.airborne_segments(f, t.keyframes)
                         for f, t in zip(flights, takes, strict=True)])
    return floors, flights, airborne, lifted


def place_all(takes: Sequence[Take], layout: np.ndarray, up: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """§2.3.3 for every performer: eq. 4's translations (P, 3) and the placed keyframe roots
    (P, n, 3) of eq. 5-7; the vertical of every root is kept (ground-plane edits only)."""
    key = np.stack([t.root[t.keyframes] for t in takes])            # (P, n, 3)
    shifts = horizontal(placement.translations(horizontal(key[:, 1], up), layout[1], ANCHOR),
                        up)
    placed = placement.place_keyframes_n(horizontal(key, up) + shifts[:, None], layout,
                                         ANCHOR)
    placed[..., up] = key[..., up]
    return shifts, placed


def before_translations(loaded: Sequence[Take], layout: np.ndarray, up: int,
                        l: np.ndarray) -> np.ndarray:
    """The one "before" of every output (BVHs, viewer, report, relative error): each take
    at its original timing and as the scene places it (no fitted turn), aligned as the
    paper does (eq. 4 on those takes: keyframe 2's relations hold). A common translation
    of the whole scene changes no relation, so it is chosen to move the first performer by
    ``l``, eq. 4's translation as printed and applied after the edit: the reference
    performer does not jump between before and after. Returns the translations (P, 3)."""
    t, _ = place_all(loaded, layout, up)
    return t - t[0] + horizontal(l, up)


def check_output_frames(scene: Scene, results: Sequence[PerformerResult]) -> None:
    """InputError when the composed (or the unedited) scene lasts more output frames than
    ``limits.MAX_OUTPUT_FRAMES`` at the output rate: checked before any timeline is
    sampled."""
    fps = scene.output_fps
    for which in ("after", "before"):
        duration = max(float(getattr(r, which).frame_times[-1]) for r in results)
        n = duration * fps + 1
        if not math.isfinite(n) or n > limits.MAX_OUTPUT_FRAMES:
            raise InputError(
                f"the {'composed' if which == 'after' else 'unedited'} scene lasts "
                f"{duration:.6g} s: {n:.3g} output frames at output_fps = {fps:g}, more "
                f"than the {limits.MAX_OUTPUT_FRAMES} kinesync writes",
                file=scene.path, where="key 'scene.output_fps'",
                hint="lower output_fps, or check the frame rates and keyframes")


def frame_transforms(take: Take, displacement: np.ndarray, loaded: Take,
                     source_place: Placement) -> tuple[np.ndarray, np.ndarray]:
    """Step 6's rigid transform of every source frame (:class:`kinesync.timeline.Edit`):
    yaw (N,) and shift (N, 3) such that a point ``x`` of source frame i (input axes,
    metres) lands at ``R(yaw_i) x + shift_i`` when the take's root moves by
    ``displacement``. A rigidly turned take has one yaw, its placement's, and shift
    ``placement.translate + displacement``; a slowly varying turn (``take.yaw_track``)
    turns each frame about its root, so its shift is what puts the frame's source root
    (``loaded``, placed by ``source_place``) on its edited root."""
    n = take.n_frames
    yaw0 = math.radians(take.placement.yaw_deg)
    if take.yaw_track is None:
        return np.full(n, yaw0), np.asarray(take.placement.translate, dtype=float) + displacement
    yaw = yaw0 + take.yaw_track
    r0 = yaw_matrices(np.array([math.radians(source_place.yaw_deg)]), take.up)[0]
    source_root = (loaded.root - np.asarray(source_place.translate, dtype=float)) @ r0
    turned_root = np.einsum("nij,nj->ni", yaw_matrices(yaw, take.up), source_root)
    return yaw, take.root + displacement - turned_root


def edit_of(take: Take, frame_times: np.ndarray, displacement: np.ndarray, loaded: Take,
            source_place: Placement) -> Edit:
    """An :class:`Edit` of ``take``: its timing, its root displacement and the rigid
    transform of each frame that follows from them (:func:`frame_transforms`)."""
    yaw, shift = frame_transforms(take, displacement, loaded, source_place)
    return Edit(frame_times, displacement, yaw, shift)


def _bodies(take: Take, yaw: np.ndarray, shift: np.ndarray, displacement: np.ndarray,
            scene: Scene, frames: np.ndarray | None = None) -> clearance.Bodies:
    """The performer's capsules (method/clearance.py) with its frames at ``R(yaw) x +
    shift`` and its root displaced by ``displacement``: on the skeleton's bones where it
    has one, else one upright capsule on the root; ``frames``: only these source frames."""
    params = scene.clearance
    sel = slice(None) if frames is None else frames
    if take.skeleton is None:
        return clearance.column_bodies((take.root + displacement)[sel], take.bottom[sel],
                                       take.up, params)
    sk = take.skeleton
    return clearance.skeleton_bodies(sk.positions[sel], sk.node_names,
                                     parent_indices(sk.bvh.nodes), yaw[sel],
                                     shift[sel], take.up, params)


def _figure(take: Take, yaw: np.ndarray, shift: np.ndarray, scene: Scene
            ) -> clearance.Figure:
    """The performer's capsules for the path's pull (``method.clearance.Figure``: built for
    the frames it looks at), placed as :func:`_bodies` places them, without displacement."""
    if take.skeleton is None:
        return clearance.Figure.of(_bodies(take, yaw, shift, np.zeros_like(take.root), scene),
                                   take.up)
    sk = take.skeleton
    return clearance.skeleton_figure(sk.positions, sk.node_names, parent_indices(sk.bvh.nodes),
                                     yaw, shift, take.up, scene.clearance)


def _measured_frames(n: int) -> np.ndarray:
    """The source frames whose capsules the report measures (every one, or for a take of
    more than ``clearance.MEASURE_SAMPLES`` frames every k-th and the last: the report
    samples the timeline no finer)."""
    k = max(1, -(-n // clearance.MEASURE_SAMPLES))
    return np.unique(np.r_[np.arange(0, n, k), n - 1])


def measure_clearance(scene: Scene, results: Sequence[PerformerResult], tm: timing.Timing,
                      apart: clearance.Apart | None) -> dict[str, object]:
    """The clearance report (``method.clearance.measure``) of the composition and of the
    unedited scene, with what the path's clearance term did (``apart``)."""
    out: dict[str, object] = {}
    for which in ("after", "before"):
        edits = [getattr(r, which) for r in results]
        keys = (tm.keyframe_times[0] if which == "after"
                else edits[0].frame_times[results[0].take.keyframes])
        frames = [_measured_frames(len(e.frame_times)) for e in edits]
        bodies = [_bodies(r.take, e.yaw, e.shift, e.displacement, scene, f)
                  for r, e, f in zip(results, edits, frames, strict=True)]
        out[which] = clearance.measure(scene.names, bodies,
                                       [e.frame_times[f] for e, f in zip(edits, frames,
                                                                         strict=True)],
                                       keys, scene.output_fps, scene.clearance)
    out["apart"] = None if apart is None else apart.as_dict()
    return out


class _Stopped(Exception):
    """Raised in a take's progress callback when another performer's load failed."""


def _load_takes(scene: Scene, say: Callable[[str], None], executor: object | None,
                ) -> list[Take]:
    """Every performer's take, read two at a time (the BVH parse, the forward kinematics
    and the mesh track run in numba kernels and file reads that release the GIL); the
    first performer's error, in scene order, is the one raised, as soon as that performer
    fails: the other loads stop at their next progress step (a mesh frame) instead of
    reading their whole take first."""
    import os
    import threading

    from .parallel import map_jobs
    from .scene import check_files

    check_files(scene)        # a missing file names its scene key
    stop = threading.Event()  # set by the map when a load fails

    def one(spec: PerformerSpec) -> Take:
        def tick(msg: str) -> None:
            if stop.is_set():
                raise _Stopped
            say(msg)

        tick(f"loading {spec.name}")
        return load_take(spec, scene.up, scene.base_dir, progress=tick, executor=executor)

    specs = list(scene.performers)
    return map_jobs(one, specs, jobs=max(1, min(2, os.cpu_count() or 1)), stop=stop,
                    what="takes")


def compose(scene: Scene, takes: Sequence[Take] | None = None,
            progress: Callable[[str], None] | None = None, *,
            executor: object | None = None) -> Result:
    """Run the method on a scene (spec pipeline). ``takes`` may be given pre-loaded.
    ``executor`` (a concurrent.futures Executor or a ``distributed.Client``) reads the mesh
    root tracks (:func:`kinesync.io.meshseq.read_track`)."""
    say = progress or (lambda _msg: None)
    if takes is None:
        takes = _load_takes(scene, say, executor)
    loaded = list(takes)
    up = scene.up
    layout, layout_residual = relation_layouts(scene)
    takes = loaded
    fits: dict[str, orientation.Orientation] = {}
    if scene.orient:
        say("orientation")
        takes, fits = orient_takes(loaded, layout, up, scene.vary, scene.max_turn_rate,
                                          scene.max_turn_deg)

    floors, flights, airborne, lifted = airborne_test(scene, takes)

    say("timing")
    tm = timing.compose_timing(np.stack([t.keyframes for t in takes]),
                               np.array([t.fps for t in takes]), airborne,
                               scene.timing.policy, scene.timing.round_rates, scene.names,
                               scene.timing.max_speed_change)

    say("placement")
    shifts, placed = place_all(takes, layout, up)
    before_shifts = before_translations(loaded, layout, up, shifts[0])

    say("path optimisation")
    results = []
    plants = [contacts.planted_steps(t.feet, t.fps, floors[i], up) for i, t in enumerate(takes)]
    times = [timing.frame_times(t.keyframes, tm.rates[i], tm.keyframe_times[i], t.n_frames,
                                scene.timing.ramp_s) for i, t in enumerate(takes)]

    def solve(i: int, pull: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        try:
            return edit_paths(takes[i], shifts[i], placed[i], scene.path_params, up,
                              plants[i], pull)
        except np.linalg.LinAlgError as e:
            raise InputError(f"the path problem of {takes[i].name!r} cannot be solved ({e})",
                             file=scene.path, where="[path]",
                             hint="lower path.hold or raise path.gamma") from None

    disps = [solve(i) for i in range(len(takes))]
    apart = None
    if scene.path_params.clearance:   # beyond the paper: bodies kept apart (eq. 18-19)
        figures = [_figure(t, *frame_transforms(t, np.zeros_like(t.root), loaded[i],
                                                scene.performers[i].place), scene)
                   for i, t in enumerate(takes)]
        disps, apart = clearance.keep_apart(
            scene.names, figures, times, [t.keyframes for t in takes], disps,
            lambda i, w, target: solve(i, (w, target)), up, plants, scene.clearance.contact)
    for i, t in enumerate(takes):
        planted = plants[i]
        spec_place = scene.performers[i].place
        after = edit_of(t, times[i], disps[i], loaded[i], spec_place)
        # the unedited scene: the take as loaded (the scene's `place`, no fitted turn) at
        # its original timing, moved by eq. 4's shift
        original = timing.original_frame_times(t.n_frames, t.fps)
        before_disp = horizontal(loaded[i].root - t.root + before_shifts[i], up)
        before = Edit(original, before_disp,
                      np.full(t.n_frames, math.radians(spec_place.yaw_deg)),
                      np.broadcast_to(np.asarray(spec_place.translate, dtype=float)
                                      + before_shifts[i], t.root.shape).copy())
        baseline = None
        if t is not loaded[i]:   # naturalness is measured against the turned take
            baseline = edit_of(t, original, np.broadcast_to(shifts[i], t.root.shape).copy(),
                               loaded[i], spec_place)
        results.append(PerformerResult(take=t, after=after, before=before, floor=floors[i],
                                       flight=flights[i], baseline=baseline,
                                       lifted=lifted[i], planted=planted))
    check_output_frames(scene, results)
    result = Result(scene=scene, timing=tm, translations=shifts, placed=placed,
                    performers=tuple(results), orientation=fits,
                    relation_residual=layout_residual,
                    clearance=measure_clearance(scene, results, tm, apart))
    say("evaluation")
    return dataclasses.replace(result, metrics=measure(result))

