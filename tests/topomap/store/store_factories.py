"""Builders of real maps and recording writes for store tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin
from topomap.graph import BuiltMap, build_map
from topomap.model import EdgeKind, Visibility
from topomap.robot_config import RobotConfig
from topomap.store.records import ImageRecord, RecordingWrite, SampleRecord
from topomap.store.store import Store

ROBOTS = Path(__file__).resolve().parents[3] / "data" / "robots"
ORIGIN = GeoOrigin(45.535, -73.15, 120.0)


def jpeg(seed: int, size: tuple[int, int] = (32, 24)) -> bytes:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return bytes(data)


def l_shaped_map(robot: RobotConfig, n: int = 12) -> BuiltMap:
    """n nodes 1 m apart heading east, then turning north: neighbours see each other."""
    xs = np.concatenate([np.arange(n // 2, dtype=float), np.full(n - n // 2, n // 2 - 1.0)])
    ys = np.concatenate([np.zeros(n // 2), np.arange(1, n - n // 2 + 1, dtype=float)])
    positions = np.stack([xs, ys, np.zeros(n)], axis=1)
    yaw = np.where(np.arange(n) < n // 2, 0.0, np.pi / 2)
    cameras = [c.model() for c in robot.cameras]
    return build_map(
        positions,
        quaternion_from_yaw(yaw),
        np.arange(n, dtype=np.int64) * 1_000_000_000,
        MapConfig(),
        cameras,
        frontiers=FrontierConfig(),
    )


def recording_write(
    robot: RobotConfig, built: BuiltMap, tag: str = "a", first_new: int = 0
) -> RecordingWrite:
    topo = built.topo
    images = [
        ImageRecord(i, cam.name, int(topo.stamps_ns[i]), jpeg(i * 10 + c), "jpeg", 32, 24)
        for i in range(first_new, topo.num_nodes)
        if topo.visited_mask[i]
        for c, cam in enumerate(robot.cameras)
    ]
    samples = [
        SampleRecord(
            stamp_ns=k * 200_000_000,
            position=np.array([k * 0.2, 0.0, 0.0]),
            orientation=np.array([0.0, 0.0, 0.0, 1.0]),
            cmd_v_mps=1.0,
            cmd_omega_radps=0.0,
            meas_v_mps=0.98,
            meas_omega_radps=0.01,
            image_stamps_ns={"front": k * 200_000_000},
        )
        for k in range(10)
    ]
    return RecordingWrite(
        sha256=hashlib.sha256(tag.encode()).hexdigest(),
        path=f"/recordings/{tag}.mcap",
        format="ros2-mcap",
        summary={"nodes": topo.num_nodes},
        built=built,
        first_new_node=first_new,
        images=images,
        samples=samples,
        cameras=[c.model() for c in robot.cameras],
    )


def site_db(tmp_path: Path, robot: RobotConfig) -> Path:
    """The file ``tmp_path/s.sqlite`` of a store holding the L-shaped map 'site-a' of 'gault'."""
    db = tmp_path / "s.sqlite"
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.add_recording(info.id, recording_write(robot, l_shaped_map(robot)))
    return db


def site_store(tmp_path: Path, robot: RobotConfig) -> tuple[Store, int, list[int]]:
    """An open store holding the L-shaped map 'site-a', the map's id and its labelable edges
    (not DRIVEN, seen from at least one end); the caller closes the store."""
    store = Store.open(tmp_path / "s.sqlite")
    info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
    store.add_recording(info.id, recording_write(robot, l_shaped_map(robot)))
    topo = store.load_map(info.id)
    visible = [
        e
        for e in range(topo.num_edges)
        if topo.edge_kinds[e] != EdgeKind.DRIVEN.code
        and topo.edge_visibility[e] != Visibility.NONE.code
    ]
    return store, info.id, visible
