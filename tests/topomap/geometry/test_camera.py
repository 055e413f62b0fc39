from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import ConfigError
from topomap.geometry.camera import CameraModel, Distortion, project, project_camera
from topomap.geometry.frames import invert_transform, make_transform, rotation_from_rpy


def _points(rng: np.random.Generator, n: int, half_fov: float) -> np.ndarray:
    """Points in front of a camera within +-half_fov of its axis, at 0.5..30 m."""
    angle_x = rng.uniform(-half_fov, half_fov, n)
    angle_y = rng.uniform(-half_fov, half_fov, n)
    depth = rng.uniform(0.5, 30.0, n)
    return np.stack([np.tan(angle_x) * depth, np.tan(angle_y) * depth, depth], axis=1)


@pytest.mark.parametrize(
    "coeffs",
    [(0.0, 0.0, 0.0, 0.0), (-0.28, 0.07, 0.001, -0.0005), (-0.3, 0.1, 0.0002, 0.0003, -0.01)],
)
def test_radtan_matches_opencv_project_points(coeffs: tuple[float, ...]) -> None:
    camera = CameraModel("c", 640, 480, 500.0, 505.0, 320.5, 239.5, Distortion.RADTAN, coeffs)
    points = _points(np.random.default_rng(0), 500, np.radians(35))
    ours, _ = project_camera(camera, points)
    theirs, _ = cv2.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, np.array(coeffs)
    )
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-6)


def test_equidistant_matches_opencv_fisheye() -> None:
    coeffs = (0.05, -0.01, 0.002, -0.0003)
    camera = CameraModel("f", 1280, 800, 400.0, 400.0, 640.0, 400.0, Distortion.EQUIDISTANT, coeffs)
    points = _points(np.random.default_rng(1), 500, np.radians(70))
    ours, _ = project_camera(camera, points)
    theirs, _ = cv2.fisheye.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, np.array(coeffs)
    )
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-6)


def test_project_with_pose_matches_opencv_with_extrinsics() -> None:
    T_base_camera = make_transform(rotation_from_rpy(-np.pi / 2, 0.0, -np.pi / 2), [0.3, 0.0, 0.5])
    camera = CameraModel(
        "front",
        640,
        480,
        450.0,
        450.0,
        319.5,
        239.5,
        Distortion.RADTAN,
        (-0.1, 0.01, 0.0, 0.0, 0.0),
        T_base_camera,
    )
    T_world_robot = make_transform(rotation_from_rpy(0.02, -0.05, 1.1), [10.0, -4.0, 2.0])
    rng = np.random.default_rng(2)
    points_world = rng.uniform([-20, -20, -2], [30, 30, 5], (400, 3))
    ours, visible = project(points_world, T_world_robot, camera)
    T_camera_world = invert_transform(T_world_robot @ T_base_camera)
    rvec, _ = cv2.Rodrigues(T_camera_world[:3, :3])
    theirs, _ = cv2.projectPoints(
        points_world.reshape(-1, 1, 3),
        rvec,
        T_camera_world[:3, 3],
        camera.K,
        np.array(camera.coeffs),
    )
    assert visible.sum() > 20
    np.testing.assert_allclose(ours[visible], theirs.reshape(-1, 2)[visible], atol=1e-6)


def test_points_behind_or_outside_are_not_visible() -> None:
    camera = CameraModel("c", 100, 80, 50.0, 50.0, 50.0, 40.0)
    points = np.array([[0, 0, 1.0], [0, 0, -1.0], [10.0, 0, 1.0], [0, 0, 0.0], [0.99, 0.79, 1.0]])
    pixels, visible = project_camera(camera, points)
    assert visible.tolist() == [True, False, False, False, True]
    np.testing.assert_allclose(pixels[0], [50.0, 40.0])


def test_strong_radial_distortion_does_not_fold_far_points_into_the_image() -> None:
    # k1 < 0 makes r(1 + k1 r^2) turn back at r = 1/sqrt(3 |k1|): a point far outside the
    # field of view would otherwise land in the middle of the image.
    camera = CameraModel(
        "c", 640, 480, 300.0, 300.0, 320.0, 240.0, Distortion.RADTAN, (-0.5, 0, 0, 0)
    )
    far = np.array([[3.0, 0.0, 1.0]])  # r = 3 -> distorted r = 3(1 - 4.5) = -10.5 -> folds
    _, visible = project_camera(camera, far)
    assert not visible[0]


@settings(max_examples=100, deadline=None)
@given(
    # Pixels a hair inside the border: at exactly u = 0 round-off may land at -1e-14, outside.
    u=st.floats(1e-6, 639),
    v=st.floats(1e-6, 479),
    depth=st.floats(0.1, 100),
)
def test_pinhole_pixel_round_trip_at_known_depth(u: float, v: float, depth: float) -> None:
    camera = CameraModel("c", 640, 480, 500.0, 480.0, 320.0, 240.0)
    ray = np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
    pixels, visible = project_camera(camera, (ray * depth)[None])
    assert visible[0]
    np.testing.assert_allclose(pixels[0], [u, v], atol=1e-6)


def test_scaled_camera_projects_to_scaled_pixels() -> None:
    camera = CameraModel("c", 4056, 3040, 2413.9, 2413.9, 2033.8, 1516.8)
    small = camera.scaled(640, 480)
    point = np.array([[0.4, -0.2, 3.0]])
    big_px, _ = project_camera(camera, point)
    small_px, _ = project_camera(small, point)
    np.testing.assert_allclose((small_px + 0.5) * 4056 / 640, big_px + 0.5, rtol=2e-3)


def test_bad_coefficient_count_is_named() -> None:
    with pytest.raises(ConfigError, match=r"camera 'c': distortion 'equidistant' takes 4"):
        CameraModel("c", 10, 10, 1.0, 1.0, 5.0, 5.0, Distortion.EQUIDISTANT, (0.1,))
