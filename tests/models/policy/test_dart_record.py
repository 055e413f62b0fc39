from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from robot.sim.record import ActionNoise, RecordConfig, record_site
from robot.sim.site import SiteConfig
from topomap.errors import ConfigError
from topomap.ingest.messages import parse_twist
from topomap.ingest.recording import Recording
from topomap.robot_config import RobotConfig, load_robot_config

REPO = Path(__file__).resolve().parents[3]
SMALL = SiteConfig(size_x_m=14.0, size_y_m=14.0)


@pytest.fixture
def sim_robot() -> RobotConfig:
    return load_robot_config(REPO / "data" / "robots" / "sim-husky.yaml")


def _commands(path: Path) -> np.ndarray:
    """(N, 2) recorded cmd_vel (v, omega) in log order."""
    rows = []
    with Recording.open(path) as recording:
        for raw in recording.iter_raw(["/cmd_vel"]):
            twist = parse_twist(recording.deserialize(raw), raw.msgtype, raw.log_time_ns)
            rows.append((twist.v_mps, twist.omega_radps))
    return np.array(rows)


def _executed_omega(path: Path, hz: float) -> np.ndarray:
    """(N,) yaw rate the robot truly turned at over each tick."""
    yaw = np.asarray(np.load(path.parent / f"{path.name}.truth.npz")["yaw_rad"], dtype=float)
    return np.asarray(np.angle(np.exp(1j * np.diff(yaw))) * hz, dtype=float)


def test_action_noise_has_the_asked_spread_and_correlation() -> None:
    config = RecordConfig(
        action_noise_v_mps=0.2, action_noise_omega_radps=0.5, action_noise_tau_s=1
    )
    noise = ActionNoise(config, 5.0, np.random.default_rng(4))
    draws = np.array([noise.perturb(0.0, 0.0) for _ in range(40_000)])  # (n, 2)
    assert draws.std(axis=0) == pytest.approx([0.2, 0.5], rel=0.06)
    lag1 = [np.corrcoef(draws[:-1, i], draws[1:, i])[0, 1] for i in range(2)]
    assert lag1 == pytest.approx([math.exp(-0.2)] * 2, abs=0.02)
    shifted = noise.perturb(0.7, -0.3)
    again = noise.perturb(0.0, 0.0)
    assert shifted != (0.7, -0.3)
    assert again != (0.0, 0.0)


@pytest.mark.slow
def test_noisy_drive_executes_noise_but_records_the_clean_command(
    tmp_path: Path, sim_robot: RobotConfig
) -> None:
    hz = sim_robot.control_hz
    clean = RecordConfig(duration_s=30.0, seed=3, has_images=False)
    noisy = RecordConfig(
        duration_s=30.0, seed=3, has_images=False, action_noise_omega_radps=0.4,
        action_noise_tau_s=1.0,
    )  # fmt: skip
    record_site(8, sim_robot, tmp_path / "clean", clean, SMALL)
    record_site(8, sim_robot, tmp_path / "noisy", noisy, SMALL)
    gaps = {}
    for name in ("clean", "noisy"):
        commands = _commands(tmp_path / name)
        executed = _executed_omega(tmp_path / name, hz)
        assert len(commands) == len(executed) == 150
        # Only clipped, rate-limited commands are driven: compare where the command is in range.
        inside = np.abs(commands[:, 1]) < 0.6
        gaps[name] = float(np.sqrt(np.mean((executed[inside] - commands[inside, 1]) ** 2)))
    assert gaps["noisy"] > 5 * gaps["clean"]
    assert gaps["noisy"] > 0.2
    sidecar = json.loads((tmp_path / "noisy.sim.json").read_text())
    assert sidecar["config"]["record"]["action_noise_omega_radps"] == 0.4


@pytest.mark.slow
def test_zero_noise_drive_is_the_default_drive(tmp_path: Path, sim_robot: RobotConfig) -> None:
    default = record_site(
        8, sim_robot, tmp_path / "a", RecordConfig(duration_s=10.0, has_images=False), SMALL
    )
    zero = record_site(
        8, sim_robot, tmp_path / "b",
        RecordConfig(duration_s=10.0, has_images=False, action_noise_tau_s=3.0), SMALL,
    )  # fmt: skip
    assert zero.distance_m == default.distance_m
    a = np.load(tmp_path / "a.truth.npz")["positions_m"]
    b = np.load(tmp_path / "b.truth.npz")["positions_m"]
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("field", "value"),
    [("action_noise_v_mps", -0.1), ("action_noise_omega_radps", math.nan),
     ("action_noise_tau_s", 0.0)],
)  # fmt: skip
def test_bad_action_noise_is_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        RecordConfig(**{field: value})  # type: ignore[arg-type]
