"""The explorer's decisions as pure step functions: pick a frontier, plan, first waypoint, events.

The explorer's state machine (:mod:`topomap.planning.explorer_state`) calls these at 5 Hz and
``robot.explorer`` does all I/O; nothing here keeps time or state. One decision (paper
Sec. III-D):

1. the active frontier nodes (:func:`topomap.frontiers.active_frontier_nodes`, zone only) that
   the robot can reach over traversable edges (:func:`topomap.planning.astar.traversable_edges`)
   without leaving the zone are the candidates;
2. the candidate with the least turn-then-drive time from the robot's pose is selected
   (:class:`Selection.EUCLIDEAN` ranks by distance instead, for comparison; ``PATH_TIME`` and
   ``TOUR`` rank on the planning graph, :mod:`topomap.planning.selection`);
3. A* gives the path, and only its first waypoint (the node after the last one within the
   arrival radius) goes to the goal controller; a waypoint far off the heading is first turned
   to on the spot (:func:`needs_alignment`), as the kinematic cost assumes. On arrival the
   explorer replans; on a goal timeout or an intervention the edge toward the waypoint is
   marked untraversable (:func:`mark_untraversable`) and the explorer replans;
4. when no candidate is left, cells whose frontier node could not be reached get another
   candidate node (:func:`frontiers_to_retry`, up to ``FrontierConfig.max_candidates`` per
   cell); when none is left either, the run is done.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.config import FrontierConfig
from topomap.errors import ConfigError
from topomap.frontiers import GridExtent, active_frontier_nodes, map_grid
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.astar import Adjacency, Path, map_adjacency, plan_path
from topomap.planning.heuristic import Selection, bearing_errors_rad, selection_costs
from topomap.planning.selection import SelectionGraph, path_times_s, tour_choice

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
CodeArray = npt.NDArray[np.int8]


INCIDENT_RADIUS_M = 0.5
"""Default :attr:`ExploreConfig.incident_radius_m`: chosen on validation sites 301-304
(``docs/explore/README.md``, "Fewer interventions")."""
CONFIDENCE_COST_M = 0.0
"""Default :attr:`ExploreConfig.confidence_cost_m` (off)."""
RECHECK_P = 0.5
"""Default :attr:`ExploreConfig.recheck_p`: chosen on validation sites 301-304 with
:data:`HEADING_CHECK_M` (``docs/explore/README.md``, "Looking again on the way")."""
HEADING_CHECK_M = 1.0
"""Default :attr:`ExploreConfig.heading_check_m`."""


@dataclass(frozen=True, slots=True)
class ExploreConfig:
    """How the explorer chooses and pursues frontiers."""

    selection: Selection = Selection.KINEMATIC
    """Frontier ranking: the paper's turn-then-drive time (default), straight-line distance, or
    one on the planning graph (path time, an open tour over frontier clusters)."""
    max_speed_mps: float = 1.0
    """Top speed used by the kinematic cost (the robot config's v_max)."""
    max_turn_radps: float = 1.0
    """Top turn rate used by the kinematic cost (the robot config's omega_max)."""
    arrival_radius_m: float = 0.5
    """A waypoint is reached when the robot is this close to it (horizontally)."""
    goal_timeout_s: float = 30.0
    """A waypoint not reached after this long marks its edge untraversable (π_θ gave up)."""
    stall_s: float = math.inf
    """A waypoint the robot has come no :attr:`stall_progress_m` closer to for this long counts
    as a goal timeout at once (off by default: ``math.inf``). A goal controller that stops
    (the oracle's finds no path) or pushes against a trunk otherwise waits out the whole
    ``goal_timeout_s``: 66 timeouts cost the oracle 33 of its 120 minutes on 1 ha site 9101.
    Measured on 1 ha dev site 9201 (oracle, 60 min): 10 s drove 1,966 m instead of 1,737 m but
    failed 50 waypoints instead of 30, and covered 31.0 % instead of 30.7 %: no gain, so off."""
    stall_progress_m: float = 0.25
    """Coming this much closer to the waypoint than ever before counts as progress."""
    align_above_rad: float = math.radians(60.0)
    """A waypoint given more than this off the robot's heading is first turned to on the spot,
    as the kinematic cost assumes (turn, then drive), before the goal controller drives;
    ``math.inf`` leaves every waypoint to the controller."""
    align_within_rad: float = math.radians(15.0)
    """The on-the-spot turn ends when the waypoint is within this of the heading."""
    driven_edge_strikes: int = 3
    """A DRIVEN edge (one the robot has driven: traversable by evidence) is marked
    untraversable only after this many failures on it (timeouts or interventions); any other
    edge after the first. Marking a driven edge at once can cut the map in two where π_θ
    failed once in a tight passage it had already come through."""
    has_second_tries: bool = True
    """When no frontier is reachable any more, what the run ruled out after its own failures
    (its untraversable marks, its abandoned frontier nodes) gets one more try each, on the way to
    the frontier they would reopen (:func:`second_try`): π_θ fails at random, and one failure in
    a passage otherwise cuts off the region behind it for the rest of the run."""
    confidence_cost_m: float = CONFIDENCE_COST_M
    """Plan with Trav_θ's probability p as a cost: an edge planned on its prediction (not
    driven) costs its length plus this many metres times -ln p, so that of two ways the planner
    takes the one the model is surer of (p = 0.6 costs 0.51 of these metres, p = 0.95 0.05).
    0 plans on length alone, as the paper does."""
    incident_radius_m: float = INCIDENT_RADIUS_M
    """Plan on no predicted edge that passes this close to where an intervention happened
    earlier in the run (:mod:`topomap.planning.incidents`); driven edges stay usable. 0 plans
    as the paper does: only the failed edge itself is marked."""
    recheck_p: float = RECHECK_P
    """While the robot drives a predicted edge, Trav_θ scores the hop again at every tick from
    the robot's own view (the camera that sees the waypoint nearest its centre, the waypoint as
    goal). Below this probability the robot stops itself before the hazard it now sees: the
    edge counts a failure, as after a goal timeout, and the explorer replans; no human is
    needed. 0 never looks again, as the paper: an edge is judged once, from its nodes' images."""
    recheck_min_m: float = 1.0
    """No re-check once the waypoint is this close: it drops out of the cameras' view, and
    goals that near are not what Trav_θ learned from (its edges are 1 to 3 m long)."""
    heading_check_m: float = HEADING_CHECK_M
    """With :attr:`recheck_p`, also score the point this far straight ahead of the robot, on
    every hop (driven edges too), and stop below ``recheck_p`` as well: the goal controller
    heading into something. 0: only the waypoint is looked at again."""
    recheck_second_tries: bool = True
    """Look again on second tries too. False drives a reopened mark or frontier without a
    re-check (more coverage, more interventions)."""
    frontier_strikes: int = 2
    """A frontier node is abandoned (no longer a candidate; its cell may get another point)
    after this many failed last hops into it. Each failure marks the edge it was driven over, so
    the next try comes over another edge, from another side."""

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_turn_radps", "arrival_radius_m", "goal_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"ExploreConfig.{name}={value!r} must be a positive number")
        if not (math.isfinite(self.incident_radius_m) and self.incident_radius_m >= 0):
            raise ConfigError(
                f"ExploreConfig.incident_radius_m={self.incident_radius_m!r} must be >= 0"
            )
        if not (math.isfinite(self.confidence_cost_m) and self.confidence_cost_m >= 0):
            raise ConfigError(
                f"ExploreConfig.confidence_cost_m={self.confidence_cost_m!r} must be >= 0"
            )
        if not 0.0 <= self.recheck_p < 1.0:  # NaN fails too
            raise ConfigError(f"ExploreConfig.recheck_p={self.recheck_p!r} must be in [0, 1)")
        if not (math.isfinite(self.heading_check_m) and self.heading_check_m >= 0):
            raise ConfigError(
                f"ExploreConfig.heading_check_m={self.heading_check_m!r} must be >= 0"
            )
        for name in ("stall_s", "stall_progress_m", "recheck_min_m"):
            if not getattr(self, name) > 0:  # NaN fails too
                raise ConfigError(f"ExploreConfig.{name}={getattr(self, name)!r} must be > 0")
        for name in ("driven_edge_strikes", "frontier_strikes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"ExploreConfig.{name}={getattr(self, name)!r} must be >= 1")
        if not (0 < self.align_within_rad <= self.align_above_rad):
            raise ConfigError(
                f"ExploreConfig.align_within_rad={self.align_within_rad!r} must be > 0 and at "
                f"most align_above_rad={self.align_above_rad!r}"
            )


class Event(Enum):
    """What happened to the current waypoint; each one triggers a replan."""

    ARRIVED = "arrived"
    GOAL_TIMEOUT = "goal_timeout"
    """The goal controller did not reach the waypoint in time: the edge is untraversable."""
    INTERVENTION = "intervention"
    """A human (or the simulator's supervisor) stopped the robot: the edge is untraversable."""


@dataclass(frozen=True, slots=True)
class Decision:
    """The outcome of one planning step."""

    frontier: int | None
    """The selected frontier node; None when no reachable frontier is left (done)."""
    path: Path | None
    """The A* path from the start node to the frontier."""
    candidates: IndexArray
    """(c,) reachable active frontier nodes that were ranked."""
    active: IndexArray
    """(f,) all active frontier nodes in the zone, reachable or not."""
    hop: int = 1
    """Position on the path of the waypoint: the node after the last within the arrival radius."""

    @property
    def is_done(self) -> bool:
        """No reachable frontier is left in the zone: exploration ends."""
        return self.frontier is None

    @property
    def waypoint(self) -> int | None:
        """The path node after the last within the arrival radius (the only one sent to π_θ)."""
        if self.path is None or len(self.path.nodes) < 2:
            return None
        return int(self.path.nodes[self.hop])

    @property
    def edge(self) -> int | None:
        """The map edge into :attr:`waypoint` (marked untraversable if it cannot be driven)."""
        if self.path is None or len(self.path.edges) == 0:
            return None
        return int(self.path.edges[self.hop - 1])


def zone_nodes(topo: TopoMap, frontiers: FrontierConfig) -> BoolArray:
    """(N,) True for nodes inside the R x R zone around the first visited node."""
    grid = map_grid(topo, frontiers, GridExtent.ZONE)
    if grid is None:
        return np.zeros(topo.num_nodes, dtype=bool)
    inside: BoolArray = grid.contains(grid.cells_of(topo.positions))
    return inside


def reachable_frontiers(
    topo: TopoMap, adjacency: Adjacency, start: int, frontiers: FrontierConfig
) -> tuple[IndexArray, IndexArray]:
    """Active frontier nodes (f,) in the zone, and those (c,) connected to ``start``."""
    active = active_frontier_nodes(topo, frontiers, GridExtent.ZONE)
    if len(active) == 0:
        return active, active
    reachable: IndexArray = active[adjacency.reached_from(start)[active]]
    return active, reachable


def select_frontier(
    topo: TopoMap,
    candidates: IndexArray,
    xy_m: FloatArray,
    yaw_rad: float,
    config: ExploreConfig,
    graph: SelectionGraph | None = None,
) -> int | None:
    """The candidate node with the least cost under ``config.selection``; ties -> lowest index.

    ``TOUR`` takes the candidate of least path time in the first cluster of its tour.

    Args:
        topo: the map.
        candidates: (c,) frontier node indices.
        xy_m: (2,) robot position, map frame.
        yaw_rad: robot heading.
        config: selection and the kinematic limits.
        graph: the planning graph and start node, needed by ``PATH_TIME`` and ``TOUR``
            (:attr:`Selection.needs_graph`); :func:`plan_next` passes its own.

    Raises:
        ValueError: a graph ranking without ``graph``.
    """
    if len(candidates) == 0:
        return None
    order = np.sort(np.asarray(candidates, dtype=np.int64))
    if not config.selection.needs_graph:
        costs = selection_costs(
            config.selection,
            xy_m,
            yaw_rad,
            topo.positions[order],
            config.max_speed_mps,
            config.max_turn_radps,
        )
        return int(order[int(np.argmin(costs))])
    if graph is None:
        raise ValueError(f"selection {config.selection.value!r} needs the planning graph")
    is_least_only = config.selection is Selection.PATH_TIME
    times = path_times_s(
        graph,
        xy_m,
        yaw_rad,
        order,
        config.max_speed_mps,
        config.max_turn_radps,
        is_least_only=is_least_only,
    )
    if is_least_only:
        return int(order[int(np.argmin(times))])
    return int(order[tour_choice(topo, graph, order, times, config.max_speed_mps)])


def nearest_visited_node(topo: TopoMap, xy_m: FloatArray) -> int | None:
    """The visited node horizontally nearest to ``xy_m`` (2,); None in an empty map."""
    visited = np.flatnonzero(topo.visited_mask)
    if len(visited) == 0:
        return None
    d = np.linalg.norm(topo.positions[visited, :2] - np.asarray(xy_m)[:2], axis=1)
    return int(visited[int(np.argmin(d))])


def start_node(topo: TopoMap, xy_m: FloatArray, reached: int | None, radius_m: float) -> int | None:
    """The node a replan starts from: the waypoint just reached, else the nearest visited node.

    A waypoint counts as reached within ``radius_m``, where another node may stand nearer (nodes
    are d apart, and taken wherever the robot was put back). Starting from that nearer node can
    send the robot back over the hop it just drove: from the node nearest the waypoint the
    shortest path may lead away from the waypoint (its edge to the waypoint untraversable), and
    at the arrival there the node nearest is the one it came from, so two waypoints alternate
    for as long as the run lasts. From the reached waypoint the rest of the same path is still
    shortest, so every arrival is progress. ``reached`` counts only while it is a visited node
    within ``radius_m`` of ``xy_m``; None in an empty map.
    """
    if (
        reached is not None
        and 0 <= reached < topo.num_nodes
        and bool(topo.visited_mask[reached])
        and float(np.linalg.norm(topo.positions[reached, :2] - np.asarray(xy_m)[:2])) <= radius_m
    ):
        return reached
    return nearest_visited_node(topo, xy_m)


def is_node_due(
    topo: TopoMap | None,
    xy_m: FloatArray,
    last_node_xy: FloatArray | None,
    spacing_m: float,
) -> bool:
    """Whether the robot at ``xy_m`` (2,) takes a new node (the paper's one every d metres).

    A node is due once the robot is ``spacing_m`` from the last one, unless a visited node of
    ``topo`` already stands within half that: after a put-back the robot drives again onto the
    spot where its previous try added a node, and a node stacked there each time gives every
    try fresh edges to fail on (a run then loops on one obstacle until its time runs out).
    """
    if last_node_xy is None:
        return True
    if float(np.linalg.norm(np.asarray(xy_m)[:2] - last_node_xy[:2])) < spacing_m:
        return False
    nearest = None if topo is None else nearest_visited_node(topo, xy_m)
    if nearest is None or topo is None:
        return True
    gap = float(np.linalg.norm(topo.positions[nearest, :2] - np.asarray(xy_m)[:2]))
    return gap >= 0.5 * spacing_m


@dataclass(frozen=True, slots=True)
class PlanRequest:
    """What every plan starts from: the map, the robot's node and pose, and the settings."""

    topo: TopoMap
    frontiers: FrontierConfig
    start: int
    """The visited node the path starts at (the one nearest the robot)."""
    xy_m: FloatArray
    """(2,) the robot's position, map frame."""
    yaw_rad: float
    config: ExploreConfig
    confidence: FloatArray | None = None
    """(E,) the probability that each edge is traversable as planning knows it: Trav_θ's for
    predicted edges, 1 for the rest; None takes every usable edge as certain. Used only with
    ``config.confidence_cost_m`` > 0."""
    near_incidents: BoolArray | None = None
    """(E,) edges that pass within ``config.incident_radius_m`` of where an earlier
    intervention happened (:mod:`topomap.planning.incidents`); None: none."""


def incident_edges(request: PlanRequest) -> BoolArray | None:
    """(E,) predicted edges too close to an earlier intervention to plan on; None: none.

    Driven edges stay usable: the robot has been over them.
    """
    near = request.near_incidents
    if near is None or not near.any():
        return None
    out: BoolArray = near & (request.topo.edge_kinds != EdgeKind.DRIVEN.code)
    return out if out.any() else None


def doubt_cost_m(topo: TopoMap, confidence: FloatArray | None, cost_m: float) -> FloatArray | None:
    """(E,) metres added to each edge's length for doubt: ``cost_m * -ln p``, 0 for driven edges.

    None (plan on lengths alone) without ``confidence`` or with ``cost_m`` 0.
    """
    if confidence is None or cost_m == 0.0:
        return None
    p = np.clip(np.asarray(confidence, dtype=np.float64), 1e-3, 1.0)
    extra: FloatArray = cost_m * -np.log(p)
    extra[topo.edge_kinds == EdgeKind.DRIVEN.code] = 0.0
    return extra


def plan_next(
    request: PlanRequest,
    current_frontier: int | None = None,
    abandoned: IndexArray | None = None,
) -> Decision:
    """Select the frontier and plan to it from node ``request.start``, the robot at (xy, yaw).

    The path never leaves the zone: nodes outside it are dropped from the planning graph.

    ``abandoned`` (a,) are frontier nodes the robot failed to drive into
    (``config.frontier_strikes`` interventions or goal timeouts on the last hop): they are not
    candidates, as if unreachable, so that one bad point does not cost an intervention per edge
    into it; :func:`frontiers_to_retry` gives their cells another point.

    ``current_frontier`` is the frontier the robot is already heading for. It is kept while it
    is still an active, reachable candidate, and only the path to it is replanned. Without this
    commitment the turn-then-drive ranking oscillates: when the path to the chosen frontier
    starts away from it, the robot faces another frontier at the first waypoint, picks it, and
    turns back at the next one.
    """
    topo, frontiers, start = request.topo, request.frontiers, request.start
    xy_m, config = request.xy_m, request.config
    allowed = zone_nodes(topo, frontiers)
    allowed[start] = True
    extra = doubt_cost_m(topo, request.confidence, config.confidence_cost_m)
    adjacency = map_adjacency(topo, allowed, extra, incident_edges(request))
    active, candidates = reachable_frontiers(topo, adjacency, start, frontiers)
    if abandoned is not None and len(abandoned):
        candidates = candidates[~np.isin(candidates, abandoned)]
    if current_frontier is not None and np.any(candidates == current_frontier):
        frontier: int | None = current_frontier
    else:
        graph = SelectionGraph(adjacency, start, frontiers)
        frontier = select_frontier(topo, candidates, xy_m, request.yaw_rad, config, graph)
    if frontier is None:
        logger.debug(
            "no reachable frontier: %d active, none connected to node %d", len(active), start
        )
        return Decision(None, None, candidates, active)
    path = plan_path(adjacency, start, frontier)
    if path is None:  # connected components said reachable; A* must agree
        raise RuntimeError(f"A* found no path from {start} to connected frontier {frontier}")
    # Nodes already within the arrival radius would count as reached at once and trigger a
    # replan every tick: the waypoint is the node after the last one within it (the frontier at
    # the latest). Not the first node beyond it: where the path doubles back past the robot,
    # that one lies behind, and reaching it makes the node after it the next "first beyond",
    # back and forth for ever.
    distances = np.hypot(*(topo.positions[path.nodes[1:], :2] - np.asarray(xy_m)[:2]).T)
    within = np.flatnonzero(distances <= config.arrival_radius_m)
    hop = min(int(within[-1]) + 2, len(path.nodes) - 1) if len(within) else 1
    return Decision(frontier, path, candidates, active, hop)


@dataclass(frozen=True, slots=True)
class SecondTry:
    """What the run ruled out after its own failures and now tries once more."""

    frontier: int
    """The frontier the reopened way leads to."""
    edges: IndexArray
    """(k,) the run's untraversable marks on the path to it, reopened."""
    is_reopened_frontier: bool
    """The frontier itself had been abandoned (after its failed last hops) and is reopened."""
    forgiven: IndexArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(f,) edges on the path that pass near an earlier incident, planned on once more (only
    when no way without them is left)."""


def second_try(
    request: PlanRequest,
    marked: IndexArray,
    abandoned: IndexArray,
    final: IndexArray | None = None,
) -> SecondTry | None:
    """One more try at what the run's own failures ruled out, or None when nothing is left.

    The frontier is planned as :func:`plan_next` would if the run's own untraversable marks
    ``marked`` (m,) were traversable again and its ``abandoned`` (a,) frontier nodes were
    candidates again, except those in ``final`` (f,) (abandoned after their second try). The
    marks on the path to that frontier, and the frontier itself if it was abandoned, get the
    try. Only when that finds nothing are the edges near earlier incidents
    (``request.near_incidents``) planned on as well; those on the path are ``forgiven``. None
    when no frontier would be reachable even so, or nothing of the run's is in the way.
    """
    marked = np.asarray(marked, dtype=np.int64)
    states = request.topo.edge_states.copy()
    states[marked] = Traversability.TRAVERSABLE.code
    reopened = replace(request, topo=request.topo.with_edge_states(states))
    decision = plan_next(reopened, None, final)
    blocked = incident_edges(request)
    if decision.path is None and blocked is not None:
        decision = plan_next(replace(reopened, near_incidents=None), None, final)
    else:
        blocked = None
    return _reopened_way(decision, marked, abandoned, blocked)


def _reopened_way(
    decision: Decision, marked: IndexArray, abandoned: IndexArray, blocked: BoolArray | None
) -> SecondTry | None:
    """The :class:`SecondTry` of a reopened ``decision``; ``blocked`` edges on it are forgiven."""
    path, frontier = decision.path, decision.frontier
    if path is None or frontier is None:
        return None
    edges: IndexArray = np.intersect1d(path.edges, marked).astype(np.int64)
    forgiven = np.zeros(0, dtype=np.int64)
    if blocked is not None:
        forgiven = np.unique(path.edges[blocked[path.edges]]).astype(np.int64)
    is_reopened = bool(np.isin(frontier, abandoned))
    if len(edges) == 0 and not is_reopened and len(forgiven) == 0:
        return None
    return SecondTry(frontier, edges, is_reopened, forgiven)


def frontiers_to_retry(topo: TopoMap, decision: Decision, frontiers: FrontierConfig) -> IndexArray:
    """Cells (c, 2), sorted, whose unreachable active frontier node may get another candidate.

    A cell may while it has had fewer than ``frontiers.max_candidates`` frontier nodes. The
    explorer calls this when nothing is reachable (``decision.is_done``): a frontier node whose
    edges all came back untraversable (predicted, or marked after a goal timeout) or stayed
    unseen may sit in an obstacle while part of its cell can be driven.
    """
    none = np.zeros((0, 2), dtype=np.int64)
    unreachable = np.setdiff1d(decision.active, decision.candidates)
    grid = map_grid(topo, frontiers, GridExtent.ZONE)
    if grid is None or len(unreachable) == 0:
        return none
    cells = grid.cells_of(topo.positions[unreachable])
    every = grid.cells_of(topo.positions[topo.frontier_mask])
    keys, counts = np.unique(every, axis=0, return_counts=True)
    tries = {(int(i), int(j)): int(c) for (i, j), c in zip(keys, counts, strict=True)}
    is_left = np.array(
        [tries.get((int(i), int(j)), 0) < frontiers.max_candidates for i, j in cells], dtype=bool
    )
    retry: IndexArray = np.unique(cells[is_left], axis=0).astype(np.int64).reshape(-1, 2)
    return retry


def check_waypoint(
    xy_m: FloatArray,
    waypoint_xy_m: FloatArray,
    elapsed_s: float,
    config: ExploreConfig,
    cell_bounds_m: FloatArray | None = None,
) -> Event | None:
    """ARRIVED within the arrival radius, GOAL_TIMEOUT past the timeout, else None (driving).

    Args:
        xy_m: (2,) robot position, map frame.
        waypoint_xy_m: (2+,) the waypoint.
        elapsed_s: time since the waypoint was given.
        config: arrival radius and timeout.
        cell_bounds_m: (2, 2) rows (low, high) of the frontier cell when the waypoint is a
            frontier node: arriving needs the robot inside it too, so that the node taken on
            arrival visits the cell (a frontier node may sit closer than the radius to the
            cell's border).
    """
    xy = np.asarray(xy_m, dtype=np.float64)[:2]
    distance = float(np.hypot(*(np.asarray(waypoint_xy_m)[:2] - xy)))
    is_in_cell = cell_bounds_m is None or bool(
        np.all(xy >= cell_bounds_m[0]) and np.all(xy < cell_bounds_m[1])
    )
    if distance <= config.arrival_radius_m and is_in_cell:
        return Event.ARRIVED
    if elapsed_s > config.goal_timeout_s:
        return Event.GOAL_TIMEOUT
    return None


def bearing_error(xy_m: FloatArray, yaw_rad: float, goal_xy_m: FloatArray) -> float:
    """Signed angle (rad, in [-pi, pi)) to turn the heading ``yaw_rad`` toward ``goal_xy_m``.

    Positive is counter-clockwise (a left turn); 0 when the goal is where the robot stands.
    """
    goal = np.asarray(goal_xy_m, dtype=np.float64)[:2]
    if np.array_equal(goal, np.asarray(xy_m, dtype=np.float64)[:2]):
        return 0.0
    return float(bearing_errors_rad(xy_m, yaw_rad, goal)[0])


def needs_alignment(error_rad: float, is_aligning: bool, config: ExploreConfig) -> bool:
    """Whether to (go on) turning on the spot toward a waypoint ``error_rad`` off the heading.

    A new waypoint starts an on-the-spot turn when it lies more than ``config.align_above_rad``
    off the heading; the turn goes on (``is_aligning``) until it is within
    ``config.align_within_rad``, and the goal controller drives from there.
    """
    limit = config.align_within_rad if is_aligning else config.align_above_rad
    return abs(error_rad) > limit


def is_marked_after_failure(is_driven_edge: bool, failures: int, config: ExploreConfig) -> bool:
    """Whether an edge that has now failed ``failures`` times (this one included) gets marked.

    An edge not yet driven is marked untraversable at its first failure (paper Sec. III-D); a
    DRIVEN edge at its ``config.driven_edge_strikes``-th.
    """
    return failures >= (config.driven_edge_strikes if is_driven_edge else 1)


def mark_untraversable(states: CodeArray, edge: int) -> CodeArray:
    """A copy of edge ``states`` (E,) with ``edge`` UNTRAVERSABLE (a runtime mark)."""
    out: CodeArray = np.array(states, dtype=np.int8, copy=True)
    out[edge] = Traversability.UNTRAVERSABLE.code
    return out
