"""A live viser view of an exploration run: the map as the store grows, the robot and its plan.

:class:`LiveView` serves a 3D scene and a status panel. A background thread polls the store about
once a second (:attr:`LiveViewConfig.refresh_s`) through its own read-only use of
:class:`~topomap.store.Store` (the run writes every node as it happens; each poll reads only the
rows added since the last, :meth:`~topomap.store.Store.refresh_map`), so the 5 Hz loop never waits
on the view, and a poll at 10^4 nodes costs what one at 100 does. It draws visited nodes coloured
by height, edges coloured by resolved state (:mod:`topomap.palette`'s colours, shared with the
labeling app and the run report's map picture; :func:`edge_colours`), frontier nodes, the robot's
pose and its latest command from what a :class:`~robot.backends.recording.RecordingBackend` saw,
and the explorer's own latest plan (:meth:`robot.explorer.Explorer.current_plan`: the A* path to
the frontier it drives to and the waypoint it gave the goal controller).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
import numpy.typing as npt
import viser

from robot.backends.base import Observation
from robot.backends.recording import RobotState
from robot.explorer import PlanSnapshot, pose_from_observation
from topomap import palette
from topomap.errors import ConfigError, StoreError
from topomap.geometry.frames import quaternion_from_rotation, yaw_from_quaternion
from topomap.geometry.geodesy import LocalFrame
from topomap.model import NodeKind, TopoMap, Traversability
from topomap.store import LiveMap, Store
from topomap.store.records import MapInfo
from topomap.store.target import parse_db

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
ColourArray = npt.NDArray[np.uint8]


STATE_RGB: dict[int, palette.RGB] = {state.code: rgb for state, rgb in palette.STATE_RGB.items()}
"""Edge state code -> RGB (:mod:`topomap.palette`, as in the labeling app and the map PNGs)."""
DRIVEN_RGB = palette.DRIVEN_RGB
"""Driven edges."""
FRONTIER_RGB = palette.FRONTIER_RGB
"""Frontier nodes."""
PATH_RGB = palette.PLAN_RGB
"""The planned path and its waypoint."""
ROBOT_RGB = palette.ROBOT_RGB
"""The robot's commanded motion."""
LEGEND_MARKDOWN = palette.legend_markdown((*palette.MAP_LEGEND, *palette.RUN_LEGEND))
"""The view's legend: the shared map legend plus the robot and its plan."""


@dataclass(frozen=True, slots=True)
class LiveViewConfig:
    """Where and how often the live view serves."""

    host: str = "127.0.0.1"
    """Address to bind (the view is read-only, but shows the robot: keep it on loopback)."""
    port: int = 8081
    """Port to serve on (viser moves on to the next free one when it is taken)."""
    refresh_s: float = 1.0
    """Time between polls of the store."""
    threshold: float = 0.5
    """Predicted probability at or above which an edge is drawn (and planned) traversable."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"live view port={self.port} must be within 0..65535")
        if not (math.isfinite(self.refresh_s) and self.refresh_s > 0):
            raise ConfigError(f"live view refresh_s={self.refresh_s!r} must be > 0")
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"live view threshold={self.threshold} must be in (0, 1)")


def height_colours(z_m: FloatArray) -> ColourArray:
    """(N, 3) RGB of heights ``z_m`` (N,): :func:`topomap.palette.height_rgb`."""
    return palette.height_rgb(z_m)


def edge_colours(topo: TopoMap) -> ColourArray:
    """(E, 3) RGB per edge: driven blue, else by state (:func:`topomap.palette.edge_rgb`)."""
    return palette.edge_rgb(topo.edge_kinds, topo.edge_states)


def describe_map(topo: TopoMap) -> str:
    """One status line: ``'12 nodes · 30 edges (20 traversable, ...) · 5 frontier nodes'``."""
    states = {t: int((topo.edge_states == t.code).sum()) for t in Traversability}
    return (
        f"{int(topo.visited_mask.sum())} nodes · {topo.num_edges} edges "
        f"({states[Traversability.TRAVERSABLE]} traversable, "
        f"{states[Traversability.UNTRAVERSABLE]} untraversable, "
        f"{states[Traversability.UNKNOWN]} unknown) · "
        f"{int(topo.frontier_mask.sum())} frontier nodes"
    )


@dataclass
class _Drawn:
    """What the scene shows now, to redraw only what changed (the poll thread's own state)."""

    map_key: bytes = b""
    is_framed: bool = False
    """The camera has been pointed at the zone (once, at the first map drawn)."""
    robot_key: tuple[int, float, float, int] | None = None
    trail: list[FloatArray] = field(default_factory=list)


class LiveView:
    """A viser server that shows one map of a store while a run writes it.

    Use as a context manager, or call :meth:`start` and :meth:`stop`::

        with LiveView(
            db, "explore-site-11", robot_state=backend.latest_state, plan=explorer.current_plan
        ) as view:
            explorer.run()
    """

    def __init__(
        self,
        db: str | Path,
        map_name: str,
        *,
        config: LiveViewConfig | None = None,
        model: str | None = None,
        robot_state: Callable[[], RobotState | None] | None = None,
        plan: Callable[[], PlanSnapshot | None] | None = None,
    ) -> None:
        """Prepare the view; nothing is served until :meth:`start`.

        Args:
            db: The store the run writes (SQLite path or database URL); it may not exist yet.
            map_name: The run's map.
            config: Host, port, refresh period, threshold.
            model: Trav_θ model whose predictions resolve edge states (as the explorer plans).
            robot_state: The latest readings and command, e.g. ``RecordingBackend.latest_state``;
                without it no robot or plan is drawn.
            plan: The explorer's latest plan, ``Explorer.current_plan``; without it no plan is
                drawn.
        """
        self.db = db
        self.map_name = map_name
        self.config = config or LiveViewConfig()
        self.model = model
        self.robot_state = robot_state
        self.plan = plan
        self.polls = 0
        """Completed polls of the store."""
        self._store: Store | None = None
        self._info: MapInfo | None = None
        self._has_nodes = False
        self._live: LiveMap | None = None
        """The map as last polled; the next poll reads only what was added since."""
        self._drawn = _Drawn()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server: viser.ViserServer | None = None
        self._map_text: viser.GuiMarkdownHandle | None = None
        self._robot_text: viser.GuiMarkdownHandle | None = None
        self._plan_text: viser.GuiMarkdownHandle | None = None

    @property
    def url(self) -> str:
        """Where browsers connect (after :meth:`start`)."""
        return f"http://{self.config.host}:{self._viser().get_port()}"

    def start(self) -> None:
        """Serve the scene and start polling the store."""
        server = viser.ViserServer(host=self.config.host, port=self.config.port, verbose=False)
        server.gui.configure_theme(show_share_button=False)
        server.scene.set_up_direction("+z")
        self._server = server
        server.gui.add_markdown(f"**Live map** `{self.map_name}`")
        self._map_text = server.gui.add_markdown("Waiting for the run to store its map…")
        self._robot_text = server.gui.add_markdown("Robot: no reading yet")
        self._plan_text = server.gui.add_markdown("Plan: none")
        with server.gui.add_folder("Legend", expand_by_default=False):
            server.gui.add_markdown(LEGEND_MARKDOWN)
        self._thread = threading.Thread(target=self._poll_forever, name="live-view", daemon=True)
        self._thread.start()
        logger.info("live view of map %r at %s", self.map_name, self.url)

    def stop(self) -> None:
        """Stop polling and serving; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        if self._server is not None:
            self._viser().stop()
            self._server = None
        if self._store is not None:
            self._store.close()
            self._store = None

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def _viser(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("the live view is not started")
        return self._server

    # -- polling --------------------------------------------------------------------------

    def _poll_forever(self) -> None:
        while not self._stop.is_set():
            self.refresh()
            self._stop.wait(self.config.refresh_s)

    def refresh(self) -> None:
        """Poll the store and the robot once and update what changed."""
        topo = self._load()
        if topo is not None:
            is_new_map = self._draw_map(topo)
            self._draw_robot(topo, is_new_map)
        self.polls += 1

    def _load(self) -> TopoMap | None:
        """The run's map with resolved edge states; None while it is not stored yet."""
        try:
            if self._store is None:
                path = parse_db(self.db).path
                if path is not None and not path.exists():
                    return None
                self._store = Store.open(self.db, create=False)
            if self._info is None:
                self._info = self._store.get_map(self.map_name)
                logger.debug("live view found map %r (id %d)", self.map_name, self._info.id)
            if not self._has_nodes:  # checked until the first node is stored, then trusted
                if self._store.load_built(self._info.id) is None:
                    return None
                self._has_nodes = True
            self._live = self._store.refresh_map(
                self._info.id, self._live, model=self.model, threshold=self.config.threshold
            )
            return self._live.topo
        except StoreError as err:
            logger.debug("live view: map not readable yet (%s)", err)
            return None

    def _draw_map(self, topo: TopoMap) -> bool:
        """Redraw nodes and edges if the map changed since the last poll; whether it did."""
        key = b"".join(
            (
                topo.node_kinds.tobytes(),
                topo.edges.tobytes(),
                topo.edge_states.tobytes(),
                topo.positions.round(3).tobytes(),
            )
        )
        if key == self._drawn.map_key:
            return False
        self._drawn.map_key = key
        server = self._viser()
        p = topo.positions.astype(np.float32)
        visited = topo.node_kinds == NodeKind.VISITED.code
        with server.atomic():
            if visited.any():
                server.scene.add_point_cloud(
                    "/map/nodes", p[visited], height_colours(topo.positions[visited, 2]),
                    point_size=0.3, point_shape="circle",
                )  # fmt: skip
            server.scene.add_point_cloud(
                "/map/frontiers", p[~visited].reshape(-1, 3), FRONTIER_RGB,
                point_size=0.3, point_shape="diamond",
            )  # fmt: skip
            if topo.num_edges:
                colours = edge_colours(topo)
                server.scene.add_line_segments(
                    "/map/edges", p[topo.edges], np.repeat(colours[:, None, :], 2, axis=1),
                    thickness=3.0, thickness_units="screen",
                )  # fmt: skip
            self._set_text(self._map_text, describe_map(topo))
        if not self._drawn.is_framed and visited.any():
            self._drawn.is_framed = True
            self._frame_zone(topo.positions[np.flatnonzero(visited)[0]])
        return True

    def _frame_zone(self, first_node_m: FloatArray) -> None:
        """Look at the zone (centred on the first node) from above its south-west corner."""
        server = self._viser()
        zone_m = self._info.robot.frontiers.zone_size_m if self._info is not None else 20.0
        position = first_node_m + np.array([-0.6, -0.6, 0.9]) * zone_m
        server.initial_camera.look_at = first_node_m
        server.initial_camera.position = position
        for client in server.get_clients().values():
            client.camera.look_at = first_node_m
            client.camera.position = position

    def _draw_robot(self, topo: TopoMap, is_new_map: bool) -> None:
        """Draw the robot, its command and the plan from its pose, when either changed."""
        state = self.robot_state() if self.robot_state is not None else None
        info = self._info
        if state is None or info is None:
            return
        observation = Observation(
            state.stamp_ns, state.gps, state.imu_orientation_xyzw, state.stamp_ns,
            state.v_mps, state.omega_radps, {},
        )  # fmt: skip
        T = pose_from_observation(observation, LocalFrame(info.origin), info.robot.gps_antenna_m)
        if T is None:
            return
        plan = self.plan() if self.plan is not None else None
        key = (
            state.stamp_ns, state.cmd_v_mps, state.cmd_omega_radps,
            plan.stamp_ns if plan is not None else -1,
        )  # fmt: skip
        if key == self._drawn.robot_key and not is_new_map:
            return
        self._drawn.robot_key = key
        xy, z = T[:2, 3], float(T[2, 3])
        q = quaternion_from_rotation(T[:3, :3])  # xyzw
        yaw = float(yaw_from_quaternion(q))
        trail = self._drawn.trail
        if not trail or float(np.linalg.norm(trail[-1][:2] - xy)) > 0.1:
            trail.append(T[:3, 3].copy())
        server = self._viser()
        with server.atomic():
            server.scene.add_frame(
                "/robot", axes_length=0.8, axes_radius=0.04,
                wxyz=(float(q[3]), float(q[0]), float(q[1]), float(q[2])), position=T[:3, 3],
            )  # fmt: skip
            ahead = T[:3, 3] + np.array([math.cos(yaw), math.sin(yaw), 0.0]) * state.cmd_v_mps
            server.scene.add_line_segments(
                "/robot_cmd", np.array([[T[:3, 3], ahead]], np.float32), ROBOT_RGB,
                thickness=4.0, thickness_units="screen",
            )  # fmt: skip
            if len(trail) > 1:
                points = np.array(trail, np.float32)
                server.scene.add_line_segments(
                    "/robot_trail", np.stack([points[:-1], points[1:]], axis=1), palette.TRACK_RGB,
                    thickness=1.0, thickness_units="screen",
                )  # fmt: skip
            plan_text = self._draw_plan(server, topo, plan)
            self._set_text(
                self._robot_text,
                f"Robot at ({xy[0]:.1f}, {xy[1]:.1f}, {z:.1f}) m, heading "
                f"{math.degrees(yaw):.0f}° · command {state.cmd_v_mps:.2f} m/s, "
                f"{state.cmd_omega_radps:.2f} rad/s",
            )
            self._set_text(self._plan_text, plan_text)

    @staticmethod
    def _draw_plan(server: viser.ViserServer, topo: TopoMap, plan: PlanSnapshot | None) -> str:
        """Draw the explorer's path and waypoint; the plan's line of the status panel."""
        nodes = np.array(plan.path_nodes if plan is not None else (), dtype=np.int64)
        if plan is None or plan.frontier is None or plan.waypoint is None or len(nodes) < 2:
            server.scene.add_line_segments("/plan/path", np.zeros((0, 2, 3), np.float32), PATH_RGB)
            return "Plan: none yet" if plan is None else "Plan: no reachable frontier"
        if int(nodes.max()) >= topo.num_nodes:  # planned on nodes this poll has not loaded
            return f"Plan: frontier node {plan.frontier} (map loading)"
        points = topo.positions[nodes].astype(np.float32) + np.float32(0.05)
        server.scene.add_line_segments(
            "/plan/path", np.stack([points[:-1], points[1:]], axis=1), PATH_RGB,
            thickness=5.0, thickness_units="screen",
        )  # fmt: skip
        server.scene.add_icosphere(
            "/plan/goal", radius=0.25, color=PATH_RGB, position=topo.positions[plan.waypoint]
        )
        return (
            f"Plan: frontier node {plan.frontier} over {len(nodes) - 1} edges "
            f"({plan.path_length_m:.1f} m), waypoint node {plan.waypoint}"
        )

    @staticmethod
    def _set_text(handle: viser.GuiMarkdownHandle | None, text: str) -> None:
        if handle is not None:
            handle.content = text


__all__ = [
    "DRIVEN_RGB",
    "FRONTIER_RGB",
    "LEGEND_MARKDOWN",
    "PATH_RGB",
    "ROBOT_RGB",
    "STATE_RGB",
    "LiveView",
    "LiveViewConfig",
    "describe_map",
    "edge_colours",
    "height_colours",
]
