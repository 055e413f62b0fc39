"""Writes robot recordings: message building in :class:`RecordingWriter`, bytes through a sink.

What is written and where it goes are two things. :class:`RecordingWriter` builds the messages
of common sensor types (each ``write_*`` method), serialises them in its sink's
:class:`MessageEncoding` (ROS 1 or CDR) and keeps each topic to one type. A
:class:`RecordingSink` only stores bytes: it opens, adds a topic with its type (a channel
handle), writes a channel's serialised message at a log time, and closes or aborts.
:class:`BagSink` (rosbags' ROS 1 ``.bag`` or ROS 2 sqlite3 / mcap bag folder, removed on abort)
is the default; :class:`~topomap.ingest.mcap_file.McapFileSink` writes a bare ``.mcap`` made
durable chunk by chunk (the explorer's run recording).

Used by the tests, the benchmark, the simulator and the explorer to produce recordings that
``topomap ingest`` reads. A topic's channel is created on its first message. Stamps are integer
nanoseconds: ``stamp_ns`` goes into the message header, ``log_time_ns`` (default: the same) is
the recording's own time, so tests can give the two different clocks::

    with RecordingWriter(tmp_path / "run.bag", RecordingFormat.ROS1) as writer:
        writer.write_gps_fix("/gps/fix", stamp_ns, lat_deg=45.5, lon_deg=-73.6, alt_m=30.0)
        writer.write_compressed_image("/cam_front/image/compressed", stamp_ns, jpeg_bytes)

    with RecordingWriter(McapFileSink(tmp_path / "run.mcap", flush_every_s=1.0)) as writer:
        writer.write_twist("/cmd_vel", stamp_ns, 0.5, 0.0)
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Sequence
from enum import Enum
from pathlib import Path
from types import TracebackType
from typing import Protocol, Self, overload

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores
from rosbags.typesys.store import Typestore

from topomap.errors import RecordingError
from topomap.geometry.camera import CameraModel, Distortion
from topomap.geometry.frames import quaternion_from_rotation
from topomap.ingest import messages as m
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import RecordingFormat, typestore_for

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_ROS_DISTORTION = {
    Distortion.NONE: "plumb_bob",
    Distortion.RADTAN: "plumb_bob",
    Distortion.EQUIDISTANT: "equidistant",
}


class MessageEncoding(Enum):
    """How a sink's messages are serialised, and so which type definitions they use."""

    ROS1 = "ros1"
    """ROS 1 wire format with ROS 1 (noetic) types."""
    CDR = "cdr"
    """ROS 2 CDR with ROS 2 (humble) types."""


class RecordingSink(Protocol):
    """Where a :class:`RecordingWriter`'s serialised messages go.

    The writer calls :meth:`open` once, :meth:`add_topic` once per topic, :meth:`write` per
    message, and then either :meth:`close` or (on an exception) :meth:`abort`, once.
    """

    @property
    def path(self) -> Path:
        """The file or folder written."""
        ...

    @property
    def encoding(self) -> MessageEncoding:
        """The serialisation the sink stores."""
        ...

    def open(self) -> None:
        """Create the file or folder."""
        ...

    def add_topic(self, topic: str, msgtype: str, typestore: Typestore) -> int:
        """Register ``topic`` carrying ``msgtype`` (defined in ``typestore``); its channel."""
        ...

    def write(self, channel: int, log_time_ns: int, data: bytes | memoryview) -> None:
        """Store one serialised message of ``channel`` at ``log_time_ns``."""
        ...

    def close(self) -> None:
        """Complete the recording (index, metadata)."""
        ...

    def abort(self) -> None:
        """Stop writing after a failure; what is kept of the recording is the sink's choice."""
        ...


def refuse_existing(path: Path) -> None:
    """Raise unless ``path`` is free: a sink only creates new recordings.

    Raises:
        RecordingError: ``path`` exists.
    """
    if path.exists():
        raise RecordingError(path, "exists already; RecordingWriter only creates new files")


class BagSink:
    """A rosbags bag: :class:`RecordingWriter`'s default sink.

    ``RecordingFormat.ROS1`` writes one ``.bag`` file, the ROS 2 formats a bag folder
    (``metadata.yaml`` plus one ``.db3`` or ``.mcap`` file). Aborting removes the recording.
    """

    def __init__(
        self, path: Path, fmt: RecordingFormat, *, ros1_compression: str | None = None
    ) -> None:
        """Prepare the rosbags writer; nothing is created before :meth:`open`.

        Args:
            path: The ``.bag`` file (ROS 1) or bag folder (ROS 2) to create.
            fmt: The container format.
            ros1_compression: 'bz2' or 'lz4' chunk compression for ROS 1, None for none.

        Raises:
            RecordingError: ``path`` exists already or the options do not fit the format.
        """
        refuse_existing(path)
        self.path = path
        self.format = fmt
        self._connections: list[Connection] = []
        self._writer: Ros1Writer | Ros2Writer
        if fmt is RecordingFormat.ROS1:
            self.encoding = MessageEncoding.ROS1
            self._writer = Ros1Writer(path)
            if ros1_compression is not None:
                choices = {c.name.lower(): c for c in Ros1Writer.CompressionFormat}
                if ros1_compression not in choices:
                    raise RecordingError(
                        path,
                        f"ROS 1 compression {ros1_compression!r}; choose one of {sorted(choices)}",
                    )
                self._writer.set_compression(choices[ros1_compression])
        else:
            if ros1_compression is not None:
                raise RecordingError(path, "ros1_compression applies to ROS 1 bags only")
            self.encoding = MessageEncoding.CDR
            plugin = (
                StoragePlugin.MCAP if fmt is RecordingFormat.ROS2_MCAP else StoragePlugin.SQLITE3
            )
            self._writer = Ros2Writer(path, version=9, storage_plugin=plugin)

    def open(self) -> None:
        """Create the file or folder."""
        self._writer.open()

    def add_topic(self, topic: str, msgtype: str, typestore: Typestore) -> int:
        """Add a rosbags connection; its index is the channel."""
        self._connections.append(self._writer.add_connection(topic, msgtype, typestore=typestore))
        return len(self._connections) - 1

    def write(self, channel: int, log_time_ns: int, data: bytes | memoryview) -> None:
        """Write one message of connection ``channel``."""
        self._writer.write(self._connections[channel], log_time_ns, data)

    def close(self) -> None:
        """Write the index and metadata; the recording is complete."""
        self._writer.close()

    def abort(self) -> None:
        """Stop writing and remove what was written."""
        self._writer.abort()
        # The path did not exist before (checked in __init__), so all of it is ours.
        if self.path.is_dir():
            shutil.rmtree(self.path)
        else:
            self.path.unlink(missing_ok=True)


class RecordingWriter:
    """A new recording, written message by message through a :class:`RecordingSink`.

    ``RecordingWriter(path, fmt)`` writes a :class:`BagSink`: ``RecordingFormat.ROS1`` one
    ``.bag`` file, the ROS 2 formats a bag folder; ``RecordingWriter(sink)`` writes through any
    sink, e.g. :class:`~topomap.ingest.mcap_file.McapFileSink`. Use it as a context manager; on
    an exception the sink is aborted (a bag is removed, a bare ``.mcap`` kept up to the failure).
    """

    @overload
    def __init__(
        self, target: Path, fmt: RecordingFormat, *, ros1_compression: str | None = None
    ) -> None: ...

    @overload
    def __init__(self, target: RecordingSink) -> None: ...

    def __init__(
        self,
        target: Path | RecordingSink,
        fmt: RecordingFormat | None = None,
        *,
        ros1_compression: str | None = None,
    ) -> None:
        """Prepare a writer; nothing is created until the context is entered.

        Args:
            target: The ``.bag`` file (ROS 1) or bag folder (ROS 2) to create, or a sink.
            fmt: The container format of a bag (not given with a sink).
            ros1_compression: 'bz2' or 'lz4' chunk compression for a ROS 1 bag, None for none.

        Raises:
            RecordingError: ``target`` exists already or the options do not fit the format.
        """
        if isinstance(target, Path):
            if fmt is None:
                raise TypeError("RecordingWriter(path, fmt): a path needs its format")
            self.sink: RecordingSink = BagSink(target, fmt, ros1_compression=ros1_compression)
        elif fmt is not None or ros1_compression is not None:
            raise TypeError("RecordingWriter(sink): the sink brings its own format and options")
        else:
            self.sink = target
        self.path = self.sink.path
        self.encoding = self.sink.encoding
        is_ros1 = self.encoding is MessageEncoding.ROS1
        self.typestore: Typestore = typestore_for(
            Stores.ROS1_NOETIC if is_ros1 else Stores.ROS2_HUMBLE
        )
        self._serialise: Callable[[object, str], memoryview] = (
            self.typestore.serialize_ros1 if is_ros1 else self.typestore.serialize_cdr
        )
        self._channels: dict[str, tuple[str, int]] = {}
        """Topic -> (message type, the sink's channel)."""
        self._is_open = False

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the file or folder."""
        self.sink.open()
        self._is_open = True

    def close(self) -> None:
        """Complete the recording (index, metadata). Safe to call twice."""
        if self._is_open:
            self._is_open = False
            self.sink.close()

    def abort(self) -> None:
        """Stop writing after a failure; the sink removes or keeps what was written."""
        if self._is_open:
            self._is_open = False
            self.sink.abort()

    # -- plumbing -------------------------------------------------------------------------

    def write_message(self, topic: str, msgtype: str, message: object, log_time_ns: int) -> None:
        """Serialise and write any message built with :attr:`typestore`'s types.

        Raises:
            RecordingError: The writer is not open, or ``topic`` already carries another type.
        """
        if not self._is_open:
            raise RecordingError(self.path, "is not open for writing")
        known = self._channels.get(topic)
        if known is None:
            known = msgtype, self.sink.add_topic(topic, msgtype, self.typestore)
            self._channels[topic] = known
        elif known[0] != msgtype:
            raise RecordingError(
                self.path, f"topic {topic!r} already carries {known[0]!r}, not {msgtype!r}"
            )
        self.sink.write(known[1], log_time_ns, self._serialise(message, msgtype))

    def _new(self, msgtype: str, **fields: object) -> object:
        return self.typestore.types[msgtype](**fields)  # type: ignore[arg-type]  # rosbags checks fields

    def _header(self, stamp_ns: int, frame_id: str) -> object:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = self._new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
        if self.encoding is MessageEncoding.ROS1:
            return self._new("std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)
        return self._new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)

    def _vector3(self, values: Sequence[float] | FloatArray) -> object:
        x, y, z = (float(v) for v in values)
        return self._new("geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def _point(self, values: Sequence[float] | FloatArray) -> object:
        x, y, z = (float(v) for v in values)
        return self._new("geometry_msgs/msg/Point", x=x, y=y, z=z)

    def _quaternion(self, xyzw: Sequence[float] | FloatArray) -> object:
        x, y, z, w = (float(v) for v in xyzw)
        return self._new("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)

    # -- sensors --------------------------------------------------------------------------

    def write_compressed_image(
        self,
        topic: str,
        stamp_ns: int,
        data: bytes,
        fmt: str = "jpeg",
        *,
        frame_id: str = "camera",
        log_time_ns: int | None = None,
    ) -> None:
        """A sensor_msgs/CompressedImage with payload ``data`` and format string ``fmt``."""
        message = self._new(
            m.COMPRESSED_IMAGE,
            header=self._header(stamp_ns, frame_id),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )
        self.write_message(topic, m.COMPRESSED_IMAGE, message, _log(stamp_ns, log_time_ns))

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        pixels: npt.NDArray[np.uint8] | npt.NDArray[np.uint16],
        encoding: str,
        *,
        step: int | None = None,
        is_bigendian: int = 0,
        frame_id: str = "camera",
        log_time_ns: int | None = None,
    ) -> None:
        """A sensor_msgs/Image whose bytes are ``pixels`` (H, W[, C]) as laid out in ``encoding``.

        ``step`` defaults to the packed row size; pass 0 to reproduce producers that leave it
        unset. 16-bit pixels are written little-endian unless ``is_bigendian``.
        """
        height, width = pixels.shape[:2]
        array = np.ascontiguousarray(pixels)
        if array.dtype == np.uint16:
            array = array.astype(">u2" if is_bigendian else "<u2")
        raw = array.tobytes()
        row_bytes = len(raw) // height
        message = self._new(
            m.IMAGE,
            header=self._header(stamp_ns, frame_id),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=is_bigendian,
            step=row_bytes if step is None else step,
            data=np.frombuffer(raw, dtype=np.uint8),
        )
        self.write_message(topic, m.IMAGE, message, _log(stamp_ns, log_time_ns))

    def write_gps_fix(
        self,
        topic: str,
        stamp_ns: int,
        *,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        status: int = 0,
        variance_m2: Sequence[float] | None = (0.0004, 0.0004, 0.0016),
        frame_id: str = "gps",
        log_time_ns: int | None = None,
    ) -> None:
        """A sensor_msgs/NavSatFix; ``variance_m2`` (E, N, U) or None for an unknown covariance."""
        covariance = np.zeros(9)
        if variance_m2 is not None:
            covariance[[0, 4, 8]] = variance_m2
        message = self._new(
            m.NAVSATFIX,
            header=self._header(stamp_ns, frame_id),
            status=self._new("sensor_msgs/msg/NavSatStatus", status=status, service=1),
            latitude=float(lat_deg),
            longitude=float(lon_deg),
            altitude=float(alt_m),
            position_covariance=covariance,
            position_covariance_type=0 if variance_m2 is None else 2,
        )
        self.write_message(topic, m.NAVSATFIX, message, _log(stamp_ns, log_time_ns))

    def write_imu(
        self,
        topic: str,
        stamp_ns: int,
        orientation_xyzw: Sequence[float] | FloatArray,
        *,
        angular_velocity_radps: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
        linear_acceleration_mps2: Sequence[float] | FloatArray = (0.0, 0.0, 9.81),
        frame_id: str = "base_link",
        log_time_ns: int | None = None,
    ) -> None:
        """A sensor_msgs/Imu with ``orientation_xyzw`` (4,) of the IMU frame in ENU."""
        covariance = np.zeros(9)
        message = self._new(
            m.IMU,
            header=self._header(stamp_ns, frame_id),
            orientation=self._quaternion(orientation_xyzw),
            orientation_covariance=covariance,
            angular_velocity=self._vector3(angular_velocity_radps),
            angular_velocity_covariance=covariance,
            linear_acceleration=self._vector3(linear_acceleration_mps2),
            linear_acceleration_covariance=covariance,
        )
        self.write_message(topic, m.IMU, message, _log(stamp_ns, log_time_ns))

    def write_odometry(
        self,
        topic: str,
        stamp_ns: int,
        position_m: Sequence[float] | FloatArray,
        orientation_xyzw: Sequence[float] | FloatArray,
        *,
        v_mps: float = 0.0,
        omega_radps: float = 0.0,
        frame_id: str = "odom",
        child_frame_id: str = "base_link",
        log_time_ns: int | None = None,
    ) -> None:
        """A nav_msgs/Odometry: pose (3,), (4,) in ``frame_id``, twist in ``child_frame_id``."""
        pose = self._new(
            "geometry_msgs/msg/Pose",
            position=self._point(position_m),
            orientation=self._quaternion(orientation_xyzw),
        )
        twist = self._new(
            "geometry_msgs/msg/Twist",
            linear=self._vector3((v_mps, 0.0, 0.0)),
            angular=self._vector3((0.0, 0.0, omega_radps)),
        )
        message = self._new(
            m.ODOMETRY,
            header=self._header(stamp_ns, frame_id),
            child_frame_id=child_frame_id,
            pose=self._new(
                "geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)
            ),
            twist=self._new(
                "geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)
            ),
        )
        self.write_message(topic, m.ODOMETRY, message, _log(stamp_ns, log_time_ns))

    def write_twist(
        self,
        topic: str,
        stamp_ns: int,
        v_mps: float,
        omega_radps: float,
        *,
        is_stamped: bool = False,
        frame_id: str = "base_link",
    ) -> None:
        """A velocity command: geometry_msgs/Twist (logged at ``stamp_ns``) or TwistStamped."""
        twist = self._new(
            m.TWIST,
            linear=self._vector3((v_mps, 0.0, 0.0)),
            angular=self._vector3((0.0, 0.0, omega_radps)),
        )
        if is_stamped:
            message = self._new(
                m.TWIST_STAMPED, header=self._header(stamp_ns, frame_id), twist=twist
            )
            self.write_message(topic, m.TWIST_STAMPED, message, stamp_ns)
        else:
            self.write_message(topic, m.TWIST, twist, stamp_ns)

    def write_camera_info(
        self,
        topic: str,
        stamp_ns: int,
        camera: CameraModel,
        *,
        frame_id: str | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """A sensor_msgs/CameraInfo of ``camera``'s intrinsics (frame defaults to its name)."""
        k = camera.K.reshape(-1)
        p = np.zeros((3, 4))
        p[:, :3] = camera.K
        coeffs = list(camera.coeffs) or [0.0] * 5
        arrays = {"d": np.array(coeffs), "k": k, "r": np.eye(3).reshape(-1), "p": p.reshape(-1)}
        if self.encoding is MessageEncoding.ROS1:
            arrays = {key.upper(): value for key, value in arrays.items()}
        roi = self._new(
            "sensor_msgs/msg/RegionOfInterest",
            x_offset=0,
            y_offset=0,
            height=0,
            width=0,
            do_rectify=False,
        )
        message = self._new(
            m.CAMERA_INFO,
            header=self._header(stamp_ns, frame_id or camera.name),
            height=camera.height,
            width=camera.width,
            distortion_model=_ROS_DISTORTION[camera.distortion],
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )
        self.write_message(topic, m.CAMERA_INFO, message, _log(stamp_ns, log_time_ns))

    def write_tf_static(
        self, stamp_ns: int, transforms: Sequence[StaticTransform], *, topic: str = "/tf_static"
    ) -> None:
        """A tf2_msgs/TFMessage of fixed transforms ``T_parent_child``."""
        stamped = []
        for t in transforms:
            transform = self._new(
                "geometry_msgs/msg/Transform",
                translation=self._vector3(t.T_parent_child[:3, 3]),
                rotation=self._quaternion(quaternion_from_rotation(t.T_parent_child[:3, :3])),
            )
            stamped.append(
                self._new(
                    "geometry_msgs/msg/TransformStamped",
                    header=self._header(stamp_ns, t.parent),
                    child_frame_id=t.child,
                    transform=transform,
                )
            )
        message = self._new(m.TF_MESSAGE, transforms=stamped)
        self.write_message(topic, m.TF_MESSAGE, message, stamp_ns)


def _log(stamp_ns: int, log_time_ns: int | None) -> int:
    return stamp_ns if log_time_ns is None else log_time_ns
