"""The ROS 2 backend against a peer node over real rclpy, in a domain of the module's own."""

from __future__ import annotations

import array
import dataclasses
import time
from typing import Any

import cv2
import numpy as np
import pytest
from polling import wait_for

from robot.backends.base import INTERVENTION_TOPIC
from robot.backends.ros2 import (
    Ros2Backend,
    Ros2Error,
    Ros2Node,
    command_qos,
    image_msgtype,
    sensor_qos,
)
from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig, Topics


def _stamped(msg: Any, stamp_ns: int) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def _raw_image(pixels: np.ndarray, encoding: str, stamp_ns: int) -> Any:
    from sensor_msgs.msg import Image

    msg = _stamped(Image(), stamp_ns)
    msg.height, msg.width = pixels.shape[:2]
    msg.encoding = encoding
    msg.step = pixels.shape[1] * (pixels.shape[2] if pixels.ndim == 3 else 1)
    msg.data = array.array("B", pixels.tobytes())
    return msg


@pytest.fixture
def mixed_robot(sim_robot: RobotConfig) -> RobotConfig:
    """The simulated Husky with its left and right cameras on raw sensor_msgs/Image topics."""
    left, front, right = sim_robot.cameras
    return dataclasses.replace(
        sim_robot,
        cameras=(
            dataclasses.replace(left, topic="/cam_left/image_raw"),
            front,
            dataclasses.replace(right, topic="/cam_right/image_raw"),
        ),
    )


@pytest.fixture
def peer(ros2_domain: int) -> Any:
    node = Ros2Node("topomap_test_peer")
    yield node
    node.close()


def test_image_type_follows_image_transport_naming() -> None:
    assert image_msgtype("/cam/image/compressed") == "sensor_msgs/msg/CompressedImage"
    assert image_msgtype("/cam/image/compressed/") == "sensor_msgs/msg/CompressedImage"
    assert image_msgtype("/cam/image_raw") == "sensor_msgs/msg/Image"
    assert image_msgtype("/cam/compressedDepth") == "sensor_msgs/msg/Image"


def test_backend_reads_sensors_both_image_kinds_and_interventions_and_sends_commands(
    mixed_robot: RobotConfig, peer: Ros2Node
) -> None:
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CompressedImage, Image, Imu, NavSatFix
    from std_msgs.msg import String

    topics = mixed_robot.topics
    assert topics.gps and topics.imu and topics.odom and topics.cmd
    rng = np.random.default_rng(0)
    left_bgr = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    right_mono = rng.integers(0, 255, (224, 224), dtype=np.uint8)
    front_rgb = np.zeros((224, 224, 3), np.uint8)
    front_rgb[:, :112] = (200, 40, 20)  # a red left half: swapped channels would show
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(front_rgb, cv2.COLOR_RGB2BGR))
    assert ok
    node = peer.node
    commands: list[tuple[float, float]] = []
    node.create_subscription(
        Twist, topics.cmd, lambda m: commands.append((m.linear.x, m.angular.z)), command_qos()
    )
    # Drivers publish reliable (the default) or best effort (sensor data): both must arrive.
    gps = node.create_publisher(NavSatFix, topics.gps, 5)
    imu = node.create_publisher(Imu, topics.imu, sensor_qos())
    odom = node.create_publisher(Odometry, topics.odom, 5)
    front = node.create_publisher(CompressedImage, "/cam_front/image/compressed", sensor_qos())
    left = node.create_publisher(Image, "/cam_left/image_raw", 5)
    right = node.create_publisher(Image, "/cam_right/image_raw", sensor_qos())
    interventions = node.create_publisher(String, INTERVENTION_TOPIC, 10)

    def publish_all(stamp_ns: int) -> None:
        fix = _stamped(NavSatFix(), stamp_ns)
        fix.latitude, fix.longitude, fix.altitude = 45.5, -73.1, 150.0
        gps.publish(fix)
        reading = _stamped(Imu(), stamp_ns)
        reading.orientation.z, reading.orientation.w = 0.6, 0.8
        imu.publish(reading)
        moving = _stamped(Odometry(), stamp_ns)
        moving.twist.twist.linear.x, moving.twist.twist.angular.z = 0.4, -0.2
        odom.publish(moving)
        compressed = _stamped(CompressedImage(), stamp_ns)
        compressed.format, compressed.data = "rgb8; jpeg compressed bgr8", array.array("B", jpeg)
        front.publish(compressed)
        left.publish(_raw_image(left_bgr, "bgr8", stamp_ns))
        right.publish(_raw_image(right_mono, "mono8", stamp_ns))

    with Ros2Backend(mixed_robot) as backend:
        assert backend.domain_id == peer.domain_id

        def everything() -> Any:
            publish_all(1_700_000_000_123_456_789)
            obs = backend.observe(with_images=True)
            is_complete = obs.gps and obs.imu_orientation_xyzw is not None and obs.v_mps
            return obs if is_complete and len(obs.images) == 3 else None

        obs = wait_for(everything, 20.0, "GPS, IMU, odometry and three images over ROS 2")
        assert obs.gps is not None
        assert (obs.gps.lat_deg, obs.gps.lon_deg, obs.gps.alt_m) == (45.5, -73.1, 150.0)
        assert obs.gps.stamp_ns == 1_700_000_000_123_456_789
        np.testing.assert_allclose(obs.imu_orientation_xyzw, [0.0, 0.0, 0.6, 0.8])
        assert (obs.v_mps, obs.omega_radps) == (0.4, -0.2)
        assert obs.image_stamps_ns == dict.fromkeys(
            ("left", "front", "right"), 1_700_000_000_123_456_789
        )
        np.testing.assert_array_equal(obs.images["left"], left_bgr[..., ::-1])
        np.testing.assert_array_equal(obs.images["right"], np.repeat(right_mono[..., None], 3, 2))
        assert np.abs(obs.images["front"].astype(int) - front_rgb).mean() < 3.0
        assert abs(obs.stamp_ns - time.time_ns()) < 5_000_000_000  # the node's clock: ROS time

        def intervened() -> Any:
            interventions.publish(String(data="e-stop"))
            return backend.observe().interventions

        seen = wait_for(intervened, 10.0, "the intervention")
        assert {i.cause for i in seen} == {"e-stop"}

        def commanded() -> list[tuple[float, float]]:
            backend.command(0.3, -0.1)
            return commands

        assert wait_for(commanded, 10.0, "cmd_vel at the peer")[-1] == pytest.approx((0.3, -0.1))
    # Closing sends a stop.
    wait_for(lambda: commands[-1] == (0.0, 0.0), 5.0, "the stop sent on close")
    with pytest.raises(Ros2Error, match="closed"):
        backend.observe()
    backend.close()


def test_backend_names_a_camera_topic_that_carries_the_other_image_type(
    sim_robot: RobotConfig, peer: Ros2Node
) -> None:
    from sensor_msgs.msg import Image

    wrong = peer.node.create_publisher(Image, "/cam_front/image/compressed", sensor_qos())
    pixels = np.zeros((4, 4, 3), np.uint8)
    with Ros2Backend(sim_robot) as backend:

        def observe() -> None:
            wrong.publish(_raw_image(pixels, "rgb8", 1))
            backend.observe()

        with pytest.raises(
            Ros2Error,
            match=r"camera 'front': '/cam_front/image/compressed' carries "
            r"\['sensor_msgs/msg/Image'\], but the backend reads it as "
            r"'sensor_msgs/msg/CompressedImage'",
        ):
            wait_for(observe, 10.0, "the type check")


def test_backend_needs_gps_imu_and_command_topics(sim_robot: RobotConfig) -> None:
    robot = dataclasses.replace(sim_robot, topics=Topics(gps=None, imu="/imu", cmd=None))
    with pytest.raises(ConfigError, match=r"topics gps, cmd are needed by the ROS 2 backend"):
        Ros2Backend(robot)
