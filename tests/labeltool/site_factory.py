"""A real store with one simulated-looking site: a lawnmower drive, three cameras, JPEG images."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin
from topomap.graph import BuiltMap, build_map
from topomap.robot_config import RobotConfig, load_robot_config
from topomap.store.records import ImageRecord, RecordingWrite
from topomap.store.store import Store

ROBOTS = Path(__file__).resolve().parents[2] / "data" / "robots"
ORIGIN = GeoOrigin(45.535, -73.15, 120.0)
MAP_NAME = "forest-a"
SITE = "site-a"


def sim_robot() -> RobotConfig:
    return load_robot_config(ROBOTS / "sim-husky.yaml")


def camera_image(node: int, camera: int, width: int, height: int) -> bytes:
    """A sky-over-ground gradient, distinct per node and camera, JPEG-encoded."""
    rows = np.linspace(0.0, 1.0, height)[:, None]
    cols = np.linspace(0.0, 1.0, width)[None, :]
    sky = rows < 0.45
    image = np.zeros((height, width, 3), np.uint8)
    image[..., 0] = np.where(sky, 200 - 60 * rows, 40 + 50 * cols)
    image[..., 1] = np.where(sky, 170, 90 + 60 * rows + 10 * (node % 7))
    image[..., 2] = np.where(sky, 120 + 40 * cols, 50 + 20 * camera)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    return bytes(data)


def lawnmower_map(robot: RobotConfig, rows: int = 3, row_length: int = 8) -> BuiltMap:
    """Rows 2 m apart driven back and forth, nodes 1 m apart: many neighbour edges."""
    xs, ys, yaws = [], [], []
    for r in range(rows):
        forward = r % 2 == 0
        for i in range(row_length):
            xs.append(float(i if forward else row_length - 1 - i))
            ys.append(2.0 * r)
            yaws.append(0.0 if forward else np.pi)
    n = len(xs)
    positions = np.stack([np.array(xs), np.array(ys), 0.05 * np.array(xs)], axis=1)
    return build_map(
        positions,
        quaternion_from_yaw(np.array(yaws)),
        np.arange(n, dtype=np.int64) * 1_000_000_000,
        MapConfig(),
        [c.model() for c in robot.cameras],
        frontiers=FrontierConfig(),
    )


def write_site(
    db: Path | str,
    *,
    rows: int = 3,
    row_length: int = 8,
    image_size: tuple[int, int] | None = None,
    map_name: str = MAP_NAME,
    site: str = SITE,
) -> int:
    """Build the map and store it with images; returns the map id."""
    robot = sim_robot()
    built = lawnmower_map(robot, rows, row_length)
    topo = built.topo
    cameras = [c.model() for c in robot.cameras]
    images = []
    for i in range(topo.num_nodes):
        if not topo.visited_mask[i]:
            continue
        for c, cam in enumerate(cameras):
            width, height = image_size or (cam.width, cam.height)
            images.append(
                ImageRecord(
                    i, cam.name, int(topo.stamps_ns[i]), camera_image(i, c, width, height),
                    "jpeg", width, height,
                )
            )  # fmt: skip
    write = RecordingWrite(
        sha256=hashlib.sha256(f"{map_name}-{rows}-{row_length}".encode()).hexdigest(),
        path=f"/recordings/{map_name}.mcap",
        format="ros2-mcap",
        summary={"nodes": topo.num_nodes},
        built=built,
        first_new_node=0,
        images=images,
        samples=[],
        cameras=cameras,
    )
    with Store.open(db) as store:
        info = store.get_or_create_map(site, map_name, ORIGIN, robot)
        store.add_recording(info.id, write)
        return info.id
