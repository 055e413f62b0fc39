from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robot.sim.oracle import map_to_site
from robot.sim.record import RecordConfig, record_site
from robot.sim.site import SiteConfig, generate_site, parse_site_name
from topomap.errors import ConfigError
from topomap.graph import select_nodes
from topomap.ingest.pipeline import IngestOptions, ingest_recording
from topomap.ingest.recording import Recording, RecordingFormat
from topomap.robot_config import RobotConfig
from topomap.store import Store

SMALL = SiteConfig(size_x_m=14.0, size_y_m=14.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("fmt", "name"),
    [
        (RecordingFormat.ROS2_MCAP, "run"),
        (RecordingFormat.ROS2_SQLITE3, "run"),
        (RecordingFormat.ROS1, "run.bag"),
    ],
)
def test_recording_has_the_robot_config_topics(
    tmp_path: Path, sim_robot: RobotConfig, fmt: RecordingFormat, name: str
) -> None:
    out = tmp_path / name
    summary = record_site(5, sim_robot, out, RecordConfig(duration_s=3.0, format=fmt), SMALL)
    assert summary.ticks == 15
    assert summary.images == 16 * 3
    sidecar = json.loads((tmp_path / f"{name}.sim.json").read_text())
    assert sidecar["site"] == "sim-5-14x14"
    assert sidecar["config"]["record"]["format"] == fmt.value
    with Recording.open(out) as recording:
        topics = {t: info.msgtype for t, info in recording.topics.items()}
        counts = {t: info.count for t, info in recording.topics.items()}
    assert topics["/gps/fix"] == "sensor_msgs/msg/NavSatFix"
    assert topics["/imu/data"] == "sensor_msgs/msg/Imu"
    assert topics["/odom"] == "nav_msgs/msg/Odometry"
    assert topics["/cmd_vel"] == "geometry_msgs/msg/Twist"
    assert topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    for cam in ("left", "front", "right"):
        assert topics[f"/cam_{cam}/image/compressed"] == "sensor_msgs/msg/CompressedImage"
        assert topics[f"/cam_{cam}/camera_info"] == "sensor_msgs/msg/CameraInfo"
        assert counts[f"/cam_{cam}/image/compressed"] == 16
    assert counts["/gps/fix"] == 16
    assert counts["/cmd_vel"] == 15


@pytest.mark.slow
def test_record_then_ingest_gives_a_node_per_metre_driven(
    tmp_path: Path, sim_robot: RobotConfig
) -> None:
    out = tmp_path / "drive"
    config = RecordConfig(duration_s=60.0, seed=3, has_images=False)
    summary = record_site(8, sim_robot, out, config, SMALL)
    assert summary.collisions == 0
    assert summary.distance_m > 20.0
    with Store.open(tmp_path / "map.sqlite") as store:
        result = ingest_recording(
            store, out, sim_robot, site=summary.site, map_name="drive",
            options=IngestOptions(with_images=False),
        )  # fmt: skip
        info = store.get_map("drive")
        topo = store.load_map(info.id)
    visited = int(topo.visited_mask.sum())
    truth = np.load(tmp_path / "drive.truth.npz")
    assert truth["positions_m"].shape == (summary.ticks + 1, 3)
    # The same node rule on the true trajectory. GPS noise of 2 cm can move a node by a tick,
    # and where the robot turns about near the 1 m threshold that shifts the nodes after it.
    expected = len(select_nodes(truth["positions_m"], sim_robot.map.node_spacing_m))
    assert abs(visited - expected) <= max(2, 0.15 * expected)
    # Each node sits where the robot truly was at its time (GPS -> WGS84 -> map ENU -> site).
    ticks = np.searchsorted(truth["stamps_ns"], topo.stamps_ns[topo.visited_mask])
    site = generate_site(8, SMALL)
    placed = map_to_site(topo.positions[topo.visited_mask], info.origin, site)
    error_m = np.linalg.norm(placed[:, :2] - truth["positions_m"][ticks, :2], axis=1)
    assert error_m.max() < 0.12
    # A node every d = 1 m of straight-line travel: never more nodes than metres driven, and
    # on a route of gentle curves not many fewer.
    assert visited <= summary.distance_m + 1
    assert visited >= 0.7 * summary.distance_m
    assert result.summary["nodes"] == visited or "nodes" not in result.summary
    seed, site_config = parse_site_name(info.site)
    assert generate_site(seed, site_config).digest() == summary.site_digest


def test_parse_site_name_rejects_other_names() -> None:
    with pytest.raises(ConfigError, match=r"site 'forest' is not a simulated site"):
        parse_site_name("forest")
    assert parse_site_name("sim-12-30x20")[0] == 12


def test_record_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match=r"duration_s=0"):
        RecordConfig(duration_s=0)
    with pytest.raises(ConfigError, match=r"jpeg_quality=0"):
        RecordConfig(jpeg_quality=0)


@pytest.mark.slow
def test_same_seeds_give_identical_recorded_images(tmp_path: Path, sim_robot: RobotConfig) -> None:
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        record_site(2, sim_robot, out, RecordConfig(duration_s=1.0), SMALL)
        with Recording.open(out) as recording:
            runs.append(
                [bytes(raw.data) for raw in recording.iter_raw(["/cam_front/image/compressed"])]
            )
    assert runs[0] == runs[1]
    assert np.mean([len(b) for b in runs[0]]) > 1000
