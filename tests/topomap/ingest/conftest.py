"""Fixtures of the ingest tests (helpers live in ingest_recordings.py)."""

from __future__ import annotations

import pytest
from ingest_recordings import SIM_ROBOT

from topomap.robot_config import RobotConfig, load_robot_config


@pytest.fixture
def robot() -> RobotConfig:
    return load_robot_config(SIM_ROBOT)
