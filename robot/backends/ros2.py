"""ROS 2 backend: the same :class:`~robot.backends.base.RobotBackend` over rclpy, in process.

ROS 2 distributions ship rclpy for the Python they were built with; where that is the Python
the explorer runs in, no bridge is needed. rclpy and the message packages are imported when
the backend is created, so this module imports anywhere. An executor spins the node on a
background thread; callbacks keep the latest message of each topic under a lock.
"""

from __future__ import annotations

import logging
import threading
from types import TracebackType
from typing import Any, Self

import cv2
import numpy as np

from robot.backends.base import GpsReading, ImageArray, Intervention, Observation
from robot.backends.ros1 import INTERVENTION_TOPIC, BridgeError, bridge_config
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)


def _ns(stamp: Any) -> int:  # rclpy messages are untyped: Any at this edge only
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Ros2Backend:
    """A robot running ROS 2, through rclpy."""

    def __init__(self, robot: RobotConfig, *, intervention_topic: str = INTERVENTION_TOPIC) -> None:
        """Create the node and its subscriptions, and start spinning.

        Raises:
            ConfigError: a topic the backend needs is missing from the robot config.
            ModuleNotFoundError: rclpy or the message packages are not installed.
        """
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import (
            CompressedImage,
            Imu,
            NavSatFix,
        )
        from std_msgs.msg import String

        config = bridge_config(robot, intervention_topic)
        topics: dict[str, str] = config["topics"]  # type: ignore[assignment]
        self.robot = robot
        self._rclpy = rclpy
        self._twist = Twist
        self._owns_context = not rclpy.ok()
        if self._owns_context:
            rclpy.init()
        self._node = rclpy.create_node("topomap_explorer")
        self._lock = threading.Lock()
        self._gps: GpsReading | None = None
        self._imu: tuple[int, list[float]] | None = None
        self._v = 0.0
        self._omega = 0.0
        self._images: dict[str, tuple[int, bytes]] = {}
        self._interventions: list[Intervention] = []
        node = self._node
        node.create_subscription(NavSatFix, topics["gps"], self._on_gps, 5)
        node.create_subscription(Imu, topics["imu"], self._on_imu, 5)
        if topics.get("odom"):
            node.create_subscription(Odometry, topics["odom"], self._on_odom, 5)
        for camera in robot.cameras:
            node.create_subscription(
                CompressedImage, camera.topic, lambda m, n=camera.name: self._on_image(m, n), 2
            )
        node.create_subscription(String, intervention_topic, self._on_intervention, 10)
        self._cmd = node.create_publisher(Twist, topics["cmd"], 1)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(node)
        self._spinner = threading.Thread(target=self._executor.spin, daemon=True)
        self._spinner.start()
        self._is_open = True
        logger.info("ROS 2 backend up: node %s", node.get_name())

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        return self.robot.camera_names

    def _on_gps(self, msg: Any) -> None:
        with self._lock:
            self._gps = GpsReading(_ns(msg.header.stamp), msg.latitude, msg.longitude, msg.altitude)

    def _on_imu(self, msg: Any) -> None:
        q = msg.orientation
        with self._lock:
            self._imu = (_ns(msg.header.stamp), [q.x, q.y, q.z, q.w])

    def _on_odom(self, msg: Any) -> None:
        with self._lock:
            self._v = float(msg.twist.twist.linear.x)
            self._omega = float(msg.twist.twist.angular.z)

    def _on_image(self, msg: Any, name: str) -> None:
        with self._lock:
            self._images[name] = (_ns(msg.header.stamp), bytes(msg.data))

    def _on_intervention(self, msg: Any) -> None:
        now = self._node.get_clock().now().nanoseconds
        with self._lock:
            self._interventions.append(Intervention(int(now), str(msg.data)))

    def observe(self, with_images: bool = False) -> Observation:
        """The latest messages; decoded images only when ``with_images``."""
        if not self._is_open:
            raise BridgeError("the ROS 2 backend is closed")
        now = int(self._node.get_clock().now().nanoseconds)
        with self._lock:
            gps, imu, images = self._gps, self._imu, dict(self._images)
            pending, self._interventions = tuple(self._interventions), []
            v, omega = self._v, self._omega
        decoded: dict[str, ImageArray] = {}
        if with_images:
            for name, (_, data) in images.items():
                bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                if bgr is None:
                    raise BridgeError(f"camera {name!r}: cannot decode a {len(data)}-byte image")
                decoded[name] = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        return Observation(
            stamp_ns=now,
            gps=gps,
            imu_orientation_xyzw=np.array(imu[1]) if imu is not None else None,
            imu_stamp_ns=imu[0] if imu is not None else -1,
            v_mps=v,
            omega_radps=omega,
            image_stamps_ns={n: images[n][0] if n in images else -1 for n in self.camera_names},
            images=decoded,
            interventions=pending,
        )

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Publish one velocity command."""
        twist = self._twist()
        twist.linear.x = float(v_mps)
        twist.angular.z = float(omega_radps)
        self._cmd.publish(twist)

    def close(self) -> None:
        """Send a stop, stop spinning and destroy the node; safe to call twice."""
        if not self._is_open:
            return
        self._is_open = False
        try:
            self.command(0.0, 0.0)
        finally:
            self._executor.shutdown()
            self._node.destroy_node()
            if self._owns_context:
                self._rclpy.shutdown()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
