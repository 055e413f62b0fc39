from __future__ import annotations

import math

import numpy as np
import pytest

from robot.sim.husky import pose_on_terrain
from robot.sim.render import CameraRig
from robot.sim.site import Site
from robot.sim.world import Landmark, build_world
from topomap.geometry.camera import project
from topomap.robot_config import RobotConfig


def _centroid(geom_ids: np.ndarray, geom: int) -> tuple[float, float] | None:
    """Centre (u, v) of the pixels that show ``geom``."""
    mask = geom_ids == geom
    if mask.sum() < 3:
        return None
    vs, us = np.nonzero(mask)
    return float(us.mean()), float(vs.mean())


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["left", "front", "right"])
def test_landmark_renders_where_project_says(sim_robot: RobotConfig, camera: str) -> None:
    site = Site.flat(12.0, 12.0)
    yaw = math.radians(30.0)
    T_world_robot = pose_on_terrain(site, 6.0, 6.0, yaw)
    spec = sim_robot.camera(camera)
    model = spec.model()
    # Points in the camera's optical frame at several depths and off-axis positions.
    offsets = [(0.0, 0.0, 2.0), (0.8, -0.2, 2.5), (-1.2, -0.5, 3.0), (1.5, -1.0, 2.0)]
    T_world_camera = T_world_robot @ spec.T_base_camera
    checked = 0
    for x, y, z in offsets:
        point = (T_world_camera @ np.array([x, y, z, 1.0]))[:3]
        world = build_world(
            site,
            sim_robot,
            start_xy=np.array([6.0, 6.0]),
            landmarks=[Landmark(float(point[0]), float(point[1]), float(point[2]), radius_m=0.03)],
        )
        world.set_pose(T_world_robot)
        with CameraRig(world) as rig:
            images = rig.render_geom_ids()
        mark = int(world.model.geom("landmark0").id)
        expected, visible = project(point[None, :], T_world_robot, model)
        assert visible[0]
        found = _centroid(images[camera], mark)
        assert found is not None, f"landmark at {point} not seen by {camera}"
        assert np.hypot(found[0] - expected[0, 0], found[1] - expected[0, 1]) < 2.0
        checked += 1
        # The other cameras do not see it where project says it is invisible.
        for other in sim_robot.camera_names:
            if other == camera:
                continue
            _, seen = project(point[None, :], T_world_robot, sim_robot.camera(other).model())
            if not seen[0]:
                assert _centroid(images[other], mark) is None
    assert checked == len(offsets)


def test_robot_body_hidden_from_its_cameras(sim_robot: RobotConfig) -> None:
    site = Site.flat(8.0, 8.0)
    world = build_world(site, sim_robot)
    with CameraRig(world) as hidden, CameraRig(world, show_robot=True) as shown:
        a = hidden.render()["front"]
        b = shown.render()["front"]
    assert a.shape == (224, 224, 3)
    # The yellow chassis appears at the bottom of the front image only when shown.
    assert not np.array_equal(a[-20:], b[-20:])
