"""Fixtures of the ingest tests (helpers live in ingest_recordings.py and every_message.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from every_message import FORMATS, write_everything, write_mcap_file
from ingest_recordings import SIM_ROBOT

from topomap.ingest.recording import RecordingFormat
from topomap.robot_config import RobotConfig, load_robot_config


@pytest.fixture
def robot() -> RobotConfig:
    return load_robot_config(SIM_ROBOT)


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
