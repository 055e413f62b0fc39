"""What one exploration run did: why it ended, its stops, interventions and trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.geometry.geodesy import GeoOrigin
from topomap.planning.explorer_state import InterventionRecord

FloatArray = npt.NDArray[np.float64]


class EndReason(Enum):
    """Why a run ended."""

    EXPLORED = "no reachable frontier left"
    TIME_LIMIT = "time limit"
    SENSORS = "sensors stale"
    INTERRUPTED = "interrupted"
    """Ctrl-C (or SIGTERM under ``topomap explore``): the run ends and its report is written."""


@dataclass(frozen=True, slots=True)
class StopRecord:
    """A safety stop."""

    stamp_ns: int
    reason: str


@dataclass(frozen=True, slots=True)
class RunResult:
    """What happened in one exploration run."""

    map_id: int
    map_name: str
    end: EndReason
    duration_s: float
    nodes: int
    replans: int
    interventions: tuple[InterventionRecord, ...]
    timeouts: tuple[int, ...]
    """Edges marked untraversable after a goal timeout."""
    stops: tuple[StopRecord, ...]
    trajectory: FloatArray
    """(K, 4) estimated x, y (map frame), yaw and time (s) at every tick."""
    origin: GeoOrigin
    frontier_retries: int = 0
    """Candidate frontier nodes added for cells whose frontier node could not be reached."""
    self_stops: tuple[int, ...] = ()
    """Edges the robot stopped itself on when Trav_θ, looking again, called them untraversable."""
    tick_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(K,) wall time of the explorer's own work at each tick (scoring new edges, frontiers,
    planning, store writes, π_θ's step), without the time spent in the robot backend."""
    model_tick_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(K,) the part of :attr:`tick_s` spent in the models (Trav_θ scoring, π_θ's step): what a
    GPU speeds up; the rest grows with the map, if anything does."""
    node_ticks: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """(K,) whether the tick added a node (the heaviest ticks)."""
    peak_rss_mb: float = 0.0
    """Peak resident memory of the process at the run's end (MiB)."""

    def tick_ms(
        self, quantile: float, *, nodes_only: bool = False, without_models: bool = False
    ) -> float:
        """The ``quantile`` (0-1) of :attr:`tick_s` in milliseconds; NaN without ticks.

        ``without_models`` leaves out :attr:`model_tick_s`.
        """
        ticks = self.tick_s - self.model_tick_s if without_models else self.tick_s
        ticks = ticks[self.node_ticks] if nodes_only else ticks
        return float(np.quantile(ticks, quantile) * 1e3) if len(ticks) else math.nan

    @property
    def distance_m(self) -> float:
        """Estimated distance driven (horizontal)."""
        xy = self.trajectory[:, :2]
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0

    @property
    def turned_rad(self) -> float:
        """Estimated total absolute heading change."""
        yaw = self.trajectory[:, 2]
        if len(yaw) < 2:
            return 0.0
        return float(np.abs((np.diff(yaw) + math.pi) % (2 * math.pi) - math.pi).sum())
