"""Terrain tiles and per-camera culling: the cost of a render stays that of a small site."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.sim.husky import pose_on_terrain
from robot.sim.render import CameraRig
from robot.sim.site import SiteConfig, generate_site
from robot.sim.world import COARSE_GROUP, build_world, terrain_heights, terrain_tiles
from topomap.robot_config import RobotConfig


def test_small_sites_keep_one_heightfield_and_culling_changes_no_pixel(
    sim_robot: RobotConfig,
) -> None:
    site = generate_site(5)  # 20 m x 20 m
    world = build_world(site, sim_robot)
    assert [t.name for t in terrain_tiles(site, terrain_heights(site, 0.2))] == ["terrain"]
    assert world.terrain_lod == ()
    rng = np.random.default_rng(0)
    with CameraRig(world) as culled, CameraRig(world, cull_m=math.inf) as cone_only:
        for x, y, yaw in rng.uniform([2, 2, -3], [18, 18, 3], (3, 3)):
            world.set_pose(pose_on_terrain(site, x, y, yaw))
            a, b = culled.render(), cone_only.render()
            for name in a:
                assert np.array_equal(a[name], b[name]), name


def test_large_site_terrain_is_tiled_and_matches_the_site_heights(sim_robot: RobotConfig) -> None:
    import mujoco

    site = generate_site(7, SiteConfig(size_x_m=60.0, size_y_m=45.0))
    world = build_world(site, sim_robot)
    tiles = terrain_tiles(site, terrain_heights(site, 0.2))
    assert len(tiles) == 12 * 9
    assert len(world.terrain_lod) == len(tiles)
    model = world.model
    fine = {int(f) for f, _ in world.terrain_lod}
    assert all(int(model.geom_group[c]) == COARSE_GROUP for _, c in world.terrain_lod)
    geomid = np.zeros(1, np.int32)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    errors: list[float] = []
    for x, y in np.random.default_rng(1).uniform([0.5, 0.5], [59.5, 44.5], size=(40, 2)):
        distance = mujoco.mj_ray(
            model, world.data, np.array([x, y, 50.0]), np.array([0.0, 0.0, -1.0]), group, 1, -1,
            geomid,
        )  # fmt: skip
        if int(geomid[0]) not in fine:
            continue  # a rock or log above this point
        errors.append(abs(50.0 - distance - float(site.height_at(np.array([[x, y]]))[0])))
    # The rendered mesh is the site resampled at 0.2 m: millimetres off on smooth ground, a few
    # centimetres on the steepest banks, as with one heightfield.
    assert len(errors) > 20
    assert float(np.median(errors)) < 0.01
    assert max(errors) < 0.15


@pytest.mark.slow
def test_culling_on_a_large_site_keeps_what_is_near_and_drops_what_is_far(
    sim_robot: RobotConfig,
) -> None:
    site = generate_site(9001, SiteConfig(size_x_m=100.0, size_y_m=100.0))
    world = build_world(site, sim_robot)
    model, data = world.model, world.data
    world.set_pose(pose_on_terrain(site, 20.0, 50.0, 0.0))  # looking east over 80 m of forest
    with (
        CameraRig(world, cull_m=20.0) as culled,
        CameraRig(world, cull_m=math.inf, fine_m=math.inf) as full,
    ):
        near_seen = 0
        for name, ids in culled.render_geom_ids().items():
            cam = data.cam_xpos[model.camera(name).id]
            shown = np.unique(ids[ids >= 0])
            reach = np.linalg.norm(data.geom_xpos[shown] - cam, axis=1) - model.geom_rbound[shown]
            assert reach.max() <= 20.0 + 1e-6, name  # nothing beyond the cull distance is drawn
            full_ids = full.render_geom_ids()[name]
            is_near_object = np.isin(full_ids, [g for g in np.unique(full_ids) if g >= 0 and (
                np.linalg.norm(data.geom_xpos[g] - cam) + model.geom_rbound[g] <= 10.0
                and not model.geom(g).name.startswith("terrain"))])  # fmt: skip
            # What stands within 10 m is drawn where the full render draws it.
            assert np.array_equal(ids[is_near_object], full_ids[is_near_object]), name
            near_seen += int(is_near_object.sum())
        assert near_seen > 0
