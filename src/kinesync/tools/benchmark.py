"""The benchmark protocol as a library: a separate capture simulated from a together capture.

See ``../shared/data/README.md`` ("Benchmark protocol"). From a together-captured pair (A, B:
same clock, one world) :func:`simulate_separate` writes a scene in which

- ``A.bvh`` is A itself (optionally trimmed, e.g. the cgspeed T-pose frame 0 of CMU 18_01);
- ``B.bvh`` is B as a performer rehearsing alone would play it: a seeded smooth monotone time
  warp (tempo within ±20 %, changing over a few seconds, :func:`make_warp`), a rigid change
  of place (a turn about the vertical up to ±20° and a shift up to ~1 m), and for
  ``difficulty="hard"`` a slow drift of its path (a few tens of cm over the take);
- ``A_together.bvh`` and ``B_together.bvh`` are the untouched references (trimmed like A);
- ``scene.toml`` has keyframes at interaction moments of the together capture
  (:func:`interaction_keyframes`), mapped into the warped B through the known warp, with the
  true relation B − A (roots) at those keyframes, and ``[evaluation]`` naming the references;
- ``benchmark.json`` records the seed and every random choice.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import ground_axes, yaw_matrix
from ..joints import hand_nodes
from ..options import DIFFICULTIES

#: Largest tempo change of the warp (fraction): tempo in [1 - MAX_TEMPO, 1 + MAX_TEMPO].
MAX_TEMPO = 0.20
#: Smallest spacing of two keyframes (and of keyframe 2 from frame 0), seconds.
MIN_GAP_S = 0.3
#: Hands closer than this (horizontal, metres) are "in close contact".
CONTACT_DISTANCE = 0.20
#: Most keyframes taken from a take (besides frame 0), as in the paper's experiment (12).
MAX_KEYFRAMES = 12


# ------------------------------------------------------------------------------------------
# time warp


@dataclass(frozen=True)
class TimeWarp:
    """A monotone map w from the separate take's clock τ to the together clock t = w(τ),
    tabulated on a fine grid; ``tempo`` = dw/dτ (1.2: B plays 20 % faster)."""

    tau: np.ndarray
    t: np.ndarray
    tempo: np.ndarray
    params: dict[str, Any]

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau, self.tau, self.t)

    def inverse(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.t, self.tau)


def make_warp(rng: np.random.Generator, duration_s: float, *,
              max_change: float = MAX_TEMPO) -> TimeWarp:
    """A smooth monotone time warp covering the together clock [0, ``duration_s``].

    Tempo ``w'(τ) = 1 + a · g(τ) / max|g|`` with ``g = Σ_{m=1..3} c_m sin(2πτ/P_m + φ_m)``,
    periods P_m ~ U(2, 6) s (tempo changes over a few seconds), c_m ~ U(0.5, 1),
    φ_m ~ U(0, 2π) and amplitude a ~ U(max_change/2, max_change), so
    ``|w' − 1| ≤ max_change`` and w is strictly increasing. ``w(τ) = ∫_0^τ w'``."""
    amp = float(rng.uniform(max_change / 2, max_change))
    periods = rng.uniform(2.0, 6.0, 3)
    coef = rng.uniform(0.5, 1.0, 3)
    phase = rng.uniform(0.0, 2 * math.pi, 3)
    span = duration_s / (1.0 - max_change) + 1.0        # τ long enough to reach the end
    tau = np.linspace(0.0, span, max(2001, int(span * 1000) + 1))
    g = (coef[:, None] * np.sin(2 * np.pi * tau[None, :] / periods[:, None]
                                + phase[:, None])).sum(axis=0)
    tempo = 1.0 + amp * g / np.max(np.abs(g))
    t = np.concatenate([[0.0], np.cumsum(0.5 * (tempo[1:] + tempo[:-1]) * np.diff(tau))])
    params = {"amplitude": amp, "periods_s": periods.tolist(), "coefficients": coef.tolist(),
              "phases_rad": phase.tolist(), "tempo_min": float(tempo.min()),
              "tempo_max": float(tempo.max())}
    return TimeWarp(tau=tau, t=t, tempo=tempo, params=params)


# ------------------------------------------------------------------------------------------
# keyframes


def partner_distance(pos_a: np.ndarray, pos_b: np.ndarray, hands_a: list[int],
                     hands_b: list[int], up: int) -> np.ndarray:
    """(N,) horizontal distance between the closest pair of hands (A's hand, B's hand), or
    between the roots when either skeleton has no hand joint."""
    g = ground_axes(up)
    if not hands_a or not hands_b:
        return np.linalg.norm(pos_b[:, 0, g] - pos_a[:, 0, g], axis=1)
    ha = pos_a[:, hands_a][:, :, g]                       # (N, Ha, 2)
    hb = pos_b[:, hands_b][:, :, g]                       # (N, Hb, 2)
    d = np.linalg.norm(ha[:, :, None, :] - hb[:, None, :, :], axis=-1)
    return d.reshape(len(d), -1).min(axis=1)


def interaction_keyframes(dist: np.ndarray, fps: float, *, min_gap_s: float = MIN_GAP_S,
                          contact: float = CONTACT_DISTANCE, max_keys: int = MAX_KEYFRAMES,
                          ) -> tuple[np.ndarray, dict[str, Any]]:
    """Keyframes (together frames, frame 0 first) at interaction moments of a partner
    distance ``dist`` (N,).

    Candidates, in priority order: (1) start and end of close contact (``dist`` crossing
    ``contact``, runs of at least ``min_gap_s``), (2) local minima of ``dist`` smoothed over
    0.1 s, deepest (largest prominence, at least 1 cm) first. A candidate is taken when it is
    at least ``min_gap_s`` from frame 0, from the last frame and from every keyframe taken,
    up to ``max_keys``. If fewer than 3 are found, the midpoints of the largest gaps are added
    (recorded as ``"filler"``)."""
    from scipy.signal import find_peaks

    n = len(dist)
    gap = max(1, int(round(min_gap_s * fps)))
    w = max(1, int(round(0.1 * fps)))
    pad = np.pad(dist, (w // 2, w - 1 - w // 2), mode="edge")
    smooth = np.convolve(pad, np.ones(w) / w, mode="valid")
    close = smooth < contact
    edges = np.flatnonzero(np.diff(close.astype(np.int8))) + 1   # first frame of a new run
    bounds = np.concatenate([[0], edges, [n]])
    runs = [(int(s), int(e)) for s, e in zip(bounds[:-1], bounds[1:], strict=True)
            if close[s] and e - s >= gap]
    contact_c = ([(s, "contact_start") for s, _ in runs]
                 + [(e - 1, "contact_end") for _, e in runs])
    peaks, props = find_peaks(-smooth, prominence=0.01)
    order = np.argsort(-props["prominences"])
    minima_c = [(int(peaks[j]), "closest_approach") for j in order]
    taken: list[tuple[int, str]] = []
    for f, why in contact_c + minima_c:
        if len(taken) >= max_keys:
            break
        if f < gap or f > n - 1 - gap:
            continue
        if all(abs(f - g) >= gap for g, _ in taken):
            taken.append((f, why))
    while len(taken) < 3:
        pts = sorted([0, n - 1] + [f for f, _ in taken])
        widths = np.diff(pts)
        j = int(np.argmax(widths))
        if widths[j] < 2 * gap:
            break
        taken.append(((pts[j] + pts[j + 1]) // 2, "filler"))
    taken.sort()
    frames = np.array([0] + [f for f, _ in taken], dtype=np.int64)
    info = {"method": "hand distance", "reasons": ["first frame"] + [w for _, w in taken],
            "contact_distance_m": contact, "min_gap_s": min_gap_s, "smooth_s": w / fps}
    return frames, info


# ------------------------------------------------------------------------------------------
# the simulation


SCENE_COMMENT = """\
kinesync benchmark scene, generated by kinesync.tools.benchmark.simulate_separate
(seed {seed}, difficulty {difficulty}; every random choice is in benchmark.json).
B.bvh is B of the together capture with its own tempo and place; the references are the
together capture itself."""


def _write_scene(path: Path, *, seed: int, difficulty: str, up: str, fps: float,
                 units: float, ka: list[int], kb: list[int], rel: np.ndarray) -> Path:
    """The benchmark's scene.toml: A and B at keyframes ``ka``/``kb``, the relations
    ``rel[k]`` (metres) of keyframes 2, 3, ... to the micrometre, the output at the capture's
    rate to 6 digits."""
    from .scene_file import Performer, relations_at, write_scene

    rate = float(f"{fps:g}")
    return write_scene(
        path,
        [Performer(name="A", bvh="A.bvh", units=units, keyframes=ka),
         Performer(name="B", bvh="B.bvh", units=units, keyframes=kb)],
        relations_at([round(float(x), 6) for x in r] for r in rel[1:]),
        up=up, output_fps=int(rate) if rate.is_integer() else rate,
        evaluation={"reference": {"A": "A_together.bvh", "B": "B_together.bvh"}},
        comment=SCENE_COMMENT.format(seed=seed, difficulty=difficulty))


def simulate_separate(ref_a: Path, ref_b: Path, *, seed: int, difficulty: str = "easy",
                      units: float, out_dir: Path, a_frames: slice | None = None,
                      up: str = "y", force: bool = False) -> Path:
    """Simulate a separate capture of B from the together capture (``ref_a``, ``ref_b``) and
    write the benchmark scene into ``out_dir``; returns the path of ``scene.toml``.

    ``units`` metres per file unit (CMU 18/19: 0.0254/0.45; salsa ≈ 1.3; hop metres: 1).
    ``a_frames`` trims the together capture (both performers, one clock), e.g.
    ``slice(1, None)`` drops the T-pose frame 0 of CMU 18_01/19_01. ``up`` the up axis.
    Every file goes through the checked writer (:func:`kinesync.io.files.staged_outputs`):
    never onto an input or through a link; one already there with other bytes is replaced
    only with ``force``."""
    from ..io.files import staged_outputs

    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty must be one of {DIFFICULTIES}, got {difficulty!r}")
    with staged_outputs(out_dir, force=force, inputs=[ref_a, ref_b]) as stage:
        _simulate(ref_a, ref_b, seed=seed, difficulty=difficulty, units=units, out=stage,
                  a_frames=a_frames, up=up)
    return Path(out_dir) / "scene.toml"


def _simulate(ref_a: Path, ref_b: Path, *, seed: int, difficulty: str, units: float,
              out: Path, a_frames: slice | None, up: str) -> Path:
    from ..geometry import up_index
    from ..io.bvh import read_bvh, write_bvh

    upi = up_index(up)
    g = ground_axes(upi)
    rng = np.random.default_rng(seed)
    ta = read_bvh(ref_a, metres_per_unit=units)
    tb = read_bvh(ref_b, metres_per_unit=units)
    if ta.n_frames != tb.n_frames:
        raise ValueError(f"a together capture has one clock, but {ref_a} has {ta.n_frames} "
                         f"frames and {ref_b} {tb.n_frames}")
    fps = ta.fps
    keep = np.arange(ta.n_frames)[a_frames if a_frames is not None else slice(None)]
    n = len(keep)
    pa, pb = ta.positions[keep], tb.positions[keep]
    # A and the references: the together capture (trimmed), integer frames copied exactly
    for take, pos, name in ((ta, pa, "A"), (ta, pa, "A_together"), (tb, pb, "B_together")):
        write_bvh(out / f"{name}.bvh", take, source_frames=keep.astype(float),
                  root_m=pos[:, 0], fps=fps)

    # B alone: its own tempo (time warp), its own place (turn + shift), a drift if hard
    duration = (n - 1) / fps
    warp = make_warp(rng, duration)
    n_sep = int(np.floor(warp.inverse(np.array([duration]))[0] * fps + 1e-9)) + 1
    tau = np.arange(n_sep) / fps
    src = np.clip(warp(tau) * fps, 0.0, n - 1)          # fractional trimmed-together frame
    yaw_deg = float(rng.uniform(-20.0, 20.0))
    shift_len = float(rng.uniform(0.3, 1.0))
    shift_dir = float(rng.uniform(0.0, 2 * math.pi))
    shift = np.zeros(3)
    shift[g[0]], shift[g[1]] = shift_len * math.cos(shift_dir), shift_len * math.sin(shift_dir)
    i0 = np.floor(src).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    f = (src - i0)[:, None]
    root = (1 - f) * pb[i0, 0] + f * pb[i1, 0]
    pivot = np.zeros(3)
    pivot[g] = pb[0, 0, g]
    r = yaw_matrix(math.radians(yaw_deg), upi)
    moved = (root - pivot) @ r.T + pivot + shift
    drift_info: dict[str, Any] | None = None
    if difficulty == "hard":
        d_len = float(rng.uniform(0.2, 0.4))
        d_dir = float(rng.uniform(0.0, 2 * math.pi))
        wobble = float(rng.uniform(0.05, 0.15))
        u = tau / tau[-1] if tau[-1] > 0 else tau
        ramp = u * u * (3 - 2 * u)
        side = wobble * np.sin(np.pi * u)
        drift = np.zeros_like(moved)
        drift[:, g[0]] = d_len * ramp * math.cos(d_dir) - side * math.sin(d_dir)
        drift[:, g[1]] = d_len * ramp * math.sin(d_dir) + side * math.cos(d_dir)
        moved = moved + drift
        drift_info = {"length_m": d_len, "direction_rad": d_dir, "sideways_m": wobble,
                      "shape": "smoothstep ramp along direction + sideways sin(pi u)"}
    src_b = keep[0] + src                                 # frames of the original file
    write_bvh(out / "B.bvh", tb, source_frames=src_b, root_m=moved,
              yaw_rad=math.radians(yaw_deg), up=upi, fps=fps)

    # keyframes at interaction moments of the together capture, mapped through the warp
    hands_a, hands_b = hand_nodes(ta.node_names), hand_nodes(tb.node_names)
    dist = partner_distance(pa, pb, hands_a, hands_b, upi)
    ka, kinfo = interaction_keyframes(dist, fps)
    if not (hands_a and hands_b):
        kinfo["method"] = "root distance (no hand joints)"
    kb = np.rint(warp.inverse(ka / fps) * fps).astype(np.int64)
    kb = np.clip(kb, 0, n_sep - 1)
    kb[0] = 0
    # keyframes ≥ 0.3 s apart stay ≥ 0.25 s apart at tempo ≤ 1.2: the order is kept
    assert np.all(np.diff(kb) > 0), kb
    rel = pb[ka, 0] - pa[ka, 0]
    rel[:, upi] = 0.0
    scene = _write_scene(out / "scene.toml", seed=seed, difficulty=difficulty, up=up, fps=fps,
                         units=float(units), ka=[int(x) for x in ka], kb=[int(x) for x in kb],
                         rel=rel)
    record = {
        "seed": seed, "difficulty": difficulty, "units_m": float(units), "up": up,
        "ref_a": str(Path(ref_a).resolve()), "ref_b": str(Path(ref_b).resolve()),
        "a_frames": None if a_frames is None else [a_frames.start, a_frames.stop,
                                                   a_frames.step],
        "fps": fps, "frames": {"together": n, "B_separate": n_sep},
        "warp": warp.params,
        "place": {"yaw_deg": yaw_deg, "pivot_m": pivot.tolist(), "shift_m": shift.tolist(),
                  "shift_length_m": shift_len, "shift_direction_rad": shift_dir},
        "drift": drift_info,
        "keyframes": {"together": ka.tolist(), "A": ka.tolist(), "B": kb.tolist(),
                      "B_source_frame": (src[kb]).tolist(), **kinfo,
                      "hands": {"A": [ta.node_names[i] for i in hands_a],
                                "B": [tb.node_names[i] for i in hands_b]},
                      "partner_distance_m": dist[ka].tolist()},
        "relations_m": rel[1:].tolist(),
    }
    (out / "benchmark.json").write_text(json.dumps(record, indent=2))
    return scene


