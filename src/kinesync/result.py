"""The result of the method: small frozen dataclasses over arrays (the core's data model).

:class:`Result` is what :func:`kinesync.compose.compose` returns and what the writers, the
metrics, the report and the viewer read; nothing here computes a step of the method.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from .method import timing
from .method.orientation import Orientation
from .scene import Scene
from .take import Take
from .timeline import Edit, Timeline, sample_timeline

if TYPE_CHECKING:
    from .contract import Summary
    from .sound import SceneSound


@dataclass(frozen=True)
class PerformerResult:
    """One performer's edit: ``after`` (the composition), ``before`` (unedited: the take as
    the scene places it, original timing, eq. 4 translation only) and ``baseline`` (the
    turned take at its original timing, when the orientation fit turned it), each an
    :class:`~kinesync.timeline.Edit` with the rigid transform of every source frame;
    ``floor`` and ``flight`` (N,) from the airborne test."""

    take: Take
    after: Edit
    before: Edit
    floor: float
    flight: np.ndarray
    baseline: Edit | None = None
    planted: np.ndarray | None = None
    lifted: np.ndarray | None = None   # (N,) both feet up, before the minimum flight duration

    @property
    def unedited(self) -> Edit:
        """The take as the path edit starts from it (after the fitted orientation, a rigid
        turn that slides no foot), at its original timing: the reference of the
        naturalness metrics. Equal to ``before`` when the take was not turned."""
        return self.baseline if self.baseline is not None else self.before

    @property
    def name(self) -> str:
        return self.take.name

    @property
    def edited_root(self) -> np.ndarray:
        return self.take.root + self.after.displacement


@dataclass(frozen=True)
class Result:
    """Everything the method computed for a scene: ``timing`` the output time of every
    event and each performer's rates between its events; ``translations`` (P, 3) eq. 4's
    translation of every performer (the paper's ``l`` is row 0); ``placed`` per performer
    (m, 3) the placed roots at its knots (its events in source order); ``relations`` every
    relation as the root offset it asked (contacts and distances resolved); ``metrics``
    what the evaluation step measured (set once, by :func:`kinesync.compose.compose`)."""

    scene: Scene
    timing: timing.EventTiming
    translations: np.ndarray
    placed: tuple[np.ndarray, ...]
    performers: tuple[PerformerResult, ...]
    metrics: dict[str, Any] = field(default_factory=dict)
    orientation: dict[str, Orientation] = field(default_factory=dict)  # fitted turns
    relation_residual: np.ndarray | None = None  # per event, inconsistent relations
    relations: tuple[Any, ...] = ()   # compose.ResolvedRelation, in event order
    clearance: dict[str, Any] | None = None  # method.clearance.measure: after, before, apart
    sound: SceneSound | None = None  # the scene's sounds as read (kinesync.sound.attach)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.performers)

    @cached_property
    def summary(self) -> Summary:
        """The summary of this result (``report.json`` less what the writer adds: its
        files, provenance, the sound's mix) as plain JSON values, computed once
        (:func:`kinesync.summary.report_dict`): the writer, the CLI's tables, the viewer's
        page, the studio and batch all read this one. Shared: copy what you change."""
        from .summary import plain_report

        return plain_report(self)

    def timeline(self, which: str = "after") -> Timeline:
        """The composition (``after``) or the unedited one (``before``) at the output rate."""
        edits = [getattr(p, which) for p in self.performers]
        return sample_timeline(self.names, [p.take.root for p in self.performers], edits,
                               self.scene.output_fps)
