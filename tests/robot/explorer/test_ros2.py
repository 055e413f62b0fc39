"""The ROS 2 backend, where rclpy exists (it is skipped here, saying why)."""

from __future__ import annotations

import importlib.util
import time

import pytest

from topomap.robot_config import RobotConfig

HAS_RCLPY = importlib.util.find_spec("rclpy") is not None
pytestmark = pytest.mark.skipif(
    not HAS_RCLPY,
    reason="rclpy is not importable in this Python (no ROS 2 distribution installed); "
    "the ROS 2 backend is tested where one is",
)


def test_round_trip_over_ros2(sim_robot: RobotConfig) -> None:
    import rclpy
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import Imu, NavSatFix

    from robot.backends.ros2 import Ros2Backend

    with Ros2Backend(sim_robot) as backend:
        peer = rclpy.create_node("topomap_test_peer")
        got: list[float] = []
        peer.create_subscription(Twist, sim_robot.topics.cmd, lambda m: got.append(m.linear.x), 1)
        gps = peer.create_publisher(NavSatFix, sim_robot.topics.gps, 5)
        imu = peer.create_publisher(Imu, sim_robot.topics.imu, 5)
        deadline = time.monotonic() + 20.0
        obs = backend.observe()
        while obs.gps is None or obs.imu_orientation_xyzw is None:
            assert time.monotonic() < deadline, "no GPS/IMU over ROS 2"
            fix = NavSatFix()
            fix.latitude, fix.longitude, fix.altitude = 45.5, -73.1, 150.0
            gps.publish(fix)
            message = Imu()
            message.orientation.w = 1.0
            imu.publish(message)
            rclpy.spin_once(peer, timeout_sec=0.1)
            obs = backend.observe()
        assert obs.gps.lat_deg == pytest.approx(45.5)
        while not got:
            assert time.monotonic() < deadline, "cmd_vel did not arrive over ROS 2"
            backend.command(0.3, 0.0)
            rclpy.spin_once(peer, timeout_sec=0.1)
        assert got[-1] == pytest.approx(0.3)
        peer.destroy_node()
