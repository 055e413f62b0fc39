"""Closed-loop evaluation in the simulator: trials run, end for a reason, and are counted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from models.policy.config import BCConfig
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy
from robot.sim.closed_loop import EvalConfig, TrialOutcome, evaluate_in_sim
from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig


def tiny_config() -> BCConfig:
    """An untrained policy small enough for a test: 56 px images, 16-wide tokens (as
    tests/models/policy/bc_factories.py's)."""
    return BCConfig(
        image_size_px=56, embed_dim=16, reduce_dims=(8, 4), code_dim=8, hidden_dim=64,
        hidden_layers=1, goal_horizon_steps=10, freeze_backbone=False, dropout=0.0,
        has_motion_history=True,
    )  # fmt: skip


@pytest.mark.slow
def test_closed_loop_trials_end_and_are_summarised(sim_robot: RobotConfig) -> None:
    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg))
    result = evaluate_in_sim(policy, sim_robot, EvalConfig(sim_seed=3, goals=2, timeout_s=1.0))
    assert len(result.trials) == 2
    for trial in result.trials:
        assert (
            3.0
            <= (
                (trial.goal_xy[0] - trial.start_xy[0]) ** 2
                + (trial.goal_xy[1] - trial.start_xy[1]) ** 2
            )
            ** 0.5
            <= 6.0
        )
        assert trial.route_m >= 3.0
        # An untrained policy cannot cover 3 m in 1 s: each trial ends by timeout or contact.
        assert not trial.is_success and trial.steps <= 5
        assert trial.reason in {"timeout", "collision", "unsafe"}
    assert result.success_rate == 0.0 and result.latency_p95_ms > 0
    out = result.to_dict()
    assert out["mean_time_s"] is None
    json.dumps(out)


def test_eval_config_validates_goal_range() -> None:
    with pytest.raises(ConfigError, match=r"goal range \[6.0, 3.0\] m"):
        EvalConfig(min_goal_m=6.0, max_goal_m=3.0)


@pytest.mark.slow
def test_a_site_gives_the_same_trials_however_long_each_ran(sim_robot: RobotConfig) -> None:
    # The robot's noise has its own generator: trials that run for 1 or 3 control steps
    # (the timeout) leave the next trials' starts and goals as they were.
    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg))
    trials = [
        evaluate_in_sim(
            policy, sim_robot, EvalConfig(sim_seed=4, goals=3, timeout_s=timeout_s)
        ).trials
        for timeout_s in (0.2, 0.6)
    ]
    assert [t.steps for t in trials[0]] != [t.steps for t in trials[1]]
    assert [(t.start_xy, t.goal_xy) for t in trials[0]] == [
        (t.start_xy, t.goal_xy) for t in trials[1]
    ]


@pytest.mark.slow
def test_straight_edge_goals_have_a_traversable_straight_line(sim_robot: RobotConfig) -> None:
    from robot.sim.site import SiteConfig, generate_site
    from robot.sim.truth import compute_truth

    truth = compute_truth(generate_site(502, SiteConfig(size_x_m=20.0, size_y_m=20.0)))

    def is_free(trial: TrialOutcome) -> bool:
        start, goal = np.array(trial.start_xy), np.array(trial.goal_xy)
        points = start + np.linspace(0.0, 1.0, 200)[:, None] * (goal - start)
        return bool(truth.is_traversable(points).all())

    cfg = tiny_config()
    policy = BCPolicy(cfg, build_backbone(cfg))
    route = evaluate_in_sim(policy, sim_robot, EvalConfig(sim_seed=502, goals=1, timeout_s=0.2))
    assert not is_free(route.trials[0])  # site 502's first route goal lies behind an obstacle
    edges = evaluate_in_sim(
        policy,
        sim_robot,
        EvalConfig(sim_seed=502, goals=3, timeout_s=0.2, has_straight_edge=True),
    )
    assert all(is_free(t) for t in edges.trials)
