"""Fixtures for the explorer tests: one finished run over the small site, shared per module."""

from __future__ import annotations

import pytest
from explore_factories import SmallRun, explore_small, small_robot

from topomap.robot_config import RobotConfig


@pytest.fixture(scope="module")
def small_run(sim_robot: RobotConfig, tmp_path_factory: pytest.TempPathFactory) -> SmallRun:
    db = tmp_path_factory.mktemp("explore") / "explore.sqlite"
    result, backend = explore_small(sim_robot, db)
    return SmallRun(result, backend, db, small_robot(sim_robot))
