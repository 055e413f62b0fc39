from __future__ import annotations

import pytest
from store_factories import ROBOTS

from topomap.robot_config import RobotConfig, load_robot_config


@pytest.fixture
def robot() -> RobotConfig:
    return load_robot_config(ROBOTS / "sim-husky.yaml")
