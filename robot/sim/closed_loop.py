"""Closed-loop evaluation of π_θ in the MuJoCo simulator on a site it was not trained on.

For each trial a start is drawn on safe ground and a goal 3-6 m away that the ground truth
connects to it (the expert driver's planner picks it on the cost-aware safe graph), from
generators seeded by the site alone, so every policy meets the same trials on a site; the robot
faces along the route's first metre, the controller drives at 5 Hz from the rendered cameras
and true pose, and the trial ends when the goal radius is reached, on a collision, on unsafe
ground, or at the timeout. The simulator's modules are imported inside the function, so that
importing this one needs no MuJoCo (the caller sets ``MUJOCO_GL`` first).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from models.policy.controller import BCController, ControllerConfig, ControlStatus, Frame
from models.policy.policy import BCPolicy
from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig

if TYPE_CHECKING:
    from robot.sim.husky import SimHusky
    from robot.sim.truth import TruthGrid

FloatArray = npt.NDArray[np.float64]
logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class EvalConfig:
    """Which site and goals the closed-loop evaluation uses."""

    sim_seed: int = 1000
    """Seed of the procedural site (pick one no training recording came from)."""
    goals: int = 20
    """Trials, each from a fresh start."""
    min_goal_m: float = 3.0
    max_goal_m: float = 6.0
    goal_radius_m: float = 0.5
    timeout_s: float = 30.0
    site_size_m: float = 20.0
    """Side of the square site."""
    chunk_blend_decay: float | None = None
    """The controller's chunk blending (:class:`ControllerConfig`); None: first action only."""
    has_straight_edge: bool = False
    """Only goals whose straight segment from the start is ground-truth traversable (a map edge
    the robot can drive straight along). False: any goal 3-6 m away that the planner's safe
    route reaches, detours around obstacles included (up to several times the straight line)."""

    def __post_init__(self) -> None:
        if self.goals < 1:
            raise ConfigError(f"EvalConfig.goals={self.goals} must be >= 1")
        if not 0 < self.min_goal_m < self.max_goal_m:
            raise ConfigError(
                f"goal range [{self.min_goal_m}, {self.max_goal_m}] m must be positive, non-empty"
            )


@dataclass(frozen=True, slots=True)
class TrialOutcome:
    """One start -> goal trial."""

    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    route_m: float
    """Length of the planner's safe route."""
    is_success: bool
    """Reached within the radius and the timeout, with no collision and no unsafe ground."""
    is_collision: bool
    is_unsafe: bool
    """The robot's centre went where the ground truth forbids."""
    time_s: float
    final_distance_m: float
    steps: int

    @property
    def reason(self) -> str:
        """'success', 'collision', 'unsafe' or 'timeout'."""
        if self.is_success:
            return "success"
        if self.is_collision:
            return "collision"
        return "unsafe" if self.is_unsafe else "timeout"


@dataclass(frozen=True, slots=True)
class EvalResult:
    """Closed-loop numbers over all trials."""

    success_rate: float
    collisions: int
    """Trials that ended in a collision."""
    mean_time_s: float
    """Mean time to goal over successful trials (NaN if none)."""
    latency_p50_ms: float
    latency_p95_ms: float
    trials: list[TrialOutcome] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (NaN becomes None)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and math.isnan(value):
                out[key] = None
        return out


def evaluate_in_sim(
    policy: BCPolicy,
    robot: RobotConfig,
    config: EvalConfig,
    on_trial: Callable[[TrialOutcome], None] | None = None,
) -> EvalResult:
    """Run ``config.goals`` closed-loop trials on the site of ``config.sim_seed``.

    Args:
        policy: the trained policy (its cameras must be the robot's).
        robot: the simulated robot (``data/robots/sim-husky.yaml``).
        config: site and goals.
        on_trial: called after each trial, for progress.
    """
    from robot.sim.driver import DriverConfig, ExpertDriver
    from robot.sim.husky import SimHusky
    from robot.sim.site import SiteConfig, generate_site
    from robot.sim.truth import compute_truth
    from robot.sim.world import build_world

    site = generate_site(
        config.sim_seed, SiteConfig(size_x_m=config.site_size_m, size_y_m=config.site_size_m)
    )
    truth = compute_truth(site)
    world = build_world(site, robot)
    rng = np.random.default_rng(config.sim_seed)
    planner = ExpertDriver(
        truth,
        np.random.default_rng(config.sim_seed + 1),
        DriverConfig(min_goal_m=config.min_goal_m, max_goal_m=config.max_goal_m),
    )
    controller = BCController(
        policy,
        ControllerConfig(
            goal_radius_m=config.goal_radius_m,
            timeout_s=config.timeout_s,
            chunk_blend_decay=config.chunk_blend_decay,
        ),
    )
    starts_ok = truth.traversable & (truth.clearance_m >= 0.8)
    rows, cols = np.nonzero(starts_ok)
    trials: list[TrialOutcome] = []
    latencies: list[float] = []
    while len(trials) < config.goals:
        k = int(rng.integers(len(rows)))
        start = np.array([cols[k], rows[k]], dtype=np.float64) * truth.cell_m
        if not planner.plan(start) or planner.goal is None:
            continue
        path = planner._path  # the safe route the goal was picked on
        goal = planner.goal
        straight = float(np.linalg.norm(goal - start))
        if not config.min_goal_m <= straight <= config.max_goal_m:
            continue
        if config.has_straight_edge and not _is_segment_traversable(truth, start, goal):
            continue
        route_m = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        ahead = path[min(len(path) - 1, max(1, round(1.0 / truth.cell_m)))]
        yaw = math.atan2(ahead[1] - start[1], ahead[0] - start[0])
        goal_z = float(site.height_at(goal[None])[0])
        # The robot's sensor noise draws from its own generator, so that the trials (starts
        # and goals) of a site are the same whatever policy drives them: paired comparisons.
        noise = np.random.default_rng([config.sim_seed, len(trials)])
        outcome = _run_trial(
            SimHusky(world, truth, robot, noise, start_yaw_rad=yaw, start_xy=start),
            controller, np.array([goal[0], goal[1], goal_z]), start, route_m,
        )  # fmt: skip
        latencies.extend(controller.latencies_s)
        controller.latencies_s.clear()
        trials.append(outcome)
        logger.info(
            "trial %d/%d: %s after %.1f s (route %.1f m, %d steps, %.1f m left)", len(trials),
            config.goals, outcome.reason, outcome.time_s, route_m, outcome.steps,
            outcome.final_distance_m,
        )  # fmt: skip
        if on_trial is not None:
            on_trial(outcome)
    successes = [t for t in trials if t.is_success]
    ms = np.array(latencies) * 1e3 if latencies else np.full(1, math.nan)
    return EvalResult(
        success_rate=len(successes) / len(trials),
        collisions=sum(t.is_collision for t in trials),
        mean_time_s=float(np.mean([t.time_s for t in successes])) if successes else math.nan,
        latency_p50_ms=float(np.percentile(ms, 50)),
        latency_p95_ms=float(np.percentile(ms, 95)),
        trials=trials,
    )


def _is_segment_traversable(truth: TruthGrid, start: FloatArray, goal: FloatArray) -> bool:
    """Whether the robot's centre may be everywhere on the segment ``start`` -> ``goal`` (2,)."""
    samples = max(2, math.ceil(float(np.linalg.norm(goal - start)) / (0.5 * truth.cell_m)) + 1)
    points = start + np.linspace(0.0, 1.0, samples)[:, None] * (goal - start)  # (S, 2)
    return bool(truth.is_traversable(points).all())


def _run_trial(
    husky: SimHusky, controller: BCController, goal: FloatArray, start: FloatArray, route_m: float
) -> TrialOutcome:  # fmt: skip
    period_s = controller.policy.config.period_s
    controller.set_goal(goal, keep_history=False)
    is_collision = is_unsafe = False
    status = ControlStatus.DRIVING
    steps = 0
    distance = math.inf
    with husky:
        while status is ControlStatus.DRIVING:
            obs = husky.observe()
            step = controller.step(
                Frame(obs.images, husky.T_world_robot, obs.odom_v_mps, obs.odom_omega_radps)
            )
            status, distance = step.status, step.distance_m
            if status is not ControlStatus.DRIVING:
                break
            report = husky.command(step.v_mps, step.omega_radps)
            steps += 1
            if report.is_collision or not report.is_safe:
                is_collision, is_unsafe = report.is_collision, not report.is_safe
                break
    is_success = status is ControlStatus.REACHED and not (is_collision or is_unsafe)
    return TrialOutcome(
        start_xy=(float(start[0]), float(start[1])),
        goal_xy=(float(goal[0]), float(goal[1])),
        route_m=route_m,
        is_success=is_success,
        is_collision=is_collision,
        is_unsafe=is_unsafe,
        time_s=steps * period_s,
        final_distance_m=distance,
        steps=steps,
    )
