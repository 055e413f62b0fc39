from __future__ import annotations

import json
from pathlib import Path

import pytest
from ingest_recordings import SIM_ROBOT, Drive, write_drive

from topomap.cli import main
from topomap.ingest.recording import RecordingFormat
from topomap.robot_config import RobotConfig
from topomap.store import Store


def test_ingest_json_summary_and_idempotent_rerun(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=8.0))
    db = tmp_path / "s.sqlite"
    args = ["ingest", str(bag), "--db", str(db), "--robot", str(SIM_ROBOT), "--site", "yard"]
    assert main([*args, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    entry = report["recordings"][0]
    assert report["map"] == "yard" and entry["already_ingested"] is False
    assert entry["nodes"] == 8 and entry["images"] == 24
    assert set(entry["edges"]) == {"driven", "neighbour", "frontier"}
    assert entry["time_offsets_s"]["/gps/fix"] == 0.0
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "already in the store (same content hash): nothing added" in table
    with Store.open(db) as store:
        assert len(store.recordings(store.get_map("yard").id)) == 1


def test_summary_table_lists_nodes_edges_and_skips(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_drive(
        tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=8.0, no_fix_every=5)
    )
    assert (
        main(
            [
                "ingest",
                str(bag),
                "--db",
                str(tmp_path / "s.sqlite"),
                "--robot",
                str(SIM_ROBOT),
                "--map",
                "m",
            ]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert "map 'm' of site 'default'" in table
    assert "GPS fixes: no fix (status < 0): 16" in table
    assert "heading from       imu" in table


def test_bad_input_exits_2_with_the_message(
    tmp_path: Path, robot: RobotConfig, caplog: pytest.LogCaptureFixture
) -> None:
    bag = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    base = ["ingest", str(bag), "--db", str(tmp_path / "s.sqlite"), "--robot", str(SIM_ROBOT)]
    assert main([*base, "--gps-topic", "/fix"]) == 2
    assert "no GPS topic '/fix'; topics present:" in caplog.text
    assert main([*base, "--camera", "rear=/rear/image"]) == 2
    assert "--camera 'rear=/rear/image': the robot has no camera 'rear'" in caplog.text
    assert main([*base, "--camera", "front"]) == 2
    assert "must look like NAME=TOPIC" in caplog.text


def test_camera_override_maps_a_topic(
    tmp_path: Path,
    robot: RobotConfig,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    bag = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=4.0))
    # Another robot file that expects the front camera on a topic this recording lacks.
    other = tmp_path / "renamed.yaml"
    text = SIM_ROBOT.read_text().replace(
        "topic: /cam_front/image/compressed", "topic: /front/image"
    )
    other.write_text(text)
    base = ["ingest", str(bag), "--db", str(tmp_path / "s.sqlite"), "--robot", str(other)]
    assert main(base) == 2
    assert (
        "camera 'front' needs image topic '/front/image', which this recording lacks" in caplog.text
    )
    assert main([*base, "--camera", "front=/cam_front/image/compressed", "--json"]) == 0
    entry = json.loads(capsys.readouterr().out)["recordings"][0]
    assert entry["topics"]["cameras"]["front"] == "/cam_front/image/compressed"
    assert entry["images"] == 3 * entry["nodes"]
