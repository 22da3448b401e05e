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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import limits
from .errors import InputError
from .evaluate import measure
from .geometry import ground_axes, horizontal, yaw_matrices
from .joints import ROOT, joint_index
from .method import clearance, contacts, orientation, path, placement, timing
from .method import events as evm
from .method import relations as rel_m
from .result import PerformerResult, Result
from .run import Run
from .scene import PerformerSpec, Placement, Relation, Scene
from .take import Take, turned, turned_varying
from .timeline import Edit

#: The performer that eq. 4 keeps in place (the paper translates A and keeps B).
ANCHOR = 1


@dataclass(frozen=True)
class ResolvedRelation:
    """A relation of event ``event`` between performers ``p`` and ``q`` (indices) and the
    root offset it asks, ``offset`` = root(q) − root(p) (ground plane, metres, world
    axes; method/relations.py), in the placed (turned) pose of both."""

    event: int
    p: int
    q: int
    relation: Relation
    offset: np.ndarray


def event_knots(scene: Scene, takes: Sequence[Take]) -> list[evm.Knots]:
    """Every performer's knots (its events in source order, method/events.py), each
    frame checked against its take (an InputError naming the event's key)."""
    idx = {n: i for i, n in enumerate(scene.names)}
    events = scene.all_events
    for e in events:
        for name, f in e.at:
            t = takes[idx[name]]
            if f > t.n_frames - 1:
                trim = scene.performers[idx[name]].trim_first
                raise InputError(
                    f"{e.title}: {name}'s frame {f} is past its take, which has "
                    f"{t.n_frames} frames (0..{t.n_frames - 1})"
                    + (f" after trim_first = {trim}" if trim else ""), file=scene.path,
                    where=e.where if e.keyframe is not None else f"key '{e.where}.at.{name}'",
                    hint="frames are 0-based source frame indices"
                    + (", counted from the first frame kept" if trim else ""))
    return evm.performer_knots([{idx[n]: f for n, f in e.at} for e in events],
                               len(scene.names))


def joint_positions(take: Take, loaded: Take, place: Placement, joint: str,
                    frames: np.ndarray) -> np.ndarray:
    """World positions (k, 3) of ``joint`` of ``take`` at source ``frames``, as the take is
    placed and turned (:func:`frame_transforms` without a path edit); ``"root"`` is the
    take's root track. A joint of a performer without a skeleton is an InputError."""
    frames = np.asarray(frames, dtype=np.int64)
    if joint == ROOT:
        return take.root[frames]
    if take.skeleton is None:
        raise InputError(f"{take.name} is a 3D video without a skeleton: its only joint is "
                         f"{ROOT!r}, not {joint!r}", where=f"performer {take.name!r}",
                         hint=f"give {take.name} a bvh (its fitted skeleton) to name its "
                         f"joints, or use \"{ROOT}\"")
    j = joint_index(take.skeleton.node_names, joint, take.name)
    yaw, shift = frame_transforms(take, np.zeros((len(frames), 3)), loaded, place, frames)
    x = take.skeleton.positions[frames, j]
    return np.einsum("kij,kj->ki", yaw_matrices(yaw, take.up), x) + shift


def placement_directions(scene: Scene, loaded: Sequence[Take]
                         ) -> dict[tuple[int, int], np.ndarray | None]:
    """The direction (3,) from p's root to q's at each (event, relation) that needs one (a
    ``distance``, or a ``contact`` with a gap), as the scene places the takes (their
    ``place``, before any fitted turn); an InputError where the roots coincide."""
    idx = {n: i for i, n in enumerate(scene.names)}
    up = scene.up
    out = {}
    for e, ev in enumerate(scene.all_events):
        for j, r in enumerate(ev.relations):
            if r.kind == "offset":
                continue
            p, q = idx[r.between[0]], idx[r.between[1]]
            v = horizontal(loaded[q].root[ev.frame(r.between[1])]
                           - loaded[p].root[ev.frame(r.between[0])], up)
            u = rel_m.unit(v)
            if u is None and (r.kind == "distance" or r.gap > 0):
                if r.kind == "distance":
                    raise InputError(
                        f"{ev.title}: {r.between[0]} and {r.between[1]} stand at one place as "
                        "the scene places them, so the distance has no direction",
                        file=scene.path, where=_rel_where(ev, j),
                        hint=f"place {r.between[1]} apart (place.translate), or give an "
                        "offset instead")
            out[(e, j)] = u
    return out


def _rel_where(ev: object, j: int) -> str:
    e = ev  # an Event
    where = getattr(e, "where", "")
    if getattr(e, "keyframe", None) is not None:
        return f"relations (keyframe {e.keyframe})"  # type: ignore[attr-defined]
    n = len(getattr(e, "relations", ()))
    return f"key '{where}'" if n <= 1 else f"key '{where}.relations[{j + 1}]'"


def resolve_relations(scene: Scene, takes: Sequence[Take], loaded: Sequence[Take],
                      directions: dict[tuple[int, int], np.ndarray | None],
                      events: Sequence[int] | None = None
                      ) -> list[list[ResolvedRelation]]:
    """Every relation of every event (of ``events``, by index, where given) as the root
    offset it asks (method/relations.py): an offset as given, a distance along the
    placement's direction, a contact from its joints' offsets in the takes' placed
    (turned) pose."""
    idx = {n: i for i, n in enumerate(scene.names)}
    up = scene.up
    every = scene.all_events
    out: list[list[ResolvedRelation]] = []
    for e in (range(len(every)) if events is None else events):
        ev = every[e]
        rows = []
        for j, r in enumerate(ev.relations):
            p, q = idx[r.between[0]], idx[r.between[1]]
            if r.offset is not None:
                off = horizontal(np.asarray(r.offset, dtype=float), up)
            elif r.distance is not None:
                u = directions[(e, j)]
                assert u is not None        # placement_directions refused a coincidence
                off = rel_m.distance_offset(r.distance, u)
            else:
                assert r.contact is not None
                fp, fq = ev.frame(r.between[0]), ev.frame(r.between[1])
                try:
                    ja = joint_positions(takes[p], loaded[p], scene.performers[p].place,
                                         r.contact[0], np.array([fp]))[0]
                    jb = joint_positions(takes[q], loaded[q], scene.performers[q].place,
                                         r.contact[1], np.array([fq]))[0]
                except InputError as x:      # named by the scene key of the contact
                    raise InputError(f"{ev.title}: {x.message}", file=scene.path,
                                     where=_rel_where(ev, j), hint=x.hint) from None
                a = horizontal(ja - takes[p].root[fp], up)
                b = horizontal(jb - takes[q].root[fq], up)
                got = rel_m.contact_offset(a, b, r.gap, directions.get((e, j)))
                if got is None:
                    raise InputError(
                        f"{ev.title}: the contact's joints sit at the same offset from their "
                        f"roots and {r.between[0]} and {r.between[1]} stand at one place, so "
                        "its gap has no direction", file=scene.path, where=_rel_where(ev, j),
                        hint="place them apart, or give the gap as an offset")
                off = got
            rows.append(ResolvedRelation(event=e, p=p, q=q, relation=r, offset=off))
        out.append(rows)
    return out


def event_layouts(resolved: list[list[ResolvedRelation]], scene: Scene,
                  events: Sequence[int] | None = None
                  ) -> tuple[list[dict[int, np.ndarray] | None], np.ndarray]:
    """Per event the positions of its performers relative to one another from its
    relations (``placement.relative_layout``: exact for a tree of relations, least
    squares for a cycle), None for a moment in time only; and the largest relation
    residual per event (nonzero only for inconsistent relations). ``events``: the
    indices of the events ``resolved`` holds, where not all."""
    idx = {n: i for i, n in enumerate(scene.names)}
    every = scene.all_events
    which = range(len(every)) if events is None else events
    layouts: list[dict[int, np.ndarray] | None] = []
    residual = np.zeros(len(resolved))
    for k, (e, rows) in enumerate(zip(which, resolved, strict=True)):
        if not rows:
            layouts.append(None)
            continue
        who = [idx[n] for n in every[e].names]
        local = {p: i for i, p in enumerate(who)}
        edges = [(local[r.p], local[r.q], r.offset) for r in rows]
        x, residual[k] = placement.relative_layout(edges, len(who), 0)
        layouts.append({p: x[local[p]] for p in who})
    return layouts, residual


def _fit_pairs(scene: Scene, q: int, fitted: set[int], takes: Sequence[Take],
               loaded: Sequence[Take], knots: Sequence[evm.Knots],
               resolved: list[list[ResolvedRelation]],
               layouts: list[dict[int, np.ndarray] | None]
               ) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The point pairs that fit performer q's turn: per knot of q at an event with a
    fitted performer, q's point (its root, or its joint for a contact) as loaded and
    where the relation puts it next to the fitted performer as fitted; a relation of q
    with a fitted performer itself where there is one (the first in scene order), else
    the event's layout relative to its first fitted performer. Returns the knot indices
    and the source and target points (k, 3)."""
    up = scene.up
    js, src, dst = [], [], []
    for j, e in enumerate(knots[q].events.tolist()):
        rows = resolved[e]
        lay = layouts[e]
        if lay is None:
            continue
        direct = [r for r in rows if (r.q == q and r.p in fitted) or (r.p == q and r.q in fitted)]
        direct.sort(key=lambda r: r.p if r.q == q else r.q)
        ev = scene.all_events[e]
        if direct:
            r = direct[0]
            other = r.p if r.q == q else r.q
            sign = 1.0 if r.q == q else -1.0
            fo, fq = ev.frame(scene.names[other]), ev.frame(scene.names[q])
            if r.relation.contact is not None:
                jq = r.relation.contact[1] if r.q == q else r.relation.contact[0]
                pq = joint_positions(takes[q], loaded[q], scene.performers[q].place, jq,
                                     np.array([fq]))[0]
                # the joints meet: q's joint goes where the fitted performer's root plus the
                # offset puts q's root, plus the joint's own offset from it
                b = horizontal(pq - takes[q].root[fq], up)
                target = takes[other].root[fo] + sign * r.offset + b
                src.append(pq)
                dst.append(target)
            else:
                src.append(takes[q].root[fq])
                dst.append(takes[other].root[fo] + sign * r.offset)
            js.append(j)
            continue
        ref = next((p for p in sorted(lay) if p in fitted), None)
        if ref is None:
            continue
        fo, fq = ev.frame(scene.names[ref]), ev.frame(scene.names[q])
        src.append(takes[q].root[fq])
        dst.append(takes[ref].root[fo] + (lay[q] - lay[ref]))
        js.append(j)
    return js, np.array(src).reshape(-1, 3), np.array(dst).reshape(-1, 3)


def orient_takes(scene: Scene, takes: list[Take], loaded: Sequence[Take],
                 knots: Sequence[evm.Knots],
                 directions: dict[tuple[int, int], np.ndarray | None],
                 ) -> tuple[list[Take], dict[str, orientation.Orientation]]:
    """Beyond the paper: turn and shift every performer after the first so its points at
    its events best land where the relations put them next to the performers already
    fitted (least squares, closed form, ``method.orientation.fit_turn``: a prior toward
    the placed orientation, the turn bounded by ``[placement] max_turn_deg``), breadth
    first from the first performer over the performers that meet; a contact fits the
    joints, every other relation the roots. A mesh performer's frames turn with it
    (vertices and normals, ``io.meshseq``). With shared keyframes and every relation to
    the first performer this is the fit of every other performer to it."""
    up = scene.up
    ax = list(orientation.yaw_plane(up))
    out = list(takes)
    fitted: set[int] = {0}
    fits: dict[str, orientation.Orientation] = {}
    max_turn_deg = scene.max_turn_deg
    n = len(takes)
    pending = [q for q in range(1, n)]
    resolved = resolve_relations(scene, out, loaded, directions)
    layouts, _ = event_layouts(resolved, scene)
    while pending:
        q = next((q for q in pending
                  if any(layouts[e] is not None and any(p in fitted for p in layouts[e] or {})
                         for e in knots[q].events.tolist())), None)
        if q is None:
            break                                     # the rest meet only in time: no turn
        pending.remove(q)
        js, src3, dst3 = _fit_pairs(scene, q, fitted, out, loaded, knots, resolved, layouts)
        fitted.add(q)
        t = out[q]
        src, dst = src3[:, ax], dst3[:, ax]
        fit = orientation.fit_turn(src, dst, max_turn=np.radians(max_turn_deg),
                                   prior_turn=orientation.PRIOR_TURN_RAD)
        theta = fit.theta
        shift = np.zeros(3)
        shift[ax] = fit.shift
        t2 = turned(t, theta, shift)
        # how well the turn is determined: an error of σ in the turn moves a frame at
        # distance r from the points' centroid (the fit's pivot) by σ·r; the largest r
        # over the take is the scene size that matters
        centre = src.mean(axis=0) if len(src) else np.zeros(2)
        spread = float(np.sqrt(((src - centre) ** 2).sum(axis=1).mean())) if len(src) else 0.0
        size = float(np.linalg.norm(t.root[:, ax] - centre, axis=1).max())
        visible = fit.sigma * size
        fits[t.name] = orientation.Orientation(
            yaw_deg=float(np.degrees(theta)), shift_m=(shift[0], shift[1], shift[2]),
            fitted_yaw_deg=float(np.degrees(fit.theta_free)), max_turn_deg=float(max_turn_deg),
            bound_hit=bool(fit.bound_hit), uncertainty_deg=float(np.degrees(fit.sigma)),
            scene_size_m=size, uncertainty_m=float(visible), residual_m=float(fit.residual_m),
            spread_m=spread, well_determined=bool(visible < orientation.VISIBLE_M))
        if scene.vary and t2.skeleton is not None and not t2.mesh_paths and js:
            t2 = _vary(scene, t, t2, theta, js, dst, fits)
        out[q] = t2
        # only q's events see its turn: their relations and layouts again
        mine = knots[q].events.tolist()
        rows = resolve_relations(scene, out, loaded, directions, mine)
        lays, _ = event_layouts(rows, scene, mine)
        for e, r, lay in zip(mine, rows, lays, strict=True):
            resolved[e], layouts[e] = r, lay
    return out, fits


def _vary(scene: Scene, t: Take, t2: Take, theta: float, js: list[int], dst: np.ndarray,
          fits: dict[str, orientation.Orientation]) -> Take:
    """The slowly varying turn on top of the rigid one (one yaw per knot with a target,
    and the take's first knot), then the rigid fit again so the whole take still sits
    where the relations ask."""
    ax = list(orientation.yaw_plane(scene.up))
    k_all = t2.keyframes
    frames = k_all[js]
    src_k = t2.root[frames][:, ax]
    rate = np.radians(scene.max_turn_rate)
    if js[0] != 0:      # the first knot has no target: it leads (the fit ignores row 0's)
        frames = np.concatenate([k_all[:1], frames])
        src_k = np.vstack([t2.root[k_all[:1]][:, ax], src_k])
        phi = orientation.fit_varying_turn(src_k, np.vstack([dst[:1], dst]), frames / t2.fps,
                                           max_rate=rate)
    else:               # it has one: a copy of it leads, so no segment is ignored
        phi = orientation.fit_varying_turn(
            np.vstack([src_k[:1], src_k]), np.vstack([dst[:1], dst]),
            np.concatenate([frames[:1], frames]) / t2.fps, max_rate=rate)[1:]
    t3 = turned_varying(t2, phi, frames)
    src3 = t3.root[k_all[js]][:, ax]
    th2, s3 = orientation.fit_yaw_shift(src3, dst)
    b = float(np.radians(scene.max_turn_deg))   # the whole rigid turn stays in the bound
    if abs(theta + th2) > b:
        th2 = float(np.clip(theta + th2, -b, b)) - theta
        c2, s2 = np.cos(th2), np.sin(th2)
        s3 = dst.mean(axis=0) - np.array([[c2, -s2], [s2, c2]]) @ src3.mean(axis=0)
        fits[t.name] = dataclasses.replace(fits[t.name], bound_hit=True)
    shift3 = np.zeros(3)
    shift3[ax] = s3
    fits[t.name] = dataclasses.replace(
        fits[t.name], yaw_deg=float(np.degrees(theta + th2)),
        keyframe_yaw_deg=tuple(float(x) for x in np.degrees(phi)),
        max_turn_rate_deg_s=float(scene.max_turn_rate))
    return turned(t3, th2, shift3)


def edit_paths(take: Take, shift: np.ndarray, placed: np.ndarray,
               params: path.PathParams, up: int, planted: np.ndarray | None = None,
               pull: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Step 5: the displacement (N, 3) of every source frame: ``shift`` (eq. 4) plus the
    optimal path of each inner segment between its placed knots (``take.keyframes``, its
    events; ``placed`` (m, 3), eq. 8-13), and a constant displacement before the first
    knot and on the tail. ``planted`` (N-1,) marks the steps where a foot is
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
    cbar[: k[0]] = c[: k[0]]                          # the head: before its first event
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
                  ) -> tuple[list[float], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """§2.3.2: floor per performer (given, or estimated), flight frames (N,) per performer
    (runs shorter than ``[timing] min_flight_s`` dropped: marker blips), the airborne flag
    per performer and segment between its knots (m-1,), and the lifted frames (N,) before
    the minimum duration (what the report shows as ignored)."""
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
    airborne = [contacts.airborne_segments(f, t.keyframes) if len(t.keyframes) > 1
                else np.zeros(0, dtype=bool) for f, t in zip(flights, takes, strict=True)]
    return floors, flights, airborne, lifted


def _events_of(take: Take) -> np.ndarray:
    """The event of each knot of a take (set by :func:`compose`; a take's keyframes are
    the shared keyframes 1..n when it was made elsewhere)."""
    if take.event_of is not None:
        return take.event_of
    return np.arange(len(take.keyframes))


def place_all(takes: Sequence[Take], layouts: list[dict[int, np.ndarray] | None], up: int
              ) -> tuple[np.ndarray, list[np.ndarray]]:
    """§2.3.3 for every performer (``placement.place_events``): eq. 4's translation (P, 3)
    of each (its displacement at its first knot) and its placed knot roots (m, 3); the
    vertical of every root is kept (ground-plane edits only)."""
    key = [t.root[t.keyframes] for t in takes]
    placed = placement.place_events([horizontal(k, up) for k in key],
                                    [_events_of(t) for t in takes], layouts, ANCHOR)
    shifts = np.stack([p[0] - horizontal(k[0], up) for p, k in zip(placed, key, strict=True)])
    for p, k in zip(placed, key, strict=True):
        p[:, up] = k[:, up]
    return horizontal(shifts, up), placed


def before_translations(loaded: Sequence[Take], layouts: list[dict[int, np.ndarray] | None],
                        up: int, l: np.ndarray) -> np.ndarray:
    """The one "before" of every output (BVHs, viewer, report, relative error): each take
    at its original timing and as the scene places it (no fitted turn), aligned as the
    paper does (eq. 4 on those takes: its first event's relations hold). A common
    translation of the whole scene changes no relation, so it is chosen to move the first
    performer by ``l``, eq. 4's translation as printed and applied after the edit: the
    reference performer does not jump between before and after. Returns the translations
    (P, 3)."""
    t, _ = place_all(loaded, layouts, up)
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
                     source_place: Placement, frames: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Step 6's rigid transform of every source frame (:class:`kinesync.timeline.Edit`):
    yaw (N,) and shift (N, 3) such that a point ``x`` of source frame i (input axes,
    metres) lands at ``R(yaw_i) x + shift_i`` when the take's root moves by
    ``displacement``. A rigidly turned take has one yaw, its placement's, and shift
    ``placement.translate + displacement``; a slowly varying turn (``take.yaw_track``)
    turns each frame about its root, so its shift is what puts the frame's source root
    (``loaded``, placed by ``source_place``) on its edited root. ``frames``: only these
    source frames (``displacement`` then one row per frame)."""
    sel = slice(None) if frames is None else np.asarray(frames, dtype=np.int64)
    n = take.n_frames if frames is None else len(sel)  # type: ignore[arg-type]
    yaw0 = math.radians(take.placement.yaw_deg)
    if take.yaw_track is None:
        return np.full(n, yaw0), np.asarray(take.placement.translate, dtype=float) + displacement
    yaw = yaw0 + take.yaw_track[sel]
    source_root = source_roots(loaded, source_place, sel)
    turned_root = np.einsum("nij,nj->ni", yaw_matrices(yaw, take.up), source_root)
    return yaw, take.root[sel] + displacement - turned_root


def source_roots(loaded: Take, source_place: Placement,
                 frames: slice | np.ndarray = slice(None)) -> np.ndarray:
    """The roots of the take as read (input axes, metres): what the take holds
    (:attr:`kinesync.take.Take.source_root`; ``source_place`` is the placement it is
    under, kept for the callers' symmetry with :func:`frame_transforms`)."""
    return loaded.source_root[frames]


def edit_of(take: Take, frame_times: np.ndarray, displacement: np.ndarray, loaded: Take,
            source_place: Placement) -> Edit:
    """An :class:`Edit` of ``take``: its timing and the rigid transform of each frame that
    moves its root by ``displacement`` (:func:`frame_transforms`; the edit's
    ``displacement`` is that transform's view)."""
    yaw, shift = frame_transforms(take, displacement, loaded, source_place)
    return Edit(frame_times, yaw, shift, source_roots(loaded, source_place), take.root,
                take.up)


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
                                     sk.parents, yaw[sel],
                                     shift[sel], take.up, params)


def _figure(take: Take, yaw: np.ndarray, shift: np.ndarray, scene: Scene,
            reach: _Reaches | None = None) -> clearance.Figure:
    """The performer's capsules for the path's pull (``method.clearance.Figure``: built for
    the frames it looks at), placed as :func:`_bodies` places them, without displacement."""
    if take.skeleton is None:
        return clearance.Figure.of(_bodies(take, yaw, shift, np.zeros_like(take.root), scene),
                                   take.up)
    sk = take.skeleton
    return clearance.skeleton_figure(sk.positions, sk.node_names, sk.parents,
                                     yaw, shift, take.up, scene.clearance,
                                     reach=None if reach is None else reach(take))


class _Reaches:
    """A skeleton's capsule reach per frame (``clearance.skeleton_reach``): the same for
    every performer of its take and every view, so worked out once per compose."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.by_skeleton: dict[int, tuple[object, np.ndarray]] = {}

    def __call__(self, take: Take) -> np.ndarray:
        sk = take.skeleton
        assert sk is not None
        got = self.by_skeleton.get(id(sk))
        if got is None:
            got = (sk, clearance.skeleton_reach(sk.positions, sk.node_names, sk.parents,
                                                take.up, self.scene.clearance))
            self.by_skeleton[id(sk)] = got
        return got[1]


def _measured_frames(n: int) -> np.ndarray:
    """The source frames whose capsules the report measures (every one, or for a take of
    more than ``clearance.MEASURE_SAMPLES`` frames every k-th and the last: the report
    samples the timeline no finer)."""
    k = max(1, -(-n // clearance.MEASURE_SAMPLES))
    if k == 1:
        return np.arange(n)
    return np.unique(np.r_[np.arange(0, n, k), n - 1])


def measure_clearance(scene: Scene, results: Sequence[PerformerResult],
                      tm: timing.EventTiming, apart: clearance.Apart | None,
                      reach: _Reaches | None = None) -> dict[str, object]:
    """The clearance report (``method.clearance.measure``) of the composition and of the
    unedited scene, per segment of the scene (:func:`kinesync.method.timing.scene_segments`),
    with what the path's clearance term did (``apart``). Each performer is a figure whose
    capsules are built only where a pair that comes near is measured."""
    out: dict[str, object] = {}
    for which in ("after", "before"):
        edits = [getattr(r, which) for r in results]
        keys = (timing.scene_segments(tm.event_times) if which == "after"
                else timing.scene_segments(before_event_times(scene, results)))
        frames = [_measured_frames(len(e.frame_times)) for e in edits]
        figures = [_measured_figure(r.take, e, scene, f, reach)
                   for r, e, f in zip(results, edits, frames, strict=True)]
        out[which] = clearance.measure(scene.names, figures,
                                       [e.frame_times[f] for e, f in zip(edits, frames,
                                                                         strict=True)],
                                       keys, scene.output_fps, scene.clearance, up=scene.up)
    out["apart"] = None if apart is None else apart.as_dict()
    return out


def _measured_figure(take: Take, edit: Edit, scene: Scene, frames: np.ndarray,
                     reach: _Reaches | None = None) -> clearance.Figure:
    """The performer's capsules under ``edit`` at its measured source ``frames``, as a
    figure (built when a pair looks at them), placed as :func:`_bodies` places them."""
    if take.skeleton is None:
        return clearance.Figure.of(_bodies(take, edit.yaw, edit.shift, edit.displacement,
                                           scene, frames), scene.up)
    sk = take.skeleton
    every = len(frames) == take.n_frames     # no copy of the take's arrays for all of them
    pick = (lambda a: a) if every else (lambda a: a[frames])
    return clearance.skeleton_figure(pick(sk.positions), sk.node_names,
                                     sk.parents, pick(edit.yaw),
                                     pick(edit.shift), scene.up, scene.clearance,
                                     reach=None if reach is None else pick(reach(take)))


def before_event_times(scene: Scene, results: Sequence[PerformerResult]) -> np.ndarray:
    """When each event falls in the unedited scene (every take at its own timing from 0):
    the time of its first performer's frame (for shared keyframes, the first performer's
    keyframes at its source rate)."""
    idx = {n: i for i, n in enumerate(scene.names)}
    out = []
    for e in scene.all_events:
        name, f = min(e.at, key=lambda nf: idx[nf[0]])
        out.append(float(results[idx[name]].before.frame_times[f]))
    return np.array(out)


def _load_takes(scene: Scene, run: Run) -> list[Take]:
    """Every performer's take, each take file read once however many performers play it
    (:func:`kinesync.take.source_key`), two at a time (the BVH parse, the forward
    kinematics and the mesh track run in numba kernels and file reads that release the
    GIL; the mesh frames on ``run``), then placed per performer; the first performer's
    error, in scene order, is the one raised, as soon as that performer fails: the other
    loads stop at their next progress step (a mesh frame: ``run.stop``, set by the map of
    the loads) instead of reading their whole take first. Each load's map of frames has a
    stop of its own: its failure is its load's, which may not be the first in scene order."""
    import os
    import threading

    from .parallel import map_jobs
    from .scene import check_files
    from .take import placed_take, read_source, source_key

    check_files(scene)        # a missing file names its scene key

    def tick(msg: str) -> None:
        run.check()           # set by a map of the run when a load fails
        run.say(msg)

    def one(spec: PerformerSpec) -> object:
        tick(f"loading {spec.name}")
        each = dataclasses.replace(run, status=tick, stop=threading.Event())
        return read_source(spec, scene.up, scene.base_dir, each)

    specs = list(scene.performers)
    keys = [source_key(s, scene.base_dir) for s in specs]
    first: dict[tuple[object, ...], int] = {}
    for i, k in enumerate(keys):
        first.setdefault(k, i)
    read = map_jobs(one, [specs[i] for i in first.values()],
                    run.local(max(1, min(2, os.cpu_count() or 1))), what="takes")
    sources = dict(zip(first, read, strict=True))
    return [placed_take(s, sources[k], scene.up)  # type: ignore[arg-type]
            for s, k in zip(specs, keys, strict=True)]


def compose(scene: Scene, takes: Sequence[Take] | None = None, *,
            run: Run | None = None) -> Result:
    """Run the method on a scene (spec pipeline). ``takes`` may be given pre-loaded.
    ``run`` (:class:`~kinesync.run.Run`, None: ``Run()``): its status gets a line per step,
    its executor (a concurrent.futures Executor or a ``distributed.Client``) or its jobs
    read the mesh root tracks (:func:`kinesync.meshjobs.read_track`)."""
    run = Run() if run is None else run
    say = run.say
    if takes is None:
        try:
            takes = _load_takes(scene, run)
        finally:
            run.loaded.set()
    else:
        run.loaded.set()
    up = scene.up
    events = scene.all_events
    knots = event_knots(scene, takes)       # each performer's events in source order
    loaded = [dataclasses.replace(t, keyframes=k.frames, event_of=k.events)
              for t, k in zip(takes, knots, strict=True)]
    directions = placement_directions(scene, loaded)
    takes = loaded
    fits: dict[str, orientation.Orientation] = {}
    if scene.orient:
        say("orientation")
        takes, fits = orient_takes(scene, loaded, loaded, knots, directions)
    resolved = resolve_relations(scene, takes, loaded, directions)
    layouts, layout_residual = event_layouts(resolved, scene)

    floors, flights, airborne, lifted = airborne_test(scene, takes)

    say("timing")
    tm = timing.compose_event_timing(
        [(k.frames, k.events) for k in knots], np.array([t.fps for t in takes]), airborne,
        len(events), scene.timing.policy, scene.timing.round_rates, scene.names,
        scene.timing.max_speed_change, [e.title for e in events])

    say("placement")
    shifts, placed = place_all(takes, layouts, up)
    before_layouts, _ = event_layouts(resolve_relations(scene, loaded, loaded, directions),
                                      scene)
    before_shifts = before_translations(loaded, before_layouts, up, shifts[0])

    say("path optimisation")
    results = []
    plants = [contacts.planted_steps(t.feet, t.fps, floors[i], up) for i, t in enumerate(takes)]
    times = [timing.frame_times(t.keyframes, tm.performers[i].rates, tm.performers[i].times,
                                t.n_frames, scene.timing.ramp_s) for i, t in enumerate(takes)]

    def solve(i: int, pull: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        try:
            return edit_paths(takes[i], shifts[i], placed[i], scene.path_params, up,
                              plants[i], pull)
        except np.linalg.LinAlgError as e:
            raise InputError(f"the path problem of {takes[i].name!r} cannot be solved ({e})",
                             file=scene.path, where="[path]",
                             hint="lower path.hold or raise path.gamma") from None

    disps = [solve(i) for i in range(len(takes))]
    reach = _Reaches(scene)
    apart = None
    if scene.path_params.clearance:   # beyond the paper: bodies kept apart (eq. 18-19)
        figures = [_figure(t, *frame_transforms(t, np.zeros_like(t.root), loaded[i],
                                                scene.performers[i].place), scene, reach)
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
        before = Edit(original, np.full(t.n_frames, math.radians(spec_place.yaw_deg)),
                      np.broadcast_to(np.asarray(spec_place.translate, dtype=float)
                                      + before_shifts[i], t.root.shape).copy(),
                      source_roots(loaded[i], spec_place), t.root, up)
        baseline = None
        if t is not loaded[i]:   # naturalness is measured against the turned take
            baseline = edit_of(t, original, np.broadcast_to(shifts[i], t.root.shape).copy(),
                               loaded[i], spec_place)
        results.append(PerformerResult(take=t, after=after, before=before, floor=floors[i],
                                       flight=flights[i], baseline=baseline,
                                       lifted=lifted[i], planted=planted))
    check_output_frames(scene, results)
    result = Result(scene=scene, timing=tm, translations=shifts, placed=tuple(placed),
                    performers=tuple(results), orientation=fits,
                    relation_residual=layout_residual,
                    relations=tuple(r for rows in resolved for r in rows),
                    clearance=measure_clearance(scene, results, tm, apart, reach))
    say("evaluation")
    return dataclasses.replace(result, metrics=measure(result))
