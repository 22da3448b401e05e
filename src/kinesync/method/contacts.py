"""Floor, foot heights and the airborne test (spec §2.3.2, "airborne segment").

A segment is airborne for a performer if it has *both* feet above ``height`` over the
floor during it (a frame inside, or a step between two such frames; a flight that only
touches its end frame does not count) (skeleton: the foot/toe nodes; mesh only: the bottom of the
frame's bounding box, paper §3.1). Gravity is what a viewer reads in flight, so timing
keeps an airborne segment's original speed.
"""

from __future__ import annotations

import numpy as np

#: Percentile of the per-frame lowest foot height taken as the floor when none is given.
FLOOR_PERCENTILE = 5.0


def lowest_point(feet: np.ndarray, up: int) -> np.ndarray:
    """Per-frame height of the lowest foot, (N,), from foot positions (N, F, 3)."""
    return feet[:, :, up].min(axis=1)


def estimate_floor(bottom: np.ndarray, percentile: float = FLOOR_PERCENTILE) -> float:
    """Floor height from per-frame lowest points (N,): a low percentile, robust to
    marker noise and to a few frames below the floor."""
    return float(np.percentile(bottom, percentile))


def airborne_frames(bottom: np.ndarray, floor: float, height: float) -> np.ndarray:
    """(N,) bool: every foot of the frame is more than ``height`` above ``floor``."""
    return bottom > floor + height


#: Default shortest flight (s, ``[timing] min_flight_s``): both feet above the airborne
#: height for less than this is a marker blip, not a flight. Real salsa blips and glitches
#: last 1-3 frames at 120 fps (8-25 ms); the hop of CMU 131_03 keeps both feet above 10 cm
#: for 17 frames (0.14 s); 0.08 s is 10 frames at 120 fps and 2 at 25 fps.
MIN_FLIGHT_S = 0.08


def flight_runs(flight: np.ndarray) -> np.ndarray:
    """(R, 2) first and last frame (inclusive) of every run of True in ``flight`` (N,)."""
    d = np.diff(np.concatenate([[0], np.asarray(flight, dtype=np.int8), [0]]))
    return np.column_stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1])


def drop_short_flights(flight: np.ndarray, min_frames: int) -> np.ndarray:
    """``flight`` (N,) without its runs shorter than ``min_frames`` frames."""
    runs = flight_runs(flight)
    keep = runs[runs[:, 1] - runs[:, 0] + 1 >= min_frames]
    d = np.zeros(len(flight) + 1, dtype=np.int64)
    np.add.at(d, keep[:, 0], 1)
    np.add.at(d, keep[:, 1] + 1, -1)
    return np.cumsum(d[:-1]) > 0


def min_flight_frames(min_flight_s: float, fps: float) -> int:
    """Frames a run needs to last ``min_flight_s`` (a run of n frames lasts n / fps)."""
    return int(np.ceil(min_flight_s * fps - 1e-9))


def airborne_segments(flight: np.ndarray, keyframes: np.ndarray) -> np.ndarray:
    """(n-1,) bool per inner segment [K_k, K_{k+1}]: the performer is in flight *during*
    it (spec §2.3.2, Table 1): some frame strictly inside is airborne, or some step
    i -> i+1 of it has both frames airborne. A flight that only touches the segment at an
    end frame (a takeoff keyframe on the first flight frame, a landing keyframe on the
    last) belongs to the neighbouring segment, not to this one. Vectorised with
    cumulative counts."""
    f = np.asarray(flight, dtype=bool)
    k = np.asarray(keyframes, dtype=np.int64)
    frames = np.concatenate([[0], np.cumsum(f.astype(np.int64))])
    steps = np.concatenate([[0], np.cumsum((f[:-1] & f[1:]).astype(np.int64))])
    inside = frames[k[1:]] - frames[k[:-1] + 1]          # frames K_k+1 .. K_{k+1}-1
    both = steps[k[1:]] - steps[k[:-1]]                  # steps K_k .. K_{k+1}-1
    return (inside > 0) | (both > 0)


#: Foot contact ("low and slow"): height above the floor and horizontal speed thresholds.
CONTACT_HEIGHT = 0.05   # m
CONTACT_SPEED = 0.20    # m/s


def contact_steps(feet: np.ndarray, fps: float, floor: float, up: int,
                  height: float = CONTACT_HEIGHT, speed: float = CONTACT_SPEED) -> np.ndarray:
    """(N-1, F) bool: foot f is in contact over the step from source frame i to i+1 —
    both ends lower than ``height`` above ``floor`` and the horizontal speed
    ``|p_f(i+1) - p_f(i)|_h * fps`` below ``speed``."""
    low = feet[:, :, up] - floor < height
    step = np.diff(feet, axis=0)
    step[..., up] = 0.0
    v = np.linalg.norm(step, axis=-1) * fps
    return low[:-1] & low[1:] & (v < speed)


def planted_steps(feet: np.ndarray | None, fps: float, floor: float, up: int) -> np.ndarray | None:
    """(N-1,) bool: some foot is in contact over step i -> i+1 (None without feet)."""
    if feet is None:
        return None
    return np.asarray(contact_steps(feet, fps, floor, up).any(axis=1))
