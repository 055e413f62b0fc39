"""RecordingWriter -> Recording round trips in every format and sink; fast path vs rosbags."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from topomap.errors import RecordingError
from topomap.geometry.camera import CameraModel, Distortion
from topomap.geometry.frames import make_transform, quaternion_from_yaw, rotation_from_rpy
from topomap.ingest import messages as m
from topomap.ingest.mcap_file import McapFileSink
from topomap.ingest.messages import StaticTransform
from topomap.ingest.recording import (
    RawMessage,
    Recording,
    RecordingFormat,
    TopicInfo,
    content_sha256,
    detect_format,
)
from topomap.ingest.wire import parse_fast
from topomap.ingest.writer import RecordingWriter

T0 = 1_600_000_000_123_456_789
CAMERA = CameraModel(
    "front",
    640,
    480,
    500.0,
    501.0,
    319.5,
    239.5,
    Distortion.RADTAN,
    (0.1, -0.05, 0.001, 0.002, 0.01),
)
T_BASE_MOUNT = make_transform(rotation_from_rpy(0.0, 0.2, 0.3), np.array([0.3, 0.0, 0.5]))
T_MOUNT_OPTICAL = make_transform(rotation_from_rpy(-np.pi / 2, 0.0, -np.pi / 2), np.zeros(3))


def write_everything(path: Path, fmt: RecordingFormat, **kwargs: str) -> Path:
    with RecordingWriter(path, fmt, **kwargs) as writer:
        fill(writer)
    return path


def fill(w: RecordingWriter) -> None:
    """Every message type the writer builds: one tf_static and CameraInfo, 20 of the others."""
    w.write_tf_static(
        T0,
        [
            StaticTransform("base_link", "mount", T_BASE_MOUNT),
            StaticTransform("mount", "front_optical", T_MOUNT_OPTICAL),
        ],
    )
    w.write_camera_info("/front/camera_info", T0, CAMERA, frame_id="front_optical")
    for i in range(20):
        t = T0 + i * 50_000_000
        w.write_gps_fix(
            "/gps/fix",
            t,
            lat_deg=45.5 + i * 1e-6,
            lon_deg=-73.6,
            alt_m=30.0 + i,
            status=i % 3 - 1,
            variance_m2=None if i % 2 else (0.1, 0.2, 0.3),
            log_time_ns=t + 7,
        )
        w.write_imu(
            "/imu/data",
            t,
            quaternion_from_yaw(0.1 * i),
            angular_velocity_radps=(0.01, 0.02, 0.1 * i),
            frame_id="imu_link",
        )
        w.write_odometry(
            "/odom",
            t,
            (i, 2.0 * i, 0.5),
            quaternion_from_yaw(-0.2 * i),
            v_mps=0.3 * i,
            omega_radps=-0.1 * i,
            child_frame_id="base_footprint",
        )
        w.write_twist("/cmd_vel", t, 0.5, -0.25 * i)
        w.write_twist("/cmd_stamped", t, -0.5, 0.25 * i, is_stamped=True)
        w.write_compressed_image("/front/compressed", t, bytes([i]) * 10, "jpeg")
        w.write_image("/front/raw", t, np.full((2, 3, 3), i, np.uint8), "rgb8")


FORMATS = [
    (RecordingFormat.ROS1, "run.bag"),
    (RecordingFormat.ROS2_SQLITE3, "run_db3"),
    (RecordingFormat.ROS2_MCAP, "run_mcap"),
]


def write_mcap_file(
    path: Path, flush_every_s: float = 1.0, chunk_size_bytes: int = 1 << 20
) -> McapFileSink:
    sink = McapFileSink(path, flush_every_s=flush_every_s, chunk_size_bytes=chunk_size_bytes)
    with RecordingWriter(sink) as writer:
        fill(writer)
    return sink


@pytest.fixture(
    params=[
        *FORMATS,
        (RecordingFormat.ROS2_MCAP, "bare.mcap"),
        (RecordingFormat.ROS2_MCAP, "sink.mcap"),
    ],
    ids=["ros1", "db3", "mcap", "bare-mcap", "mcap-file-sink"],
)
def recording_path(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    fmt, name = request.param
    assert isinstance(fmt, RecordingFormat) and isinstance(name, str)
    if name == "bare.mcap":
        folder = write_everything(tmp_path / "folder", fmt)
        shutil.copy(next(folder.glob("*.mcap")), tmp_path / name)
        return tmp_path / name
    if name == "sink.mcap":
        write_mcap_file(tmp_path / name)
        return tmp_path / name
    return write_everything(tmp_path / name, fmt)


def test_topics_types_and_counts_survive(recording_path: Path) -> None:
    with Recording.open(recording_path) as recording:
        types = {t.name: (t.msgtype, t.count) for t in recording.topics.values()}
    assert types == {
        "/tf_static": (m.TF_MESSAGE, 1),
        "/front/camera_info": (m.CAMERA_INFO, 1),
        "/gps/fix": (m.NAVSATFIX, 20),
        "/imu/data": (m.IMU, 20),
        "/odom": (m.ODOMETRY, 20),
        "/cmd_vel": (m.TWIST, 20),
        "/cmd_stamped": (m.TWIST_STAMPED, 20),
        "/front/compressed": (m.COMPRESSED_IMAGE, 20),
        "/front/raw": (m.IMAGE, 20),
    }


def values_equal(a: object, b: object) -> bool:
    for name in a.__dataclass_fields__:  # type: ignore[attr-defined]
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif x != y:
            return False
    return True


def test_fast_path_equals_rosbags_deserialisation(recording_path: Path) -> None:
    slow: dict[str, Callable[[object, RawMessage], object]] = {
        m.NAVSATFIX: lambda msg, raw: m.parse_gps_fix(msg),
        m.IMU: lambda msg, raw: m.parse_imu(msg),
        m.ODOMETRY: lambda msg, raw: m.parse_odometry(msg),
        m.TWIST: lambda msg, raw: m.parse_twist(msg, raw.msgtype, raw.log_time_ns),
        m.TWIST_STAMPED: lambda msg, raw: m.parse_twist(msg, raw.msgtype, raw.log_time_ns),
    }
    checked = 0
    with Recording.open(recording_path) as recording:
        for raw in recording.iter_raw(
            ["/gps/fix", "/imu/data", "/odom", "/cmd_vel", "/cmd_stamped"]
        ):
            fast = parse_fast(raw.data, raw.msgtype, recording.is_ros2, raw.log_time_ns)
            reference = slow[raw.msgtype](recording.deserialize(raw), raw)
            assert fast is not None, raw.msgtype
            assert values_equal(fast, reference), (raw.msgtype, fast, reference)
            checked += 1
            # A message cut short is refused, not misread.
            assert parse_fast(raw.data[:-8], raw.msgtype, recording.is_ros2, 0) is None
    assert checked == 100


def test_big_endian_cdr_falls_back() -> None:
    data = bytes([0, 0, 0, 0]) + bytes(48)
    assert parse_fast(data, m.TWIST, True, 0) is None


def test_values_written_are_read_back(recording_path: Path) -> None:
    with Recording.open(recording_path) as recording:
        fixes = [
            m.parse_gps_fix(recording.deserialize(r)) for r in recording.iter_raw(["/gps/fix"])
        ]
        odom = [m.parse_odometry(recording.deserialize(r)) for r in recording.iter_raw(["/odom"])]
        info = [
            m.parse_camera_info(recording.deserialize(r))
            for r in recording.iter_raw(["/front/camera_info"])
        ]
        tf = [
            t
            for r in recording.iter_raw(["/tf_static"])
            for t in m.parse_tf_message(recording.deserialize(r))
        ]
        stamps = [
            (recording.header_stamp_ns(r), m.stamp_ns(recording.deserialize(r)), r.log_time_ns)
            for r in recording.iter_raw(["/front/compressed", "/front/raw", "/gps/fix"])
        ]
    assert [f.status for f in fixes[:4]] == [-1, 0, 1, -1]
    assert not fixes[0].has_fix and fixes[1].has_fix
    assert np.isnan(fixes[1].variance_m2).all()
    np.testing.assert_allclose(fixes[2].variance_m2, [0.1, 0.2, 0.3])
    assert fixes[3].alt_m == 33.0 and fixes[3].stamp_ns == T0 + 150_000_000
    assert odom[4].position_m.tolist() == [4.0, 8.0, 0.5]
    assert odom[4].v_mps == pytest.approx(1.2) and odom[4].child_frame_id == "base_footprint"
    intrinsics = info[0].intrinsics
    assert (intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.cy) == (
        640,
        480,
        500.0,
        239.5,
    )
    assert intrinsics.distortion is Distortion.RADTAN and intrinsics.coeffs == CAMERA.coeffs
    assert info[0].frame_id == "front_optical"
    T = m.chain_transform(tf, "base_link", "front_optical")
    assert T is not None
    np.testing.assert_allclose(T, T_BASE_MOUNT @ T_MOUNT_OPTICAL, atol=1e-12)
    assert m.chain_transform(tf, "base_link", "nowhere") is None
    for header, deserialised, log in stamps:
        assert header == deserialised
        assert log - header in (0, 7)  # GPS was logged 7 ns after its stamp


def test_format_detection_and_content_hash(tmp_path: Path) -> None:
    paths = {fmt: write_everything(tmp_path / name, fmt) for fmt, name in FORMATS}
    for fmt, path in paths.items():
        assert detect_format(path) is fmt
    hashes = {content_sha256(p) for p in paths.values()}
    assert len(hashes) == 3
    copy = tmp_path / "copy.bag"
    shutil.copy(paths[RecordingFormat.ROS1], copy)
    assert content_sha256(copy) == content_sha256(paths[RecordingFormat.ROS1])
    with pytest.raises(RecordingError, match=r"notes.txt: is not a recording"):
        (tmp_path / "notes.txt").write_text("x")
        detect_format(tmp_path / "notes.txt")
    with pytest.raises(RecordingError, match=r"missing.bag: does not exist"):
        Recording.open(tmp_path / "missing.bag")


def test_mcap_file_sink_reads_back_as_the_ros2_bag_folder_does(tmp_path: Path) -> None:
    folder = write_everything(tmp_path / "folder", RecordingFormat.ROS2_MCAP)
    sink = write_mcap_file(tmp_path / "run.mcap", flush_every_s=0.25, chunk_size_bytes=512)
    assert detect_format(sink.path) is RecordingFormat.ROS2_MCAP
    read: list[tuple[dict[str, TopicInfo], list[tuple[str, str, int, bytes]], tuple[int, ...]]] = []
    for path in (folder, sink.path):
        with Recording.open(path) as recording:
            topics = dict(recording.topics)
            raw = [
                (r.topic, r.msgtype, r.log_time_ns, bytes(r.data))
                for r in recording.iter_raw(list(topics))
            ]
            span = (recording.start_ns, recording.end_ns, recording.message_count)
        read.append((topics, raw, span))
    (bag_topics, bag_raw, bag_span), (file_topics, file_raw, file_span) = read
    assert file_topics == bag_topics
    assert file_span == bag_span
    assert len(file_raw) == 142
    assert file_raw == bag_raw  # the same bytes, in the same order
    assert sink.topic_counts == {t.name: t.count for t in bag_topics.values()}
    assert sink.message_count == 142


def test_writer_over_a_sink_takes_no_format_of_its_own(tmp_path: Path) -> None:
    sink = McapFileSink(tmp_path / "run.mcap")
    with pytest.raises(TypeError, match=r"the sink brings its own format"):
        RecordingWriter(sink, RecordingFormat.ROS1)  # type: ignore[call-overload]
    with pytest.raises(TypeError, match=r"a path needs its format"):
        RecordingWriter(tmp_path / "run.bag")  # type: ignore[call-overload]
    assert not (tmp_path / "run.mcap").exists() and not (tmp_path / "run.bag").exists()


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_compressed_ros1_chunks_read_back(tmp_path: Path, compression: str) -> None:
    path = write_everything(
        tmp_path / "run.bag", RecordingFormat.ROS1, ros1_compression=compression
    )
    with Recording.open(path) as recording:
        assert sum(1 for _ in recording.iter_raw(["/imu/data"])) == 20


def test_writer_refuses_to_overwrite_or_mix_types(tmp_path: Path) -> None:
    path = write_everything(tmp_path / "run.bag", RecordingFormat.ROS1)
    with pytest.raises(RecordingError, match=r"run.bag: exists already"):
        RecordingWriter(path, RecordingFormat.ROS1)
    with (
        pytest.raises(
            RecordingError, match=r"topic '/x' already carries 'geometry_msgs/msg/Twist'"
        ),
        RecordingWriter(tmp_path / "b.bag", RecordingFormat.ROS1) as w,
    ):
        w.write_twist("/x", T0, 1.0, 0.0)
        w.write_imu("/x", T0, (0.0, 0.0, 0.0, 1.0))
    assert not (tmp_path / "b.bag").exists()  # the failed write was removed


def test_missing_topic_lists_topics_with_types(tmp_path: Path) -> None:
    path = write_everything(tmp_path / "run.bag", RecordingFormat.ROS1)
    with (
        Recording.open(path) as recording,
        pytest.raises(
            RecordingError,
            match=r"no IMU topic '/imu'; topics present: /cmd_stamped "
            r"\(geometry_msgs/msg/TwistStamped\), /cmd_vel \(geometry_msgs/msg/Twist\)",
        ),
    ):
        recording.require_topic("/imu", (m.IMU,), "IMU")
    with (
        Recording.open(path) as recording,
        pytest.raises(
            RecordingError,
            match=r"GPS topic '/odom' has type 'nav_msgs/msg/Odometry'; expected one of "
            r"\['sensor_msgs/msg/NavSatFix'\]",
        ),
    ):
        recording.require_topic("/odom", (m.NAVSATFIX,), "GPS")
