from __future__ import annotations

import numpy as np
import pytest

from robot.sim.driver import DriverConfig, ExpertDriver
from robot.sim.husky import SimHusky
from robot.sim.site import SiteConfig, generate_site
from robot.sim.truth import compute_truth
from robot.sim.world import build_world
from topomap.robot_config import RobotConfig


def _drive(seed: int, robot: RobotConfig, ticks: int) -> tuple[np.ndarray, int, int, int]:
    site = generate_site(seed, SiteConfig(size_x_m=16.0, size_y_m=16.0))
    truth = compute_truth(site)
    rng = np.random.default_rng(seed)
    world = build_world(site, robot)
    driver = ExpertDriver(truth, rng, DriverConfig(min_goal_m=3.0, max_goal_m=10.0))
    poses = []
    collisions = unsafe = 0
    with SimHusky(world, truth, robot, rng, has_cameras=False) as husky:
        report = None
        for _ in range(ticks):
            v, omega = driver.act(*husky.xy_yaw, report)
            report = husky.command(v, omega)
            collisions += report.is_collision
            unsafe += not report.is_safe
            poses.append(husky.xy_yaw)
    return np.array(poses), collisions, unsafe, driver.goals_reached


@pytest.mark.slow
def test_expert_drives_safely_and_reaches_goals(sim_robot: RobotConfig) -> None:
    for seed in (1, 4):
        poses, collisions, unsafe, reached = _drive(seed, sim_robot, 5 * 90)
        assert collisions == 0
        assert unsafe == 0
        assert reached >= 2
        travelled = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1).sum()
        assert travelled > 25.0


@pytest.mark.slow
def test_expert_hesitates_and_varies_its_speed(sim_robot: RobotConfig) -> None:
    poses, *_ = _drive(2, sim_robot, 5 * 90)
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) * 5.0
    assert (speed < 0.02).sum() >= 3  # stops: hesitations and turns in place
    moving = speed[speed > 0.3]
    assert moving.std() > 0.08


def test_same_seed_gives_the_same_drive(sim_robot: RobotConfig) -> None:
    a, *_ = _drive(3, sim_robot, 100)
    b, *_ = _drive(3, sim_robot, 100)
    assert np.array_equal(a, b)
