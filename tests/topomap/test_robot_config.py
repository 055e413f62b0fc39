from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from topomap.errors import RobotConfigError
from topomap.geometry.camera import project
from topomap.robot_config import load_robot_config, parse_robot_config, robot_config_to_dict

ROBOTS = Path(__file__).resolve().parents[2] / "data" / "robots"


@pytest.mark.parametrize("name", ["husky-oakd", "sim-husky"])
def test_shipped_configs_load_and_round_trip(name: str) -> None:
    config = load_robot_config(ROBOTS / f"{name}.yaml")
    assert config.camera_names == ("left", "front", "right")
    again = parse_robot_config(robot_config_to_dict(config))
    for a, b in zip(config.cameras, again.cameras, strict=True):
        np.testing.assert_allclose(a.T_base_camera, b.T_base_camera, atol=1e-12)
        assert a.intrinsics == b.intrinsics


def test_husky_cameras_match_reference_release_calibration() -> None:
    config = load_robot_config(ROBOTS / "husky-oakd.yaml")
    # The release's rotations map base_link to camera: R[I | -C] with these R and centres C.
    reference = {
        "left": (np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]), [0.0, 0.25, 0.0]),
        "front": (np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), [0.2985, 0.0, 0.0]),
        "right": (np.array([[-1, 0, 0], [0, 0, -1], [0, -1, 0]]), [0.0, -0.25, 0.0]),
    }
    for name, (R_camera_base, centre) in reference.items():
        T = config.camera(name).T_base_camera
        np.testing.assert_allclose(T[:3, :3].T, R_camera_base, atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], centre)
    front = config.camera("front").model()
    assert (front.width, front.height) == (4056, 3040)
    # A point 5 m ahead of the robot lands near the front image centre and in no side image.
    ahead = np.array([[5.0, 0.0, 0.0]])
    for name in ("left", "front", "right"):
        _, visible = project(ahead, np.eye(4), config.camera(name).model())
        assert visible[0] == (name == "front")


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _base() -> dict[str, object]:
    return yaml.safe_load((ROBOTS / "sim-husky.yaml").read_text())


def test_error_names_file_field_and_value(tmp_path: Path) -> None:
    data = _base()
    data["cameras"]["front"]["intrinsics"]["fx"] = "wide"  # type: ignore[index]
    path = _write(tmp_path, data)
    with pytest.raises(
        RobotConfigError,
        match=r"robot.yaml: cameras.front.intrinsics.fx: must be a finite number, got 'wide'",
    ):
        load_robot_config(path)


def test_unknown_keys_list_the_known_ones(tmp_path: Path) -> None:
    data = _base()
    data["limits"]["v_max"] = 2.0  # type: ignore[index]
    with pytest.raises(RobotConfigError, match=r"limits: unknown keys \['v_max'\]; known: \["):
        load_robot_config(_write(tmp_path, data))


def test_inconsistent_map_parameters_are_rejected(tmp_path: Path) -> None:
    data = _base()
    data["map"]["node_spacing_m"] = 5.0  # type: ignore[index]
    with pytest.raises(
        RobotConfigError, match=r"node_spacing_m=5.0 must be > 0 and below neighbour_radius_m=3.0"
    ):
        load_robot_config(_write(tmp_path, data))


def test_camera_without_intrinsics_or_info_topic(tmp_path: Path) -> None:
    data = _base()
    del data["cameras"]["left"]["intrinsics"]  # type: ignore[index]
    del data["cameras"]["left"]["info_topic"]  # type: ignore[index]
    with pytest.raises(RobotConfigError, match=r"cameras.left: needs intrinsics or an info_topic"):
        load_robot_config(_write(tmp_path, data))


def test_bad_distortion_lists_models(tmp_path: Path) -> None:
    data = _base()
    data["cameras"]["left"]["intrinsics"]["distortion"] = "plumb_bob"  # type: ignore[index]
    with pytest.raises(
        RobotConfigError,
        match=r"'plumb_bob' is not a distortion model; choose one of \['none', 'radtan', 'equid",
    ):
        load_robot_config(_write(tmp_path, data))


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(RobotConfigError, match=r"nope.yaml: <file>: cannot be read"):
        load_robot_config(tmp_path / "nope.yaml")
