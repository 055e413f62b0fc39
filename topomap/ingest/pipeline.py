"""Ingest of one recording into a map: read streams, place nodes, fetch node images, store.

Two passes over the file. The first deserialises the pose, command and calibration topics and
reads only the 8-byte header stamp of every image (no image is deserialised, except the first
of each camera, decoded to check its encoding and size). The pure functions of
:mod:`topomap.ingest.sync` then place the nodes, and the second pass reads the image topics
again, keeping only the images matched to nodes and decoding them on a thread pool (OpenCV
releases the GIL, so both cores decode). Nothing is written until everything is read: the store
gets the recording in one transaction, so a failure or Ctrl-C leaves the store as it was.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt

from topomap.errors import RecordingError, TopomapError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_yaw, yaw_from_quaternion
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import BuiltMap, MapBuilder, build_map, select_nodes
from topomap.ingest import messages as m
from topomap.ingest import sync
from topomap.ingest.images import (
    ImageDecodeError,
    StoredImage,
    decode_image_message,
    store_image_message,
)
from topomap.ingest.prefetch import ImagePrefetch
from topomap.ingest.recording import RawMessage, Recording, content_sha256
from topomap.ingest.wire import parse_fast
from topomap.model import EdgeKind
from topomap.robot_config import Intrinsics, RobotConfig
from topomap.store.records import ImageRecord, MapInfo, RecordingWrite, SampleRecord
from topomap.store.store import Store

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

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


@dataclass(frozen=True, slots=True)
class IngestResult:
    """What ingesting one recording did."""

    path: Path
    sha256: str
    is_duplicate: bool
    """True when the recording was already in the store (nothing was added)."""
    recording_id: int
    summary: dict[str, object]


@dataclass(slots=True)
class _Camera:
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
class _Streams:
    """Everything pass 1 read, as growing lists (turned into arrays by :func:`_plan`)."""

    gps: list[m.GpsFix] = field(default_factory=list)
    gps_log_ns: list[int] = field(default_factory=list)
    imu: list[m.ImuOrientation] = field(default_factory=list)
    odom: list[m.Odom] = field(default_factory=list)
    cmd: list[m.Twist] = field(default_factory=list)
    cmd_is_stamped: bool = False
    tf_static: list[m.StaticTransform] = field(default_factory=list)
    cameras: dict[str, _Camera] = field(default_factory=dict)
    offsets_ns: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    messages: int = 0

    def note_offset(self, topic: str, header_ns: int, log_ns: int) -> None:
        """Keep (header stamp, log time) of a topic's first 1000 messages."""
        pairs = self.offsets_ns.setdefault(topic, [])
        if len(pairs) < 1000:
            pairs.append((header_ns, log_ns))

    def add(self, raw: RawMessage, topics: _Topics, value: object) -> None:
        """File the parsed GPS fix, IMU reading, odometry or command of a message."""
        topic, log_ns = raw.topic, raw.log_time_ns
        if topic == topics.gps and isinstance(value, m.GpsFix):
            self.gps.append(value)
            self.gps_log_ns.append(log_ns)
            self.note_offset(topic, value.stamp_ns, log_ns)
        elif topic == topics.imu and isinstance(value, m.ImuOrientation):
            self.imu.append(value)
        elif topic == topics.odom and isinstance(value, m.Odom):
            self.odom.append(value)
        elif topic == topics.cmd and isinstance(value, m.Twist):
            self.cmd_is_stamped = raw.msgtype == m.TWIST_STAMPED
            self.cmd.append(value)


@dataclass(frozen=True, slots=True)
class _Topics:
    gps: str
    imu: str | None
    odom: str | None
    cmd: str | None


def _resolve_topics(recording: Recording, robot: RobotConfig, options: IngestOptions) -> _Topics:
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

    return _Topics(
        gps=gps,
        imu=optional(options.imu_topic, robot.topics.imu, (m.IMU,), "IMU"),
        odom=optional(options.odom_topic, robot.topics.odom, (m.ODOMETRY,), "odometry"),
        cmd=optional(options.cmd_topic, robot.topics.cmd, m.TWIST_TYPES, "command"),
    )


def _resolve_cameras(
    recording: Recording, robot: RobotConfig, options: IngestOptions
) -> dict[str, _Camera]:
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
        cameras[spec.name] = _Camera(spec.name, topic, info.msgtype, info_topic)
    return cameras


def _image_error(
    recording: Recording, topic: str, message: object, err: ImageDecodeError
) -> RecordingError:
    what = getattr(message, "encoding", None) or getattr(message, "format", "?")
    return RecordingError(recording.path, f"topic {topic!r} (encoding {what!r}): {err}")


def _scan(
    recording: Recording,
    topics: _Topics,
    cameras: dict[str, _Camera],
    prefetch: ImagePrefetch | None,
    progress: ProgressCallback | None,
) -> _Streams:
    """Pass 1: pose, command and calibration messages; image header stamps; predicted images."""
    streams = _Streams(cameras=cameras)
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
                    raise _image_error(recording, raw.topic, message, err) from err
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


@dataclass(frozen=True, slots=True)
class _Plan:
    """Where the nodes go and what each 5 Hz tick holds (pass 1's result, made pure)."""

    node_positions: FloatArray  # (K, 3)
    node_orientations: FloatArray  # (K, 4)
    node_stamps_ns: IntArray  # (K,)
    node_images: dict[str, IntArray]
    """Camera -> (K,) index into that camera's stamps."""
    samples: list[SampleRecord]
    heading: sync.HeadingSource
    skipped: dict[str, int]
    offsets_s: dict[str, float]


def _plan(
    path: Path, streams: _Streams, topics: _Topics, robot: RobotConfig, frame: LocalFrame,
    options: IngestOptions,
) -> _Plan:  # fmt: skip
    if not streams.gps:
        raise RecordingError(path, f"GPS topic {topics.gps!r} has no messages")
    fixes = streams.gps
    stamps = np.array([f.stamp_ns for f in fixes], dtype=np.int64)
    log_ns = np.array(streams.gps_log_ns, dtype=np.int64)
    stamps = np.where(stamps == 0, log_ns, stamps)
    check = sync.filter_fixes(
        np.array([f.status for f in fixes], dtype=np.int64),
        np.array([f.lat_deg for f in fixes]),
        np.array([f.lon_deg for f in fixes]),
        np.array([f.alt_m for f in fixes]),
        np.stack([f.variance_m2 for f in fixes]),
        options.max_gps_std_m,
    )
    skipped = {f"GPS fixes: {reason}": n for reason, n in check.skipped.items()}
    valid = np.flatnonzero(check.is_valid)
    if len(valid) == 0:
        raise RecordingError(
            path,
            f"GPS topic {topics.gps!r}: none of {len(fixes)} fixes is usable ({check.skipped})",
        )
    if skipped:
        logger.warning("%s: skipped %s", path, skipped)
    order = valid[np.argsort(stamps[valid], kind="stable")]
    t_ns = stamps[order]
    antenna = frame.to_enu(
        np.array([fixes[i].lat_deg for i in order]),
        np.array([fixes[i].lon_deg for i in order]),
        np.array([fixes[i].alt_m for i in order]),
    ).reshape(-1, 3)
    track, moving = sync.track_yaw(antenna)
    imu = [s for s in streams.imu if s.has_orientation]
    if imu:
        heading = sync.HeadingSource.IMU
        orientations = sync.interpolate_orientations(
            np.array([s.stamp_ns for s in imu], dtype=np.int64),
            np.stack([s.orientation_xyzw for s in imu]),
            t_ns,
        )
    elif streams.odom:
        heading = sync.HeadingSource.ODOM
        odom_q = sync.interpolate_orientations(
            np.array([o.stamp_ns for o in streams.odom], dtype=np.int64),
            np.stack([o.orientation_xyzw for o in streams.odom]),
            t_ns,
        )
        offset = sync.align_yaw_offset(yaw_from_quaternion(odom_q), track, moving)
        orientations = sync.rotate_yaw(odom_q, offset)
    else:
        heading = sync.HeadingSource.GPS_TRACK
        orientations = quaternion_from_yaw(track)
    positions = sync.base_positions(antenna, orientations, robot.gps_antenna_m)

    tolerance_ns = round(robot.map.image_tolerance_s * 1e9)
    matches = {
        name: sync.match_nearest(t_ns, np.array(c.stamps_ns, dtype=np.int64), tolerance_ns)
        for name, c in streams.cameras.items()
    }
    eligible = np.ones(len(t_ns), dtype=bool)
    for match in matches.values():
        eligible &= match >= 0
    if matches:
        unconstrained = select_nodes(positions, robot.map.node_spacing_m)
        for name, match in matches.items():
            missing = int(np.sum(match[unconstrained] < 0))
            if missing:
                skipped[
                    f"nodes without a '{name}' image within {robot.map.image_tolerance_s:g} s"
                ] = missing
    nodes = select_nodes(positions, robot.map.node_spacing_m, eligible)

    offsets_s = {
        topic: sync.clock_offset_ns(np.array([h for h, _ in p]), np.array([g for _, g in p])) / 1e9
        for topic, p in streams.offsets_ns.items()
    }
    samples = _samples(
        streams,
        t_ns,
        positions,
        orientations,
        track,
        robot,
        options,
        offsets_s.get(topics.gps, 0.0),
    )
    return _Plan(
        node_positions=positions[nodes],
        node_orientations=orientations[nodes],
        node_stamps_ns=t_ns[nodes],
        node_images={name: match[nodes] for name, match in matches.items()},
        samples=samples,
        heading=heading,
        skipped=skipped,
        offsets_s=offsets_s,
    )


def _samples(
    streams: _Streams, t_ns: IntArray, positions: FloatArray, orientations: FloatArray,
    track: FloatArray, robot: RobotConfig, options: IngestOptions, gps_offset_s: float,
) -> list[SampleRecord]:  # fmt: skip
    ticks = sync.control_ticks(int(t_ns[0]), int(t_ns[-1]), robot.control_hz)
    tick_positions = sync.interpolate_positions(t_ns, positions, ticks)
    tick_orientations = sync.interpolate_orientations(t_ns, orientations, ticks)
    max_age_ns = round(options.cmd_max_age_s * 1e9)
    if streams.cmd:
        # A bare Twist has no header; its log time is moved onto the GPS header clock.
        shift_ns = 0 if streams.cmd_is_stamped else round(gps_offset_s * 1e9)
        cmd_ns = np.array([c.stamp_ns for c in streams.cmd], dtype=np.int64) + shift_ns
        cmd = sync.hold_last(
            cmd_ns, np.array([[c.v_mps, c.omega_radps] for c in streams.cmd]), ticks, max_age_ns
        )
    else:
        cmd = np.zeros((len(ticks), 2))
    if streams.odom:
        odom_ns = np.array([o.stamp_ns for o in streams.odom], dtype=np.int64)
        meas = sync.hold_last(
            odom_ns, np.array([[o.v_mps, o.omega_radps] for o in streams.odom]), ticks, max_age_ns
        )
    else:
        v, omega = sync.speeds_from_track(t_ns, positions, yaw_from_quaternion(orientations))
        meas = np.stack([np.interp(ticks, t_ns, v), np.interp(ticks, t_ns, omega)], axis=-1)
    tolerance_ns = round(robot.map.image_tolerance_s * 1e9)
    tick_images: dict[str, tuple[IntArray, IntArray]] = {}
    for name, camera in streams.cameras.items():
        cam_ns = np.array(camera.stamps_ns, dtype=np.int64)
        tick_images[name] = (cam_ns, sync.match_nearest(ticks, cam_ns, tolerance_ns))
    out = []
    for i, tick in enumerate(ticks.tolist()):
        image_stamps = {
            name: int(cam_ns[match[i]])
            for name, (cam_ns, match) in tick_images.items()
            if match[i] >= 0
        }
        out.append(
            SampleRecord(
                stamp_ns=tick,
                position=tick_positions[i],
                orientation=tick_orientations[i],
                cmd_v_mps=float(cmd[i, 0]),
                cmd_omega_radps=float(cmd[i, 1]),
                meas_v_mps=float(meas[i, 0]),
                meas_omega_radps=float(meas[i, 1]),
                image_stamps_ns=image_stamps,
            )
        )
    return out


def _camera_models(
    path: Path, robot: RobotConfig, streams: _Streams, map_name: str,
    map_cameras: tuple[CameraModel, ...],
) -> tuple[list[CameraModel], dict[str, dict[str, object]]]:  # fmt: skip
    """Camera models and where their parameters came from.

    Intrinsics come from the robot config (scaled to the recorded image size) or else from
    CameraInfo; extrinsics from /tf_static when it links the camera's frame to the base frame.
    """
    if not streams.cameras:
        if map_cameras:
            raise RecordingError(
                path,
                f"map {map_name!r} has cameras {[c.name for c in map_cameras]}, so its "
                "nodes need images; ingest this recording without --no-images or into another map",
            )
        return [], {}
    models: list[CameraModel] = []
    notes: dict[str, dict[str, object]] = {}
    for spec in robot.cameras:
        camera = streams.cameras.get(spec.name)
        intrinsics: Intrinsics | None = spec.intrinsics
        source = "robot config"
        if intrinsics is None and camera is not None and camera.info is not None:
            intrinsics, source = camera.info.intrinsics, "camera_info"
        if intrinsics is None:
            raise RecordingError(
                path,
                f"camera {spec.name!r}: no intrinsics in the robot config and no CameraInfo "
                f"on {spec.info_topic!r}",
            )
        T_base_camera = spec.T_base_camera
        extrinsics = "robot config"
        frame_id = camera.frame_id if camera is not None else ""
        if camera is not None and camera.info is not None and camera.info.frame_id:
            frame_id = camera.info.frame_id
        if frame_id and streams.tf_static:
            chained = m.chain_transform(streams.tf_static, robot.base_frame, frame_id)
            if chained is not None:
                T_base_camera, extrinsics = chained, "/tf_static"
        model = spec.model(intrinsics)
        model = replace(model, T_base_camera=T_base_camera)
        if camera is not None and (camera.width, camera.height) != (model.width, model.height):
            if abs(camera.width * model.height - camera.height * model.width) > max(
                model.width, model.height
            ):
                raise RecordingError(
                    path,
                    f"camera {spec.name!r} on {camera.topic!r}: images are "
                    f"{camera.width}x{camera.height} but the intrinsics ({source}) are for "
                    f"{model.width}x{model.height}, another aspect ratio",
                )
            model = model.scaled(camera.width, camera.height)
        models.append(model)
        notes[spec.name] = {
            "intrinsics": source, "extrinsics": extrinsics, "width": model.width,
            "height": model.height,
        }  # fmt: skip
    return models, notes


def _fetch_images(
    recording: Recording, streams: _Streams, plan: _Plan, node_indices: IntArray,
    prefetch: ImagePrefetch, progress: ProgressCallback | None,
) -> tuple[list[ImageRecord], int]:  # fmt: skip
    """The node images: predicted ones from pass 1, the rest from a second pass if needed."""
    jobs: dict[tuple[str, int], tuple[Future[StoredImage], object]] = {}
    needed = {
        (name, int(ordinal))
        for name, match in plan.node_images.items()
        for ordinal in match.tolist()
    }
    missing = {key for key in needed if key not in prefetch.futures}
    for key in needed - missing:
        jobs[key] = prefetch.futures[key]
    unused = len(prefetch.futures) - len(needed - missing)
    if missing or unused:
        logger.debug("%d node images not predicted, %d predicted but unused", len(missing), unused)
    if missing:
        logger.info("%s: second pass for %d of %d node images", recording.path, len(missing),
                    len(needed))  # fmt: skip
        topics = {streams.cameras[name].topic: name for name, _ in missing}
        counters = dict.fromkeys(topics, -1)
        for raw in recording.iter_raw(list(topics)):
            counters[raw.topic] += 1
            key = (topics[raw.topic], counters[raw.topic])
            if key in missing:
                message = recording.deserialize(raw)
                jobs[key] = (
                    prefetch.pool.submit(store_image_message, raw.msgtype, message),
                    message,
                )
    images = []
    for name, match in plan.node_images.items():
        camera = streams.cameras[name]
        for k, ordinal in enumerate(match.tolist()):
            future, message = jobs[(name, ordinal)]
            try:
                stored = future.result()
            except ImageDecodeError as err:
                raise _image_error(recording, camera.topic, message, err) from err
            images.append(
                ImageRecord(
                    int(node_indices[k]), name, camera.stamps_ns[ordinal], stored.data,
                    stored.encoding, stored.width, stored.height,
                )
            )  # fmt: skip
            if progress is not None:
                progress(0, 1)
    images.sort(key=lambda r: (r.node_index, r.camera))
    return images, len(missing)


def _extend_map(
    existing: BuiltMap | None, plan: _Plan, robot: RobotConfig, cameras: list[CameraModel]
) -> tuple[BuiltMap, int, IntArray, int]:
    """The whole map with the plan's nodes added; first new node, their indices, old edge count."""
    if existing is None:
        built = build_map(
            plan.node_positions, plan.node_orientations, plan.node_stamps_ns, robot.map, cameras,
            frontiers=robot.frontiers,
        )  # fmt: skip
        return built, 0, np.arange(len(plan.node_stamps_ns), dtype=np.int64), 0
    builder = MapBuilder.from_built(existing, robot.map, cameras, robot.frontiers)
    first = builder.num_nodes
    old_edges = builder.num_edges
    indices = []
    for k in range(len(plan.node_stamps_ns)):
        update = builder.add_node(
            plan.node_positions[k], plan.node_orientations[k], int(plan.node_stamps_ns[k]),
            connect_previous=k > 0,
        )  # fmt: skip
        indices.append(update.node)
    builder.update_frontiers()
    return builder.snapshot(), first, np.array(indices, dtype=np.int64), old_edges


def ingest_recording(
    store: Store,
    path: Path,
    robot: RobotConfig,
    *,
    site: str,
    map_name: str,
    options: IngestOptions | None = None,
    progress: ProgressCallback | None = None,
) -> IngestResult:
    """Add one recording to map ``map_name`` of ``site`` (created at its first GPS fix if new).

    Idempotent: a recording whose content hash is in the store is not read again.

    Args:
        store: The open store.
        path: A ``.bag`` file, a ROS 2 bag folder or a ``.mcap`` file.
        robot: The robot that recorded it.
        site: Site of the map.
        map_name: Name of the map.
        options: Topic overrides and switches.
        progress: Called with (messages, images) counts as they are read and decoded.

    Raises:
        RecordingError: The file is unreadable, lacks a needed topic, or holds bad data.
        StoreError: The map belongs to another site or robot, or its cameras differ.
    """
    options = options or IngestOptions()
    started = time.perf_counter()
    with (
        Recording.open(path) as recording,
        ThreadPoolExecutor(max_workers=1) as hashing,
        ThreadPoolExecutor(max_workers=max(1, options.workers)) as decoding,
    ):
        # The content hash (one more read of the file) runs on the other core during pass 1.
        hashed = hashing.submit(content_sha256, path)
        topics = _resolve_topics(recording, robot, options)
        cameras = _resolve_cameras(recording, robot, options)
        # A new map is created only once everything is read, right before the recording's
        # transaction, so a bad recording leaves no empty map behind.
        map_info = _find_map(store, site, map_name, robot)
        prefetch = ImagePrefetch(
            recording, list(cameras), spacing_m=robot.map.node_spacing_m,
            tolerance_s=robot.map.image_tolerance_s, max_gps_std_m=options.max_gps_std_m,
            origin=map_info.origin if map_info is not None else None, pool=decoding,
        )  # fmt: skip
        streams = _scan(recording, topics, cameras, prefetch if cameras else None, progress)
        sha256 = hashed.result()
        found = store.find_recording(sha256)
        if found is not None:
            logger.info("%s is already in the store (recording %d); skipped", path, found.id)
            return IngestResult(path, sha256, True, found.id, dict(found.summary))
        if not any(f.has_fix for f in streams.gps):
            raise RecordingError(
                path, f"GPS topic {topics.gps!r}: no message has a fix (of {len(streams.gps)})"
            )
        origin = map_info.origin if map_info is not None else _first_usable_fix(streams, options)
        plan = _plan(path, streams, topics, robot, LocalFrame(origin), options)
        map_cameras = map_info.cameras if map_info is not None else ()
        models, camera_notes = _camera_models(path, robot, streams, map_name, map_cameras)
        existing = store.load_built(map_info.id) if map_info is not None else None
        built, first_new, node_indices, old_edges = _extend_map(existing, plan, robot, models)
        images, reread = _fetch_images(recording, streams, plan, node_indices, prefetch, progress)
        summary = _summary(
            recording, topics, streams, plan, built, first_new, old_edges, images, camera_notes
        )
        summary["images_read_twice"] = reread
        summary["seconds"] = round(time.perf_counter() - started, 3)
        write = RecordingWrite(
            sha256=sha256,
            path=str(path),
            format=recording.format.value,
            summary=summary,
            built=built,
            first_new_node=first_new,
            images=images,
            samples=plan.samples,
            cameras=models,
        )
    if map_info is None:
        map_info = store.get_or_create_map(site, map_name, origin, robot)
    info = store.add_recording(map_info.id, write)
    logger.info(
        "ingested %s: %d nodes, %d images, %d samples into map %r in %.1f s",
        path, len(node_indices), len(images), len(plan.samples), map_name,
        time.perf_counter() - started,
    )  # fmt: skip
    return IngestResult(path, sha256, False, info.id, summary)


def _first_usable_fix(streams: _Streams, options: IngestOptions) -> GeoOrigin:
    """Where a new map's ENU frame starts: the first fix (in log order) the plan can use."""
    fixes = streams.gps
    check = sync.filter_fixes(
        np.array([f.status for f in fixes], dtype=np.int64),
        np.array([f.lat_deg for f in fixes]),
        np.array([f.lon_deg for f in fixes]),
        np.array([f.alt_m for f in fixes]),
        np.stack([f.variance_m2 for f in fixes]),
        options.max_gps_std_m,
    )
    usable = np.flatnonzero(check.is_valid)
    fix = fixes[int(usable[0])] if len(usable) else next(f for f in fixes if f.has_fix)
    return GeoOrigin(fix.lat_deg, fix.lon_deg, fix.alt_m)


def _find_map(store: Store, site: str, map_name: str, robot: RobotConfig) -> MapInfo | None:
    """The existing map ``map_name`` (checked to be of ``site`` and ``robot``), or None."""
    for info in store.list_maps():
        if info.name == map_name:
            return store.get_or_create_map(site, map_name, info.origin, robot)
    return None


def _summary(
    recording: Recording, topics: _Topics, streams: _Streams, plan: _Plan, built: BuiltMap,
    first_new: int, old_edges: int, images: list[ImageRecord],
    camera_notes: dict[str, dict[str, object]],
) -> dict[str, object]:  # fmt: skip
    topo = built.topo
    new_kinds = topo.edge_kinds[old_edges:]
    edges = {kind.value: int(np.sum(new_kinds == kind.code)) for kind in EdgeKind}
    steps = np.diff(plan.node_positions[:, :2], axis=0)
    distance = float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0
    duration = (
        (int(plan.node_stamps_ns[-1]) - int(plan.node_stamps_ns[0])) / 1e9
        if len(plan.node_stamps_ns)
        else 0.0
    )
    offsets = {t: round(s, 3) for t, s in plan.offsets_s.items()}
    large = {t: s for t, s in offsets.items() if abs(s) > 1.0}
    if large:
        logger.warning(
            "%s: header stamps differ from bag time by %s s; header stamps are used",
            recording.path,
            large,
        )
    return {
        "recording": str(recording.path),
        "format": recording.format.value,
        "messages_read": streams.messages,
        "recording_duration_s": round((recording.end_ns - recording.start_ns) / 1e9, 3),
        "topics": {
            "gps": topics.gps,
            "imu": topics.imu,
            "odom": topics.odom,
            "cmd": topics.cmd,
            "cameras": {name: c.topic for name, c in streams.cameras.items()},
        },
        "heading_source": plan.heading.value,
        "nodes": len(plan.node_stamps_ns),
        "frontier_nodes": int(topo.frontier_mask.sum()),
        "map_nodes": topo.num_nodes,
        "first_new_node": first_new,
        "edges": edges,
        "map_edges": topo.num_edges,
        "images": len(images),
        "samples": len(plan.samples),
        "distance_m": round(distance, 3),
        "duration_s": round(duration, 3),
        "skipped": plan.skipped,
        "time_offsets_s": offsets,
        "cameras": camera_notes,
    }


def ingest_many(
    store: Store,
    paths: list[Path],
    robot: RobotConfig,
    *,
    site: str,
    map_name: str,
    options: IngestOptions | None = None,
    progress: ProgressCallback | None = None,
) -> list[IngestResult]:
    """Ingest several recordings into one map, in order; each is its own transaction."""
    results = []
    for path in paths:
        try:
            results.append(
                ingest_recording(
                    store,
                    path,
                    robot,
                    site=site,
                    map_name=map_name,
                    options=options,
                    progress=progress,
                )
            )
        except TopomapError:
            logger.error("ingest of %s failed; recordings before it stay in the store", path)
            raise
    return results
