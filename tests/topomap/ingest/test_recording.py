"""topomap.ingest.recording: RecordingWriter -> Recording round trips in every format and sink."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from every_message import CAMERA, FORMATS, T0, T_BASE_MOUNT, T_MOUNT_OPTICAL, write_everything

from topomap.errors import RecordingError
from topomap.geometry.camera import Distortion
from topomap.ingest import messages as m
from topomap.ingest.recording import Recording, RecordingFormat, content_sha256, detect_format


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
