"""What the explorer's loop and its state machine tell each other: events in, actions out.

The loop in ``robot.explorer`` turns what it senses into an :data:`ExplorerEvent` for
:func:`topomap.planning.explorer_state.step` and carries out the :data:`ExplorerAction` list
that comes back, in order. :class:`AddNode`, :class:`Replan` and :class:`RetryFrontiers` are
answered with an event (:class:`NodeAdded`, :class:`MapLoaded`, :class:`FrontiersRetried`).
Plain values only: arrays are (2,) or (3,) map-frame coordinates unless said otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from topomap.frontiers import FrontierGrid
from topomap.model import TopoMap, Traversability

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class PlanSnapshot:
    """The explorer's latest plan, published for viewers."""

    stamp_ns: int
    """Backend time of the replan that made it."""
    frontier: int | None
    """The frontier node driven to; None when no reachable frontier was left."""
    path_nodes: tuple[int, ...]
    """Map node indices of the A* path, start to frontier; () without one."""
    waypoint: int | None
    """The node sent to the goal controller."""
    path_length_m: float = 0.0


# --- events: what the loop tells step ------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class Sensed:
    """A tick with fresh sensors and a pose, and no intervention."""

    stamp_ns: int
    xy_m: FloatArray
    """(2,) the robot's position, map frame."""
    yaw_rad: float
    topo: TopoMap | None
    """The run's map as built so far; None before its first node."""
    grid: FrontierGrid | None
    """The frontier occupancy grid; None before the first node."""
    ahead_p: float | None = None
    """Trav_θ's least probability for the goals of
    :func:`~topomap.planning.explorer_state.recheck_goals`, scored from this tick's view;
    None: none asked for, or none in a camera's view."""


@dataclass(frozen=True, slots=True, eq=False)
class Intervened:
    """A human (or the simulator's supervisor) stopped the robot and moved it."""

    interventions: tuple[tuple[int, str], ...]
    """(stamp_ns, cause) of each intervention since the last tick; at least one."""
    topo: TopoMap | None
    """The run's map as built so far; None before its first node."""
    xy_m: FloatArray | None = None
    """(2,) where the robot was last sensed before it was stopped (map frame); None: unknown."""


@dataclass(frozen=True, slots=True, eq=False)
class NodeAdded:
    """The loop took the node :class:`AddNode` asked for."""

    xy_m: FloatArray
    """(2,) where."""


@dataclass(frozen=True, slots=True, eq=False)
class MapLoaded:
    """The store's map with resolved edge states, read back for the :class:`Replan` asked for."""

    stamp_ns: int
    xy_m: FloatArray
    yaw_rad: float
    topo: TopoMap
    has_nodes: bool
    """The run has stored a node."""
    confidence: FloatArray | None = None
    """(E,) the probability each edge is traversable, for planning with doubt as a cost
    (:attr:`~topomap.planning.explore.PlanRequest.confidence`); None: not asked for."""


@dataclass(frozen=True, slots=True)
class FrontiersRetried:
    """The loop gave :class:`RetryFrontiers`' cells new candidate nodes (and stored them)."""

    new_nodes: int


ExplorerEvent = Sensed | Intervened | NodeAdded | MapLoaded | FrontiersRetried


# --- actions: what step asks of the loop ---------------------------------------------------


@dataclass(frozen=True, slots=True)
class Halt:
    """Command zero velocity."""


@dataclass(frozen=True, slots=True)
class Turn:
    """Turn on the spot at ``omega_radps`` (no forward speed) for this tick."""

    omega_radps: float


@dataclass(frozen=True, slots=True, eq=False)
class Drive:
    """Let the goal controller drive toward ``goal_world`` (3,) for this tick."""

    goal_world: FloatArray


@dataclass(frozen=True, slots=True)
class ResetController:
    """Start the goal controller afresh (a new waypoint, or after a put-back)."""


@dataclass(frozen=True, slots=True)
class AddNode:
    """Take a node here with its images, store it and predict its edges; answer NodeAdded."""

    connect_previous: bool


@dataclass(frozen=True, slots=True)
class Replan:
    """Read the map back from the store and answer :class:`MapLoaded`."""


@dataclass(frozen=True, slots=True)
class MarkEdge:
    """Write a runtime mark on ``edge``."""

    edge: int
    state: Traversability
    reason: str


@dataclass(frozen=True, slots=True)
class PublishPlan:
    """The latest plan, for viewers."""

    plan: PlanSnapshot


@dataclass(frozen=True, slots=True, eq=False)
class RetryFrontiers:
    """Give ``cells`` (c, 2) new candidate frontier nodes; answer :class:`FrontiersRetried`."""

    cells: IndexArray


@dataclass(frozen=True, slots=True)
class Finish:
    """No reachable frontier is left: the run is done."""


ExplorerAction = (
    Halt | Turn | Drive | ResetController | AddNode | Replan | MarkEdge | PublishPlan
    | RetryFrontiers | Finish
)  # fmt: skip
