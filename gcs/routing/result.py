"""The result every planner returns: a status, never ``None``."""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["PlanResult", "PlanStatus", "path_length_px"]


class PlanStatus(str, enum.Enum):
    """Outcome of a planning call.

    ``EXACT``: the path ends at the requested goal. ``APPROXIMATE``: it ends at an
    intermediate goal (the goal is off the mapped area or not connected to the start
    on the current map). ``UNREACHABLE``: no road path leads anywhere useful.
    """

    EXACT = "exact"
    APPROXIMATE = "approximate"
    UNREACHABLE = "unreachable"


def path_length_px(path: npt.ArrayLike) -> float:
    """Euclidean length of a polyline ``(N, 2)`` in pixels (0 for fewer than 2 points)."""
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """A planned route in raster pixel coordinates ``(x, y)`` = ``(col, row)``.

    Attributes
    ----------
    status : PlanStatus
        ``exact`` | ``approximate`` | ``unreachable``.
    path : tuple of (float, float)
        Vertices from start to ``goal``; empty when unreachable.
    length_px : float
        Polyline length in pixels (``inf`` when unreachable).
    goal : (float, float)
        The goal the path actually ends at (an intermediate goal when approximate).
    planner : str
        Planner name (``"rrt"``, ``"astar"``, ``"thesis-rrt"`` ...).
    ms : float
        Wall time spent planning, milliseconds (measured by the caller of the core).
    stats : dict
        Planner-specific counters (iterations, nodes, raw length, ...).
    """

    status: PlanStatus
    path: tuple[tuple[float, float], ...]
    length_px: float
    goal: tuple[float, float]
    planner: str
    ms: float = 0.0
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether there is a path (exact or approximate)."""
        return self.status is not PlanStatus.UNREACHABLE

    @property
    def array(self) -> npt.NDArray[np.float64]:
        """The path as an ``(N, 2)`` float array."""
        return np.asarray(self.path, float).reshape(-1, 2)

    @classmethod
    def from_path(
        cls,
        status: PlanStatus,
        path: npt.ArrayLike,
        *,
        goal: tuple[float, float],
        planner: str,
        ms: float = 0.0,
        stats: dict[str, Any] | None = None,
    ) -> PlanResult:
        """Build a result from an ``(N, 2)`` array, computing ``length_px``."""
        p = np.asarray(path, float).reshape(-1, 2)
        pts = tuple((float(x), float(y)) for x, y in p)
        length = path_length_px(p) if status is not PlanStatus.UNREACHABLE else math.inf
        return cls(status, pts, length, (float(goal[0]), float(goal[1])), planner, ms, dict(stats or {}))

    @classmethod
    def unreachable(
        cls, *, goal: tuple[float, float], planner: str, ms: float = 0.0, reason: str = "", **stats: Any
    ) -> PlanResult:
        """A result with no path; ``stats['reason']`` says why."""
        st = dict(stats)
        if reason:
            st["reason"] = reason
        return cls(PlanStatus.UNREACHABLE, (), math.inf, (float(goal[0]), float(goal[1])), planner, ms, st)

    def with_(self, **changes: Any) -> PlanResult:
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """The ``gcs route --json`` fields."""
        return {
            "status": self.status.value,
            "path": [[round(x, 2), round(y, 2)] for x, y in self.path],
            "length_px": None if math.isinf(self.length_px) else round(self.length_px, 3),
            "goal": [round(self.goal[0], 2), round(self.goal[1], 2)],
            "planner": self.planner,
            "ms": round(self.ms, 2),
        }
