"""The 5 Hz exploration loop: sense, grow the map, predict, plan, drive; store everything at once.

This module keeps the clock and does the I/O; every decision is the pure state machine's
(:func:`topomap.planning.explorer_state.step`): at each tick the loop feeds it what it sensed and
carries out the actions it returns. It talks to the :class:`~robot.backends.base.RobotBackend`, the
models and the :class:`~topomap.store.Store`, and logs. Every d metres a node is added with its
images (:class:`topomap.graph.MapBuilder`), Trav_θ (an :class:`EdgeScorer`) predicts its new edges,
and node, images, edges, frontiers and predictions are written to the store before the next tick,
so a crash loses at most the current step. Edge states for planning are read back from the store
(:meth:`~topomap.store.Store.refresh_map`: the rows added since the last read, labels and marks
whole, so a replan costs about as much at 10^4 nodes as at 100), so labels that people give while
the robot runs count at the next replan. A goal timeout or an intervention is written as a runtime
mark (UNTRAVERSABLE) on the edge toward the waypoint, and triggers a replan.

Safety: a GPS fix or camera image older than ``SafetyConfig.stale_s`` stops the robot; commands
are clipped to the robot's velocity limits; every stop is logged with its reason and kept in
the run's :class:`RunResult`.
"""

from __future__ import annotations

import hashlib
import logging
import resource
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from robot.backends.base import ImageArray, Observation, RobotBackend
from robot.run_result import EndReason, RunResult, StopRecord
from robot.sensing import SafetyConfig, pose_from_observation, stale_reason
from topomap.codec import decode_rgb, encode_jpeg
from topomap.errors import ConfigError, ImageDecodeError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_rotation, yaw_from_quaternion
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import BuiltMap, MapBuilder
from topomap.model import TopoMap, Traversability
from topomap.planning.explore import ExploreConfig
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
from topomap.planning.explorer_state import (
    ExplorerRules,
    ExplorerState,
    InterventionRecord,
    recheck_goals,
    step,
)
from topomap.robot_config import RobotConfig
from topomap.store import LiveMap, Store
from topomap.store.records import ImageRecord, RecordingWrite

__all__ = [
    "EdgeScorer",
    "EdgeScores",
    "EndReason",
    "Explorer",
    "ExplorerConfig",
    "GoalController",
    "InterventionRecord",
    "PlanSnapshot",
    "RunResult",
    "SafetyConfig",
    "StopRecord",
    "pose_from_observation",
    "stale_reason",
]

logger = logging.getLogger(__name__)

SLOW_TICK_S = 1.0
"""A tick whose work beside the robot and the models takes longer is logged with its actions."""

IMAGE_CACHE_NODES = 256
"""Nodes whose JPEGs the explorer keeps in memory for scoring their new edges; older nodes'
images (an edge to a node from long ago, on a revisit) are read back from the store."""

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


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

    view_needs_images: bool
    """Whether :meth:`score_view` reads the observation's camera images."""

    def score_view(
        self,
        observation: Observation,
        T_world_robot: FloatArray,
        goals_world: FloatArray,
        is_frontier: npt.NDArray[np.bool_],
    ) -> list[float | None]:
        """Per goal of ``goals_world`` (k, 3), the probability that the robot can drive to it.

        Definition 1 from this tick's view: the robot at ``T_world_robot`` (4, 4), map frame,
        and the camera that sees the goal nearest its centre; None for a goal no camera sees.
        ``is_frontier`` (k,) says which goals are frontier nodes.
        """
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


@dataclass
class _Run:
    """The loop's own state in one run: the map being built, the store's ids, the clock."""

    builder: MapBuilder
    decided: ExplorerState
    """What the state machine decided so far (replaced at each step)."""
    built: BuiltMap | None = None
    frame: LocalFrame | None = None
    origin: GeoOrigin | None = None
    map_id: int = -1
    stored_nodes: int = 0
    recording_id: int | None = None
    """The run's recording row, created with the first node and extended with each next one."""
    start_ns: int | None = None
    stale_since_ns: int | None = None
    stops: list[StopRecord] = field(default_factory=list)
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    backend_s: float = 0.0
    """Wall time spent in the robot backend so far (the simulator's, on a simulated robot)."""
    model_s: float = 0.0
    """Wall time spent in Trav_θ's scoring and π_θ's steps so far."""
    tick_s: list[float] = field(default_factory=list)
    model_tick_s: list[float] = field(default_factory=list)
    node_ticks: list[bool] = field(default_factory=list)
    added_node: bool = False
    """Whether the current tick added a node."""
    tick_actions: list[str] = field(default_factory=list)
    """The actions the current tick carried out, for the slow-tick log."""
    live: LiveMap | None = None
    """The map as last read back for planning; the next read starts from it."""


@dataclass(frozen=True, slots=True, eq=False)
class _Tick:
    """What the loop sensed at this tick, for the actions that need it."""

    observation: Observation
    T_world_robot: FloatArray
    xy: FloatArray
    yaw: float
    elapsed_s: float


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
        self._images: OrderedDict[int, dict[str, ImageRecord]] = OrderedDict()
        """The JPEGs of the nodes added last (:data:`IMAGE_CACHE_NODES`), the rest in the store."""
        self._plan: PlanSnapshot | None = None

    def current_plan(self) -> PlanSnapshot | None:
        """The latest plan (None before the first); safe to call from another thread.

        The loop replaces the immutable snapshot whole at each replan, so a reader on another
        thread (the live view) sees one plan or the next, never a mix.
        """
        return self._plan

    def run(self) -> RunResult:
        """Explore until no reachable frontier is left, the time limit, stale sensors, or Ctrl-C.

        A KeyboardInterrupt during a tick ends the run as :attr:`EndReason.INTERRUPTED` with
        its result (and so its report) as far as it got; one during the rest propagates.
        """
        rules = ExplorerRules(
            explore=self.config.explore,
            frontiers=self.robot.frontiers,
            node_spacing_m=self.robot.map.node_spacing_m,
            max_turn_radps=self.robot.limits.omega_max_radps,
            startup_turns=self.config.startup_turns,
        )
        state = _Run(
            builder=MapBuilder(self.robot.map, self.cameras, self.robot.frontiers),
            decided=ExplorerState(rules),
            origin=self.origin,
        )
        try:
            end = self._loop(state)
        finally:
            self.backend.command(0.0, 0.0)
        decided = state.decided
        duration = state.trajectory[-1][3] if state.trajectory else 0.0
        nodes = int(state.built.topo.visited_mask.sum()) if state.built is not None else 0
        logger.info(
            "run %s ended (%s) after %.0f s: %d nodes, %d interventions, %d timeouts, "
            "%d self-stops, %d safety stops",
            self.map_name, end.value, duration, nodes, len(decided.interventions),
            len(decided.timeouts), len(decided.self_stops), len(state.stops),
        )  # fmt: skip
        return RunResult(
            map_id=state.map_id,
            map_name=self.map_name,
            end=end,
            duration_s=duration,
            nodes=nodes,
            replans=decided.replans,
            interventions=decided.interventions,
            timeouts=decided.timeouts,
            stops=tuple(state.stops),
            trajectory=np.array(state.trajectory, dtype=np.float64).reshape(-1, 4),
            origin=state.origin if state.origin is not None else GeoOrigin(0.0, 0.0, 0.0),
            frontier_retries=decided.frontier_retries,
            self_stops=decided.self_stops,
            tick_s=np.array(state.tick_s, dtype=np.float64),
            model_tick_s=np.array(state.model_tick_s, dtype=np.float64),
            node_ticks=np.array(state.node_ticks, dtype=bool),
            peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        )

    def _loop(self, state: _Run) -> EndReason:
        period_s = 1.0 / self.robot.control_hz
        next_tick = time.monotonic()
        while True:
            if self.config.is_realtime:  # every iteration, whichever way it ends, is one tick
                time.sleep(max(0.0, next_tick - time.monotonic()))
                next_tick = max(next_tick + period_s, time.monotonic() - period_s)
            started, in_backend, in_models = time.perf_counter(), state.backend_s, state.model_s
            state.added_node = False
            state.tick_actions.clear()
            try:
                end = self._tick(state)
            except KeyboardInterrupt:
                # The store is as the last finished transaction left it; the report is written.
                logger.warning("interrupted: ending the run and writing its report")
                return EndReason.INTERRUPTED
            state.tick_s.append(time.perf_counter() - started - (state.backend_s - in_backend))
            state.model_tick_s.append(state.model_s - in_models)
            state.node_ticks.append(state.added_node)
            if state.tick_s[-1] - state.model_tick_s[-1] > SLOW_TICK_S:
                logger.warning(
                    "slow tick %d: %.0f ms beside the robot and the models (%s)",
                    len(state.tick_s) - 1,
                    (state.tick_s[-1] - state.model_tick_s[-1]) * 1e3,
                    ", ".join(state.tick_actions) or "no action",
                )
            if end is not None:
                return end

    def _observe(self, state: _Run, *, with_images: bool) -> Observation:
        started = time.perf_counter()
        try:
            return self.backend.observe(with_images=with_images)
        finally:
            state.backend_s += time.perf_counter() - started

    def _command(self, state: _Run, v_mps: float, omega_radps: float) -> None:
        started = time.perf_counter()
        try:
            self.backend.command(v_mps, omega_radps)
        finally:
            state.backend_s += time.perf_counter() - started

    def _tick(self, state: _Run) -> EndReason | None:
        """One control tick: sense, step the state machine, act; the end reason, if it ends."""
        cfg = self.config
        rechecks = self.config.explore.recheck_p > 0 and state.decided.goal is not None
        with_images = self.controller.needs_images or (rechecks and self.scorer.view_needs_images)
        obs = self._observe(state, with_images=with_images)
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
            return None
        state.stale_since_ns = None
        if state.frame is None:
            self._open_map(state, obs)
        assert state.frame is not None
        T = pose_from_observation(obs, state.frame, self.robot.gps_antenna_m)
        if T is None:
            self._stop(state, obs.stamp_ns, "no IMU orientation yet")
            return None
        xy = T[:2, 3].copy()
        yaw = float(yaw_from_quaternion(quaternion_from_rotation(T[:3, :3])))
        state.trajectory.append((float(xy[0]), float(xy[1]), yaw, elapsed_s))
        tick = _Tick(obs, T, xy, yaw, elapsed_s)
        topo = state.built.topo if state.built is not None else None
        event: ExplorerEvent
        if obs.interventions:
            causes = tuple((i.stamp_ns, i.cause) for i in obs.interventions)
            before = state.trajectory[-2] if len(state.trajectory) > 1 else None
            where = np.array(before[:2]) if before is not None else None
            event = Intervened(causes, topo, where)
        else:
            occupancy = state.builder.occupancy
            grid = occupancy.grid if occupancy is not None else None
            ahead_p = self._recheck(state, tick, topo) if rechecks else None
            event = Sensed(obs.stamp_ns, xy, yaw, topo, grid, ahead_p)
        return EndReason.EXPLORED if self._apply(state, event, tick) else None

    def _recheck(self, state: _Run, tick: _Tick, topo: TopoMap | None) -> float | None:
        """Trav_θ's least probability for the goals to look at again from this tick's view."""
        goals, is_frontier = recheck_goals(state.decided, topo, tick.T_world_robot[:3, 3], tick.yaw)
        if not len(goals):
            return None
        started = time.perf_counter()
        scores = self.scorer.score_view(tick.observation, tick.T_world_robot, goals, is_frontier)
        state.model_s += time.perf_counter() - started
        seen = [p for p in scores if p is not None]
        return min(seen) if seen else None

    def _apply(self, state: _Run, event: ExplorerEvent, tick: _Tick) -> bool:
        """Step the state machine and carry out its actions in order; True when it finished."""
        state.decided, actions = step(state.decided, event)
        return any(self._perform(state, action, tick) for action in actions)

    def _perform(self, state: _Run, action: ExplorerAction, tick: _Tick) -> bool:
        """Carry out one action (and the events it answers with); True on Finish."""
        state.tick_actions.append(type(action).__name__)
        match action:
            case Halt():
                self._command(state, 0.0, 0.0)
            case Turn():
                self._command(state, 0.0, action.omega_radps)
            case Drive():
                started = time.perf_counter()
                v, omega = self.controller.select_action(
                    tick.observation, tick.T_world_robot, action.goal_world
                )
                state.model_s += time.perf_counter() - started
                limits = self.robot.limits
                v = min(max(v, limits.v_min_mps), limits.v_max_mps)
                omega = min(max(omega, limits.omega_min_radps), limits.omega_max_radps)
                self._command(state, v, omega)
            case ResetController():
                self.controller.reset()
            case AddNode():
                if self._add_node(state, tick.T_world_robot, tick.elapsed_s, action):
                    return self._apply(state, NodeAdded(tick.T_world_robot[:2, 3]), tick)
            case Replan():
                state.live = self.store.refresh_map(
                    state.map_id,
                    state.live,
                    model=self.scorer.name,
                    threshold=self.config.threshold,
                )
                topo = state.live.topo
                loaded = MapLoaded(
                    tick.observation.stamp_ns,
                    tick.xy,
                    tick.yaw,
                    topo,
                    state.stored_nodes > 0,
                    self._confidence(state.live),
                )
                return self._apply(state, loaded, tick)
            case MarkEdge():
                self.store.add_runtime_mark(state.map_id, action.edge, action.state, action.reason)
            case PublishPlan():
                self._plan = action.plan
            case RetryFrontiers():
                update = state.builder.retry_frontiers(action.cells)
                if len(update.nodes) > 0:
                    stamp_ns = tick.observation.stamp_ns
                    self._store_growth(state, [], (stamp_ns - (state.start_ns or stamp_ns)) * 1e-9)
                return self._apply(state, FrontiersRetried(len(update.nodes)), tick)
            case Finish():
                return True
        return False

    def _confidence(self, live: LiveMap) -> FloatArray | None:
        """(E,) Trav_θ's probability for predicted edges, 1 for the rest, when planning needs it.

        An edge whose state a label or mark turned traversable against its prediction counts
        as certain; one labelled traversable that the model also predicts keeps its probability.
        """
        if self.config.explore.confidence_cost_m == 0.0:
            return None
        is_doubted = live.is_predicted & (live.topo.edge_states == Traversability.TRAVERSABLE.code)
        is_doubted &= live.probability >= self.config.threshold
        return np.where(is_doubted, live.probability, 1.0)

    def _stop(self, state: _Run, stamp_ns: int, reason: str) -> None:
        if not state.stops or state.stops[-1].reason != reason:
            logger.warning("stop: %s", reason)
        state.stops.append(StopRecord(stamp_ns, reason))
        self._command(state, 0.0, 0.0)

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

    def _add_node(self, state: _Run, T: FloatArray, elapsed_s: float, ask: AddNode) -> bool:
        """Add a node with images; store it, its edges and frontiers; predict the new edges.

        False (and a stop) when a camera has no image for it.
        """
        shot = self._observe(state, with_images=True)
        missing = [name for name in self.robot.camera_names if name not in shot.images]
        if missing:
            self._stop(state, shot.stamp_ns, f"no image from cameras {missing} for a new node")
            return False
        builder = state.builder
        node = builder.add_node(
            T[:3, 3],
            quaternion_from_rotation(T[:3, :3]),
            shot.stamp_ns,
            connect_previous=ask.connect_previous,
        ).node
        builder.update_frontiers()
        records = [
            self._encode(node, name, shot.stamp_ns, shot.images[name])
            for name in self.robot.camera_names
        ]
        self._images[node] = {r.camera: r for r in records}
        while len(self._images) > IMAGE_CACHE_NODES:
            self._images.popitem(last=False)
        state.added_node = True
        self._store_growth(state, records, elapsed_s)
        return True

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
        edges = built.topo.edges
        new_edges = np.flatnonzero(np.maximum(edges[:, 0], edges[:, 1]) >= first).astype(np.int64)
        started = time.perf_counter()
        scores = self.scorer.score_edges(
            built, new_edges, lambda node: self._decode(state.map_id, node)
        )
        state.model_s += time.perf_counter() - started
        self.store.add_predictions(
            state.map_id, self.scorer.name, scores.edges, scores.images, is_update=True
        )
        logger.debug(
            "nodes %d..%d: %d new edges, %d predicted",
            first, built.topo.num_nodes - 1, len(new_edges), len(scores.edges),
        )  # fmt: skip

    def _encode(self, node: int, camera: str, stamp_ns: int, rgb: ImageArray) -> ImageRecord:
        height, width = rgb.shape[:2]
        data = encode_jpeg(rgb, self.config.jpeg_quality)
        return ImageRecord(node, camera, stamp_ns, data, "jpeg", width, height)

    def _decode(self, map_id: int, node: int) -> dict[str, ImageArray]:
        """Camera name -> (H, W, 3) RGB of a node of this run (from the store if not kept)."""
        records = self._images.get(node)
        if records is None:
            records = {r.camera: r for r in self.store.node_images(map_id, node)}
        out: dict[str, ImageArray] = {}
        for name, record in records.items():
            try:
                out[name] = decode_rgb(record.data)
            except ImageDecodeError as err:
                raise RuntimeError(f"cannot decode the {name!r} image of node {node}") from err
        return out
