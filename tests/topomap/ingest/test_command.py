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


def _sidecar(recording: Path, site: str) -> None:
    (recording.parent / f"{recording.name}.sim.json").write_text(json.dumps({"site": site}))


def test_ingest_names_site_and_map_from_the_simulator_sidecar(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    _sidecar(bag, "sim-7-20x20")
    db = tmp_path / "s.sqlite"
    base = ["ingest", str(bag), "--db", str(db), "--robot", str(SIM_ROBOT), "--json"]
    assert main(base) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["site"] == "sim-7-20x20" and report["map"] == "sim-7-20x20"
    other = write_drive(tmp_path / "b.bag", RecordingFormat.ROS1, robot, Drive(duration_s=3.0))
    _sidecar(other, "sim-7-20x20")
    again = ["ingest", str(other), "--db", str(db), "--robot", str(SIM_ROBOT), "--json"]
    assert main([*again, "--site", "yard", "--map", "m"]) == 0  # a given --site still wins
    assert json.loads(capsys.readouterr().out)["site"] == "yard"
    with Store.open(db, create=False) as store:
        assert store.get_map("sim-7-20x20").site == "sim-7-20x20"
        assert store.get_map("m").site == "yard"


def test_the_mcap_inside_a_bag_folder_finds_the_folders_sidecar(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = write_drive(tmp_path / "site7", RecordingFormat.ROS2_MCAP, robot, Drive(2.0))
    _sidecar(folder, "sim-7-20x20")
    (mcap,) = folder.glob("*.mcap")
    args = ["ingest", str(mcap), "--db", str(tmp_path / "s.sqlite"), "--robot", str(SIM_ROBOT)]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["site"] == "sim-7-20x20"


def test_sidecars_of_different_sites_or_without_a_site_are_refused(
    tmp_path: Path, robot: RobotConfig, caplog: pytest.LogCaptureFixture
) -> None:
    a = write_drive(tmp_path / "a.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    b = write_drive(tmp_path / "b.bag", RecordingFormat.ROS1, robot, Drive(duration_s=2.0))
    _sidecar(a, "sim-7-20x20")
    _sidecar(b, "sim-8-20x20")
    db = tmp_path / "s.sqlite"
    base = ["--db", str(db), "--robot", str(SIM_ROBOT)]
    assert main(["ingest", str(a), str(b), *base]) == 2
    assert "the recordings are of different simulated sites" in caplog.text
    assert "'sim-7-20x20'" in caplog.text and "'sim-8-20x20'" in caplog.text
    (tmp_path / "b.bag.sim.json").write_text(json.dumps({"duration_s": 60.0}))
    assert main(["ingest", str(b), *base]) == 2
    assert "b.bag.sim.json: simulator sidecar has no 'site' name (found None)" in caplog.text
    assert not db.exists()  # refused before the store is created
