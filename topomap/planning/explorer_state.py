"""The explorer as a state machine: a frozen :class:`ExplorerState` and a pure :func:`step`.

``robot.explorer`` keeps the clock and does the I/O. At each tick it senses and feeds
:func:`step` what happened (an event of :mod:`topomap.planning.explorer_events`); ``step``
returns the next state and the actions that the loop carries out in order, some of which report
back with a new event (a node taken, the map read back for a replan, frontier cells retried).
What ``step`` decides, on top of the planning steps of :mod:`topomap.planning.explore`:

- interventions: the edge being driven counts a failure and is marked untraversable when due
  (:func:`~topomap.planning.explore.is_marked_after_failure`); a failed last hop into the
  frontier counts a strike against it, which is abandoned at ``frontier_strikes``; the next
  node after a put-back does not connect to the previous one, and node spacing counts from the
  nearest visited node there (or every put-back adds a node on the same spot); where it
  happened is remembered, and no replan uses a predicted edge near such a spot
  (``ExploreConfig.incident_radius_m``) until a second try forgives it;
- goals: arrival, or a goal timeout that counts a failure on its edge as an intervention does;
  reaching the frontier forces a node there (the cell is visited); with
  ``ExploreConfig.recheck_p``, a predicted edge that Trav_θ scores below it from the robot's
  view on the way (:func:`recheck_goals`) stops the robot there, and counts a failure as a
  timeout does (a self-stop, before the hazard and without a human);
- replans: the path to the frontier and its first waypoint, turned to on the spot when far off
  the heading; when no frontier is reachable, a start-up scan turn (a quarter turn and a node,
  while the first nodes see no reachable frontier), else new candidate nodes for unreachable
  cells, else a second try at what the run's own failures ruled out, else the end.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from topomap.config import FrontierConfig
from topomap.frontiers import inset_bounds
from topomap.geometry.frames import wrap_angle
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.explore import (
    Event,
    ExploreConfig,
    PlanRequest,
    bearing_error,
    check_waypoint,
    frontiers_to_retry,
    is_marked_after_failure,
    is_node_due,
    nearest_visited_node,
    needs_alignment,
    plan_next,
    second_try,
    start_node,
)
from topomap.planning.explorer_events import (
    AddNode,
    Drive,
    ExplorerAction,
    ExplorerEvent,
    Finish,
    FrontiersRetried,
    Halt,
    Intervened,
    MapLoaded,
    MarkEdge,
    NodeAdded,
    PlanSnapshot,
    PublishPlan,
    Replan,
    ResetController,
    RetryFrontiers,
    Sensed,
    Turn,
)
from topomap.planning.incidents import NearIncidents, update_near

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

SCAN_TOLERANCE_RAD = 0.1
"""A start-up scan turn is complete within this of its heading."""
SCAN_TURN_FRACTION = 0.6
"""A start-up scan turns at this fraction of the robot's top turn rate."""
ALIGN_TURN_FRACTION = 0.8
"""The on-the-spot turn toward a waypoint goes at this fraction of the top turn rate."""


@dataclass(frozen=True, slots=True)
class ExplorerRules:
    """What :func:`step` decides with: the explore settings and the robot's numbers."""

    explore: ExploreConfig
    frontiers: FrontierConfig
    node_spacing_m: float
    """d: a node every this many metres."""
    max_turn_radps: float
    """The robot's top turn rate (its velocity limit), for on-the-spot turns."""
    startup_turns: int = 3
    """Start-up scan: while no frontier is reachable from the first node (its frontiers all
    outside the cameras' views), turn on the spot by a quarter turn and take another node
    there, up to this many times."""


@dataclass(frozen=True, slots=True)
class InterventionRecord:
    """An intervention, with the edge being driven when it happened."""

    stamp_ns: int
    cause: str
    edge: int | None
    is_driven_edge: bool
    """The edge was DRIVEN (known traversable) rather than predicted."""


@dataclass(frozen=True, slots=True, eq=False)
class Goal:
    """The waypoint being driven to."""

    target_world: FloatArray
    """(3,) where the controller drives, map frame."""
    started_ns: int
    waypoint: int | None = None
    """The waypoint node; None for a move that is not a hop of a path."""
    edge: int | None = None
    """The edge toward the waypoint; None for a move that is not a hop of a path."""
    is_aligning: bool = False
    """Turning on the spot toward the waypoint before the goal controller drives."""
    closest_m: float = math.inf
    """The robot's least distance to the target so far."""
    closer_ns: int | None = None
    """When the robot last came ``stall_progress_m`` closer than ever; None: not yet."""


@dataclass(frozen=True, slots=True, eq=False)
class PendingReplan:
    """A replan that found nothing reachable and waits for its frontier cells' new nodes."""

    request: PlanRequest
    active: int
    """Active frontier nodes in the zone."""
    cells: int
    """Unreachable frontier cells given to :class:`RetryFrontiers`."""


@dataclass(frozen=True, slots=True, eq=False)
class ExplorerState:
    """Everything the explorer decided and remembers; replaced whole at each :func:`step`."""

    rules: ExplorerRules
    goal: Goal | None = None
    frontier: int | None = None
    """The frontier being driven to; kept across replans while it stays reachable."""
    reached: int | None = None
    """The waypoint just arrived at: the next replan starts from it (:func:`start_node`)."""
    last_node_xy: FloatArray | None = None
    """(2,) where the last node was taken (node spacing counts from there)."""
    connect_previous: bool = True
    """The next node connects to the previous one (False after a put-back)."""
    is_put_back: bool = False
    """An intervention moved the robot since the last tick."""
    force_node: bool = False
    """Take a node at the next tick whatever the distance (end of a scan turn, a frontier)."""
    scan_turns: int = 0
    """Quarter turns of the start-up scan made so far."""
    scan_target_yaw: float | None = None
    """Heading the start-up scan is turning to; None when not scanning."""
    replans: int = 0
    frontier_retries: int = 0
    """Candidate frontier nodes added for unreachable cells."""
    interventions: tuple[InterventionRecord, ...] = ()
    timeouts: tuple[int, ...] = ()
    """Edges that had a goal timeout, one entry per timeout."""
    self_stops: tuple[int, ...] = ()
    """Edges the robot stopped itself on after a re-check (``ExploreConfig.recheck_p``)."""
    incidents: tuple[tuple[float, float], ...] = ()
    """(x, y) where each intervention happened: the robot's last position before it."""
    near_incidents: NearIncidents | None = None
    """Which edges pass near those incidents, as of the last replan (updated incrementally)."""
    forgiven: frozenset[int] = frozenset()
    """Edges near an incident that a second try planned on once more: no longer blocked."""
    edge_failures: Mapping[int, int] = field(default_factory=dict)
    """Edge -> timeouts and interventions on it so far."""
    marked: frozenset[int] = frozenset()
    """Edges this run marked untraversable (and has not given another try since)."""
    second_tries: frozenset[int] = frozenset()
    """Edges given another try after their mark (each gets one)."""
    final_abandoned: frozenset[int] = frozenset()
    """Frontier nodes reopened once: abandoned for good when they fail again."""
    frontier_failures: Mapping[int, int] = field(default_factory=dict)
    """Frontier node -> failed last hops into it so far."""
    abandoned: tuple[int, ...] = ()
    """Frontier nodes the robot failed to drive into (intervention or timeout on the last hop)."""
    pending: PendingReplan | None = None
    """A replan waiting for :class:`FrontiersRetried`."""


Step = tuple[ExplorerState, list[ExplorerAction]]


def step(state: ExplorerState, event: ExplorerEvent) -> Step:
    """The next state and what the loop must do, in order, after ``event``."""
    match event:
        case Intervened():
            return _intervened(state, event)
        case Sensed():
            return _sensed(state, event)
        case NodeAdded():
            return replace(state, connect_previous=True, last_node_xy=event.xy_m[:2].copy()), []
        case MapLoaded():
            return _replan(state, event)
        case FrontiersRetried():
            return _retried(state, event)


def _intervened(state: ExplorerState, event: Intervened) -> Step:
    actions: list[ExplorerAction] = []
    goal = state.goal
    edge = goal.edge if goal is not None else None
    records = list(state.interventions)
    for stamp_ns, cause in event.interventions:
        is_driven = False
        if edge is not None:
            state, is_driven = _edge_failed(
                state, event.topo, edge, f"intervention: {cause}", actions
            )
        records.append(InterventionRecord(stamp_ns, cause, edge, is_driven))
        logger.info("intervention (%s) on edge %s: replanning", cause, edge)
    if goal is not None and goal.waypoint is not None and goal.waypoint == state.frontier:
        state = _abandon_frontier(state, goal.waypoint)
    incidents = state.incidents
    if event.xy_m is not None:
        incidents = (*incidents, (float(event.xy_m[0]), float(event.xy_m[1])))
    state = replace(
        state,
        interventions=tuple(records),
        incidents=incidents,
        goal=None,
        reached=None,
        connect_previous=False,
        is_put_back=True,
    )
    # The robot was stopped and moved: sense again before mapping the new place.
    return state, [*actions, ResetController(), Halt()]


def _edge_failed(
    state: ExplorerState,
    topo: TopoMap | None,
    edge: int,
    reason: str,
    actions: list[ExplorerAction],
) -> tuple[ExplorerState, bool]:
    """Count a failure on ``edge``; mark it untraversable when due. True if it is DRIVEN."""
    if topo is None:
        raise RuntimeError("an edge was driven before the map had one")
    is_driven = bool(topo.edge_kinds[edge] == EdgeKind.DRIVEN.code)
    failures = state.edge_failures.get(edge, 0) + 1
    state = replace(state, edge_failures={**state.edge_failures, edge: failures})
    if is_marked_after_failure(is_driven, failures, state.rules.explore):
        actions.append(MarkEdge(edge, Traversability.UNTRAVERSABLE, reason))
        state = replace(state, marked=state.marked | {edge})
    else:
        logger.info("driven edge %d failed (%d so far): not marked yet", edge, failures)
    return state, is_driven


def _abandon_frontier(state: ExplorerState, frontier: int) -> ExplorerState:
    """Count a failed last hop into ``frontier``; abandon it at its strikes."""
    failures = state.frontier_failures.get(frontier, 0) + 1
    state = replace(state, frontier_failures={**state.frontier_failures, frontier: failures})
    if failures < state.rules.explore.frontier_strikes:
        logger.info("last hop into frontier node %d failed (%d so far)", frontier, failures)
        return state
    logger.info("frontier node %d abandoned: its cell may get another point", frontier)
    return replace(state, abandoned=(*state.abandoned, frontier), frontier=None)


def _sensed(state: ExplorerState, event: Sensed) -> Step:
    rules = state.rules
    xy, yaw = event.xy_m, event.yaw_rad
    if state.scan_target_yaw is not None:
        error = float(wrap_angle(state.scan_target_yaw - yaw))
        if abs(error) > SCAN_TOLERANCE_RAD:
            turn = SCAN_TURN_FRACTION * rules.max_turn_radps
            return state, [Turn(math.copysign(turn, error))]
        state = replace(state, scan_target_yaw=None, force_node=True)
    actions: list[ExplorerAction] = []
    if state.goal is not None:
        state = _check_goal(state, event, actions)
    if state.is_put_back and event.topo is not None:
        # Put back on ground driven before: spacing counts from the nearest node there, or
        # every put-back adds a node (and r-edges) on the same spot.
        state = replace(state, is_put_back=False)
        nearest = nearest_visited_node(event.topo, xy)
        if nearest is not None:
            state = replace(state, last_node_xy=event.topo.positions[nearest, :2].copy())
    if state.force_node or is_node_due(event.topo, xy, state.last_node_xy, rules.node_spacing_m):
        state = replace(state, force_node=False)
        actions.append(AddNode(state.connect_previous))
    if state.goal is None:
        return state, [*actions, Replan()]
    state, move = _move(state, state.goal, xy, yaw)
    return state, [*actions, move]


def recheck_goals(
    state: ExplorerState, topo: TopoMap | None, position: FloatArray, yaw: float
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """The goals to score again from this tick's view, and whether each is a frontier node.

    (k, 3) points and (k,) flags; k = 0 when the robot should not look again. While the goal
    controller drives a hop of a path: its waypoint, when the edge is predicted (not DRIVEN)
    and the waypoint farther than ``recheck_min_m``
    (:attr:`~topomap.planning.explore.ExploreConfig.recheck_p`); and, with
    ``heading_check_m``, the point that far straight ahead of the robot at ``position`` (3,),
    heading ``yaw``, on any edge; on a second try only with ``recheck_second_tries``. The loop
    answers with :attr:`Sensed.ahead_p`.
    """
    explore, goal = state.rules.explore, state.goal
    goals: list[FloatArray] = []
    is_frontier: list[bool] = []
    if explore.recheck_p == 0.0 or goal is None or goal.edge is None or goal.waypoint is None:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    if goal.is_aligning or topo is None or goal.edge >= topo.num_edges:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    is_second_try = goal.edge in state.second_tries or goal.waypoint in state.final_abandoned
    if is_second_try and not explore.recheck_second_tries:
        # Looking again may be what ruled it out, and it is the last way to what lies behind.
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    here = np.asarray(position, dtype=np.float64).reshape(3)
    distance = float(np.hypot(*(goal.target_world[:2] - here[:2])))
    is_driven = topo.edge_kinds[goal.edge] == EdgeKind.DRIVEN.code
    if not is_driven and distance > explore.recheck_min_m:
        goals.append(goal.target_world)
        is_frontier.append(bool(topo.frontier_mask[goal.waypoint]))
    if explore.heading_check_m > 0 and distance > explore.heading_check_m:
        reach = explore.heading_check_m
        goals.append(here + np.array([reach * math.cos(yaw), reach * math.sin(yaw), 0.0]))
        is_frontier.append(False)
    return np.array(goals, dtype=np.float64).reshape(-1, 3), np.array(is_frontier, dtype=bool)


def _check_goal(
    state: ExplorerState, event: Sensed, actions: list[ExplorerAction]
) -> ExplorerState:
    goal = state.goal
    assert goal is not None
    explore = state.rules.explore
    is_frontier_hop = goal.waypoint is not None and goal.waypoint == state.frontier
    cell_bounds = None
    if is_frontier_hop and event.grid is not None:
        grid = event.grid
        cell_bounds = inset_bounds(grid, grid.cells_of(goal.target_world[:2])[0], 0.0)
    outcome = check_waypoint(
        event.xy_m,
        goal.target_world[:2],
        (event.stamp_ns - goal.started_ns) * 1e-9,
        explore,
        cell_bounds,
    )
    distance = float(np.hypot(*(goal.target_world[:2] - np.asarray(event.xy_m)[:2])))
    if distance <= goal.closest_m - explore.stall_progress_m or goal.closer_ns is None:
        goal = replace(goal, closest_m=min(distance, goal.closest_m), closer_ns=event.stamp_ns)
        state = replace(state, goal=goal)
    elif outcome is None and (event.stamp_ns - goal.closer_ns) * 1e-9 > explore.stall_s:
        logger.info("no progress toward the waypoint in %.0f s", explore.stall_s)
        outcome = Event.GOAL_TIMEOUT
    p = event.ahead_p
    if outcome is None and p is not None and p < explore.recheck_p and goal.edge is not None:
        logger.info("Trav_θ gives edge %d p=%.2f from here: stopping before it", goal.edge, p)
        state, _ = _edge_failed(state, event.topo, goal.edge, f"self-stop: p={p:.2f}", actions)
        state = replace(state, self_stops=(*state.self_stops, goal.edge), goal=None)
        if goal.waypoint is not None and goal.waypoint == state.frontier:
            state = _abandon_frontier(state, goal.waypoint)
        return state
    if outcome is Event.GOAL_TIMEOUT and goal.edge is None:
        logger.info("start-up move timed out")
    elif outcome is Event.GOAL_TIMEOUT and goal.edge is not None:
        state, _ = _edge_failed(state, event.topo, goal.edge, "goal timeout", actions)
        state = replace(state, timeouts=(*state.timeouts, goal.edge))
        logger.info("goal timeout on edge %d: replanning", goal.edge)
        if goal.waypoint is not None and goal.waypoint == state.frontier:
            state = _abandon_frontier(state, goal.waypoint)
    if outcome is Event.ARRIVED:
        state = replace(state, reached=goal.waypoint)
    if outcome is Event.ARRIVED and goal.waypoint is not None and goal.waypoint == state.frontier:
        # Reaching a frontier visits its cell: take a node there even when the last one is
        # closer than d, or the frontier stays active and is chosen again and again.
        state = replace(state, force_node=True, frontier=None)
    if outcome is not None:
        state = replace(state, goal=None)
    return state


def _move(
    state: ExplorerState, goal: Goal, xy: FloatArray, yaw: float
) -> tuple[ExplorerState, Turn | Drive]:
    """Turn on the spot toward a waypoint given far off the heading; Drive once it is ahead.

    Only at the start of a waypoint: from there on the goal controller drives.
    """
    if goal.is_aligning:
        error = bearing_error(xy, yaw, goal.target_world)
        is_aligning = needs_alignment(error, True, state.rules.explore)
        state = replace(state, goal=replace(goal, is_aligning=is_aligning))
        if is_aligning:
            turn = ALIGN_TURN_FRACTION * state.rules.max_turn_radps
            return state, Turn(math.copysign(turn, error))
    return state, Drive(goal.target_world)


def _replan(state: ExplorerState, event: MapLoaded) -> Step:
    """Plan to the next frontier from the store's resolved edge states."""
    rules = state.rules
    topo, xy, yaw = event.topo, event.xy_m, event.yaw_rad
    start = start_node(topo, xy, state.reached, rules.explore.arrival_radius_m)
    state = replace(state, reached=None)
    if start is None:
        raise RuntimeError("replanning before the first node was stored")
    near = None
    radius = rules.explore.incident_radius_m
    if radius > 0 and state.incidents:
        points = np.array(state.incidents, dtype=np.float64)
        found = update_near(state.near_incidents, topo.positions, topo.edges, points, radius)
        state, near = replace(state, near_incidents=found), found.near
        if state.forgiven:
            near = near.copy()
            near[sorted(state.forgiven)] = False
    request = PlanRequest(
        topo, rules.frontiers, start, xy, yaw, rules.explore, event.confidence, near
    )
    decision = plan_next(request, state.frontier, np.array(state.abandoned, dtype=np.int64))
    state = replace(state, replans=state.replans + 1)
    path = decision.path
    plan = PlanSnapshot(
        event.stamp_ns,
        decision.frontier,
        tuple(int(n) for n in path.nodes) if path is not None else (),
        decision.waypoint,
        float(path.length_m) if path is not None else 0.0,
    )
    actions: list[ExplorerAction] = [PublishPlan(plan)]
    if decision.is_done:
        if (
            state.scan_turns < rules.startup_turns
            and event.has_nodes
            and (int(topo.visited_mask.sum()) == state.scan_turns + 1)
        ):
            state = replace(
                state, scan_turns=state.scan_turns + 1, scan_target_yaw=yaw + math.pi / 2.0
            )
            logger.info(
                "%d active frontiers, none reachable from the start: start-up scan turn %d",
                len(decision.active), state.scan_turns,
            )  # fmt: skip
            return state, actions
        cells = frontiers_to_retry(topo, decision, rules.frontiers)
        if len(cells) > 0:
            pending = PendingReplan(request, len(decision.active), len(cells))
            return replace(state, pending=pending), [*actions, RetryFrontiers(cells)]
        state, more = _second_tries(state, request, len(decision.active))
        return state, [*actions, *more]
    assert decision.waypoint is not None and decision.edge is not None
    logger.debug(
        "replan at (%.2f, %.2f): frontier %d (%d candidates), waypoint %d over edge %d",
        xy[0], xy[1], decision.frontier, len(decision.candidates), decision.waypoint,
        decision.edge,
    )  # fmt: skip
    target = topo.positions[decision.waypoint].copy()
    is_aligning = needs_alignment(bearing_error(xy, yaw, target), False, rules.explore)
    goal = Goal(target, event.stamp_ns, decision.waypoint, decision.edge, is_aligning)
    state = replace(state, frontier=decision.frontier, goal=goal)
    state, move = _move(state, goal, xy, yaw)
    return state, [*actions, ResetController(), move]


def _retried(state: ExplorerState, event: FrontiersRetried) -> Step:
    pending = state.pending
    if pending is None:
        raise RuntimeError("FrontiersRetried without a RetryFrontiers to answer")
    state = replace(state, pending=None)
    if event.new_nodes == 0:
        return _second_tries(state, pending.request, pending.active)
    logger.info(
        "%d unreachable frontier cells: %d new candidate frontier nodes, replanning",
        pending.cells, event.new_nodes,
    )  # fmt: skip
    return replace(
        state, frontier=None, frontier_retries=state.frontier_retries + event.new_nodes
    ), []


def _second_tries(state: ExplorerState, request: PlanRequest, active: int) -> Step:
    """Try once more what the run's own failures ruled out; Finish when nothing is left."""
    chance = None
    if state.rules.explore.has_second_tries:
        chance = second_try(
            request,
            np.array(sorted(state.marked - state.second_tries), dtype=np.int64),
            np.array(state.abandoned, dtype=np.int64),
            np.array(sorted(state.final_abandoned), dtype=np.int64),
        )
    if chance is None:
        logger.info("no reachable frontier left (%d active in the zone)", active)
        return state, [Finish()]
    edges, forgiven = chance.edges.tolist(), set(chance.forgiven.tolist())
    actions: list[ExplorerAction] = [
        MarkEdge(edge, Traversability.TRAVERSABLE, "second try after a failure") for edge in edges
    ]
    state = replace(
        state,
        marked=state.marked - set(edges),
        second_tries=state.second_tries | set(edges) | forgiven,
        forgiven=state.forgiven | forgiven,
    )
    if chance.is_reopened_frontier:
        abandoned = list(state.abandoned)
        abandoned.remove(chance.frontier)
        state = replace(
            state,
            abandoned=tuple(abandoned),
            final_abandoned=state.final_abandoned | {chance.frontier},
            frontier_failures={**state.frontier_failures, chance.frontier: 0},
        )
    logger.info(
        "no frontier reachable: another try for frontier node %d%s over edges %s%s",
        chance.frontier, " (reopened)" if chance.is_reopened_frontier else "", edges,
        f" and {sorted(forgiven)} near earlier incidents" if forgiven else "",
    )  # fmt: skip
    return state, actions
