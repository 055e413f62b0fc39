"""The 5 Hz exploration loop: sense, grow the map, predict, plan, drive; store everything at once.

Decisions come from the pure step functions of :mod:`topomap.planning.explore`; this module
keeps time, talks to the :class:`~robot.backends.base.RobotBackend`, the models and the
:class:`~topomap.store.Store`, and logs. Every d metres a node is added with its images
(:class:`topomap.graph.MapBuilder`), Trav_θ (an :class:`EdgeScorer`) predicts its new edges,
and node, images, edges, frontiers and predictions are written to the store before the next
tick, so a crash loses at most the current step. Edge states for planning are read back from
the store (:meth:`~topomap.store.Store.load_map`), so labels that people give while the robot
runs count at the next replan. A goal timeout or an intervention is written as a runtime mark
(UNTRAVERSABLE) on the edge toward the waypoint, and triggers a replan.

Safety: a GPS fix or camera image older than ``SafetyConfig.stale_s`` stops the robot; commands
are clipped to the robot's velocity limits; every stop is logged with its reason and kept in
the run's :class:`RunResult`.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from robot.backends.base import ImageArray, Observation, RobotBackend
from topomap.errors import ConfigError
from topomap.frontiers import inset_bounds
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import (
    make_transform,
    quaternion_from_rotation,
    rotation_from_quaternion,
    wrap_angle,
    yaw_from_quaternion,
)
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import BuiltMap, MapBuilder
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.explore import (
    Decision,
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
from topomap.robot_config import RobotConfig
from topomap.store import Store
from topomap.store.records import ImageRecord, RecordingWrite

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


_SCAN_TOLERANCE_RAD = 0.1
"""A start-up scan turn is complete within this of its heading."""


class EdgeScores(NamedTuple):
    """Trav_θ's output for some edges."""

    edges: dict[int, float]
    """Edge index -> probability that it is traversable."""
    images: tuple[tuple[int, str, int, float], ...]
    """(viewer node, camera, target node, probability) per image that sees the other end."""


class EdgeScorer(Protocol):
    """What the explorer needs from Trav_θ: edge probabilities from the nodes' images."""

    name: str
    """Model name, as registered in the store."""

    def score_edges(
        self,
        built: BuiltMap,
        edges: IndexArray,
        images_of: Callable[[int], Mapping[str, ImageArray]],
    ) -> EdgeScores:
        """Probabilities for ``edges`` (k,) of ``built``; ``images_of(node)`` gives RGB images."""
        ...


class GoalController(Protocol):
    """What the explorer needs from π_θ: an action toward a goal, one control tick at a time."""

    name: str
    needs_images: bool
    """Whether :meth:`select_action` needs the camera images of every tick."""

    def reset(self) -> None:
        """Start afresh: called on every new waypoint."""
        ...

    def select_action(
        self, observation: Observation, T_world_robot: FloatArray, goal_world: FloatArray
    ) -> tuple[float, float]:
        """(v m/s, omega rad/s) toward ``goal_world`` (3,), map frame, robot at (4, 4) pose."""
        ...


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """When the robot must stop."""

    stale_s: float = 1.0
    """A GPS fix or camera image older than this stops the robot."""
    give_up_s: float = 10.0
    """Stale sensors for this long end the run."""

    def __post_init__(self) -> None:
        if not (0 < self.stale_s < self.give_up_s):
            raise ConfigError(
                f"SafetyConfig.stale_s={self.stale_s} must be > 0 and below "
                f"give_up_s={self.give_up_s}"
            )


@dataclass(frozen=True, slots=True)
class ExplorerConfig:
    """The exploration run."""

    explore: ExploreConfig = field(default_factory=ExploreConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    max_duration_s: float = 1800.0
    """The run ends after this much backend time whatever is left."""
    threshold: float = 0.5
    """Predicted probability at or above which an edge is traversable."""
    is_realtime: bool = False
    """Sleep to keep the control rate (robots); False runs as fast as possible (simulator)."""
    jpeg_quality: int = 90
    startup_turns: int = 3
    """Start-up scan: while no frontier is reachable from the first node (its frontiers all
    outside the cameras' views), turn on the spot by a quarter turn and take another node
    there, up to this many times."""

    def __post_init__(self) -> None:
        if not self.max_duration_s > 0:
            raise ConfigError(f"max_duration_s={self.max_duration_s} must be > 0")
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold={self.threshold} must be in (0, 1)")


class EndReason(Enum):
    """Why a run ended."""

    EXPLORED = "no reachable frontier left"
    TIME_LIMIT = "time limit"
    SENSORS = "sensors stale"


@dataclass(frozen=True, slots=True)
class InterventionRecord:
    """An intervention, with the edge being driven when it happened."""

    stamp_ns: int
    cause: str
    edge: int | None
    is_driven_edge: bool
    """The edge was DRIVEN (known traversable) rather than predicted."""


@dataclass(frozen=True, slots=True)
class StopRecord:
    """A safety stop."""

    stamp_ns: int
    reason: str


@dataclass(frozen=True, slots=True)
class PlanSnapshot:
    """The explorer's latest plan, published for viewers (:meth:`Explorer.current_plan`)."""

    stamp_ns: int
    """Backend time of the replan that made it."""
    frontier: int | None
    """The frontier node driven to; None when no reachable frontier was left."""
    path_nodes: tuple[int, ...]
    """Map node indices of the A* path, start to frontier; () without one."""
    waypoint: int | None
    """The node sent to the goal controller."""
    path_length_m: float = 0.0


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


@dataclass
class _Goal:
    target_world: FloatArray
    """(3,) where the controller drives, map frame."""
    started_ns: int
    waypoint: int | None = None
    """The waypoint node; None for the start-up move."""
    edge: int | None = None
    """The edge toward the waypoint; None for the start-up move."""
    is_aligning: bool = False
    """Turning on the spot toward the waypoint before the goal controller drives."""


@dataclass
class _Run:
    """The mutable state of one run (the loop's bookkeeping, not a decision)."""

    builder: MapBuilder
    built: BuiltMap | None = None
    frame: LocalFrame | None = None
    origin: GeoOrigin | None = None
    map_id: int = -1
    stored_nodes: int = 0
    recording_id: int | None = None
    """The run's recording row, created with the first node and extended with each next one."""
    last_node_xy: FloatArray | None = None
    is_put_back: bool = False
    """An intervention moved the robot since the last tick."""
    connect_previous: bool = True
    goal: _Goal | None = None
    frontier: int | None = None
    """The frontier being driven to; kept across replans while it stays reachable."""
    reached: int | None = None
    """The waypoint just arrived at: the next replan starts from it (:func:`start_node`)."""
    replans: int = 0
    start_ns: int | None = None
    stale_since_ns: int | None = None
    interventions: list[InterventionRecord] = field(default_factory=list)
    timeouts: list[int] = field(default_factory=list)
    stops: list[StopRecord] = field(default_factory=list)
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    scan_turns: int = 0
    """Quarter turns of the start-up scan made so far."""
    scan_target_yaw: float | None = None
    """Heading the start-up scan is turning to; None when not scanning."""
    force_node: bool = False
    """Take a node at the next tick whatever the distance (end of a scan turn)."""
    frontier_retries: int = 0
    """Candidate frontier nodes added for unreachable cells."""
    edge_failures: dict[int, int] = field(default_factory=dict)
    """Edge -> timeouts and interventions on it so far."""
    marked: set[int] = field(default_factory=set)
    """Edges this run marked untraversable (and has not given another try since)."""
    second_tries: set[int] = field(default_factory=set)
    """Edges given another try after their mark (each gets one)."""
    final_abandoned: set[int] = field(default_factory=set)
    """Frontier nodes reopened once: abandoned for good when they fail again."""
    frontier_failures: dict[int, int] = field(default_factory=dict)
    """Frontier node -> failed last hops into it so far."""
    abandoned: list[int] = field(default_factory=list)
    """Frontier nodes the robot failed to drive into (intervention or timeout on the last hop)."""


def pose_from_observation(
    observation: Observation, frame: LocalFrame, antenna_m: FloatArray
) -> FloatArray | None:
    """``T_world_robot`` (4, 4) in ``frame`` from GPS and IMU; None before both have arrived.

    The antenna sits at ``antenna_m`` (3,) in base_link, so base_link is the antenna position
    minus the rotated offset.
    """
    if observation.gps is None or observation.imu_orientation_xyzw is None:
        return None
    gps = observation.gps
    antenna = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m).reshape(3)
    R = rotation_from_quaternion(observation.imu_orientation_xyzw)
    return make_transform(R, antenna - R @ antenna_m)


def stale_reason(observation: Observation, safety: SafetyConfig) -> str | None:
    """Why the sensors are too old to drive on, or None when they are fresh."""
    limit_ns = safety.stale_s * 1e9
    now = observation.stamp_ns
    if observation.gps is None:
        return "no GPS fix yet"
    if now - observation.gps.stamp_ns > limit_ns:
        return f"GPS fix older than {safety.stale_s:g} s"
    for name, stamp in observation.image_stamps_ns.items():
        if stamp < 0:
            return f"no image from camera {name!r} yet"
        if now - stamp > limit_ns:
            return f"camera {name!r} image older than {safety.stale_s:g} s"
    return None


class Explorer:
    """One exploration run of a robot into a map of the store (paper Sec. III-D)."""

    def __init__(
        self,
        backend: RobotBackend,
        store: Store,
        robot: RobotConfig,
        scorer: EdgeScorer,
        controller: GoalController,
        *,
        site: str,
        map_name: str,
        origin: GeoOrigin | None = None,
        config: ExplorerConfig | None = None,
        trav_path: str = "",
    ) -> None:
        """Prepare a run; nothing moves until :meth:`run`.

        Args:
            backend: the robot.
            store: where the map goes, node by node.
            robot: cameras, d, r, λ, R, limits, control rate.
            scorer: Trav_θ, or the oracle.
            controller: π_θ, or the oracle.
            site: site name in the store.
            map_name: the new map's name; must not exist yet.
            origin: WGS84 anchor of the map frame; the first GPS fix when None.
            config: run settings.
            trav_path: where the scorer's weights are, recorded with the model.
        """
        self.backend = backend
        self.store = store
        self.robot = robot
        self.scorer = scorer
        self.controller = controller
        self.site = site
        self.map_name = map_name
        self.origin = origin
        self.config = config or ExplorerConfig()
        self.trav_path = trav_path
        self.cameras: tuple[CameraModel, ...] = tuple(c.model() for c in robot.cameras)
        self._images: dict[int, dict[str, ImageRecord]] = {}
        self._plan: PlanSnapshot | None = None

    def current_plan(self) -> PlanSnapshot | None:
        """The latest plan (None before the first); safe to call from another thread.

        The loop replaces the immutable snapshot whole at each replan, so a reader on another
        thread (the live view) sees one plan or the next, never a mix.
        """
        return self._plan

    def run(self) -> RunResult:
        """Explore until no reachable frontier is left, the time limit, or stale sensors."""
        state = _Run(
            builder=MapBuilder(self.robot.map, self.cameras, self.robot.frontiers),
            origin=self.origin,
        )
        try:
            end = self._loop(state)
        finally:
            self.backend.command(0.0, 0.0)
        duration = state.trajectory[-1][3] if state.trajectory else 0.0
        nodes = int(state.built.topo.visited_mask.sum()) if state.built is not None else 0
        logger.info(
            "run %s ended (%s) after %.0f s: %d nodes, %d interventions, %d timeouts, %d stops",
            self.map_name, end.value, duration, nodes, len(state.interventions),
            len(state.timeouts), len(state.stops),
        )  # fmt: skip
        return RunResult(
            map_id=state.map_id,
            map_name=self.map_name,
            end=end,
            duration_s=duration,
            nodes=nodes,
            replans=state.replans,
            interventions=tuple(state.interventions),
            timeouts=tuple(state.timeouts),
            stops=tuple(state.stops),
            trajectory=np.array(state.trajectory, dtype=np.float64).reshape(-1, 4),
            origin=state.origin if state.origin is not None else GeoOrigin(0.0, 0.0, 0.0),
            frontier_retries=state.frontier_retries,
        )

    def _loop(self, state: _Run) -> EndReason:
        cfg = self.config
        period_s = 1.0 / self.robot.control_hz
        next_tick = time.monotonic()
        while True:
            if cfg.is_realtime:  # every iteration, whichever branch it ends in, is one tick
                time.sleep(max(0.0, next_tick - time.monotonic()))
                next_tick = max(next_tick + period_s, time.monotonic() - period_s)
            obs = self.backend.observe(with_images=self.controller.needs_images)
            if state.start_ns is None:
                state.start_ns = obs.stamp_ns
            elapsed_s = (obs.stamp_ns - state.start_ns) * 1e-9
            if elapsed_s > cfg.max_duration_s:
                return EndReason.TIME_LIMIT
            reason = stale_reason(obs, cfg.safety)
            if reason is not None:
                if state.stale_since_ns is None:
                    state.stale_since_ns = obs.stamp_ns
                if (obs.stamp_ns - state.stale_since_ns) * 1e-9 > cfg.safety.give_up_s:
                    self._stop(state, obs.stamp_ns, f"{reason}: giving up")
                    return EndReason.SENSORS
                self._stop(state, obs.stamp_ns, reason)
                continue
            state.stale_since_ns = None
            if state.frame is None:
                self._open_map(state, obs)
            assert state.frame is not None
            T = pose_from_observation(obs, state.frame, self.robot.gps_antenna_m)
            if T is None:
                self._stop(state, obs.stamp_ns, "no IMU orientation yet")
                continue
            xy = T[:2, 3].copy()
            yaw = float(yaw_from_quaternion(quaternion_from_rotation(T[:3, :3])))
            state.trajectory.append((float(xy[0]), float(xy[1]), yaw, elapsed_s))
            if obs.interventions:
                self._intervened(state, obs)
                # The robot was stopped and moved: sense again before mapping the new place.
                self.backend.command(0.0, 0.0)
                continue
            if state.scan_target_yaw is not None:
                error = float(wrap_angle(state.scan_target_yaw - yaw))
                if abs(error) > _SCAN_TOLERANCE_RAD:
                    turn = 0.6 * self.robot.limits.omega_max_radps
                    self.backend.command(0.0, math.copysign(turn, error))
                    continue
                state.scan_target_yaw = None
                state.force_node = True
            if state.goal is not None:
                self._check_goal(state, xy, obs.stamp_ns)
            if state.is_put_back and state.built is not None:
                # Put back on ground driven before: spacing counts from the nearest node there,
                # or every put-back adds a node (and r-edges) on the same spot.
                state.is_put_back = False
                nearest = nearest_visited_node(state.built.topo, xy)
                if nearest is not None:
                    state.last_node_xy = state.built.topo.positions[nearest, :2].copy()
            topo = state.built.topo if state.built is not None else None
            if state.force_node or is_node_due(
                topo, xy, state.last_node_xy, self.robot.map.node_spacing_m
            ):
                state.force_node = False
                self._add_node(state, T, elapsed_s)
            if state.goal is None and not self._replan(state, xy, yaw, obs.stamp_ns):
                return EndReason.EXPLORED
            if state.goal is None:  # a start-up scan turn begins
                continue
            if self._align(state.goal, xy, yaw):
                continue
            v, omega = self.controller.select_action(obs, T, state.goal.target_world)
            limits = self.robot.limits
            v = min(max(v, limits.v_min_mps), limits.v_max_mps)
            omega = min(max(omega, limits.omega_min_radps), limits.omega_max_radps)
            self.backend.command(v, omega)

    def _align(self, goal: _Goal, xy: FloatArray, yaw: float) -> bool:
        """Turn on the spot toward a waypoint given far off the heading; False once it is ahead.

        Only at the start of a waypoint: from there on the goal controller drives.
        """
        if not goal.is_aligning:
            return False
        error = bearing_error(xy, yaw, goal.target_world)
        goal.is_aligning = needs_alignment(error, True, self.config.explore)
        if not goal.is_aligning:
            return False
        turn = 0.8 * self.robot.limits.omega_max_radps
        self.backend.command(0.0, math.copysign(turn, error))
        return True

    def _stop(self, state: _Run, stamp_ns: int, reason: str) -> None:
        if not state.stops or state.stops[-1].reason != reason:
            logger.warning("stop: %s", reason)
        state.stops.append(StopRecord(stamp_ns, reason))
        self.backend.command(0.0, 0.0)

    def _open_map(self, state: _Run, obs: Observation) -> None:
        if state.origin is None:
            if obs.gps is None:
                raise RuntimeError("_open_map needs a GPS fix; stale_reason checks for one")
            state.origin = GeoOrigin(obs.gps.lat_deg, obs.gps.lon_deg, obs.gps.alt_m)
        state.frame = LocalFrame(state.origin)
        info = self.store.get_or_create_map(self.site, self.map_name, state.origin, self.robot)
        if self.store.load_built(info.id) is not None:
            raise ConfigError(
                f"map {self.map_name!r} already has nodes; explore into a new map name"
            )
        state.map_id = info.id
        self.store.register_model(self.scorer.name, "trav", self.trav_path, {})
        logger.info("exploring into map %r (id %d) at %s", self.map_name, info.id, state.origin)

    def _add_node(self, state: _Run, T: FloatArray, elapsed_s: float) -> None:
        """Add a node with images; store it, its edges and frontiers; predict the new edges."""
        shot = self.backend.observe(with_images=True)
        missing = [name for name in self.robot.camera_names if name not in shot.images]
        if missing:
            self._stop(state, shot.stamp_ns, f"no image from cameras {missing} for a new node")
            return
        builder = state.builder
        node = builder.add_node(
            T[:3, 3],
            quaternion_from_rotation(T[:3, :3]),
            shot.stamp_ns,
            connect_previous=state.connect_previous,
        ).node
        builder.update_frontiers()
        state.connect_previous = True
        state.last_node_xy = T[:2, 3].copy()
        records = [
            self._encode(node, name, shot.stamp_ns, shot.images[name])
            for name in self.robot.camera_names
        ]
        self._images[node] = {r.camera: r for r in records}
        self._store_growth(state, records, elapsed_s)

    def _store_growth(self, state: _Run, records: list[ImageRecord], elapsed_s: float) -> None:
        """Write the nodes and edges added since the last write; predict the new edges."""
        built = state.builder.snapshot()
        first = state.stored_nodes
        visited = int(built.topo.visited_mask.sum())
        write = RecordingWrite(
            sha256=hashlib.sha256(
                f"explore:{self.map_name}:{state.origin}:{state.start_ns}".encode()
            ).hexdigest(),
            path=f"explore:{self.map_name}",
            format="explore",
            summary={"nodes": visited, "elapsed_s": round(elapsed_s, 3)},
            built=built,
            first_new_node=first,
            images=records,
            samples=(),
            cameras=self.cameras,
        )
        if state.recording_id is None:
            state.recording_id = self.store.add_recording(state.map_id, write).id
        else:
            self.store.extend_recording(state.recording_id, write)
        state.built = built
        state.stored_nodes = built.topo.num_nodes
        new_edges = np.flatnonzero(built.topo.edges.max(axis=1) >= first).astype(np.int64)
        scores = self.scorer.score_edges(built, new_edges, self._decode)
        self.store.add_predictions(
            state.map_id, self.scorer.name, scores.edges, scores.images, is_update=True
        )
        logger.debug(
            "nodes %d..%d: %d new edges, %d predicted",
            first, built.topo.num_nodes - 1, len(new_edges), len(scores.edges),
        )  # fmt: skip

    def _intervened(self, state: _Run, obs: Observation) -> None:
        for intervention in obs.interventions:
            goal = state.goal
            edge = goal.edge if goal is not None else None
            is_driven = False
            if edge is not None:
                is_driven = self._edge_failed(state, edge, f"intervention: {intervention.cause}")
            state.interventions.append(
                InterventionRecord(intervention.stamp_ns, intervention.cause, edge, is_driven)
            )
            logger.info("intervention (%s) on edge %s: replanning", intervention.cause, edge)
        if goal is not None and goal.waypoint is not None and goal.waypoint == state.frontier:
            self._abandon_frontier(state, goal.waypoint)
        state.goal = None
        state.reached = None
        state.connect_previous = False
        state.is_put_back = True
        self.controller.reset()

    def _edge_failed(self, state: _Run, edge: int, reason: str) -> bool:
        """Count a failure on ``edge``; mark it untraversable when it is due. True if DRIVEN."""
        assert state.built is not None, "an edge was driven before the map had one"
        is_driven = bool(state.built.topo.edge_kinds[edge] == EdgeKind.DRIVEN.code)
        failures = state.edge_failures.get(edge, 0) + 1
        state.edge_failures[edge] = failures
        if is_marked_after_failure(is_driven, failures, self.config.explore):
            self.store.add_runtime_mark(state.map_id, edge, Traversability.UNTRAVERSABLE, reason)
            state.marked.add(edge)
        else:
            logger.info("driven edge %d failed (%d so far): not marked yet", edge, failures)
        return is_driven

    def _abandon_frontier(self, state: _Run, frontier: int) -> None:
        """Count a failed last hop into ``frontier``; abandon it at its strikes."""
        failures = state.frontier_failures.get(frontier, 0) + 1
        state.frontier_failures[frontier] = failures
        if failures < self.config.explore.frontier_strikes:
            logger.info("last hop into frontier node %d failed (%d so far)", frontier, failures)
            return
        state.abandoned.append(frontier)
        state.frontier = None
        logger.info("frontier node %d abandoned: its cell may get another point", frontier)

    def _check_goal(self, state: _Run, xy: FloatArray, stamp_ns: int) -> None:
        goal = state.goal
        assert goal is not None
        cell_bounds = None
        occupancy = state.builder.occupancy
        if goal.waypoint is not None and goal.waypoint == state.frontier and occupancy is not None:
            grid = occupancy.grid
            cell_bounds = inset_bounds(grid, grid.cells_of(goal.target_world[:2])[0], 0.0)
        event = check_waypoint(
            xy,
            goal.target_world[:2],
            (stamp_ns - goal.started_ns) * 1e-9,
            self.config.explore,
            cell_bounds,
        )
        if event is Event.GOAL_TIMEOUT and goal.edge is None:
            logger.info("start-up move timed out")
        elif event is Event.GOAL_TIMEOUT and goal.edge is not None:
            self._edge_failed(state, goal.edge, "goal timeout")
            state.timeouts.append(goal.edge)
            logger.info("goal timeout on edge %d: replanning", goal.edge)
            if goal.waypoint is not None and goal.waypoint == state.frontier:
                self._abandon_frontier(state, goal.waypoint)
        if event is Event.ARRIVED:
            state.reached = goal.waypoint
        if event is Event.ARRIVED and goal.waypoint is not None and goal.waypoint == state.frontier:
            # Reaching a frontier visits its cell: take a node there even when the last one is
            # closer than d, or the frontier stays active and is chosen again and again.
            state.force_node = True
            state.frontier = None
        if event is not None:
            state.goal = None

    def _replan(self, state: _Run, xy: FloatArray, yaw: float, stamp_ns: int) -> bool:
        """Plan to the next frontier from the store's resolved edge states; False when done."""
        topo = self.store.load_map(
            state.map_id, model=self.scorer.name, threshold=self.config.threshold
        )
        start = start_node(topo, xy, state.reached, self.config.explore.arrival_radius_m)
        state.reached = None
        if start is None:
            raise RuntimeError("replanning before the first node was stored")
        request = PlanRequest(topo, self.robot.frontiers, start, xy, yaw, self.config.explore)
        decision = plan_next(request, state.frontier, np.array(state.abandoned, dtype=np.int64))
        state.replans += 1
        path = decision.path
        self._plan = PlanSnapshot(
            stamp_ns,
            decision.frontier,
            tuple(int(n) for n in path.nodes) if path is not None else (),
            decision.waypoint,
            float(path.length_m) if path is not None else 0.0,
        )
        if decision.is_done:
            if (
                state.scan_turns < self.config.startup_turns
                and state.stored_nodes > 0
                and (int(topo.visited_mask.sum()) == state.scan_turns + 1)
            ):
                state.scan_turns += 1
                state.scan_target_yaw = yaw + math.pi / 2.0
                logger.info(
                    "%d active frontiers, none reachable from the start: start-up scan turn %d",
                    len(decision.active), state.scan_turns,
                )  # fmt: skip
                return True
            if self._retry_frontiers(state, topo, decision, stamp_ns):
                return True
            if self._second_tries(state, request):
                return True
            logger.info("no reachable frontier left (%d active in the zone)", len(decision.active))
            return False
        assert decision.waypoint is not None and decision.edge is not None
        logger.debug(
            "replan at (%.2f, %.2f): frontier %d (%d candidates), waypoint %d over edge %d",
            xy[0], xy[1], decision.frontier, len(decision.candidates), decision.waypoint,
            decision.edge,
        )  # fmt: skip
        state.frontier = decision.frontier
        target = topo.positions[decision.waypoint].copy()
        is_aligning = needs_alignment(bearing_error(xy, yaw, target), False, self.config.explore)
        state.goal = _Goal(target, stamp_ns, decision.waypoint, decision.edge, is_aligning)
        self.controller.reset()
        return True

    def _second_tries(self, state: _Run, request: PlanRequest) -> bool:
        """Try once more what the run's own failures ruled out; False when nothing is left."""
        if not self.config.explore.has_second_tries:
            return False
        chance = second_try(
            request,
            np.array(sorted(state.marked - state.second_tries), dtype=np.int64),
            np.array(state.abandoned, dtype=np.int64),
            np.array(sorted(state.final_abandoned), dtype=np.int64),
        )
        if chance is None:
            return False
        for edge in chance.edges.tolist():
            self.store.add_runtime_mark(
                state.map_id, edge, Traversability.TRAVERSABLE, "second try after a failure"
            )
            state.marked.discard(edge)
            state.second_tries.add(edge)
        if chance.is_reopened_frontier:
            state.abandoned.remove(chance.frontier)
            state.final_abandoned.add(chance.frontier)
            state.frontier_failures[chance.frontier] = 0
        logger.info(
            "no frontier reachable: another try for frontier node %d%s over edges %s",
            chance.frontier, " (reopened)" if chance.is_reopened_frontier else "",
            chance.edges.tolist(),
        )  # fmt: skip
        return True

    def _retry_frontiers(
        self, state: _Run, topo: TopoMap, decision: Decision, stamp_ns: int
    ) -> bool:
        """Give unreachable frontier cells new candidate nodes; False when none got one."""
        cells = frontiers_to_retry(topo, decision, self.robot.frontiers)
        if len(cells) == 0:
            return False
        update = state.builder.retry_frontiers(cells)
        if len(update.nodes) == 0:
            return False
        elapsed_s = (stamp_ns - (state.start_ns or stamp_ns)) * 1e-9
        self._store_growth(state, [], elapsed_s)
        state.frontier = None
        state.frontier_retries += len(update.nodes)
        logger.info(
            "%d unreachable frontier cells: %d new candidate frontier nodes, replanning",
            len(cells), len(update.nodes),
        )  # fmt: skip
        return True

    def _encode(self, node: int, camera: str, stamp_ns: int, rgb: ImageArray) -> ImageRecord:
        ok, data = cv2.imencode(
            ".jpg",
            cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality],
        )
        if not ok:
            raise RuntimeError(f"JPEG encoding failed for node {node} camera {camera!r}")
        height, width = rgb.shape[:2]
        return ImageRecord(node, camera, stamp_ns, bytes(data), "jpeg", width, height)

    def _decode(self, node: int) -> dict[str, ImageArray]:
        """Camera name -> (H, W, 3) RGB of a node of this run."""
        out: dict[str, ImageArray] = {}
        for name, record in self._images.get(node, {}).items():
            bgr = cv2.imdecode(np.frombuffer(record.data, np.uint8), cv2.IMREAD_COLOR)
            if bgr is None:
                raise RuntimeError(f"cannot decode the {name!r} image of node {node}")
            out[name] = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        return out
