"""ROS 2 backend: the :class:`~robot.backends.base.RobotBackend` over rclpy, in process.

rclpy, Fast DDS and the message packages install as wheels into the project's Python (the
``ros2`` extra), so unlike ROS 1 no bridge process is needed. They are imported when a node is
created, so this module imports anywhere. A :class:`Ros2Node` has an rclpy context of its own
(its own domain, no signal handlers) and is spun by an executor on a background thread; the
backend's callbacks keep the latest message of each topic under a lock.

Topics and QoS, as robot drivers publish them:

* GPS (sensor_msgs/NavSatFix), IMU (sensor_msgs/Imu), odometry (nav_msgs/Odometry) and the
  cameras are read best effort, keep last 5 (rclpy's sensor-data profile), which matches
  best-effort and reliable publishers alike. A camera topic that ends in ``/compressed``
  carries sensor_msgs/CompressedImage (image_transport's naming), any other sensor_msgs/Image.
* Velocity commands go out as geometry_msgs/Twist, reliable, keep last 1.
* Interventions arrive as std_msgs/String (the operator's cause, as for ROS 1) on
  :data:`INTERVENTION_TOPIC`, reliable, keep last 10.

rcl reads ``ROS_DOMAIN_ID`` (unless a domain id is given here), ``ROS_AUTOMATIC_DISCOVERY_RANGE``
(``LOCALHOST`` keeps discovery on this machine; the default also multicasts on the network)
and ``RMW_IMPLEMENTATION`` (Fast DDS, ``rmw_fastrtps_cpp``, unless set).
"""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections.abc import Collection
from types import TracebackType
from typing import TYPE_CHECKING, Any, NamedTuple, Self

import cv2
import numpy as np

from robot.backends.base import (
    INTERVENTION_TOPIC,
    GpsReading,
    ImageArray,
    Intervention,
    Observation,
)
from topomap.errors import ConfigError, ImageDecodeError, TopomapError
from topomap.ingest.images import decode_image_message
from topomap.ingest.messages import COMPRESSED_IMAGE, IMAGE
from topomap.robot_config import RobotConfig

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

logger = logging.getLogger(__name__)

MODULES = (
    "rclpy",
    "std_msgs.msg",
    "sensor_msgs.msg",
    "nav_msgs.msg",
    "geometry_msgs.msg",
)
"""What the backend and the simulator bridge import (the ``ros2`` extra installs them)."""
COMPRESSED_SUFFIX = "/compressed"
_TYPE_CHECK_EVERY_S = 1.0


class Ros2Error(TopomapError):
    """rclpy is missing, or what arrived over ROS 2 cannot be used; the message says which."""


def require_rclpy() -> None:
    """Import rclpy and the message packages, or say how to install them.

    Raises:
        Ros2Error: one of :data:`MODULES` does not import.
    """
    for name in MODULES:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise Ros2Error(
                f"{name} does not import ({err}); install the ros2 extra "
                "(scripts/setup-env, or pip install -c constraints.txt -e '.[ros2]')"
            ) from err


def sensor_qos() -> QoSProfile:
    """Best effort, keep last 5, volatile: what sensor drivers publish with."""
    from rclpy.qos import qos_profile_sensor_data

    return qos_profile_sensor_data


def command_qos() -> QoSProfile:
    """Reliable, keep last 1: velocity commands (only the latest one matters)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)


def event_qos() -> QoSProfile:
    """Reliable, keep last 10: interventions, none of which may be lost."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def image_msgtype(topic: str) -> str:
    """The image type a camera topic carries: CompressedImage for ``.../compressed``, else Image."""
    return COMPRESSED_IMAGE if topic.rstrip("/").endswith(COMPRESSED_SUFFIX) else IMAGE


def ros_class(msgtype: str) -> Any:  # rclpy message classes are untyped: Any at this edge only
    """The rclpy message class of ``'pkg/msg/Name'``."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RobotTopics(NamedTuple):
    """The non-camera topics a ROS 2 robot needs (odometry is optional)."""

    gps: str
    imu: str
    cmd: str
    odom: str | None


def required_topics(robot: RobotConfig, user: str) -> RobotTopics:
    """``robot``'s GPS, IMU, command and odometry topics.

    Args:
        robot: The robot config.
        user: Who needs them, for the error message.

    Raises:
        ConfigError: the GPS, IMU or command topic is missing from the robot config.
    """
    topics = robot.topics
    if topics.gps is None or topics.imu is None or topics.cmd is None:
        missing = [n for n in ("gps", "imu", "cmd") if getattr(topics, n) is None]
        raise ConfigError(
            f"{robot.source or robot.name}: topics {', '.join(missing)} are needed by {user}"
        )
    return RobotTopics(topics.gps, topics.imu, topics.cmd, topics.odom)


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Ros2Node:
    """An rclpy node in a context of its own, spun by an executor on a background thread."""

    def __init__(self, name: str, *, domain_id: int | None = None) -> None:
        """Initialise the context, create the node and start spinning.

        Args:
            name: The node's name.
            domain_id: The ROS domain; None: ``ROS_DOMAIN_ID``, else 0.

        Raises:
            Ros2Error: rclpy or the message packages do not import.
        """
        require_rclpy()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        try:
            self.node: Node = rclpy.create_node(name, context=self.context)
            self._executor = SingleThreadedExecutor(context=self.context)
            self._executor.add_node(self.node)
        except BaseException:
            self.context.try_shutdown()
            raise
        self._spinner = threading.Thread(
            target=self._executor.spin, name=f"rclpy-{name}", daemon=True
        )
        self._spinner.start()
        self._is_open = True
        logger.info("ROS 2 node %s up in domain %d", name, self.domain_id)

    @property
    def domain_id(self) -> int:
        """The ROS domain the node is in."""
        return int(self.context.get_domain_id())

    def now_ns(self) -> int:
        """The node's clock (ROS time) now."""
        return int(self.node.get_clock().now().nanoseconds)

    def close(self) -> None:
        """Stop spinning, destroy the node and shut the context down; safe to call twice."""
        if not self._is_open:
            return
        self._is_open = False
        try:
            self._executor.shutdown()
            self._spinner.join(timeout=5.0)
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()


class Ros2Backend:
    """A robot running ROS 2, through rclpy (see the module docstring for topics and QoS)."""

    def __init__(
        self,
        robot: RobotConfig,
        *,
        domain_id: int | None = None,
        intervention_topic: str = INTERVENTION_TOPIC,
        node_name: str = "topomap_explorer",
    ) -> None:
        """Create the node, its subscriptions and the command publisher.

        Args:
            robot: Topics and cameras.
            domain_id: The ROS domain; None: ``ROS_DOMAIN_ID``, else 0.
            intervention_topic: Where an operator reports an intervention (std_msgs/String).
            node_name: The node's name.

        Raises:
            ConfigError: a topic the backend needs is missing from the robot config.
            Ros2Error: rclpy or the message packages are not installed.
        """
        topics = required_topics(robot, "the ROS 2 backend")
        self.robot = robot
        self._ros = Ros2Node(node_name, domain_id=domain_id)
        self._lock = threading.Lock()
        self._gps: GpsReading | None = None
        self._imu: tuple[int, list[float]] | None = None
        self._v = 0.0
        self._omega = 0.0
        self._images: dict[str, tuple[int, str, Any]] = {}
        """Camera -> (header stamp ns, message type, the latest message), decoded on demand."""
        self._interventions: list[Intervention] = []
        self._image_types = {c.name: (c.topic, image_msgtype(c.topic)) for c in robot.cameras}
        self._next_type_check = time.monotonic() + _TYPE_CHECK_EVERY_S
        self._twist: Any = None
        self._cmd: Any = None
        self._is_open = True
        try:
            self._cmd = self._subscribe(topics, intervention_topic)
        except BaseException:
            self.close()
            raise
        logger.info(
            "ROS 2 backend: %d cameras, GPS %s, IMU %s, odometry %s, commands on %s",
            len(robot.cameras), topics.gps, topics.imu, topics.odom, topics.cmd,
        )  # fmt: skip

    def _subscribe(self, topics: RobotTopics, intervention_topic: str) -> Any:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, NavSatFix
        from std_msgs.msg import String

        node, sensors = self._ros.node, sensor_qos()
        node.create_subscription(NavSatFix, topics.gps, self._on_gps, sensors)
        node.create_subscription(Imu, topics.imu, self._on_imu, sensors)
        if topics.odom:
            node.create_subscription(Odometry, topics.odom, self._on_odom, sensors)
        for name, (topic, msgtype) in self._image_types.items():
            node.create_subscription(
                ros_class(msgtype),
                topic,
                lambda m, n=name, t=msgtype: self._on_image(m, n, t),
                sensors,
            )
        node.create_subscription(String, intervention_topic, self._on_intervention, event_qos())
        self._twist = Twist
        return node.create_publisher(Twist, topics.cmd, command_qos())

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        return self.robot.camera_names

    @property
    def domain_id(self) -> int:
        """The ROS domain the backend's node is in."""
        return self._ros.domain_id

    def _on_gps(self, msg: Any) -> None:
        reading = GpsReading(stamp_ns(msg.header.stamp), msg.latitude, msg.longitude, msg.altitude)
        with self._lock:
            self._gps = reading

    def _on_imu(self, msg: Any) -> None:
        q = msg.orientation
        with self._lock:
            self._imu = (stamp_ns(msg.header.stamp), [q.x, q.y, q.z, q.w])

    def _on_odom(self, msg: Any) -> None:
        with self._lock:
            self._v = float(msg.twist.twist.linear.x)
            self._omega = float(msg.twist.twist.angular.z)

    def _on_image(self, msg: Any, name: str, msgtype: str) -> None:
        with self._lock:
            self._images[name] = (stamp_ns(msg.header.stamp), msgtype, msg)

    def _on_intervention(self, msg: Any) -> None:
        now = self._ros.now_ns()
        with self._lock:
            self._interventions.append(Intervention(now, str(msg.data)))

    def observe(self, with_images: bool = False) -> Observation:
        """The latest messages; decoded images only when ``with_images``.

        Raises:
            Ros2Error: the backend is closed, an image does not decode, or a camera topic is
                published with another image type than its name says.
        """
        if not self._is_open:
            raise Ros2Error("the ROS 2 backend is closed")
        now = self._ros.now_ns()
        with self._lock:
            gps, imu, images = self._gps, self._imu, dict(self._images)
            pending, self._interventions = tuple(self._interventions), []
            v, omega = self._v, self._omega
        if len(images) < len(self._image_types):
            self._check_image_types(images.keys())
        decoded: dict[str, ImageArray] = {}
        if with_images:
            for name, (_, msgtype, message) in images.items():
                decoded[name] = self._decode(name, msgtype, message)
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

    def _decode(self, name: str, msgtype: str, message: Any) -> ImageArray:
        topic = self._image_types[name][0]
        try:
            pixels = decode_image_message(msgtype, message)
        except ImageDecodeError as err:
            raise Ros2Error(f"camera {name!r} on {topic!r}: {err}") from err
        if pixels.dtype != np.uint8:
            raise Ros2Error(
                f"camera {name!r} on {topic!r}: {pixels.dtype} pixels; the explorer needs an "
                "8-bit colour or mono camera, not a depth image"
            )
        rgb = cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGB) if pixels.ndim == 2 else pixels
        return np.asarray(rgb, dtype=np.uint8)

    def _check_image_types(self, arrived: Collection[str]) -> None:
        """Fail clearly when a silent camera's topic exists with another image type."""
        if time.monotonic() < self._next_type_check:
            return
        self._next_type_check = time.monotonic() + _TYPE_CHECK_EVERY_S
        for name, (topic, msgtype) in self._image_types.items():
            if name in arrived:
                continue
            infos = self._ros.node.get_publishers_info_by_topic(topic)
            types = {info.topic_type for info in infos}
            if not types or msgtype in types:
                continue
            raise Ros2Error(
                f"camera {name!r}: {topic!r} carries {sorted(types)}, but the backend reads it "
                f"as {msgtype!r} (a topic ending in {COMPRESSED_SUFFIX!r} is read as "
                f"{COMPRESSED_IMAGE!r}, any other as {IMAGE!r}); point the robot config's "
                "camera at a topic of the other kind"
            )

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Publish one velocity command.

        Raises:
            Ros2Error: the backend is closed.
        """
        if not self._is_open:
            raise Ros2Error("the ROS 2 backend is closed")
        twist = self._twist()
        twist.linear.x = float(v_mps)
        twist.angular.z = float(omega_radps)
        self._cmd.publish(twist)

    def close(self) -> None:
        """Send a stop, stop spinning and destroy the node; safe to call twice."""
        if not self._is_open:
            return
        try:
            if self._cmd is not None:
                self.command(0.0, 0.0)
        finally:
            self._is_open = False
            self._ros.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
