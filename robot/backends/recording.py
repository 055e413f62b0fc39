"""A backend wrapper that records what the explorer receives and sends as one MCAP file.

:class:`RecordingBackend` implements :class:`~robot.backends.base.RobotBackend` over another
backend (the simulator, a ROS robot) and writes, on the robot config's topics, every fix
(sensor_msgs/NavSatFix), IMU orientation (sensor_msgs/Imu), odometry (nav_msgs/Odometry),
camera image (sensor_msgs/CompressedImage, JPEG) the explorer is handed and every command
(geometry_msgs/Twist) it sends, as ROS 2 CDR messages. ``/tf_static`` (camera and antenna
mounts) goes out once and CameraInfo once a second, so ``topomap ingest RUN.mcap --robot ...``
reads the run like any robot recording.

The messages are built by :class:`~topomap.ingest.writer.RecordingWriter` and written through
its bare ``.mcap`` sink, :class:`~topomap.ingest.mcap_file.McapFileSink`: the chunk in progress
is flushed to disk every ``flush_every_s`` of backend time, so a process killed mid-run leaves a
file whose complete chunks a streaming reader reads; ``topomap repair-mcap``
(:func:`topomap.ingest.repair.recover_recording`) turns such a file into a complete one (index
and summary) that ``topomap ingest`` accepts.

What the :class:`~robot.backends.base.Observation` does not carry is not invented: the IMU's
angular velocity and acceleration are written as zeros and gravity (the writer's defaults), the
fix's covariance as unknown, and the odometry pose is dead-reckoned from the measured velocities
(the twist is the measured one).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from robot.backends.base import FloatArray, GpsReading, Observation, RobotBackend
from topomap.codec import encode_jpeg
from topomap.errors import ConfigError
from topomap.geometry.frames import make_transform, quaternion_from_yaw
from topomap.ingest.mcap_file import McapFileSink
from topomap.ingest.messages import StaticTransform
from topomap.ingest.writer import RecordingWriter
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RobotState:
    """The latest readings the wrapper passed on, and the latest command (for a live view)."""

    stamp_ns: int
    gps: GpsReading | None
    imu_orientation_xyzw: FloatArray | None
    """(4,) base_link in ENU."""
    v_mps: float
    """Measured."""
    omega_radps: float
    """Measured."""
    cmd_v_mps: float = 0.0
    cmd_omega_radps: float = 0.0


class RecordingBackend:
    """A :class:`~robot.backends.base.RobotBackend` that records its inner backend's traffic.

    Every observation returned and every command passed on is written to ``path`` (see the
    module docstring). Closing the wrapper finishes the file and closes the inner backend.
    """

    def __init__(
        self,
        inner: RobotBackend,
        robot: RobotConfig,
        path: Path,
        *,
        flush_every_s: float = 1.0,
        jpeg_quality: int = 90,
        camera_info_every_s: float = 1.0,
    ) -> None:
        """Wrap ``inner`` and create the recording at ``path``.

        Args:
            inner: The robot.
            robot: Topics, cameras, GPS antenna, base frame.
            path: The ``.mcap`` file to create.
            flush_every_s: Backend time between flushes to disk (what a kill may lose).
            jpeg_quality: JPEG quality of the camera images.
            camera_info_every_s: Backend time between CameraInfo messages.

        Raises:
            RecordingError: ``path`` exists or is not a ``.mcap`` file.
            ConfigError: ``jpeg_quality`` is outside 1..100.
        """
        if not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality={jpeg_quality!r} must be within 1..100")
        self.inner = inner
        self.robot = robot
        self.path = path
        self.jpeg_quality = jpeg_quality
        self._info_every_ns = round(camera_info_every_s * 1e9)
        self.writer = RecordingWriter(McapFileSink(path, flush_every_s=flush_every_s))
        self.frames: dict[str, int] = dict.fromkeys(robot.camera_names, 0)
        """Camera name -> images recorded (each image the explorer was handed, once)."""
        self.commands = 0
        """Commands recorded."""
        self._cameras = {spec.name: spec for spec in robot.cameras}
        self._models = {spec.name: spec.model() for spec in robot.cameras}
        self._last_gps_ns = -1
        self._last_imu_ns = -1
        self._last_odom_ns = -1
        self._last_image_ns: dict[str, int] = dict.fromkeys(robot.camera_names, -1)
        self._last_info_ns: int | None = None
        self._odom_xy_yaw = np.zeros(3)
        self._state: RobotState | None = None
        self.writer.open()
        self._is_open = True

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras, in the robot config's order."""
        return self.inner.camera_names

    def latest_state(self) -> RobotState | None:
        """The latest readings and command; None before the first observation. Thread-safe."""
        return self._state

    def observe(self, with_images: bool = False) -> Observation:
        """The inner backend's observation, recorded."""
        obs = self.inner.observe(with_images)
        if self._is_open:
            self._record(obs)
        last = self._state
        self._state = RobotState(
            obs.stamp_ns, obs.gps, obs.imu_orientation_xyzw, obs.v_mps, obs.omega_radps,
            last.cmd_v_mps if last else 0.0, last.cmd_omega_radps if last else 0.0,
        )  # fmt: skip
        return obs

    def command(self, v_mps: float, omega_radps: float) -> None:
        """Record the command (at the latest observation's time) and pass it on.

        A command before the first observation has no time on the backend's clock and is
        passed on without being recorded.
        """
        state = self._state
        topic = self.robot.topics.cmd
        if self._is_open and state is not None and topic is not None:
            self.writer.write_twist(topic, state.stamp_ns, v_mps, omega_radps)
            self.commands += 1
        if state is not None:
            self._state = RobotState(
                state.stamp_ns, state.gps, state.imu_orientation_xyzw, state.v_mps,
                state.omega_radps, v_mps, omega_radps,
            )  # fmt: skip
        self.inner.command(v_mps, omega_radps)

    def close(self) -> None:
        """Finish the recording and close the inner backend; safe to call twice."""
        try:
            if self._is_open:
                self._is_open = False
                self.writer.close()
                logger.info(
                    "run recording %s: %d camera frames %s, %d commands",
                    self.path, sum(self.frames.values()), self.frames, self.commands,
                )  # fmt: skip
        finally:
            self.inner.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- recording ------------------------------------------------------------------------

    def _record(self, obs: Observation) -> None:
        writer, topics, stamp = self.writer, self.robot.topics, obs.stamp_ns
        if self._last_info_ns is None:
            writer.write_tf_static(stamp, static_transforms(self.robot))
        if self._last_info_ns is None or stamp - self._last_info_ns >= self._info_every_ns:
            self._last_info_ns = stamp
            for name, spec in self._cameras.items():
                if spec.info_topic is not None:
                    writer.write_camera_info(
                        spec.info_topic, stamp, self._models[name], frame_id=f"{name}_optical"
                    )
        gps = obs.gps
        if topics.gps is not None and gps is not None and gps.stamp_ns != self._last_gps_ns:
            self._last_gps_ns = gps.stamp_ns
            writer.write_gps_fix(
                topics.gps, gps.stamp_ns, lat_deg=gps.lat_deg, lon_deg=gps.lon_deg,
                alt_m=gps.alt_m, variance_m2=None,
            )  # fmt: skip
        q = obs.imu_orientation_xyzw
        if topics.imu is not None and q is not None and obs.imu_stamp_ns != self._last_imu_ns:
            self._last_imu_ns = obs.imu_stamp_ns
            writer.write_imu(topics.imu, obs.imu_stamp_ns, q, frame_id=self.robot.base_frame)
        if topics.odom is not None and stamp != self._last_odom_ns:
            self._write_odometry(topics.odom, obs)
        for name, image in obs.images.items():
            image_ns = obs.image_stamps_ns.get(name, stamp)
            camera = self._cameras.get(name)
            if camera is None or image_ns <= self._last_image_ns[name]:
                continue  # the same frame handed out again (a second look in one tick)
            self._last_image_ns[name] = image_ns
            writer.write_compressed_image(
                camera.topic, image_ns, encode_jpeg(image, self.jpeg_quality), "jpeg",
                frame_id=f"{name}_optical",
            )  # fmt: skip
            self.frames[name] += 1

    def _write_odometry(self, topic: str, obs: Observation) -> None:
        """Dead-reckon the odometry pose from the measured velocities (unicycle model)."""
        if self._last_odom_ns >= 0:
            dt_s = (obs.stamp_ns - self._last_odom_ns) * 1e-9
            x, y, yaw = self._odom_xy_yaw
            self._odom_xy_yaw = np.array(
                [
                    x + obs.v_mps * dt_s * math.cos(yaw),
                    y + obs.v_mps * dt_s * math.sin(yaw),
                    yaw + obs.omega_radps * dt_s,
                ]
            )
        self._last_odom_ns = obs.stamp_ns
        x, y, yaw = self._odom_xy_yaw
        self.writer.write_odometry(
            topic, obs.stamp_ns, (float(x), float(y), 0.0), quaternion_from_yaw(float(yaw)),
            v_mps=obs.v_mps, omega_radps=obs.omega_radps, child_frame_id=self.robot.base_frame,
        )  # fmt: skip


def static_transforms(robot: RobotConfig) -> list[StaticTransform]:
    """``T_base_camera`` of each camera's optical frame and the GPS antenna's mount."""
    transforms = [
        StaticTransform(robot.base_frame, f"{spec.name}_optical", spec.T_base_camera)
        for spec in robot.cameras
    ]
    antenna = make_transform(np.eye(3), robot.gps_antenna_m)
    transforms.append(StaticTransform(robot.base_frame, "gps", antenna))
    return transforms


def default_recording_path(db: str | Path, run_name: str) -> Path:
    """``RUN.mcap`` next to the SQLite store ``db`` (the working folder for a database URL)."""
    from topomap.store.target import parse_db

    path = parse_db(db).path
    folder = path.parent if path is not None else Path()
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in run_name)
    return folder / f"{safe}.mcap"


__all__ = [
    "RecordingBackend",
    "RobotState",
    "default_recording_path",
    "static_transforms",
]
