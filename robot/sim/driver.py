"""The expert driver: a simulated teleoperator who drives random routes on safe ground.

It stands in for the human of the paper's data collection (step 1): it plans with the ground
truth, prefers to keep a metre from hazards, follows the plan with pure pursuit, and drives
like a person: it changes speed now and then, hesitates, and steers a little unevenly.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from robot.sim.husky import StepReport
from robot.sim.truth import TruthGrid
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))
"""Half of the 8-neighbourhood; the graph is symmetric."""


@dataclass(frozen=True, slots=True)
class DriverConfig:
    """How the expert picks routes and how it drives them."""

    control_hz: float = 5.0
    min_goal_m: float = 4.0
    """Goals are at least this far (straight line) from where the robot is."""
    max_goal_m: float = 14.0
    goal_clearance_m: float = 0.8
    """Goals keep this far from hazards, so the robot can turn in place there."""
    border_m: float = 1.0
    """Routes stay this far inside the site's edge."""
    comfort_m: float = 1.0
    """Clearance the driver prefers; closer cells cost up to ``1 + proximity_cost`` per metre."""
    proximity_cost: float = 4.0
    lookahead_m: float = 0.8
    speed_range_mps: tuple[float, float] = (0.45, 1.0)
    """The driver's preferred speed is redrawn from this range every few seconds."""
    speed_change_s: tuple[float, float] = (3.0, 8.0)
    hesitation_rate_hz: float = 0.03
    """How often, on average, the driver stops for a moment."""
    hesitation_s: tuple[float, float] = (0.4, 2.0)
    steering_noise_radps: float = 0.06
    turn_in_place_rad: float = 0.9
    """Heading errors above this are corrected by turning on the spot."""
    stuck_s: float = 8.0
    """Without progress for this long, the driver gives up on the goal and picks another."""

    def __post_init__(self) -> None:
        if not 0 < self.min_goal_m < self.max_goal_m:
            raise ConfigError(
                f"DriverConfig goal range [{self.min_goal_m}, {self.max_goal_m}] m must be "
                f"positive and non-empty"
            )
        if self.control_hz <= 0:
            raise ConfigError(f"DriverConfig.control_hz={self.control_hz!r} must be positive")


class ExpertDriver:
    """Drives toward random goals along cost-aware shortest paths on the ground truth."""

    def __init__(
        self, truth: TruthGrid, rng: np.random.Generator, config: DriverConfig | None = None
    ) -> None:
        self.truth = truth
        self.config = config or DriverConfig()
        self._rng = rng
        cfg = self.config
        border = max(1, math.ceil(cfg.border_m / truth.cell_m))
        drivable = truth.traversable.copy()
        drivable[:border, :] = drivable[-border:, :] = False
        drivable[:, :border] = drivable[:, -border:] = False
        self._drivable = drivable
        self._goal_ok = drivable & (truth.clearance_m >= cfg.goal_clearance_m)
        self._graph = self._build_graph(drivable)
        self._path: FloatArray = np.zeros((0, 2))
        self._progress = 0
        self.goal: FloatArray | None = None
        self._speed = float(rng.uniform(*cfg.speed_range_mps))
        self._speed_left_s = float(rng.uniform(*cfg.speed_change_s))
        self._pause_left_s = 0.0
        self._steer_noise = 0.0
        self._best_remaining = math.inf
        self._stuck_for_s = 0.0
        self.goals_reached = 0
        self.goals_abandoned = 0

    def _build_graph(self, drivable: npt.NDArray[np.bool_]) -> csr_matrix:
        cfg = self.config
        ny, nx = drivable.shape
        proximity = np.clip(1.0 - self.truth.clearance_m / cfg.comfort_m, 0.0, 1.0)
        cost = 1.0 + cfg.proximity_cost * proximity
        rows: list[npt.NDArray[np.int64]] = []
        cols: list[npt.NDArray[np.int64]] = []
        weights: list[FloatArray] = []
        index = np.arange(ny * nx).reshape(ny, nx)
        for dr, dc in _OFFSETS:
            r0, r1 = max(0, -dr), ny - max(0, dr)
            c0, c1 = max(0, -dc), nx - max(0, dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            both = drivable[a] & drivable[b]
            step_m = math.hypot(dr, dc) * self.truth.cell_m
            rows.append(index[a][both])
            cols.append(index[b][both])
            weights.append(step_m * 0.5 * (cost[a][both] + cost[b][both]))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        w = np.concatenate(weights)
        return csr_matrix(
            (np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))),
            shape=(ny * nx, ny * nx),
        )

    def _nearest_drivable(self, xy: FloatArray) -> int | None:
        nx = self._drivable.shape[1]
        rc = self.truth.cell_of(xy)[0]
        rows, cols = np.nonzero(self._drivable)
        if len(rows) == 0:
            return None
        k = int(np.argmin((rows - rc[0]) ** 2 + (cols - rc[1]) ** 2))
        return int(rows[k] * nx + cols[k])

    def plan(self, xy: FloatArray) -> bool:
        """Pick a new random goal reachable from ``xy`` (2,) and plan a route; False if none."""
        cfg = self.config
        nx = self._drivable.shape[1]
        start = self._nearest_drivable(xy)
        if start is None:
            return False
        dist, pred = dijkstra(self._graph, indices=start, return_predecessors=True)
        rows, cols = np.nonzero(self._goal_ok)
        flat = rows * nx + cols
        reach = np.isfinite(dist[flat])
        cells_xy = np.stack([cols, rows], axis=1) * self.truth.cell_m
        straight = np.linalg.norm(cells_xy - xy[None, :], axis=1)
        ok = reach & (straight >= cfg.min_goal_m) & (straight <= cfg.max_goal_m)
        if not ok.any():
            ok = reach & (straight >= 1.0)
        if not ok.any():
            return False
        choice = int(self._rng.choice(np.nonzero(ok)[0]))
        node = int(flat[choice])
        chain = [node]
        while node != start:
            node = int(pred[node])
            chain.append(node)
        chain.reverse()
        cells = np.array(chain)
        path = np.stack([cells % nx, cells // nx], axis=1).astype(np.float64) * self.truth.cell_m
        self._path = path
        self._progress = 0
        self.goal = path[-1].copy()
        self._best_remaining = math.inf
        self._stuck_for_s = 0.0
        logger.debug("new goal %s, route %.1f m", self.goal.round(2), float(dist[flat[choice]]))
        return True

    def act(
        self, x_m: float, y_m: float, yaw_rad: float, report: StepReport | None
    ) -> tuple[float, float]:
        """The next command (v m/s, omega rad/s) for a robot at (x, y, yaw) after ``report``."""
        cfg = self.config
        dt = 1.0 / cfg.control_hz
        xy = np.array([x_m, y_m])
        is_stuck = report is not None and report.is_collision
        if self.goal is not None and float(np.linalg.norm(self.goal - xy)) < 0.4:
            self.goals_reached += 1
            self.goal = None
        if self.goal is not None:
            remaining = len(self._path) - self._progress
            if remaining < self._best_remaining - 2:
                self._best_remaining = remaining
                self._stuck_for_s = 0.0
            else:
                self._stuck_for_s += dt
            if self._stuck_for_s > cfg.stuck_s or is_stuck:
                self.goals_abandoned += 1
                self.goal = None
        if self.goal is None and not self.plan(xy):
            return 0.0, 0.0
        self._speed_left_s -= dt
        if self._speed_left_s <= 0:
            self._speed = float(self._rng.uniform(*cfg.speed_range_mps))
            self._speed_left_s = float(self._rng.uniform(*cfg.speed_change_s))
        if self._pause_left_s > 0:
            self._pause_left_s -= dt
            return 0.0, 0.0
        if self._rng.uniform() < cfg.hesitation_rate_hz * dt:
            self._pause_left_s = float(self._rng.uniform(*cfg.hesitation_s))
            return 0.0, 0.0
        return self._pursue(xy, yaw_rad, dt)

    def _pursue(self, xy: FloatArray, yaw_rad: float, dt: float) -> tuple[float, float]:
        cfg = self.config
        path = self._path
        window = path[self._progress : self._progress + 40]
        nearest = self._progress + int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        self._progress = nearest
        ahead = nearest
        while ahead < len(path) - 1 and np.linalg.norm(path[ahead] - xy) < cfg.lookahead_m:
            ahead += 1
        target = path[ahead]
        heading = math.atan2(target[1] - xy[1], target[0] - xy[0])
        error = (heading - yaw_rad + math.pi) % (2 * math.pi) - math.pi
        self._steer_noise = 0.8 * self._steer_noise + 0.6 * cfg.steering_noise_radps * float(
            self._rng.standard_normal()
        )
        if abs(error) > cfg.turn_in_place_rad:
            return 0.0, math.copysign(0.7, error)
        omega = 1.8 * error + self._steer_noise
        to_goal = float(np.linalg.norm(path[-1] - xy))
        v = self._speed * max(0.2, 1.0 - abs(error) / 1.2) * min(1.0, 0.4 + to_goal / 2.0)
        return v, omega
