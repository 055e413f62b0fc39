"""Real stores with labelled maps for the Trav_θ tests (sim-husky cameras, JPEG images)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin
from topomap.graph import BuiltMap, build_map
from topomap.model import EdgeKind, Traversability
from topomap.robot_config import RobotConfig, load_robot_config
from topomap.store import ImageRecord, LabelRecord, MapInfo, RecordingWrite, Store

ROBOTS = Path(__file__).resolve().parents[2] / "data" / "robots"
ORIGIN = GeoOrigin(45.535, -73.15, 120.0)


def sim_robot() -> RobotConfig:
    return load_robot_config(ROBOTS / "sim-husky.yaml")


def jpeg(seed: int, size: tuple[int, int] = (64, 48)) -> bytes:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return bytes(data)


def zigzag_map(robot: RobotConfig, n: int = 14, *, has_frontiers: bool = False) -> BuiltMap:
    """n nodes 1 m apart on a serpentine (east, north, west): neighbours see each other.

    With ``has_frontiers``, also the frontier nodes of the default occupancy grid and their edges.
    """
    k = np.arange(n)
    third = max(n // 3, 1)
    xs = np.where(k < third, k, np.where(k < 2 * third, third, 2 * third - (k - 2 * third) * 1.0))
    ys = np.where(k < third, 0.0, np.where(k < 2 * third, k - third + 1.0, third + 1.0))
    yaw = np.where(k < third, 0.0, np.where(k < 2 * third, np.pi / 2, np.pi))
    positions = np.stack([xs, ys, np.zeros(n)], axis=1).astype(np.float64)
    return build_map(
        positions,
        quaternion_from_yaw(yaw),
        k.astype(np.int64) * 1_000_000_000,
        MapConfig(),
        [c.model() for c in robot.cameras],
        frontiers=FrontierConfig() if has_frontiers else None,
    )


def add_map(
    store: Store,
    robot: RobotConfig,
    site: str,
    name: str,
    seed: int = 0,
    *,
    has_frontiers: bool = False,
) -> MapInfo:
    info = store.get_or_create_map(site, name, ORIGIN, robot)
    built = zigzag_map(robot, has_frontiers=has_frontiers)
    topo = built.topo
    images = [
        ImageRecord(
            i, cam.name, int(topo.stamps_ns[i]), jpeg(seed * 1000 + i * 10 + c), "jpeg", 64, 48
        )
        for i in range(topo.num_nodes)
        if topo.visited_mask[i]
        for c, cam in enumerate(robot.cameras)
    ]
    store.add_recording(
        info.id,
        RecordingWrite(
            sha256=hashlib.sha256(f"{name}-{seed}".encode()).hexdigest(),
            path=f"/recordings/{name}.mcap",
            format="ros2-mcap",
            summary={"nodes": topo.num_nodes},
            built=built,
            first_new_node=0,
            images=images,
            samples=[],
            cameras=[c.model() for c in robot.cameras],
        ),
    )
    return store.get_map(name)


def seen_edges(built: BuiltMap) -> list[int]:
    """Non-driven edges whose ends see each other in at least one image."""
    topo, vis = built.topo, built.visibility
    pairs = {(int(a), int(b)) for a, b in zip(vis.viewer, vis.target, strict=True)}
    return [
        e
        for e, (a, b) in enumerate(topo.edges.tolist())
        if topo.edge_kinds[e] != EdgeKind.DRIVEN.code and ((a, b) in pairs or (b, a) in pairs)
    ]


def label_map(store: Store, info: MapInfo, annotator: str = "alice") -> dict[int, Traversability]:
    """Label every seen edge: untraversable when its index is divisible by 3."""
    built = store.load_built(info.id)
    assert built is not None
    labels = {
        e: Traversability.UNTRAVERSABLE if e % 3 == 0 else Traversability.TRAVERSABLE
        for e in seen_edges(built)
    }
    store.add_labels(info.id, [LabelRecord(e, s, annotator) for e, s in labels.items()])
    return labels
