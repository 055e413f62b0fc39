"""Trajectories, cameras and checks shared by the map-building tests."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from topomap.config import MapConfig
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import BuiltMap, build_map, select_nodes
from topomap.model import EdgeKind
from topomap.robot_config import load_robot_config

ROOT = Path(__file__).resolve().parents[3]
CONFIG = MapConfig()  # d = 1 m, r = 3 m


def husky_cameras() -> list[CameraModel]:
    robot = load_robot_config(ROOT / "data" / "robots" / "husky-oakd.yaml")
    return [spec.model().scaled(640, 480) for spec in robot.cameras]


def polyline(corners: list[tuple[float, float]], step_m: float = 0.25) -> np.ndarray:
    """Samples (T, 3) every step_m along straight segments between corners, z = 0."""
    samples = [np.asarray(corners[0], dtype=np.float64)]
    for start, stop in itertools.pairwise(corners):
        a, b = np.asarray(start, dtype=np.float64), np.asarray(stop, dtype=np.float64)
        steps = round(float(np.linalg.norm(b - a)) / step_m)
        for k in range(1, steps + 1):
            samples.append(a + (b - a) * (k / steps))
    xy = np.array(samples)
    return np.column_stack([xy, np.zeros(len(xy))])


def headings(positions: np.ndarray) -> np.ndarray:
    """Yaw (T,) along the direction of travel (the last sample keeps the previous heading)."""
    delta = np.diff(positions[:, :2], axis=0)
    yaw = np.arctan2(delta[:, 1], delta[:, 0])
    return np.append(yaw, yaw[-1]) if len(yaw) else np.zeros(len(positions))


def map_of_samples(
    samples: np.ndarray, cameras: list[CameraModel] | None = None, **kwargs: object
) -> BuiltMap:
    nodes = select_nodes(samples, CONFIG.node_spacing_m)
    yaw = headings(samples)[nodes]
    return build_map(
        samples[nodes],
        quaternion_from_yaw(yaw),
        nodes.astype(np.int64) * 200_000_000,
        CONFIG,
        cameras or [],
        **kwargs,  # type: ignore[arg-type]
    )


def kind_counts(built: BuiltMap) -> dict[EdgeKind, int]:
    return {kind: int(np.sum(built.topo.edge_kinds == kind.code)) for kind in EdgeKind}


def pair_map(yaw_a: float, b_xy: tuple[float, float], yaw_b: float) -> BuiltMap:
    positions = np.array([[0.0, 0.0, 0.0], [b_xy[0], b_xy[1], 0.0]])
    return build_map(
        positions,
        quaternion_from_yaw(np.array([yaw_a, yaw_b])),
        np.array([0, 1], dtype=np.int64),
        CONFIG,
        husky_cameras(),
    )


def random_walk(n: int, seed: int, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0.0, 0.4, n))
    xy = np.cumsum(step_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    return np.column_stack([xy, rng.normal(0.0, 0.2, n)]), quaternion_from_yaw(yaw)


def assert_same_map(one: BuiltMap, other: BuiltMap) -> None:
    for name in (
        "positions", "orientations", "node_kinds", "stamps_ns", "edges", "edge_kinds",
        "edge_states", "edge_visibility",
    ):  # fmt: skip
        np.testing.assert_array_equal(getattr(one.topo, name), getattr(other.topo, name), name)
    for name in ("viewer", "camera", "target"):
        np.testing.assert_array_equal(
            getattr(one.visibility, name), getattr(other.visibility, name)
        )
    np.testing.assert_allclose(one.visibility.pixel, other.visibility.pixel, rtol=0, atol=1e-9)
