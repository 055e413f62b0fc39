from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robot.sim.husky import HuskyConfig, SimHusky, pose_on_terrain
from robot.sim.site import Rock, Site, Tree, Water
from robot.sim.truth import Hazard, compute_truth
from robot.sim.world import build_world
from topomap.errors import ConfigError
from topomap.geometry.frames import yaw_from_quaternion
from topomap.geometry.geodesy import LocalFrame
from topomap.robot_config import RobotConfig


def _husky(site: Site, robot: RobotConfig, **config: float) -> SimHusky:
    truth = compute_truth(site)
    world = build_world(site, robot, start_xy=np.array([2.0, 5.0]))
    cfg = dataclasses.replace(HuskyConfig.from_robot(robot), **config)  # type: ignore[arg-type]  # only float fields are passed
    return SimHusky(
        world, truth, robot, np.random.default_rng(0), cfg,
        start_xy=np.array([2.0, 5.0]), has_cameras=False,
    )  # fmt: skip


def test_commands_are_clipped_to_the_velocity_limits(sim_robot: RobotConfig) -> None:
    with _husky(Site.flat(20.0, 10.0), sim_robot) as husky:
        reports = [husky.command(5.0, 3.0) for _ in range(15)]
        assert max(r.v_mps for r in reports) == pytest.approx(1.0)
        assert max(r.omega_radps for r in reports) == pytest.approx(1.0)
        back = [husky.command(-2.0, -3.0) for _ in range(15)]
        assert min(r.v_mps for r in back) == pytest.approx(0.0)
        assert min(r.omega_radps for r in back) == pytest.approx(-1.0)


def test_driving_straight_covers_the_commanded_distance(sim_robot: RobotConfig) -> None:
    with _husky(Site.flat(20.0, 10.0), sim_robot, odom_scale_error=0.0) as husky:
        for _ in range(50):  # 10 s at 0.5 m/s, after a short acceleration
            report = husky.command(0.5, 0.0)
        x, y, _ = husky.xy_yaw
        assert x - 2.0 == pytest.approx(5.0 - 0.5 * 0.5 / 1.5 / 2, abs=0.02)
        assert y == pytest.approx(5.0)
        assert report.stamp_ns == 50 * 200_000_000
        obs = husky.observe(with_images=False)
        assert obs.odom_position_m[0] == pytest.approx(x - 2.0, abs=0.05)


def test_collision_with_a_tree_stops_the_robot_and_is_reported(sim_robot: RobotConfig) -> None:
    site = dataclasses.replace(Site.flat(20.0, 10.0), trees=(Tree(6.0, 5.0, 0.2, 8.0),))
    with _husky(site, sim_robot) as husky:
        reports = [husky.command(1.0, 0.0) for _ in range(40)]
    hits = [r for r in reports if r.is_collision]
    assert hits
    assert hits[0].hit_geoms == ("tree0",)
    x, _, _ = husky.xy_yaw
    # The chassis front (0.495 m ahead of base_link) stops at the trunk (0.2 m radius).
    assert 6.0 - 0.2 - 0.495 - 0.25 < x < 6.0 - 0.2 - 0.495


def test_rock_collision_and_clear_passage_beside_it(sim_robot: RobotConfig) -> None:
    site = dataclasses.replace(Site.flat(20.0, 10.0), rocks=(Rock(6.0, 6.2, 0.4),))
    with _husky(site, sim_robot) as husky:
        reports = [husky.command(1.0, 0.0) for _ in range(50)]
    # The robot's side passes 1.2 - 0.335 - 0.4 = 0.465 m from the rock: no contact.
    assert not any(r.is_collision for r in reports)
    assert husky.xy_yaw[0] > 9.0


def test_entering_water_is_reported(sim_robot: RobotConfig) -> None:
    site = dataclasses.replace(Site.flat(20.0, 10.0), water=(Water(8.0, 5.0, 1.5, -0.05),))
    with _husky(site, sim_robot) as husky:
        reports = [husky.command(1.0, 0.0) for _ in range(40)]
    wet = [r for r in reports if r.hazard is Hazard.WATER]
    assert wet and not any(r.is_collision for r in reports)
    assert all(not r.is_safe for r in wet)


@pytest.mark.slow
def test_gps_fixes_scatter_around_the_antenna_by_the_configured_noise(
    sim_robot: RobotConfig,
) -> None:
    site = Site.flat(20.0, 10.0)
    noise = {"gps_noise_m": 0.5, "gps_noise_up_m": 1.0, "gps_correlation_s": 0.0}
    with _husky(site, sim_robot, **noise) as husky:
        frame = LocalFrame(site.origin)
        fixes = [husky.observe(with_images=False).gps for _ in range(2000)]
    enu = np.array([frame.to_enu(f.lat_deg, f.lon_deg, f.alt_m) for f in fixes])
    antenna = np.array([2.0, 5.0, 0.0]) + sim_robot.gps_antenna_m
    error = enu - antenna
    assert np.abs(error.mean(axis=0)).max() < 0.06
    assert error[:, 0].std() == pytest.approx(0.5, rel=0.1)
    assert error[:, 2].std() == pytest.approx(1.0, rel=0.1)
    assert fixes[0].variance_m2 == pytest.approx((0.25, 0.25, 1.0))


def test_imu_reports_heading_and_terrain_tilt(sim_robot: RobotConfig) -> None:
    site = Site.flat(20.0, 10.0)
    _, gy = site.grid_xy()
    ramp = dataclasses.replace(site, heights_m=0.2 * gy)  # uphill to the north, 11.3 deg
    T = pose_on_terrain(ramp, 5.0, 5.0, math.pi / 2)
    assert T[2, 3] == pytest.approx(1.0)
    pitch = math.asin(-T[2, 0])
    assert pitch == pytest.approx(-math.atan(0.2), abs=1e-3)  # nose up: negative pitch
    with _husky(site, sim_robot, imu_noise_rad=0.0) as husky:
        for _ in range(8):
            husky.command(0.0, 1.0)
        obs = husky.observe(with_images=False)
    assert float(yaw_from_quaternion(obs.imu_orientation_xyzw)) == pytest.approx(husky.xy_yaw[2])
    assert obs.imu_linear_acceleration_mps2[2] == pytest.approx(9.81)


def test_husky_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match=r"HuskyConfig.gps_noise_m=-1"):
        HuskyConfig(gps_noise_m=-1)
    with pytest.raises(ConfigError, match=r"velocity limits"):
        HuskyConfig(v_min_mps=1.0, v_max_mps=0.5)
