"""The simulator as a ROS 2 robot: its sensors published over rclpy, its cmd_vel obeyed.

The ROS 2 twin of :func:`robot.backends.ros1.serve_sim_over_ros1`, in process (rclpy is a
wheel in this Python). Each control period, in real time, :func:`serve_sim_over_ros2` publishes
on the robot config's topics what the sensors read, stamped with the node's clock: the cameras
(sensor_msgs/CompressedImage JPEG on ``.../compressed`` topics, sensor_msgs/Image ``rgb8``
on others), the GPS fix (sensor_msgs/NavSatFix), the IMU orientation (sensor_msgs/Imu), the
odometry (nav_msgs/Odometry, pose dead-reckoned from the measured velocities) and, once a
second, each camera's sensor_msgs/CameraInfo, all best effort as sensor drivers publish them.
The simulated supervisor's interventions go out on the intervention topic (std_msgs/String,
the cause), as a human operator's would. ``/tf_static`` (camera and antenna mounts,
tf2_msgs/TFMessage, transient local) is published where tf2_msgs imports: the ``ros2`` extra's
wheels have no tf2_msgs, so there it is skipped with a warning. Then the simulator drives one
period with the latest ``cmd_vel`` (reliable, as robot controllers subscribe), or stands still
when none arrived within ``command_timeout_s``.
"""

from __future__ import annotations

import array
import importlib
import logging
import math
import threading
import time
from typing import Any

import numpy as np

from robot.backends.base import INTERVENTION_TOPIC, Observation
from robot.backends.recording import static_transforms
from robot.backends.ros2 import (
    RobotTopics,
    Ros2Node,
    command_qos,
    event_qos,
    image_msgtype,
    required_topics,
    ros_class,
    sensor_qos,
)
from robot.backends.sim import SimBackend
from topomap.codec import encode_jpeg
from topomap.errors import ConfigError
from topomap.geometry.camera import Distortion
from topomap.geometry.frames import quaternion_from_rotation, quaternion_from_yaw
from topomap.ingest.messages import COMPRESSED_IMAGE
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

JPEG_FORMAT = "rgb8; jpeg compressed bgr8"
"""CompressedImage ``format`` of the JPEGs: image_transport's for a colour camera."""
DISTORTION_MODELS = {
    Distortion.NONE: "plumb_bob",
    Distortion.RADTAN: "plumb_bob",
    Distortion.EQUIDISTANT: "equidistant",
}
"""CameraInfo ``distortion_model`` of each lens model."""


def _time(stamp_ns: int) -> Any:
    from rclpy.time import Time

    return Time(nanoseconds=stamp_ns).to_msg()


def transform_messages(robot: RobotConfig, stamp_ns: int) -> list[Any]:
    """geometry_msgs/TransformStamped of each camera's optical frame and the GPS antenna."""
    from geometry_msgs.msg import TransformStamped

    out = []
    for static in static_transforms(robot):
        msg = TransformStamped()
        msg.header.stamp = _time(stamp_ns)
        msg.header.frame_id = static.parent
        msg.child_frame_id = static.child
        t = static.T_parent_child
        msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
            float(v) for v in t[:3, 3]
        )
        q = quaternion_from_rotation(t[:3, :3])
        rotation = msg.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in q)
        out.append(msg)
    return out


def camera_info_message(robot: RobotConfig, camera: str, stamp_ns: int) -> Any:
    """sensor_msgs/CameraInfo of ``camera``'s intrinsics, in its optical frame."""
    from sensor_msgs.msg import CameraInfo

    model = next(spec for spec in robot.cameras if spec.name == camera).model()
    msg = CameraInfo()
    msg.header.stamp = _time(stamp_ns)
    msg.header.frame_id = f"{camera}_optical"
    msg.width, msg.height = model.width, model.height
    msg.distortion_model = DISTORTION_MODELS[model.distortion]
    msg.d = [float(c) for c in model.coeffs] or [0.0] * 5
    msg.k = model.K.reshape(-1).astype(np.float64)
    msg.r = np.eye(3).reshape(-1)
    p = np.zeros((3, 4))
    p[:, :3] = model.K
    msg.p = p.reshape(-1)
    return msg


class SimRos2Node:
    """The simulated Husky's ROS 2 side: publishes its sensors, hears its velocity commands."""

    def __init__(
        self,
        robot: RobotConfig,
        *,
        domain_id: int | None = None,
        intervention_topic: str = INTERVENTION_TOPIC,
        jpeg_quality: int = 90,
        node_name: str = "topomap_sim",
    ) -> None:
        """Create the node, its publishers and the ``cmd_vel`` subscription.

        Raises:
            ConfigError: a topic is missing from the robot config, or ``jpeg_quality`` is
                outside 1..100.
            Ros2Error: rclpy or the message packages are not installed.
        """
        if not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality={jpeg_quality!r} must be within 1..100")
        topics = required_topics(robot, "the ROS 2 simulator bridge")
        self.robot = robot
        self.jpeg_quality = jpeg_quality
        self._ros = Ros2Node(node_name, domain_id=domain_id)
        self._lock = threading.Lock()
        self._cmd = (0.0, 0.0, -1)
        """The latest cmd_vel: (v m/s, omega rad/s, node time it arrived, ns; -1: none yet)."""
        self._odom_xy_yaw = (0.0, 0.0, 0.0)
        self._last_odom_ns = -1
        self._last_info_ns: int | None = None
        try:
            self._make_endpoints(topics, intervention_topic)
        except BaseException:
            self._ros.close()
            raise

    def _make_endpoints(self, topics: RobotTopics, intervention_topic: str) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, Imu, NavSatFix
        from std_msgs.msg import String

        node, sensors = self._ros.node, sensor_qos()
        self._gps = node.create_publisher(NavSatFix, topics.gps, sensors)
        self._imu = node.create_publisher(Imu, topics.imu, sensors)
        self._odom = node.create_publisher(Odometry, topics.odom, sensors) if topics.odom else None
        self._cameras = {
            spec.name: (
                image_msgtype(spec.topic),
                node.create_publisher(ros_class(image_msgtype(spec.topic)), spec.topic, sensors),
            )
            for spec in self.robot.cameras
        }
        self._infos = {
            spec.name: node.create_publisher(CameraInfo, spec.info_topic, sensors)
            for spec in self.robot.cameras
            if spec.info_topic is not None
        }
        self._interventions = node.create_publisher(String, intervention_topic, event_qos())
        node.create_subscription(Twist, topics.cmd, self._on_cmd, command_qos())
        self._publish_tf_static()

    def _publish_tf_static(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        try:
            tf2_msgs = importlib.import_module("tf2_msgs.msg")
        except ImportError:
            logger.warning(
                "tf2_msgs does not import in this Python: /tf_static is not published (the "
                "camera and antenna mounts are in the robot config)"
            )
            return
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._tf_static = self._ros.node.create_publisher(tf2_msgs.TFMessage, "/tf_static", latched)
        self._tf_static.publish(
            tf2_msgs.TFMessage(transforms=transform_messages(self.robot, self._ros.now_ns()))
        )

    def now_ns(self) -> int:
        """The node's clock now."""
        return self._ros.now_ns()

    def _on_cmd(self, msg: Any) -> None:
        now = self._ros.now_ns()
        with self._lock:
            self._cmd = (float(msg.linear.x), float(msg.angular.z), now)

    def latest_command(self, timeout_s: float) -> tuple[float, float]:
        """(v m/s, omega rad/s) of the latest ``cmd_vel``; zeros if none within ``timeout_s``."""
        with self._lock:
            v, omega, stamp = self._cmd
        is_fresh = stamp >= 0 and (self._ros.now_ns() - stamp) * 1e-9 < timeout_s
        return (v, omega) if is_fresh else (0.0, 0.0)

    def publish(self, obs: Observation, stamp_ns: int) -> None:
        """Publish one observation's readings, images and interventions at ``stamp_ns``."""
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, NavSatFix
        from std_msgs.msg import String

        stamp = _time(stamp_ns)
        if obs.gps is not None:
            fix = NavSatFix()
            fix.header.stamp, fix.header.frame_id = stamp, "gps"
            fix.latitude, fix.longitude = obs.gps.lat_deg, obs.gps.lon_deg
            fix.altitude = obs.gps.alt_m
            fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN
            self._gps.publish(fix)
        if obs.imu_orientation_xyzw is not None:
            imu = Imu()
            imu.header.stamp, imu.header.frame_id = stamp, self.robot.base_frame
            q = imu.orientation
            q.x, q.y, q.z, q.w = (float(v) for v in obs.imu_orientation_xyzw)
            imu.angular_velocity_covariance[0] = -1.0  # not measured (sensor_msgs/Imu)
            imu.linear_acceleration_covariance[0] = -1.0
            self._imu.publish(imu)
        if self._odom is not None:
            odom = Odometry()
            odom.header.stamp, odom.header.frame_id = stamp, "odom"
            odom.child_frame_id = self.robot.base_frame
            x, y, yaw = self._dead_reckon(obs, stamp_ns)
            odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
            pose_q = odom.pose.pose.orientation
            pose_q.x, pose_q.y, pose_q.z, pose_q.w = (float(v) for v in quaternion_from_yaw(yaw))
            odom.twist.twist.linear.x = float(obs.v_mps)
            odom.twist.twist.angular.z = float(obs.omega_radps)
            self._odom.publish(odom)
        for name, image in obs.images.items():
            msgtype, publisher = self._cameras[name]
            msg = ros_class(msgtype)()
            msg.header.stamp, msg.header.frame_id = stamp, f"{name}_optical"
            if msgtype == COMPRESSED_IMAGE:
                msg.format = JPEG_FORMAT
                msg.data = array.array("B", encode_jpeg(image, self.jpeg_quality))
            else:
                msg.height, msg.width = int(image.shape[0]), int(image.shape[1])
                msg.encoding, msg.step = "rgb8", 3 * int(image.shape[1])
                msg.data = array.array("B", np.ascontiguousarray(image).tobytes())
            publisher.publish(msg)
        if self._last_info_ns is None or stamp_ns - self._last_info_ns >= 1_000_000_000:
            self._last_info_ns = stamp_ns
            for name, info in self._infos.items():
                info.publish(camera_info_message(self.robot, name, stamp_ns))
        for intervention in obs.interventions:
            self._interventions.publish(String(data=intervention.cause))

    def _dead_reckon(self, obs: Observation, stamp_ns: int) -> tuple[float, float, float]:
        x, y, yaw = self._odom_xy_yaw
        if self._last_odom_ns >= 0:
            dt_s = (stamp_ns - self._last_odom_ns) * 1e-9
            x += obs.v_mps * dt_s * math.cos(yaw)
            y += obs.v_mps * dt_s * math.sin(yaw)
            yaw += obs.omega_radps * dt_s
        self._last_odom_ns = stamp_ns
        self._odom_xy_yaw = (x, y, yaw)
        return x, y, yaw

    def close(self) -> None:
        """Destroy the node; safe to call twice."""
        self._ros.close()


def serve_sim_over_ros2(
    backend: SimBackend,
    duration_s: float,
    *,
    domain_id: int | None = None,
    intervention_topic: str = INTERVENTION_TOPIC,
    jpeg_quality: int = 90,
    command_timeout_s: float = 0.5,
    stop: threading.Event | None = None,
) -> int:
    """Run the simulator as a ROS 2 robot in real time for ``duration_s``; returns the ticks.

    Each control period it publishes the sensors (see the module docstring), then drives one
    period with the latest ``cmd_vel`` (zero when none arrived within ``command_timeout_s``).
    A tick that takes longer than the period is not made up: the simulator then runs slower
    than real time.

    Args:
        backend: The simulator.
        duration_s: Wall time to serve.
        domain_id: The ROS domain; None: ``ROS_DOMAIN_ID``, else 0.
        intervention_topic: Where the supervisor's interventions go.
        jpeg_quality: JPEG quality of compressed camera topics.
        command_timeout_s: A command older than this stops the robot.
        stop: Set it to stop early.
    """
    robot = backend.robot
    period_s = 1.0 / robot.control_hz
    node = SimRos2Node(
        robot, domain_id=domain_id, intervention_topic=intervention_topic,
        jpeg_quality=jpeg_quality,
    )  # fmt: skip
    ticks = 0
    started = time.monotonic()
    try:
        while time.monotonic() - started < duration_s and not (stop and stop.is_set()):
            tick = time.monotonic()
            node.publish(backend.observe(with_images=True), node.now_ns())
            backend.command(*node.latest_command(command_timeout_s))
            ticks += 1
            time.sleep(max(0.0, period_s - (time.monotonic() - tick)))
    finally:
        node.close()
    logger.info("served the simulator over ROS 2 for %d ticks", ticks)
    return ticks
