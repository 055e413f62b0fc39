"""labeltool.render: the panorama, relative positions and image decoding."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labeltool.render import (
    DIM_FACTOR,
    NODE_B_RGB,
    compose_panorama,
    decode_image,
    relative_position,
)
from topomap.errors import ImageDecodeError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_yaw, transform_from_pose
from topomap.robot_config import camera_extrinsics


def front_camera() -> CameraModel:
    T = camera_extrinsics(np.array([0.3, 0.0, 0.5]), np.array([0.0, 10.0, 0.0]))
    return CameraModel("front", 224, 224, 94.0, 94.0, 111.5, 111.5, T_base_camera=T)


def back_camera() -> CameraModel:
    T = camera_extrinsics(np.array([-0.3, 0.0, 0.5]), np.array([180.0, 10.0, 0.0]))
    return CameraModel("back", 224, 224, 94.0, 94.0, 111.5, 111.5, T_base_camera=T)


def grey(width: int = 224) -> np.ndarray:
    return np.full((width, width, 3), 128, np.uint8)


def test_marker_drawn_where_target_projects_and_unseen_view_dimmed() -> None:
    T = transform_from_pose(np.zeros(3), quaternion_from_yaw(0.0))
    target = np.array([2.5, 0.0, 0.0])
    panorama, seen = compose_panorama(
        [grey(), grey()], [front_camera(), back_camera()], T, target, NODE_B_RGB, "B"
    )
    assert seen == [True, False]
    assert panorama.shape == (224, 448, 3)
    front, back = panorama[:, :224].astype(int), panorama[:, 224:]
    marker = np.abs(front - np.array(NODE_B_RGB)).sum(axis=2) < 30
    ys, xs = np.nonzero(marker)
    assert abs(np.median(xs) - 111.5) < 6  # straight ahead: the image's centre column
    assert ys.max() > 130  # ground line runs down toward the robot
    assert np.all(back == int(128 * DIM_FACTOR))


def test_relative_position_bearing_is_left_positive() -> None:
    rel = relative_position(np.zeros(3), quaternion_from_yaw(math.pi / 2), np.array([-2.0, 0, 0]))
    assert rel.distance_m == pytest.approx(2.0)
    assert rel.bearing_rad == pytest.approx(math.pi / 2)
    assert rel.describe() == "2.0 m, 90° left"


def test_decode_reduces_large_jpeg_to_width() -> None:
    image = np.zeros((3040, 4056, 3), np.uint8)
    image[:, :2028] = (0, 0, 255)  # BGR red left half
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    rgb = decode_image(bytes(data), 320)
    assert rgb.shape == (240, 320, 3)
    assert rgb[120, 40, 0] > 200 and rgb[120, 300, 0] < 40


def test_decode_rejects_garbage_naming_the_bytes() -> None:
    with pytest.raises(ImageDecodeError, match="cannot decode 4 image bytes"):
        decode_image(b"nope", 320)
