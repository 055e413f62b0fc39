"""Every recording in ../shared/data/real-bags (see its SOURCES.md) is read as it really is."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from ingest_recordings import real_bags

from topomap.errors import RecordingError
from topomap.ingest import messages as m
from topomap.ingest.images import decode_image_message
from topomap.ingest.pipeline import IngestOptions, ingest_recording
from topomap.ingest.recording import Recording, RecordingFormat
from topomap.ingest.sync import clock_offset_ns
from topomap.robot_config import load_robot_config
from topomap.store import Store

HUSKY = Path(__file__).resolve().parents[3] / "data" / "robots" / "husky-oakd.yaml"
DAY_S = 86_400.0


def decode_all(path: Path) -> dict[str, np.ndarray]:
    """Topic -> decoded pixels of its first image."""
    out: dict[str, np.ndarray] = {}
    with Recording.open(path) as recording:
        topics = [t.name for t in recording.topics.values() if t.msgtype in m.IMAGE_TYPES]
        for raw in recording.iter_raw(topics):
            out.setdefault(raw.topic, decode_image_message(raw.msgtype, recording.deserialize(raw)))
    return out


def test_ctu_raw_images_decode_to_their_shapes() -> None:
    images = decode_all(real_bags() / "ctu-spot-images" / "raw.bag")
    assert images["/spot/camera/frontleft/image"].shape == (480, 640)  # mono8, is_bigendian=1
    assert images["/spot/camera/hand_color/image"].shape == (480, 640, 3)  # rgb8, is_bigendian=1
    assert images["/spot/camera/hand_mono/image"].shape == (171, 224)
    depth = images["/spot/depth/frontleft/image"]
    assert depth.shape == (240, 424) and depth.dtype == np.uint16 and depth.max() > 1000


def test_ctu_jpeg_compressed_bgr8_has_the_raw_rgb8_colours() -> None:
    raw = decode_all(real_bags() / "ctu-spot-images" / "raw.bag")
    compressed = decode_all(real_bags() / "ctu-spot-images" / "compressed.bag")
    rgb = raw["/spot/camera/hand_color/image"].astype(np.int64)  # 'rgb8'
    jpeg = compressed["/spot/camera/hand_color/image/compressed"].astype(
        np.int64
    )  # 'rgb8; jpeg compressed bgr8'
    assert jpeg.shape == rgb.shape
    # The same frame: where red clearly exceeds blue in the raw image, it does in the JPEG too.
    redder = (rgb[..., 0] - rgb[..., 2]) > 40
    assert redder.sum() > 1000
    assert np.mean(jpeg[redder, 0] > jpeg[redder, 2]) > 0.95
    assert np.abs(rgb - jpeg).mean() < 0.7 * np.abs(rgb - jpeg[..., ::-1]).mean()
    mono_raw = raw["/spot/camera/frontleft/image"].astype(np.int64)
    mono_jpeg = compressed["/spot/camera/frontleft/image/compressed"].astype(
        np.int64
    )  # 'mono8; jpeg compressed '
    assert mono_jpeg.shape == (480, 640) and np.abs(mono_raw - mono_jpeg).mean() < 3.0


def test_ctu_png_and_compressed_depth_are_lossless() -> None:
    raw = decode_all(real_bags() / "ctu-spot-images" / "raw.bag")["/spot/depth/frontleft/image"]
    png = decode_all(real_bags() / "ctu-spot-images" / "compressed.bag")[
        "/spot/depth/frontleft/image/compressed"
    ]  # '16UC1; png compressed '
    depth = decode_all(real_bags() / "ctu-spot-images" / "compressedDepth.bag")[
        "/spot/depth/frontleft/image/compressedDepth"
    ]  # '16UC1; compressedDepth'
    np.testing.assert_array_equal(png, raw)
    np.testing.assert_array_equal(depth, raw)


def test_ctu_header_stamps_are_287_days_before_bag_time() -> None:
    with Recording.open(real_bags() / "ctu-spot-images" / "compressed.bag") as recording:
        pairs = [
            (recording.header_stamp_ns(raw), raw.log_time_ns)
            for raw in recording.iter_raw(list(recording.topics))
        ]
    header, log = (np.array(x, dtype=np.int64) for x in zip(*pairs, strict=True))
    offset_days = clock_offset_ns(header, log) / 1e9 / DAY_S
    assert -288 < offset_days < -286


def test_terra_db3_bgr8_images_with_step_zero_decode() -> None:
    folder = real_bags() / "terra-ros2-db3-camera" / "rosbag2_2020_08_27-10_07_41"
    with Recording.open(folder) as recording:
        assert recording.format is RecordingFormat.ROS2_SQLITE3
        shapes = set()
        count = 0
        for raw in recording.iter_raw(["/camera"]):
            message = recording.deserialize(raw)
            assert message.step == 0  # type: ignore[attr-defined]
            pixels = decode_image_message(raw.msgtype, message)
            shapes.add(pixels.shape)
            assert recording.header_stamp_ns(raw) == m.stamp_ns(message)
            count += 1
    assert count == 93 and shapes == {(64, 64, 3)}
    # bgr8 turned into RGB: the first pixel's channels are the message's bytes reversed.
    assert pixels[0, 0].tolist() == list(message.data[:3][::-1])  # type: ignore[attr-defined]


def test_jackal_odometry_and_imu_are_parsed() -> None:
    path = real_bags() / "rl-jackal-odom-imu" / "test2.bag"
    with Recording.open(path) as recording:
        odom = [
            m.parse_odometry(recording.deserialize(r))
            for r in recording.iter_raw(["/jackal_velocity_controller/odom"])
        ]
        imu = [m.parse_imu(recording.deserialize(r)) for r in recording.iter_raw(["/imu/data"])]
    assert len(odom) == 3060 and len(imu) == 3061
    x = np.array([o.position_m[0] for o in odom])
    y = np.array([o.position_m[1] for o in odom])
    assert x.min() == pytest.approx(-9.1, abs=0.1) and x.max() == pytest.approx(3.7, abs=0.1)
    assert y.min() == pytest.approx(-1.9, abs=0.1) and y.max() == pytest.approx(23.1, abs=0.1)
    assert max(o.v_mps for o in odom) == pytest.approx(1.99, abs=0.01)
    assert odom[0].frame_id == "odom" and odom[0].child_frame_id == "base_link"
    assert all(i.frame_id == "base_link" for i in imu)
    assert all(abs(np.linalg.norm(i.orientation_xyzw) - 1) < 1e-9 for i in imu)
    # Epoch-near-zero clock: the header stamps are 47 s after 1970-01-01.
    assert 47e9 < odom[0].stamp_ns < 49e9


def test_jackal_without_gps_is_refused_listing_its_topics(tmp_path: Path) -> None:
    path = real_bags() / "rl-jackal-odom-imu" / "test2.bag"
    with (
        Store.open(tmp_path / "s.sqlite") as store,
        pytest.raises(
            RecordingError,
            match=r"no GPS topic '/gps/fix'; topics present: /imu/data \(sensor_msgs/msg/Imu\), "
            r"/jackal_velocity_controller/odom \(nav_msgs/msg/Odometry\)",
        ),
    ):
        ingest_recording(store, path, load_robot_config(HUSKY), site="s", map_name="m")


def test_stationary_gps_gives_a_few_nodes_not_one_per_fix(tmp_path: Path) -> None:
    path = real_bags() / "rviz-satellite-gps-static" / "sample.bag"
    with Store.open(tmp_path / "s.sqlite") as store:
        result = ingest_recording(
            store,
            path,
            load_robot_config(HUSKY),
            site="philadelphia",
            map_name="static",
            options=IngestOptions(with_images=False),
        )
        info = store.get_map("static")
    summary = result.summary
    assert summary["messages_read"] == 151
    assert summary["skipped"] == {}
    assert 1 <= summary["nodes"] <= 10  # type: ignore[operator]
    assert summary["heading_source"] == "gps-track"
    assert summary["images"] == 0
    assert info.origin.lat_deg == pytest.approx(39.95112, abs=1e-4)
    assert info.origin.lon_deg == pytest.approx(-75.18993, abs=1e-4)


def test_talker_mcap_folder_and_bare_file_read_alike(tmp_path: Path) -> None:
    folder = real_bags() / "rosbag2-talker-mcap" / "talker"
    bare = tmp_path / "talker.mcap"
    shutil.copy(folder / "talker.mcap", bare)
    texts = []
    for source in (folder, bare):
        with Recording.open(source) as recording:
            assert recording.format is RecordingFormat.ROS2_MCAP
            assert recording.topics["/topic"].msgtype == "std_msgs/msg/String"
            assert recording.topics["/topic"].count == 10
            texts.append(
                [
                    recording.deserialize(r).data  # type: ignore[attr-defined]
                    for r in recording.iter_raw(["/topic"])
                ]
            )
    assert texts[0] == texts[1] and len(texts[0]) == 10
    assert texts[0][0] == "Hello, world! 0"


def test_rosbagjs_lz4_and_bz2_give_the_same_twist_commands() -> None:
    commands = []
    for name in ("example-lz4.bag", "example-bz2.bag"):
        with Recording.open(real_bags() / "rosbagjs-compressed" / name) as recording:
            info = recording.require_topic("/turtle1/cmd_vel", m.TWIST_TYPES, "command")
            assert info.count == 357
            commands.append(
                [
                    m.parse_twist(recording.deserialize(r), r.msgtype, r.log_time_ns)
                    for r in recording.iter_raw(["/turtle1/cmd_vel"])
                ]
            )
    assert commands[0] == commands[1]
    v = np.array([c.v_mps for c in commands[0]])
    omega = np.array([c.omega_radps for c in commands[0]])
    assert v.min() == -2.0 and v.max() == 2.0 and omega.min() == -2.0 and omega.max() == 2.0


def test_rosbagjs_tf_static_is_parsed() -> None:
    with Recording.open(real_bags() / "rosbagjs-compressed" / "example-lz4.bag") as recording:
        transforms = [
            t
            for r in recording.iter_raw(["/tf_static"])
            for t in m.parse_tf_message(recording.deserialize(r))
        ]
    assert transforms
    for t in transforms:
        assert t.T_parent_child.shape == (4, 4)
        np.testing.assert_allclose(
            t.T_parent_child[:3, :3] @ t.T_parent_child[:3, :3].T, np.eye(3), atol=1e-9
        )
