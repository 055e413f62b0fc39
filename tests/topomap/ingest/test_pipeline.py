from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from ingest_recordings import SUFFIX, Drive, write_drive

from topomap.errors import RecordingError
from topomap.ingest.pipeline import IngestOptions, IngestResult, ingest_recording
from topomap.ingest.recording import RecordingFormat
from topomap.model import EdgeKind
from topomap.robot_config import RobotConfig
from topomap.store import Store

DAY_NS = 86_400 * 10**9


def ingest(store: Store, path: Path, robot: RobotConfig, **options: Any) -> IngestResult:
    return ingest_recording(
        store,
        path,
        robot,
        site="test",
        map_name="m",
        options=IngestOptions(**options),
    )


def summary_of(result: IngestResult) -> dict[str, Any]:
    return result.summary


def store_state(store: Store) -> tuple[object, ...]:
    """Everything a failed ingest must leave unchanged."""
    maps = store.list_maps()
    state: list[object] = [[m.name for m in maps]]
    for info in maps:
        built = store.load_built(info.id)
        state.append([r.sha256 for r in store.recordings(info.id)])
        state.append(None if built is None else (built.topo.num_nodes, built.topo.num_edges))
    return tuple(state)


def decode_bgr(data: bytes) -> np.ndarray:
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None
    return np.asarray(decoded)


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    with Store.open(tmp_path / "store.sqlite") as opened:
        yield opened


def test_three_formats_give_identical_maps(tmp_path: Path, robot: RobotConfig) -> None:
    results = {}
    for fmt in RecordingFormat:
        path = write_drive(tmp_path / SUFFIX[fmt], fmt, robot)
        with Store.open(tmp_path / f"{fmt.value}.sqlite") as store:
            result = ingest(store, path, robot)
            info = store.get_map("m")
            built = store.load_built(info.id)
            assert built is not None
            images = {
                (r.node_index, r.camera): (r.stamp_ns, r.data)
                for node in range(int(built.topo.visited_mask.sum()))
                for r in store.node_images(info.id, node)
            }
            samples = store.samples(result.recording_id)
            results[fmt] = (built, images, samples, summary_of(result))
    reference, ref_images, ref_samples, ref_summary = results[RecordingFormat.ROS1]
    # 30 m around a 4 m circle with d = 1 m: one node per metre, driven edges between them.
    assert ref_summary["nodes"] == 28
    assert ref_summary["edges"]["driven"] == 27
    assert ref_summary["heading_source"] == "imu"
    assert ref_summary["skipped"] == {}
    assert len(ref_images) == 3 * 28
    assert len(ref_samples) == 150  # 30 s at 5 Hz
    for fmt, (built, images, samples, summary) in results.items():
        for name in (
            "positions",
            "orientations",
            "node_kinds",
            "stamps_ns",
            "edges",
            "edge_kinds",
            "edge_states",
            "edge_visibility",
        ):
            np.testing.assert_array_equal(
                getattr(built.topo, name),
                getattr(reference.topo, name),
                err_msg=f"{fmt.value}: {name}",
            )
        np.testing.assert_array_equal(built.visibility.viewer, reference.visibility.viewer)
        np.testing.assert_array_equal(built.visibility.pixel, reference.visibility.pixel)
        assert images == ref_images, fmt
        assert [(s.stamp_ns, s.cmd_v_mps, s.image_stamps_ns) for s in samples] == [
            (s.stamp_ns, s.cmd_v_mps, s.image_stamps_ns) for s in ref_samples
        ]
        assert summary["edges"] == ref_summary["edges"]
        # Every node image was predicted during the first pass: the file was read once.
        assert summary["images_read_twice"] == 0


def test_node_images_keep_jpeg_bytes_and_colour_order(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot)
    ingest(store, path, robot)
    info = store.get_map("m")
    records = {r.camera: r for r in store.node_images(info.id, 3)}
    assert set(records) == {"left", "front", "right"}
    for camera, rgb in (
        ("left", (200, 30, 30)),
        ("front", (30, 200, 30)),
        ("right", (30, 30, 200)),
    ):
        record = records[camera]
        assert record.encoding == "jpeg" and (record.width, record.height) == (56, 56)
        bgr = decode_bgr(record.data)
        np.testing.assert_allclose(bgr[2, 2][::-1], rgb, atol=12)


def test_raw_bgr8_images_are_stored_as_png_in_rgb_order(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "raw.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=6.0, raw_encoding="bgr8"),
    )
    ingest(store, path, robot)
    record = store.node_images(store.get_map("m").id, 1)[0]
    assert record.encoding == "png"
    bgr = decode_bgr(record.data)
    expected = {"left": (200, 30, 30), "front": (30, 200, 30), "right": (30, 30, 200)}
    assert tuple(bgr[2, 2][::-1]) == expected[record.camera]


def test_second_recording_extends_the_map_keeping_old_nodes(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    first = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot)
    second = write_drive(
        tmp_path / "b.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(start_ns=Drive().start_ns + DAY_NS, centre_offset_m=(3.0, 0.0)),
    )
    ingest(store, first, robot)
    info = store.get_map("m")
    before = store.load_built(info.id)
    assert before is not None
    result = ingest(store, second, robot)
    after = store.load_built(info.id)
    assert after is not None
    n = before.topo.num_nodes
    np.testing.assert_array_equal(after.topo.positions[:n], before.topo.positions[:n])
    assert summary_of(result)["first_new_node"] == n
    assert summary_of(result)["nodes"] == 28
    # The second drive overlaps the first, so neighbour edges join the two recordings.
    edges = after.topo.edges
    crossing = (edges[:, 0] < n) & (edges[:, 1] >= n)
    kinds = after.topo.edge_kinds[crossing]
    assert np.sum(kinds == EdgeKind.NEIGHBOUR.code) > 0
    assert np.sum(kinds == EdgeKind.DRIVEN.code) == 0
    assert len(store.recordings(info.id)) == 2


def test_same_recording_twice_is_added_once(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=8.0))
    first = ingest(store, path, robot)
    copy = tmp_path / "copy.bag"
    shutil.copy(path, copy)
    second = ingest(store, copy, robot)
    assert not first.is_duplicate and second.is_duplicate
    assert second.recording_id == first.recording_id
    assert len(store.recordings(store.get_map("m").id)) == 1


def test_missing_gps_topic_lists_topics_with_types(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    with pytest.raises(
        RecordingError,
        match=r"no GPS topic '/fix'; topics present: .*"
        r"/cam_front/image/compressed \(sensor_msgs/msg/CompressedImage\), .*"
        r"/gps/fix \(sensor_msgs/msg/NavSatFix\)",
    ):
        ingest(store, path, robot, gps_topic="/fix")
    assert store.list_maps() == []


def test_config_camera_missing_from_recording_names_both(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=2.0, cameras=("left", "front")),
    )
    with pytest.raises(
        RecordingError,
        match=r"run.bag: robot 'sim-husky' camera 'right' needs "
        r"image topic '/cam_right/image/compressed', which this recording lacks",
    ):
        ingest(store, path, robot)
    assert store.list_maps() == []


def test_camera_topic_override_and_pose_only_map(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=6.0, cameras=("left", "front")),
    )
    with pytest.raises(RecordingError, match=r"--camera names \['rear'\]"):
        ingest(store, path, robot, camera_topics={"rear": "/x"})
    result = ingest(store, path, robot, with_images=False)
    assert summary_of(result)["images"] == 0 and summary_of(result)["nodes"] == 6


def test_unknown_compressed_format_names_topic_and_encoding(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=2.0, image_format="webp"),
    )
    with pytest.raises(
        RecordingError,
        match=r"topic '/cam_\w+/image/compressed' \(encoding "
        r"'webp'\): compressed format 'webp' is not supported",
    ):
        ingest(store, path, robot)
    assert store.list_maps() == []


def test_unknown_raw_encoding_names_topic_and_encoding(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.db3",
        RecordingFormat.ROS2_SQLITE3,
        robot,
        Drive(duration_s=2.0, raw_encoding="32FC3"),
    )
    with pytest.raises(
        RecordingError,
        match=r"topic '/cam_\w+/image/compressed' \(encoding "
        r"'32FC3'\): encoding '32FC3' is not supported; supported: .*bayer_rggb8",
    ):
        ingest(store, path, robot)


def test_fixes_without_fix_are_skipped_and_counted(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=10.0, no_fix_every=4)
    )
    result = ingest(store, path, robot)
    assert summary_of(result)["skipped"] == {"GPS fixes: no fix (status < 0)": 25}
    # The first fix is one without a fix, so the track starts 0.1 s late: 9 nodes, not 10.
    assert summary_of(result)["nodes"] == 9


def test_gps_with_no_fix_at_all_is_an_error(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0, gps_status=-1)
    )
    with pytest.raises(
        RecordingError, match=r"GPS topic '/gps/fix': no message has a fix \(of 20\)"
    ):
        ingest(store, path, robot)
    assert store.list_maps() == []


def test_header_stamps_are_used_and_offsets_reported(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    offset_ns = -287 * DAY_NS
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=10.0, header_offset_ns=offset_ns),
    )
    result = ingest(store, path, robot)
    offsets = summary_of(result)["time_offsets_s"]
    assert offsets == {t: pytest.approx(offset_ns / 1e9) for t in offsets}
    assert set(offsets) >= {"/gps/fix", "/cam_front/image/compressed", "/imu/data"}
    assert summary_of(result)["clock_warnings"] == []
    built = store.load_built(store.get_map("m").id)
    assert built is not None
    assert built.topo.stamps_ns[0] == Drive().start_ns + offset_ns
    # Bare Twist commands have no header; they are moved onto the header clock too.
    samples = store.samples(result.recording_id)
    assert all(s.cmd_v_mps == 1.0 for s in samples[5:-5])
    assert summary_of(result)["images"] == 30


def test_interrupt_mid_ingest_leaves_store_unchanged(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    first = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=8.0))
    second = write_drive(
        tmp_path / "b.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=8.0, start_ns=Drive().start_ns + DAY_NS),
    )
    ingest(store, first, robot)
    before = store_state(store)

    def interrupt(messages: int, images: int) -> None:
        if images:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ingest_recording(store, second, robot, site="test", map_name="m", progress=interrupt)
    assert store_state(store) == before
    with pytest.raises(KeyboardInterrupt):
        ingest_recording(store, second, robot, site="test", map_name="new", progress=interrupt)
    assert store_state(store) == before


def test_truncated_bag_names_file_and_commits_nothing(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=6.0))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match=rf"{path}: cannot be read"):
        ingest(store, path, robot)
    assert store.list_maps() == []


def test_unindexed_ros1_bag_names_file(store: Store, robot: RobotConfig, tmp_path: Path) -> None:
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # what a recorder killed before writing its index leaves
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=rf"{path}: cannot be read .*not indexed"):
        ingest(store, path, robot)
    assert store.list_maps() == []


def test_corrupt_db3_names_file_and_commits_nothing(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    folder = write_drive(
        tmp_path / "run", RecordingFormat.ROS2_SQLITE3, robot, Drive(duration_s=4.0)
    )
    db3 = next(folder.glob("*.db3"))
    data = bytearray(db3.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 4096] = b"\xff" * 4096
    db3.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=rf"{folder}: .*(corrupt|cannot be read)"):
        ingest(store, folder, robot)
    assert store.list_maps() == []


def test_truncated_bare_mcap_names_file(store: Store, robot: RobotConfig, tmp_path: Path) -> None:
    folder = write_drive(tmp_path / "run", RecordingFormat.ROS2_MCAP, robot, Drive(duration_s=4.0))
    bare = tmp_path / "bare.mcap"
    data = next(folder.glob("*.mcap")).read_bytes()
    bare.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(RecordingError, match=rf"{bare}: cannot be read"):
        ingest(store, bare, robot)
    assert store.list_maps() == []


def test_bare_mcap_gives_the_same_map_as_its_folder(tmp_path: Path, robot: RobotConfig) -> None:
    folder = write_drive(tmp_path / "run", RecordingFormat.ROS2_MCAP, robot, Drive(duration_s=8.0))
    bare = tmp_path / "bare.mcap"
    shutil.copy(next(folder.glob("*.mcap")), bare)
    maps = []
    for source, name in ((folder, "a"), (bare, "b")):
        with Store.open(tmp_path / f"{name}.sqlite") as store:
            ingest(store, source, robot)
            built = store.load_built(store.get_map("m").id)
            assert built is not None
            maps.append(built.topo)
    np.testing.assert_array_equal(maps[0].positions, maps[1].positions)
    np.testing.assert_array_equal(maps[0].edges, maps[1].edges)


def test_gps_track_heading_when_no_imu(store: Store, robot: RobotConfig, tmp_path: Path) -> None:
    path = write_drive(
        tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=10.0, with_imu=False)
    )
    result = ingest(store, path, robot)
    assert summary_of(result)["heading_source"] == "gps-track"
    built = store.load_built(store.get_map("m").id)
    assert built is not None
    yaw = 2 * np.arctan2(built.topo.orientations[:5, 2], built.topo.orientations[:5, 3])
    # Driving a circle counter-clockwise from the origin heading east: yaw = s / R.
    stamps_s = (built.topo.stamps_ns[1:5] - Drive().start_ns) / 1e9
    np.testing.assert_allclose(np.cos(yaw[1:] - stamps_s / 4.0), 1.0, atol=1e-3)


def test_robot_without_camera_intrinsics_uses_camera_info(
    tmp_path: Path, robot: RobotConfig
) -> None:
    specs = tuple(replace(spec, intrinsics=None) for spec in robot.cameras)
    no_intrinsics = replace(robot, cameras=specs)
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, robot, Drive(duration_s=4.0))
    with Store.open(tmp_path / "s.sqlite") as store:
        result = ingest(store, path, no_intrinsics)
    cameras = summary_of(result)["cameras"]
    assert cameras["front"]["intrinsics"] == "camera_info"
    assert cameras["front"]["width"] == 56


@pytest.mark.parametrize("fmt", list(RecordingFormat))
def test_late_images_are_read_in_a_second_pass_with_the_same_map(
    tmp_path: Path, robot: RobotConfig, fmt: RecordingFormat
) -> None:
    """Images logged 3 s after their stamps defeat the one-pass prediction, not the result."""
    drive = Drive(duration_s=10.0)
    late = replace(drive, image_log_delay_ns=3_000_000_000)
    results = []
    for name, d in (("on_time", drive), ("late", late)):
        path = write_drive(tmp_path / f"{name}_{SUFFIX[fmt]}", fmt, robot, d)
        with Store.open(tmp_path / f"{name}.sqlite") as store:
            result = ingest(store, path, robot)
            info = store.get_map("m")
            built = store.load_built(info.id)
            assert built is not None
            images = [
                (r.node_index, r.camera, r.stamp_ns, r.data)
                for node in range(summary_of(result)["nodes"])
                for r in store.node_images(info.id, node)
            ]
            results.append((summary_of(result), built, images))
    (on_time, built_a, images_a), (late_summary, built_b, images_b) = results
    assert on_time["images_read_twice"] == 0
    assert late_summary["images_read_twice"] > 0
    np.testing.assert_array_equal(built_a.topo.positions, built_b.topo.positions)
    assert images_a == images_b


def test_odometry_heading_is_aligned_to_the_gps_track(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=20.0, with_imu=False, with_odom=True, odom_yaw_offset_rad=1.2),
    )
    result = ingest(store, path, robot)
    assert summary_of(result)["heading_source"] == "odom"
    built = store.load_built(store.get_map("m").id)
    assert built is not None
    visited = built.topo.visited_mask
    yaw = 2 * np.arctan2(built.topo.orientations[visited, 2], built.topo.orientations[visited, 3])
    true_yaw = (built.topo.stamps_ns[visited] - Drive().start_ns) / 1e9 / 4.0
    np.testing.assert_allclose(np.cos(yaw - true_yaw), 1.0, atol=2e-3)
    # Measured velocities of the 5 Hz samples come from the odometry twist.
    samples = store.samples(result.recording_id)
    assert all(s.meas_v_mps == 1.0 for s in samples[2:-2])


def test_antenna_lever_arm_is_removed(store: Store, robot: RobotConfig, tmp_path: Path) -> None:
    lever = replace(robot, gps_antenna_m=np.array([-0.4, 0.2, 0.8]))
    path = write_drive(tmp_path / "run.bag", RecordingFormat.ROS1, lever, Drive(duration_s=20.0))
    ingest(store, path, lever)
    built = store.load_built(store.get_map("m").id)
    assert built is not None
    xy = built.topo.positions[built.topo.visited_mask, :2]
    # base_link drives a 4 m circle centred at (0, 4); the antenna a circle of another radius.
    origin_shift = np.array([-0.4, 0.2])  # the map origin is the first antenna fix
    radius = np.hypot(xy[:, 0] + origin_shift[0], xy[:, 1] + origin_shift[1] - 4.0)
    np.testing.assert_allclose(radius, 4.0, atol=0.01)


def test_nodes_missing_a_camera_are_skipped_and_counted(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=20.0, left_gap_s=(8.0, 12.0)),
    )
    result = ingest(store, path, robot)
    skipped = summary_of(result)["skipped"]
    # 1 m chords on the 4 m circle take 1.0026 s, so nodes fall every 1.1 s of the 10 Hz GPS:
    # those at 8.8, 9.9 and 11.0 s lack a left image; the next node waits for the camera.
    assert skipped == {"nodes without a 'left' image within 0.1 s": 3}
    built = store.load_built(store.get_map("m").id)
    assert built is not None
    stamps_s = (built.topo.stamps_ns[built.topo.visited_mask] - Drive().start_ns) / 1e9
    assert not np.any((stamps_s > 8.1) & (stamps_s < 11.9))
    # Every node that was kept has all three images.
    for node in range(len(stamps_s)):
        assert len(store.node_images(store.get_map("m").id, node)) == 3


def test_cameras_on_another_clock_are_an_error_naming_the_offset(
    store: Store, robot: RobotConfig, tmp_path: Path
) -> None:
    path = write_drive(
        tmp_path / "run.bag",
        RecordingFormat.ROS1,
        robot,
        Drive(duration_s=6.0, camera_clock_offset_ns=-100_000_000_000),
    )
    with pytest.raises(
        RecordingError,
        match=r"no node has an image of every camera within 0.1 s"
        r".*/cam_front/image/compressed header stamps are -100.000 s off the GPS clock",
    ):
        ingest(store, path, robot)
    assert store.list_maps() == []
