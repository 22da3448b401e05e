"""A crowd scene from a few takes (``kinesync new TAKES --crowd N``): N performers that
reuse the takes in turn, stood on a ring or a grid, each meeting its neighbours in rounds
of ``[[events]]`` (a party, a troupe that changes partners).

Round r (r = 0 .. rounds-1) pairs neighbours: on a ring, performer i with i + 1 for every
even i in even rounds and every odd i in odd rounds (the last with the first where the
count is even), so that each performer meets its left and its right neighbour in turn; on
a grid the rounds go through the four pairings (columns 0-1, 2-3, ... then 1-2, 3-4, ...,
then the same down the rows). Every performer plays its events in round order, so the
events' order is the same in every take (no cycle of order), and two neighbours meet at the
same fraction of their own takes (round r at ``(r + 1) / (rounds + 1)`` of each). Each
meeting is a ``distance`` relation (``meet_m`` between the roots, along the line the
placement gives), or a ``contact`` of two joints. The shared form (``shared``) writes
shared keyframes at the rounds' frames with a relation of every performer to the first
(an offset: their places on the ring or grid), the form of the paper with many performers.

Performers are named after their take and their count (``A1``, ``B1``, ``A2`` ...); each
take's root is centred on its place on the floor (``place.translate``); on a ring each is
turned by its place's angle (the crowd looks the same from every side).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

LAYOUTS = ("ring", "grid")
#: Default spacing of neighbours' places (m); their roots meet this far apart unless told
#: otherwise (a meeting nearer than the spacing draws the whole crowd in: each performer
#: keeps its own path between its meetings, so the places follow the meetings).
SPACING_M = 2.0
ROUNDS = 4
#: The most performers a crowd scene is written for.
MAX_PERFORMERS = 1000


def sites(n: int, layout: str, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The places (n, 2) on the floor (the two ground axes, metres) and the turn of each
    (n,) degrees: a ring whose neighbours are ``spacing`` apart (its angle), or a grid of
    ``ceil(sqrt(n))`` columns, row by row (no turn)."""
    if layout == "ring":
        radius = spacing / (2.0 * math.sin(math.pi / n)) if n > 2 else spacing / 2.0
        ang = 2.0 * math.pi * np.arange(n) / n
        xy = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        return xy, np.degrees(ang)
    cols = math.ceil(math.sqrt(n))
    i = np.arange(n)
    xy = spacing * np.stack([i % cols, i // cols], axis=1).astype(float)
    return xy - xy.mean(axis=0), np.zeros(n)


def rounds_pairs(n: int, layout: str, rounds: int) -> list[list[tuple[int, int]]]:
    """The pairs (i, j) of performers that meet in each round (module docstring)."""
    out: list[list[tuple[int, int]]] = []
    if layout == "ring":
        for r in range(rounds):
            pairs = []
            for i in range(r % 2, n, 2):
                j = i + 1
                if j == n:
                    if n % 2 or n == 2:
                        continue          # an odd ring's last waits; two meet once a round
                    j = 0
                pairs.append((min(i, j), max(i, j)))
            out.append(pairs)
        return out
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    for r in range(rounds):
        phase, odd = divmod(r % 4, 2)
        pairs = []
        if phase == 0:                      # along the rows
            for y in range(rows):
                for x in range(odd, cols - 1, 2):
                    i, j = y * cols + x, y * cols + x + 1
                    if j < n:
                        pairs.append((i, j))
        else:                               # down the columns
            for y in range(odd, rows - 1, 2):
                for x in range(cols):
                    i, j = y * cols + x, (y + 1) * cols + x
                    if j < n:
                        pairs.append((i, j))
        out.append(pairs)
    return out


def check_options(n: int, layout: str, spacing: float, meet_m: float | None,
                  rounds: int) -> float:
    """InputError (naming the option) for a count, layout, spacing, meeting distance or
    round count that cannot make a connected crowd; returns the meeting distance (the
    spacing where none is given)."""
    if layout not in LAYOUTS:
        raise InputError(f"unknown layout {layout!r}", where="--layout",
                         hint=f"use one of {', '.join(LAYOUTS)}")
    if not 2 <= n <= MAX_PERFORMERS:
        raise InputError(f"a crowd has 2 to {MAX_PERFORMERS} performers, not {n}",
                         where="--crowd")
    need = 2 if layout == "ring" else (4 if n > 2 else 1)
    if rounds < need:
        raise InputError(f"a {layout} needs at least {need} rounds for every performer to "
                         f"meet the others through its neighbours, not {rounds}",
                         where="--rounds", hint=f"--rounds {need}")
    meet_m = spacing if meet_m is None else meet_m
    if not spacing > 0:
        raise InputError(f"the spacing must be positive, not {spacing:g}", where="--spacing")
    if not meet_m >= 0:
        raise InputError(f"the meeting distance must not be negative: {meet_m:g}",
                         where="--meet")
    return meet_m


def crowd_tables(data: dict[str, Any], takes: Sequence[Any], n: int, *,
                 layout: str = "ring", spacing: float = SPACING_M, meet_m: float | None = None,
                 rounds: int = ROUNDS, contact: tuple[str, str] | None = None,
                 gap: float = 0.0, shared: bool = False) -> dict[str, Any]:
    """The scene tables of a crowd of ``n`` performers from the bare scene ``data`` (one
    performer per take, :func:`kinesync.tools.suggest.new_scene_tables`) and its takes as
    loaded (``takes``, one each, in that order: their lengths and roots): performer i plays
    take ``i mod len(takes)`` (each take file is read once however many play it). Raises
    InputError for a count, layout or round count that cannot make a connected crowd."""
    from ..geometry import ground_axes, yaw_matrix

    meet_m = check_options(n, layout, spacing, meet_m, rounds)
    up = {"y": 1, "z": 2}[data["scene"].get("up", "y")]
    g = ground_axes(up)
    rows = data["performers"]
    xy, yaw = sites(n, layout, spacing)
    digits = len(str(math.ceil(n / len(rows))))
    names: list[str] = []
    performers: list[dict[str, Any]] = []
    for i in range(n):
        k, take = i % len(rows), takes[i % len(rows)]
        name = f"{rows[k]['name']}{i // len(rows) + 1:0{digits}d}"
        names.append(name)
        centre = np.asarray(take.root, dtype=float).mean(axis=0)
        turned = yaw_matrix(math.radians(float(yaw[i])), up) @ centre
        shift = np.zeros(3)
        shift[list(g)] = xy[i] - turned[list(g)]
        row = {key: v for key, v in rows[k].items() if key not in ("name", "keyframes")}
        performers.append({"name": name, **row,
                           "place": {"yaw_deg": round(float(yaw[i]), 3),
                                     "translate": [round(float(x), 4) for x in shift]}})

    def frame(i: int, r: int) -> int:
        m = takes[i % len(rows)].n_frames
        return int(np.clip(round((m - 1) * (r + 1) / (rounds + 1)), 1, m - 2))

    out: dict[str, Any] = {"scene": dict(data["scene"]), "performers": performers}
    if shared:
        for i, p in enumerate(performers):
            p["keyframes"] = [0] + [frame(i, r) for r in range(rounds)]
        rel = []
        for r in range(rounds):
            for i in range(1, n):
                off = np.zeros(3)
                off[list(g)] = xy[i] - xy[0]
                rel.append({"keyframe": r + 2, "between": [names[0], names[i]],
                            "offset": [round(float(x), 4) for x in off]})
        out["relations"] = rel
        return out
    events = []
    for r, pairs in enumerate(rounds_pairs(n, layout, rounds)):
        for i, j in pairs:
            ev: dict[str, Any] = {"label": f"round {r + 1}: {names[i]} meets {names[j]}",
                                  "at": {names[i]: frame(i, r), names[j]: frame(j, r)}}
            if contact is not None:
                ev["contact"] = {names[i]: contact[0], names[j]: contact[1]}
                if gap:
                    ev["gap"] = gap
            else:
                ev["distance"] = meet_m
            events.append(ev)
    out["events"] = events
    return out


def crowd_text(data: dict[str, Any], comment: str | None = None) -> str:
    """The crowd's tables as a scene file's text (:mod:`kinesync.tools.scene_file`)."""
    from .scene_file import scene_document, scene_text

    sc = data["scene"]
    doc = scene_document(data["performers"], data.get("relations", ()),
                         events=data.get("events", ()), up=sc.get("up", "y"),
                         output_fps=sc.get("output_fps", 60), comment=comment)
    return scene_text(doc)


def load_crowd_takes(data: dict[str, Any], scene_path: Path) -> list[Any]:
    """The takes of the bare scene ``data`` (one per take file), read once each as
    ``kinesync edit`` reads them."""
    from ..scene import check_files, parse_scene
    from ..take import load_take
    from .suggest import _provisional

    rows = data["performers"]
    two = rows if len(rows) > 1 else rows + [{**rows[0], "name": rows[0]["name"] + "_"}]
    prov = parse_scene(_provisional({**data, "performers": two}), scene_path)
    check_files(prov)
    return [load_take(p, prov.up, prov.base_dir) for p in prov.performers[: len(rows)]]
