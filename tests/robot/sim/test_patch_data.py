from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.datasets.patches import PatchDataError
from robot.sim.husky import pose_on_terrain
from robot.sim.patch_data import (
    CLASSES,
    GRID,
    PATCH_PX,
    PatchDataConfig,
    PatchTargets,
    geom_classes,
    load_patch_info,
    parse_site_range,
    patch_targets,
    render_samples,
    sample_poses,
    save_patch_data,
)
from robot.sim.render import CameraRig
from robot.sim.site import Rock, Site, generate_site
from robot.sim.truth import compute_truth
from robot.sim.world import build_world
from topomap.errors import ConfigError
from topomap.robot_config import CameraSpec, RobotConfig

ROCK = CLASSES.index("rock")
GROUND = CLASSES.index("ground")
SKY = CLASSES.index("sky")


def _rock_ahead() -> tuple[Site, np.ndarray]:
    """A flat 12 x 12 m site, the robot at (6, 3) facing north, a 0.8 m rock 2.5 m ahead."""
    site = dataclasses.replace(Site.flat(12.0, 12.0), rocks=(Rock(6.0, 5.5, 0.8),))
    return site, pose_on_terrain(site, 6.0, 3.0, math.pi / 2)


def _front_targets(
    site: Site, T_world_robot: np.ndarray, robot: RobotConfig
) -> tuple[PatchTargets, CameraSpec]:
    world = build_world(site, robot, start_xy=T_world_robot[:2, 3])
    world.set_pose(T_world_robot)
    with CameraRig(world) as rig:
        depth = rig.render_depth()["front"]
        ids = rig.render_geom_ids()["front"]
    spec = robot.camera("front")
    assert spec.intrinsics is not None
    targets = patch_targets(
        depth,
        ids,
        geom_classes(world),
        T_world_robot @ spec.T_base_camera,
        spec.intrinsics,
        compute_truth(site),
        30.0,
    )
    return targets, spec


def test_rock_patches_are_rock_and_unsafe_and_open_ground_is_safe(sim_robot: RobotConfig) -> None:
    site, T_world_robot = _rock_ahead()
    targets, _ = _front_targets(site, T_world_robot, sim_robot)
    fractions = targets.class_fraction
    assert fractions.shape == (GRID, GRID, len(CLASSES))
    np.testing.assert_allclose(fractions.sum(-1), 1.0, atol=1e-5)
    rock = fractions[..., ROCK] > 0.8
    assert rock.sum() >= 4, "the rock fills several patches"
    cols = np.nonzero(rock)[1]
    assert 5 <= cols.mean() <= 10, "the rock is in front, near the image's centre column"
    assert np.all(targets.safe_valid[rock] > 0.9)
    assert np.all(targets.safe[rock] < 0.05), "ground under and around the rock is unsafe"
    # Open ground in the bottom corners, beside the robot's path: safe, fully on the site.
    corners = targets.safe[-3:, [0, 1, -2, -1]]
    assert np.all(targets.class_fraction[-3:, [0, 1, -2, -1], GROUND] > 0.99)
    assert np.all(corners > 0.99)
    # The top row is sky: no depth, no safety target.
    assert np.all(fractions[0, :, SKY] > 0.99)
    assert np.all(targets.depth_valid[0] == 0) and np.all(targets.safe_valid[0] == 0)


def test_ground_depth_matches_ray_plane_intersection(sim_robot: RobotConfig) -> None:
    site = Site.flat(12.0, 12.0)
    T_world_robot = pose_on_terrain(site, 6.0, 3.0, math.pi / 2)
    targets, spec = _front_targets(site, T_world_robot, sim_robot)
    intr = spec.intrinsics
    assert intr is not None
    T_world_camera = T_world_robot @ spec.T_base_camera
    row, col = GRID - 2, GRID // 2
    v, u = np.mgrid[row * PATCH_PX : (row + 1) * PATCH_PX, col * PATCH_PX : (col + 1) * PATCH_PX]
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], -1)
    direction_world = rays.reshape(-1, 3) @ T_world_camera[:3, :3].T  # (196, 3), per unit z
    z_cam = -T_world_camera[2, 3] / direction_world[:, 2]  # ground plane z = 0
    expected = float(np.log(z_cam).mean())
    assert targets.depth_valid[row, col] == 1.0
    assert targets.log_depth[row, col] == pytest.approx(expected, abs=0.02)


def test_sampled_poses_stand_on_safe_ground() -> None:
    site = generate_site(5001)
    truth = compute_truth(site)
    rng = np.random.default_rng(0)
    poses = sample_poses(site, truth, 20, 1.5, rng, aim_fraction=0.5)
    assert len(poses) == 20
    xy = np.array([T[:2, 3] for T in poses])
    assert truth.is_traversable(xy).all()
    assert (xy >= 1.5).all() and (xy <= site.size_x_m - 1.5).all()


@pytest.mark.slow
def test_saved_shards_hold_every_camera_and_target(tmp_path: Path, sim_robot: RobotConfig) -> None:
    summary = save_patch_data(tmp_path, [5000], sim_robot, PatchDataConfig(poses_per_site=2))
    assert summary.images == 6 and summary.sites == 1
    info = load_patch_info(tmp_path)
    assert info["digest"] == summary.digest
    assert info["classes"] == list(CLASSES)
    with np.load(tmp_path / "site-5000.npz") as npz:
        assert npz["images"].shape == (6, 224, 224, 3)
        assert npz["class_fraction"].shape == (6, GRID, GRID, len(CLASSES))
        assert npz["safe"].shape == (6, GRID, GRID)
        assert list(npz["camera"]) == [0, 1, 2, 0, 1, 2]


@pytest.mark.slow
def test_render_samples_is_deterministic(sim_robot: RobotConfig) -> None:
    site, T_world_robot = _rock_ahead()
    a = render_samples(site, sim_robot, [T_world_robot], 30.0)
    b = render_samples(site, sim_robot, [T_world_robot], 30.0)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_reserved_site_seeds_are_refused(tmp_path: Path, sim_robot: RobotConfig) -> None:
    with pytest.raises(ConfigError, match=r"site seeds \[31, 32, 33, 34, 35\] are below 5000"):
        parse_site_range("31-47")
    with pytest.raises(ConfigError, match=r"below 5000"):
        save_patch_data(tmp_path, [4999], sim_robot)
    assert parse_site_range("5000-5002") == [5000, 5001, 5002]
    with pytest.raises(ConfigError, match=r"--sites 'a-b' must look like"):
        parse_site_range("a-b")


def test_patch_info_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(PatchDataError, match=r"info.json: no info.json"):
        load_patch_info(tmp_path)
    (tmp_path / "info.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(PatchDataError, match=r"format_version 99; expected 1"):
        load_patch_info(tmp_path)
