from __future__ import annotations

import numpy as np
import pytest

from robot.sim.husky import pose_on_terrain
from robot.sim.site import SiteConfig, generate_site
from robot.sim.world import build_world
from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig, parse_robot_config, robot_config_to_dict


def test_mujoco_terrain_matches_the_site_heights(sim_robot: RobotConfig) -> None:
    import mujoco

    site = generate_site(4, SiteConfig(size_x_m=10.0, size_y_m=8.0))
    world = build_world(site, sim_robot)
    terrain = int(world.model.geom("terrain").id)
    rng = np.random.default_rng(0)
    geomid = np.zeros(1, np.int32)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # only group 0: the terrain and site
    for x, y in rng.uniform([0.5, 0.5], [9.5, 7.5], size=(30, 2)):
        origin = np.array([x, y, 50.0])
        distance = mujoco.mj_ray(
            world.model, world.data, origin, np.array([0.0, 0.0, -1.0]), group, 1, -1, geomid
        )
        if geomid[0] != terrain:
            continue  # a tree crown or rock is above this point
        ground = float(site.height_at(np.array([[x, y]]))[0])
        assert 50.0 - distance == pytest.approx(ground, abs=0.01)


def test_chassis_overlapping_a_log_is_a_contact(sim_robot: RobotConfig) -> None:
    site = next(s for s in (generate_site(k) for k in range(20)) if s.logs)
    world = build_world(site, sim_robot)
    log = site.logs[0]
    x = 0.5 * (log.x0_m + log.x1_m)
    y = 0.5 * (log.y0_m + log.y1_m)
    world.set_pose(pose_on_terrain(site, x, y, 0.0))
    assert int(world.model.geom("log0").id) in world.chassis_contacts()
    cx, cy = site.centre_m
    world.set_pose(pose_on_terrain(site, float(cx), float(cy), 0.0))
    assert world.chassis_contacts() == []


def test_distorted_cameras_are_refused(sim_robot: RobotConfig) -> None:
    data = robot_config_to_dict(sim_robot)
    cameras = data["cameras"]
    assert isinstance(cameras, dict)
    cameras["front"]["intrinsics"]["distortion"] = "equidistant"
    cameras["front"]["intrinsics"]["coeffs"] = [0.1, 0.0, 0.0, 0.0]
    robot = parse_robot_config(data)
    with pytest.raises(ConfigError, match=r"camera 'front': distortion 'equidistant'"):
        build_world(generate_site(0, SiteConfig(size_x_m=6, size_y_m=6)), robot)
