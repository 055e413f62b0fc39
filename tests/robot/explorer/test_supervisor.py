"""The simulated supervisor stops the robot at an incident and puts it back with room to turn."""

from __future__ import annotations

import dataclasses

import numpy as np

from robot.backends.sim import SimBackend, SupervisorConfig
from robot.sim.site import Rock, Site
from topomap.robot_config import RobotConfig


def _clearance_m(backend: SimBackend, x_m: float, y_m: float) -> float:
    rc = backend.truth.cell_of(np.array([[x_m, y_m]]))[0]
    return float(backend.truth.clearance_m[rc[0], rc[1]])


def test_driving_into_a_rock_is_reported_and_the_robot_is_put_back_with_room(
    sim_robot: RobotConfig,
) -> None:
    site = dataclasses.replace(Site.flat(12.0, 12.0), rocks=(Rock(8.4, 6.0, 0.5),))
    config = SupervisorConfig()
    with SimBackend(site, sim_robot, seed=0, supervisor=config) as backend:
        interventions = []
        for _ in range(60):
            backend.command(1.0, 0.0)
            interventions = list(backend.observe().interventions)
            if interventions:
                break
        assert interventions, "the robot drove into the rock without an intervention"
        assert "rock" in interventions[0].cause or "unsafe ground" in interventions[0].cause
        x, y, _ = backend.husky.xy_yaw
        assert _clearance_m(backend, x, y) >= config.put_back_clearance_m
        assert x < 8.4 - 0.5 - config.put_back_clearance_m + 1e-6
        # From there it turns on the spot without touching anything.
        for _ in range(20):
            backend.command(0.0, 1.0)
        assert not backend.observe().interventions


def test_where_no_pose_has_the_clearance_the_roomiest_recent_one_is_chosen(
    sim_robot: RobotConfig,
) -> None:
    # A corridor between two rows of rocks: 0.5 m to either side, nowhere 0.8 m from every
    # rock, too narrow to turn in.
    rocks = tuple(Rock(x, y, 0.3) for x in np.arange(2.0, 11.0, 0.4) for y in (5.2, 6.8))
    site = dataclasses.replace(Site.flat(12.0, 12.0), rocks=rocks)
    with SimBackend(site, sim_robot, seed=0) as backend:
        # (odometer, clearance) of every pose the robot drove through
        poses = [(backend.odometer_m, _clearance_m(backend, *backend.husky.xy_yaw[:2]))]
        for _ in range(15):
            backend.command(1.0, 0.0)
            assert not backend.observe().interventions
            poses.append((backend.odometer_m, _clearance_m(backend, *backend.husky.xy_yaw[:2])))
        assert max(c for _, c in poses) < SupervisorConfig().put_back_clearance_m
        for _ in range(10):  # turning in the corridor hits a rock
            backend.command(0.0, 1.0)
            if backend.interventions:
                break
        assert backend.interventions
        x, y, _ = backend.husky.xy_yaw
        far_enough = [c for odometer, c in poses if odometer <= backend.odometer_m - 1.0]
        assert _clearance_m(backend, x, y) == max(far_enough)
