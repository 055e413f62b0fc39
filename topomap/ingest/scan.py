"""Pass 1 of an ingest: which topics to read, and the streams read from them.

Pose, command and calibration messages are parsed (through the struct fast path of
:mod:`topomap.ingest.wire` where it applies); of the images only the 8-byte header stamp is
read, except the first of each camera, which is decoded to check its encoding and size, and
those an :class:`~topomap.ingest.prefetch.ImagePrefetch` predicts to be node images.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import cast

from topomap.errors import ImageDecodeError, RecordingError
from topomap.ingest import messages as m
from topomap.ingest.images import decode_image_message
from topomap.ingest.prefetch import ImagePrefetch
from topomap.ingest.recording import RawMessage, Recording
from topomap.ingest.wire import parse_fast
from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

ProgressCallback = Callable[[int, int], None]
"""Called with (messages read, images decoded) since the last call."""

_PROGRESS_EVERY = 500


@dataclass(frozen=True, slots=True)
class IngestOptions:
    """How recordings are read: topic overrides and switches."""

    gps_topic: str | None = None
    """sensor_msgs/NavSatFix topic; None takes the robot config's."""
    imu_topic: str | None = None
    """sensor_msgs/Imu topic for orientation; None takes the robot config's, if present."""
    odom_topic: str | None = None
    """nav_msgs/Odometry topic; None takes the robot config's, if present."""
    cmd_topic: str | None = None
    """geometry_msgs/Twist(Stamped) command topic; None takes the robot config's, if present."""
    camera_topics: Mapping[str, str] = field(default_factory=dict)
    """Camera name -> image topic, overriding the robot config."""
    with_images: bool = True
    """False builds a pose-only map (no images read, no camera topics needed)."""
    max_gps_std_m: float = 10.0
    """Fixes with a larger horizontal standard deviation are skipped."""
    workers: int = 2
    """Threads that decode node images."""
    cmd_max_age_s: float = 0.5
    """A command older than this at a 5 Hz tick counts as zero."""
    is_full_decode: bool = False
    """Validate node JPEGs by a full decode instead of a 1/8-scale one (same checks, ~3x slower)."""


@dataclass(slots=True)
class CameraStream:
    """One camera's topic and what pass 1 learnt about it."""

    name: str
    topic: str
    msgtype: str
    info_topic: str | None
    stamps_ns: list[int] = field(default_factory=list)
    width: int = 0
    height: int = 0
    frame_id: str = ""
    info: m.CameraInfo | None = None


@dataclass(slots=True)
class Streams:
    """Everything pass 1 read, as growing lists (turned into arrays by :func:`plan_nodes`)."""

    gps: list[m.GpsFix] = field(default_factory=list)
    gps_log_ns: list[int] = field(default_factory=list)
    imu: list[m.ImuOrientation] = field(default_factory=list)
    odom: list[m.Odom] = field(default_factory=list)
    cmd: list[m.Twist] = field(default_factory=list)
    cmd_is_stamped: bool = False
    tf_static: list[m.StaticTransform] = field(default_factory=list)
    cameras: dict[str, CameraStream] = field(default_factory=dict)
    offsets_ns: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    messages: int = 0

    def note_offset(self, topic: str, header_ns: int, log_ns: int) -> None:
        """Keep (header stamp, log time) of a topic's first 1000 messages."""
        pairs = self.offsets_ns.setdefault(topic, [])
        if len(pairs) < 1000:
            pairs.append((header_ns, log_ns))

    def add(self, raw: RawMessage, topics: Topics, value: object) -> None:
        """File the parsed GPS fix, IMU reading, odometry or command of a message."""
        topic, log_ns = raw.topic, raw.log_time_ns
        if topic == topics.gps and isinstance(value, m.GpsFix):
            self.gps.append(value)
            self.gps_log_ns.append(log_ns)
            self.note_offset(topic, value.stamp_ns, log_ns)
        elif topic == topics.imu and isinstance(value, m.ImuOrientation):
            self.imu.append(value)
            self.note_offset(topic, value.stamp_ns, log_ns)
        elif topic == topics.odom and isinstance(value, m.Odom):
            self.odom.append(value)
            self.note_offset(topic, value.stamp_ns, log_ns)
        elif topic == topics.cmd and isinstance(value, m.Twist):
            self.cmd_is_stamped = raw.msgtype == m.TWIST_STAMPED
            self.cmd.append(value)
            if self.cmd_is_stamped:
                self.note_offset(topic, value.stamp_ns, log_ns)


@dataclass(frozen=True, slots=True)
class Topics:
    """The topics an ingest reads (None: absent from the recording)."""

    gps: str
    imu: str | None
    odom: str | None
    cmd: str | None


def resolve_topics(recording: Recording, robot: RobotConfig, options: IngestOptions) -> Topics:
    """The GPS (required), IMU, odometry and command topics, overrides first.

    A topic named on the command line must exist; one from the robot config is used when the
    recording has it.

    Raises:
        RecordingError: A required topic is missing (the message lists the topics present with
            their types) or has the wrong type.
    """
    gps = options.gps_topic or robot.topics.gps
    if gps is None:
        raise RecordingError(recording.path, "no GPS topic: give --gps-topic or topics.gps")
    recording.require_topic(gps, (m.NAVSATFIX,), "GPS")

    def optional(
        override: str | None, configured: str | None, types: tuple[str, ...], role: str
    ) -> str | None:
        if override is not None:
            recording.require_topic(override, types, role)
            return override
        if configured is not None and configured in recording.topics:
            recording.require_topic(configured, types, role)
            return configured
        return None

    return Topics(
        gps=gps,
        imu=optional(options.imu_topic, robot.topics.imu, (m.IMU,), "IMU"),
        odom=optional(options.odom_topic, robot.topics.odom, (m.ODOMETRY,), "odometry"),
        cmd=optional(options.cmd_topic, robot.topics.cmd, m.TWIST_TYPES, "command"),
    )


def resolve_cameras(
    recording: Recording, robot: RobotConfig, options: IngestOptions
) -> dict[str, CameraStream]:
    """Each robot camera's image topic in the recording (none for a pose-only ingest).

    Raises:
        RecordingError: A camera of the robot config has no topic in the recording (naming both),
            an override names an unknown camera, or intrinsics are nowhere to be found.
    """
    unknown = set(options.camera_topics) - set(robot.camera_names)
    if unknown:
        raise RecordingError(
            recording.path,
            f"--camera names {sorted(unknown)} are not cameras of robot {robot.name!r}; "
            f"its cameras: {list(robot.camera_names)}",
        )
    if not options.with_images:
        return {}
    cameras = {}
    for spec in robot.cameras:
        topic = options.camera_topics.get(spec.name, spec.topic)
        info = recording.topics.get(topic)
        if info is None:
            raise RecordingError(
                recording.path,
                f"robot {robot.name!r} camera {spec.name!r} needs image topic {topic!r}, which "
                f"this recording lacks; topics present: {recording.describe_topics()} "
                "(map it with --camera NAME=TOPIC, or use --no-images)",
            )
        recording.require_topic(topic, m.IMAGE_TYPES, f"camera {spec.name!r}")
        info_topic = spec.info_topic if spec.info_topic in recording.topics else None
        if spec.intrinsics is None and info_topic is None:
            raise RecordingError(
                recording.path,
                f"camera {spec.name!r} has no intrinsics in robot config {robot.name!r} and its "
                f"info topic {spec.info_topic!r} is not in the recording",
            )
        cameras[spec.name] = CameraStream(spec.name, topic, info.msgtype, info_topic)
    return cameras


def image_error(
    recording: Recording, topic: str, message: object, err: ImageDecodeError
) -> RecordingError:
    """The error for an undecodable image, naming the file, topic and encoding."""
    what = getattr(message, "encoding", None) or getattr(message, "format", "?")
    return RecordingError(recording.path, f"topic {topic!r} (encoding {what!r}): {err}")


def scan_recording(
    recording: Recording,
    topics: Topics,
    cameras: dict[str, CameraStream],
    prefetch: ImagePrefetch | None,
    progress: ProgressCallback | None,
) -> Streams:
    """Pass 1: pose, command and calibration messages; image header stamps; predicted images."""
    streams = Streams(cameras=cameras)
    by_image_topic = {c.topic: c for c in cameras.values()}
    by_info_topic = {c.info_topic: c for c in cameras.values() if c.info_topic}
    wanted = {topics.gps, *by_image_topic, *by_info_topic}
    wanted |= {t for t in (topics.imu, topics.odom, topics.cmd) if t is not None}
    if "/tf_static" in recording.topics and recording.topics["/tf_static"].msgtype == m.TF_MESSAGE:
        wanted.add("/tf_static")
    pending = 0
    for raw in recording.iter_raw(wanted):
        streams.messages += 1
        pending += 1
        if progress is not None and pending >= _PROGRESS_EVERY:
            progress(pending, 0)
            pending = 0
        if prefetch is not None:
            prefetch.advance(raw.log_time_ns)
        camera = by_image_topic.get(raw.topic)
        if camera is not None:
            stamp = recording.header_stamp_ns(raw)
            camera.stamps_ns.append(stamp if stamp else raw.log_time_ns)
            streams.note_offset(raw.topic, stamp, raw.log_time_ns)
            if prefetch is not None:
                prefetch.add_image(
                    camera.name, len(camera.stamps_ns) - 1, camera.stamps_ns[-1], raw
                )
            if len(camera.stamps_ns) == 1:
                message = recording.deserialize(raw)
                try:
                    pixels = decode_image_message(camera.msgtype, message)
                except ImageDecodeError as err:
                    raise image_error(recording, raw.topic, message, err) from err
                camera.height, camera.width = pixels.shape[:2]
                camera.frame_id = cast(m._StampedMessage, message).header.frame_id
            continue
        value = parse_fast(raw.data, raw.msgtype, recording.is_ros2, raw.log_time_ns)
        if value is None and raw.topic == topics.gps:
            value = m.parse_gps_fix(recording.deserialize(raw))
        if isinstance(value, m.GpsFix) and prefetch is not None:
            prefetch.add_fix(value, value.stamp_ns or raw.log_time_ns, raw.log_time_ns)
        if value is not None:
            streams.add(raw, topics, value)
            continue
        message = recording.deserialize(raw)
        if raw.topic == topics.imu:
            streams.add(raw, topics, m.parse_imu(message))
        elif raw.topic == topics.odom:
            streams.add(raw, topics, m.parse_odometry(message))
        elif raw.topic == topics.cmd:
            value = m.parse_twist(message, raw.msgtype, raw.log_time_ns)
            streams.add(raw, topics, value)
        elif raw.topic == "/tf_static":
            streams.tf_static.extend(m.parse_tf_message(message))
        if raw.topic in by_info_topic and by_info_topic[raw.topic].info is None:
            try:
                by_info_topic[raw.topic].info = m.parse_camera_info(message)
            except m.CameraInfoError as err:
                raise RecordingError(recording.path, f"topic {raw.topic!r}: {err}") from err
    if prefetch is not None:
        prefetch.finish()
    if progress is not None and pending:
        progress(pending, 0)
    return streams
