"""Ground-truth stand-ins for Trav_θ and π_θ from the simulator (tests, and an upper bound).

:class:`OracleEdgeScorer` answers Definition 1 from the truth (:mod:`robot.sim.oracle`): the
probability is 1 when a safe path to the target stays inside the image, else 0, per image; the
edge takes the largest of its images (Definition 2). :class:`OracleController` drives to the
goal along the safest path on the truth grid with pure pursuit, and gives up (stands still, so
the explorer's goal timeout fires) when the goal cannot be reached on safe ground.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from robot.backends.base import ImageArray, Observation
from robot.explorer import EdgeScores
from robot.sim.oracle import OracleConfig, image_traversable, map_to_site
from robot.sim.site import Site
from robot.sim.truth import TruthGrid
from topomap.geometry.camera import CameraModel, project
from topomap.geometry.frames import (
    quaternion_from_rotation,
    transform_from_pose,
    yaw_from_quaternion,
)
from topomap.geometry.geodesy import GeoOrigin
from topomap.graph import BuiltMap

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


class OracleEdgeScorer:
    """An :class:`~robot.explorer.EdgeScorer` that reads the simulator's ground truth."""

    name = "oracle-trav"

    def __init__(
        self,
        site: Site,
        truth: TruthGrid,
        cameras: Sequence[CameraModel],
        map_origin: GeoOrigin,
        config: OracleConfig | None = None,
    ) -> None:
        """Score edges of maps whose ENU frame is anchored at ``map_origin``, in ``site``."""
        self.site = site
        self.truth = truth
        self.cameras = tuple(cameras)
        self.map_origin = map_origin
        self.config = config or OracleConfig()

    def score_edges(
        self,
        built: BuiltMap,
        edges: IndexArray,
        images_of: Callable[[int], Mapping[str, ImageArray]],
    ) -> EdgeScores:
        """Probabilities (0 or 1) for ``edges`` (k,) from every image that sees the other end."""
        del images_of  # the truth needs no pixels
        topo, vis = built.topo, built.visibility
        edges = np.asarray(edges, dtype=np.int64)
        wanted = {(int(topo.edges[e, 0]), int(topo.edges[e, 1])): int(e) for e in edges}
        # Only the visibility rows of the wanted edges, and only their nodes' positions: the
        # cost stays that of the new edges however large the map grows.
        n = max(topo.num_nodes, 1)
        keys = np.minimum(vis.viewer, vis.target) * n + np.maximum(vis.viewer, vis.target)
        edge_keys = topo.edges[edges, 0] * n + topo.edges[edges, 1]
        rows = np.flatnonzero(np.isin(keys, edge_keys))
        nodes = np.unique(np.concatenate([vis.viewer[rows], vis.target[rows]])).astype(np.int64)
        positions = np.zeros((topo.num_nodes, 3))
        if len(nodes):
            positions[nodes] = map_to_site(topo.positions[nodes], self.map_origin, self.site)
        edge_p: dict[int, float] = {}
        image_p: list[tuple[int, str, int, float]] = []
        for viewer, cam, target in zip(
            vis.viewer[rows].tolist(),
            vis.camera[rows].tolist(),
            vis.target[rows].tolist(),
            strict=True,
        ):
            edge = wanted.get((min(viewer, target), max(viewer, target)))
            if edge is None:
                continue
            T = transform_from_pose(positions[viewer], topo.orientations[viewer])
            camera = self.cameras[cam]
            ok = image_traversable(self.site, self.truth, T, camera, positions[target], self.config)
            p = 1.0 if ok else 0.0
            image_p.append((viewer, camera.name, target, p))
            edge_p[edge] = max(edge_p.get(edge, 0.0), p)
        return EdgeScores(edge_p, tuple(image_p))

    view_needs_images = False

    def score_view(
        self,
        observation: Observation,
        T_world_robot: FloatArray,
        goals_world: FloatArray,
        is_frontier: npt.NDArray[np.bool_],
    ) -> list[float | None]:
        """Definition 1 from the truth, for the robot where it is, per goal of ``goals_world``.

        1 when a camera sees a safe path to the goal, 0 when one sees the goal but none a path,
        None when none sees it.
        """
        del observation, is_frontier  # the truth needs neither
        goals = np.asarray(goals_world, dtype=np.float64).reshape(-1, 3)
        points = map_to_site(
            np.concatenate([T_world_robot[None, :3, 3], goals]), self.map_origin, self.site
        )
        T = T_world_robot.copy()
        T[:3, 3] = points[0]
        out: list[float | None] = []
        for goal in points[1:]:
            seeing = [c for c in self.cameras if project(goal[None, :], T, c)[1][0]]
            ok = any(
                image_traversable(self.site, self.truth, T, c, goal, self.config) for c in seeing
            )
            out.append((1.0 if ok else 0.0) if seeing else None)
        return out


_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))
_HALF_LENGTH_M, _HALF_WIDTH_M = 0.495, 0.335
_OUTLINE = np.array(
    [(_HALF_LENGTH_M, w) for w in np.linspace(-_HALF_WIDTH_M, _HALF_WIDTH_M, 5)]
    + [(x, side * _HALF_WIDTH_M) for x in (0.25, 0.0, -0.25, -_HALF_LENGTH_M) for side in (1, -1)]
)
"""Points on the Husky's chassis outline, base_link frame (front edge, then the sides)."""
_OUTLINE_MARGIN_M = 0.06
"""A chassis point nearer than this to a hazard counts as a collision to come."""
_LOOKAHEAD_S, _LOOKAHEAD_STEPS = 0.6, 3
_SEARCH_SLACK_M = 20.0
"""Cost allowance on top of the straight line before the oracle's path search widens."""
_TURN_CLEARANCE_M = 0.62
"""Clearance needed to turn a Husky on the spot (half its diagonal plus a little)."""


class OracleController:
    """A :class:`~robot.explorer.GoalController` that follows safe paths on the truth grid."""

    name = "oracle-bc"
    needs_images = False

    def __init__(
        self,
        site: Site,
        truth: TruthGrid,
        map_origin: GeoOrigin,
        max_speed_mps: float = 1.0,
        max_turn_radps: float = 1.0,
        comfort_m: float = 1.0,
        lookahead_m: float = 0.6,
    ) -> None:
        """Plan on ``truth``; goals arrive in the ENU frame anchored at ``map_origin``."""
        self.site = site
        self.truth = truth
        self.map_origin = map_origin
        self.max_speed_mps = max_speed_mps
        self.max_turn_radps = max_turn_radps
        self.lookahead_m = lookahead_m
        self._graph = _grid_graph(truth, comfort_m)
        self._goal_key: tuple[float, float] | None = None
        self._path: FloatArray = np.zeros((0, 2))
        self._progress = 0

    def reset(self) -> None:
        """Forget the current goal (a new one comes with the next action)."""
        self._goal_key = None
        self._path = np.zeros((0, 2))
        self._progress = 0

    def select_action(
        self, observation: Observation, T_world_robot: FloatArray, goal_world: FloatArray
    ) -> tuple[float, float]:
        """(v m/s, omega rad/s) toward ``goal_world`` (3,) from the estimated ``T_world_robot``."""
        del observation
        both = map_to_site(
            np.stack([T_world_robot[:3, 3], np.asarray(goal_world)]), self.map_origin, self.site
        )
        xy, goal = both[0, :2], both[1, :2]
        yaw = float(yaw_from_quaternion(quaternion_from_rotation(T_world_robot[:3, :3])))
        key = (round(float(goal[0]), 3), round(float(goal[1]), 3))
        if key != self._goal_key:
            self._goal_key = key
            self._path = self._plan(xy, goal)
            self._progress = 0
        if len(self._path) == 0:
            return 0.0, 0.0
        return self._pursue(xy, yaw, goal)

    def _plan(self, xy: FloatArray, goal: FloatArray) -> FloatArray:
        truth = self.truth
        nx = truth.traversable.shape[1]
        cells = truth.cell_of(np.stack([xy, goal]))
        start = _nearest_ok(truth, cells[0])
        end = _nearest_ok(truth, cells[1], max_cells=4)
        if start is None or end is None:
            return np.zeros((0, 2))
        # Dijkstra stops past a cost bound that any path to the goal but a long detour keeps
        # under (a step costs at most 5x its length): the search stays near the robot instead
        # of spreading over a whole 1 ha grid, and the path is the same; without a path within
        # the bound, the search is repeated unbounded.
        bound = 5.0 * float(np.linalg.norm(goal - xy)) + _SEARCH_SLACK_M
        dist, pred = dijkstra(self._graph, indices=start, return_predecessors=True, limit=bound)
        if not np.isfinite(dist[end]):
            dist, pred = dijkstra(self._graph, indices=start, return_predecessors=True)
        if not np.isfinite(dist[end]):
            return np.zeros((0, 2))
        chain = [end]
        while chain[-1] != start:
            chain.append(int(pred[chain[-1]]))
        flat = np.array(chain[::-1])
        path = np.stack([flat % nx, flat // nx], axis=1).astype(np.float64) * truth.cell_m
        return path

    def _pursue(self, xy: FloatArray, yaw: float, goal: FloatArray) -> tuple[float, float]:
        path = self._path
        window = path[self._progress : self._progress + 30]
        self._progress += int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        ahead = self._progress
        while ahead < len(path) - 1 and np.linalg.norm(path[ahead] - xy) < self.lookahead_m:
            ahead += 1
        target = path[ahead]
        heading = math.atan2(target[1] - xy[1], target[0] - xy[0])
        error = (heading - yaw + math.pi) % (2 * math.pi) - math.pi
        if abs(error) > 0.8:
            rc = self.truth.cell_of(xy[None, :])[0]
            # Turning on the spot sweeps the chassis corners (0.6 m out): creep where tight.
            creep = 0.0 if self.truth.clearance_m[rc[0], rc[1]] >= _TURN_CLEARANCE_M else 0.15
            omega = math.copysign(self.max_turn_radps * 0.8, error)
            if creep and self._chassis_would_hit(xy, yaw, creep, omega):
                creep = 0.0
            return creep, omega
        to_goal = float(np.linalg.norm(goal - xy))
        v = self.max_speed_mps * max(0.2, 1.0 - abs(error) / 1.0) * min(1.0, 0.3 + to_goal)
        omega = float(np.clip(2.0 * error, -self.max_turn_radps, self.max_turn_radps))
        if self._chassis_would_hit(xy, yaw, v, omega):
            # The centre's route is clear but the chassis is not (its front and corners reach
            # past the half width the truth keeps): turn toward the route before driving on.
            return 0.0, math.copysign(self.max_turn_radps * 0.8, error if error else 1.0)
        return v, omega

    def _chassis_would_hit(self, xy: FloatArray, yaw: float, v: float, omega: float) -> bool:
        """Whether the chassis outline meets a hazard within :data:`_LOOKAHEAD_S` of driving."""
        poses = []
        x, y, heading = float(xy[0]), float(xy[1]), yaw
        for _ in range(_LOOKAHEAD_STEPS):
            dt = _LOOKAHEAD_S / _LOOKAHEAD_STEPS
            x, y = x + v * dt * math.cos(heading), y + v * dt * math.sin(heading)
            heading += omega * dt
            poses.append((x, y, heading))
        points = []
        for px, py, h in poses:
            c, s = math.cos(h), math.sin(h)
            points.append(
                np.stack(
                    [
                        px + c * _OUTLINE[:, 0] - s * _OUTLINE[:, 1],
                        py + s * _OUTLINE[:, 0] + c * _OUTLINE[:, 1],
                    ],
                    axis=1,
                )
            )
        rc = self.truth.cell_of(np.concatenate(points))
        return bool((self.truth.clearance_m[rc[:, 0], rc[:, 1]] < _OUTLINE_MARGIN_M).any())


def _nearest_ok(truth: TruthGrid, rc: IndexArray, max_cells: int = 6) -> int | None:
    """Flat index of the traversable vertex nearest to (row, col) within ``max_cells``."""
    ny, nx = truth.traversable.shape
    r, c = int(rc[0]), int(rc[1])
    r0, r1 = max(0, r - max_cells), min(ny, r + max_cells + 1)
    c0, c1 = max(0, c - max_cells), min(nx, c + max_cells + 1)
    rows, cols = np.nonzero(truth.traversable[r0:r1, c0:c1])
    if len(rows) == 0:
        return None
    k = int(np.argmin((rows + r0 - r) ** 2 + (cols + c0 - c) ** 2))
    return int((rows[k] + r0) * nx + cols[k] + c0)


def _grid_graph(truth: TruthGrid, comfort_m: float) -> csr_matrix:
    """8-connected graph of traversable vertices, costlier within ``comfort_m`` of hazards."""
    ok = truth.traversable
    ny, nx = ok.shape
    cost = 1.0 + 4.0 * np.clip(1.0 - truth.clearance_m / comfort_m, 0.0, 1.0)
    index = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, weights = [], [], []
    for dr, dc in _OFFSETS:
        r0, r1 = max(0, -dr), ny - max(0, dr)
        c0, c1 = max(0, -dc), nx - max(0, dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        both = ok[a] & ok[b]
        step = math.hypot(dr, dc) * truth.cell_m
        rows.append(index[a][both])
        cols.append(index[b][both])
        weights.append(step * 0.5 * (cost[a][both] + cost[b][both]))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    return csr_matrix(
        (np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))),
        shape=(ny * nx, ny * nx),
    )
