from __future__ import annotations

import dataclasses
import math

import numpy as np

from robot.sim.husky import pose_on_terrain
from robot.sim.oracle import image_traversable, label_edges, map_to_site, view_mask
from robot.sim.render import CameraRig
from robot.sim.site import Log, Rock, Site
from robot.sim.truth import compute_truth
from robot.sim.world import build_world
from topomap.config import MapConfig
from topomap.geometry.camera import project
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import build_map
from topomap.model import EdgeKind, Traversability, combine_image_level
from topomap.robot_config import RobotConfig

GOAL = np.array([8.0, 5.0, 0.0])


def _front(robot: RobotConfig, site: Site) -> bool:
    T = pose_on_terrain(site, 5.0, 5.0, 0.0)  # at (5, 5) facing east, toward GOAL
    return image_traversable(site, compute_truth(site), T, robot.camera("front").model(), GOAL)


def test_open_ground_in_view_is_traversable(sim_robot: RobotConfig) -> None:
    assert _front(sim_robot, Site.flat(12.0, 10.0))


def test_log_across_the_view_is_untraversable(sim_robot: RobotConfig) -> None:
    site = dataclasses.replace(Site.flat(12.0, 10.0), logs=(Log(6.5, 0.0, 6.5, 10.0, 0.2),))
    assert not _front(sim_robot, site)


def test_gap_in_view_is_traversable_but_a_gap_out_of_view_is_not(sim_robot: RobotConfig) -> None:
    in_view = dataclasses.replace(
        Site.flat(12.0, 10.0),
        logs=(Log(6.5, 0.0, 6.5, 4.0, 0.2), Log(6.5, 5.6, 6.5, 10.0, 0.2)),
    )
    assert compute_truth(in_view).is_traversable(np.array([[6.5, 4.8]]))[0]
    assert _front(sim_robot, in_view)
    # A safe detour exists through the gap at y > 9.3, but it leaves the front image.
    out_of_view = dataclasses.replace(Site.flat(12.0, 10.0), logs=(Log(6.5, 0.0, 6.5, 8.5, 0.2),))
    assert compute_truth(out_of_view).is_traversable(np.array([[6.5, 9.5]]))[0]
    assert not _front(sim_robot, out_of_view)


def test_goal_outside_the_image_is_not_traversable_in_it(sim_robot: RobotConfig) -> None:
    site = Site.flat(12.0, 10.0)
    T = pose_on_terrain(site, 5.0, 5.0, math.pi)  # facing west, GOAL behind
    truth = compute_truth(site)
    assert not image_traversable(site, truth, T, sim_robot.camera("front").model(), GOAL)
    assert not view_mask(site, T, sim_robot.camera("front").model())[50, 80]


def test_edge_labels_combine_both_ends(sim_robot: RobotConfig) -> None:
    """Three nodes along y = 5 facing east; a log cuts the second pair apart."""
    site = dataclasses.replace(Site.flat(14.0, 10.0), logs=(Log(8.5, 0.0, 8.5, 10.0, 0.2),))
    truth = compute_truth(site)
    positions = np.array([[5.0, 5.0, 0.0], [7.5, 5.0, 0.0], [10.0, 5.0, 0.0]])
    orientations = quaternion_from_yaw(np.zeros(3))
    cameras = [spec.model() for spec in sim_robot.cameras]
    built = build_map(positions, orientations, np.arange(3, dtype=np.int64), MapConfig(), cameras)
    labels = {
        lab.edge_index: lab for lab in label_edges(site, truth, built, tuple(cameras), site.origin)
    }
    edges = {tuple(int(v) for v in e): k for k, e in enumerate(built.topo.edges)}
    kinds = {k: EdgeKind.from_code(int(c)) for k, c in enumerate(built.topo.edge_kinds)}
    assert all(kinds[k] is not EdgeKind.DRIVEN for k in labels)
    # Consecutive nodes are DRIVEN-linked and not labelled; 0-2 is 5 m apart (> r): no edge.
    assert (0, 2) not in edges
    assert labels == {}
    # As neighbours (not driven), 0-1 is clear and 1-2 is cut by the log.
    built = build_map(
        positions, orientations, np.arange(3, dtype=np.int64), MapConfig(), cameras,
        segments=np.arange(3, dtype=np.int64),
    )  # fmt: skip
    labels = {
        lab.edge_index: lab for lab in label_edges(site, truth, built, tuple(cameras), site.origin)
    }
    edges = {tuple(int(v) for v in e): k for k, e in enumerate(built.topo.edges)}
    assert labels[edges[(0, 1)]].state is Traversability.TRAVERSABLE
    assert labels[edges[(1, 2)]].state is Traversability.UNTRAVERSABLE
    assert labels[edges[(1, 2)]].images >= 1
    # Each image's own verdict is kept: the edge state is Definition 2 over them, and the
    # log blocks the view from node 1 toward node 2 (its front camera sees node 2).
    for lab in labels.values():
        assert len(lab.views) == lab.images
        assert lab.state is combine_image_level(state for _, _, state in lab.views)
    blocked = labels[edges[(1, 2)]].views
    assert (1, "front", Traversability.UNTRAVERSABLE) in blocked


def test_map_positions_reach_the_site_frame_through_wgs84() -> None:
    site = Site.flat(10.0, 10.0)
    frame = LocalFrame(site.origin)
    lat, lon, alt = frame.to_wgs84(np.array([[3.0, 4.0, 1.0]]))
    map_origin = GeoOrigin(float(lat[0]), float(lon[0]), float(alt[0]))
    back = map_to_site(np.array([[1.0, -2.0, 0.0]]), map_origin, site)
    np.testing.assert_allclose(back, [[4.0, 2.0, 1.0]], atol=1e-3)


def _depth(site: Site, robot: RobotConfig, T: np.ndarray) -> np.ndarray:
    with CameraRig(build_world(site, robot)) as rig:
        return rig.depth_at(T)["front"]


def test_depth_hides_nothing_on_open_ground(sim_robot: RobotConfig) -> None:
    site = Site.flat(12.0, 10.0)
    T = pose_on_terrain(site, 5.0, 5.0, 0.0)
    camera = sim_robot.camera("front").model()
    plain = view_mask(site, T, camera)
    occluded = view_mask(site, T, camera, depth_m=_depth(site, sim_robot, T))
    assert occluded.sum() >= 0.99 * plain.sum()
    assert not (occluded & ~plain).any()


def test_ground_behind_a_rock_is_hidden(sim_robot: RobotConfig) -> None:
    site = dataclasses.replace(Site.flat(12.0, 10.0), rocks=(Rock(7.0, 5.0, 0.5),))
    goal = np.array([9.0, 5.0, 0.0])
    truth = compute_truth(site)
    T = pose_on_terrain(site, 5.0, 5.0, 0.0)
    camera = sim_robot.camera("front").model()
    depth = _depth(site, sim_robot, T)
    # Without occlusion the detour around the rock is in view; with it, the goal is hidden.
    assert image_traversable(site, truth, T, camera, goal)
    assert not image_traversable(site, truth, T, camera, goal, depth_m=depth)
    mask = view_mask(site, T, camera, depth_m=depth)
    assert not mask[50, 90]  # (9, 5): behind the rock
    assert mask[50, 60]  # (6, 5): in front of it


def test_the_windowed_search_answers_as_the_whole_grid_does(sim_robot: RobotConfig) -> None:
    from robot.sim.oracle import OracleConfig
    from robot.sim.site import SiteConfig, generate_site
    from robot.sim.truth import has_safe_path

    site = generate_site(11, SiteConfig(size_x_m=50.0, size_y_m=40.0))
    truth = compute_truth(site)
    config = OracleConfig()
    gx, gy = site.grid_xy()
    cameras = [spec.model() for spec in sim_robot.cameras]
    rng = np.random.default_rng(4)
    answers = []
    for x, y, yaw in rng.uniform([0.0, 0.0, -3.0], [50.0, 40.0, 3.0], (60, 3)):
        T = pose_on_terrain(site, x, y, yaw)
        camera = cameras[int(rng.integers(len(cameras)))]
        d, a = rng.uniform(0.5, 5.0), rng.uniform(-math.pi, math.pi)
        goal = np.array([x + d * math.cos(a), y + d * math.sin(a), 0.0])
        goal[2] = float(site.height_at(goal[:2])[0])
        windowed = image_traversable(site, truth, T, camera, goal, config)
        # Definition 1 on the whole grid, as the oracle computed it before it was windowed.
        allowed = view_mask(site, T, camera, config)
        allowed |= np.hypot(gx - x, gy - y) <= config.start_radius_m
        visible = bool(project(goal[None, :], T, camera)[1][0])
        whole = visible and has_safe_path(truth, T[:2, 3], goal[:2], allowed, config.snap_m)
        assert windowed == whole, (x, y, yaw, camera.name, goal)
        answers.append(windowed)
    assert 0 < sum(answers) < len(answers)  # both answers were exercised
