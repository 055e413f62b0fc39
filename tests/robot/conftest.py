"""Fixtures for the robot tests: headless MuJoCo rendering and the simulated Husky's config."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from topomap.robot_config import RobotConfig, load_robot_config

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session", autouse=True)
def _headless_gl() -> None:
    # MuJoCo picks its GL backend when first imported; robot.sim imports it lazily, after this.
    os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def sim_robot() -> RobotConfig:
    return load_robot_config(REPO / "data" / "robots" / "sim-husky.yaml")
