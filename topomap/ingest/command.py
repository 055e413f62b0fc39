"""The ``topomap ingest`` subcommand: recordings into a map, with a progress bar and summary."""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import Annotated, Never

import tyro
from tqdm import tqdm

from topomap.errors import ConfigError
from topomap.ingest.pipeline import IngestOptions, IngestResult, ingest_recording
from topomap.ingest.sim_sidecar import sim_site_of
from topomap.robot_config import load_robot_config

logger = logging.getLogger(__name__)

DEFAULT_SITE = "default"
"""The site of a map whose recordings name none (and no ``--site``)."""


def _parse_cameras(pairs: tuple[str, ...], camera_names: tuple[str, ...]) -> dict[str, str]:
    out: dict[str, str] = {}
    for pair in pairs:
        name, sep, topic = pair.partition("=")
        if not sep or not name or not topic:
            raise ConfigError(f"--camera {pair!r} must look like NAME=TOPIC, e.g. front=/cam/image")
        if name not in camera_names:
            raise ConfigError(
                f"--camera {pair!r}: the robot has no camera {name!r}; "
                f"cameras: {list(camera_names)}"
            )
        out[name] = topic
    return out


def ingest(
    recordings: tyro.conf.Positional[tuple[Path, ...]],
    db: str,
    robot: Path,
    site: str | None = None,
    map: str | None = None,
    gps_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    cmd_topic: str | None = None,
    camera: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = (),
    no_images: bool = False,
    max_gps_std_m: float = 10.0,
    workers: int = 2,
    full_decode: bool = False,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Ingest ROS 1 bags, ROS 2 bag folders (sqlite3 or mcap) or .mcap files into a map.

    Nodes are placed every d metres along the GPS track (in the map's ENU frame), oriented by
    the IMU, the odometry or the GPS track; each node gets one image per camera, matched within
    the robot config's tolerance. Every 5 Hz tick is indexed for behaviour cloning. A recording
    already in the store (same content hash) is not added again; each recording is one
    transaction, so a failure or Ctrl-C leaves the store as it was.

    For example:

        topomap ingest run.bag --db forest.sqlite --robot data/robots/husky-oakd.yaml
        topomap ingest day1/ day2.mcap --db forest.sqlite --robot data/robots/husky-oakd.yaml
            --site gault --map gault-2023
        topomap ingest sample.bag --db poses.sqlite --robot data/robots/husky-oakd.yaml
            --gps-topic /fix --no-images --json
        topomap ingest run.bag --db a.sqlite --robot data/robots/sim-husky.yaml
            --camera front=/front/image_raw --camera left=/left/image_raw
        topomap ingest runs/site7 --db runs/sim.sqlite --robot data/robots/sim-husky.yaml

    A recording made by ``topomap sim record`` has a ``.sim.json`` sidecar next to it; without
    ``--site`` its site name (``sim-7-20x20``) names the site and the map, so ``topomap sim
    label`` finds the ground truth.

    Args:
        recordings: .bag files, ROS 2 bag folders (with metadata.yaml) or .mcap files.
        db: The store (SQLite path or database URL); created if missing.
        robot: Robot config YAML (topics, cameras, GPS antenna, d, r, tolerance).
        site: Site the map belongs to (default: the simulated site named in the sidecar
            files of the recordings, RECORDING.sim.json, else 'default').
        map: Map name (default: the site name).
        gps_topic: sensor_msgs/NavSatFix topic (default: the robot config's).
        imu_topic: sensor_msgs/Imu topic for orientation (default: the robot config's).
        odom_topic: nav_msgs/Odometry topic (default: the robot config's).
        cmd_topic: geometry_msgs/Twist or TwistStamped command topic (default: the config's).
        camera: NAME=TOPIC pairs overriding a camera's image topic; repeat for each camera.
        no_images: Build a pose-only map: no camera topics are needed or read.
        max_gps_std_m: Skip fixes whose horizontal standard deviation exceeds this.
        workers: Threads that decode node images.
        full_decode: Validate node JPEGs by a full decode instead of a 1/8-scale one.
        json_output: Print the summary as one JSON object on stdout instead of a table.
    """
    from topomap.store.store import Store

    if not recordings:
        raise ConfigError("give at least one recording (.bag file, ROS 2 bag folder or .mcap)")
    robot_config = load_robot_config(robot)
    options = IngestOptions(
        gps_topic=gps_topic,
        imu_topic=imu_topic,
        odom_topic=odom_topic,
        cmd_topic=cmd_topic,
        camera_topics=_parse_cameras(camera, robot_config.camera_names),
        with_images=not no_images,
        max_gps_std_m=max_gps_std_m,
        workers=workers,
        is_full_decode=full_decode,
    )
    site = site or sim_site_of(recordings) or DEFAULT_SITE
    map_name = map or site
    started = time.perf_counter()
    results: list[IngestResult] = []
    with Store.open(db) as store:
        for path in recordings:
            with tqdm(desc=path.name, unit="msg", file=sys.stderr, leave=False) as bar:
                results.append(
                    ingest_recording(
                        store, path, robot_config, site=site, map_name=map_name, options=options,
                        progress=_Progress(bar),
                    )
                )  # fmt: skip
    report = {
        "db": str(store.target),
        "site": site,
        "map": map_name,
        "seconds": round(time.perf_counter() - started, 3),
        "recordings": [
            {
                "path": str(r.path),
                "sha256": r.sha256,
                "already_ingested": r.is_duplicate,
                **r.summary,
            }
            for r in results
        ],
    }
    if json_output:
        sys.stdout.write(json.dumps(report) + "\n")
    else:
        sys.stdout.write(format_summary(report))


class _Progress:
    """Feeds (messages, images) counts into a tqdm bar, with images/s as its postfix."""

    def __init__(self, bar: tqdm[Never]) -> None:
        self.bar = bar
        self.images = 0
        self.started = time.perf_counter()

    def __call__(self, messages: int, images: int) -> None:
        self.images += images
        elapsed = max(time.perf_counter() - self.started, 1e-9)
        self.bar.set_postfix(images=self.images, images_per_s=f"{self.images / elapsed:.0f}")
        self.bar.update(messages)


def format_summary(report: dict[str, object]) -> str:
    """The final summary table of an ingest report, one block per recording."""
    lines = [f"map {report['map']!r} of site {report['site']!r} in {report['db']}"]
    recordings = report["recordings"]
    assert isinstance(recordings, list)
    for entry in recordings:
        lines.append(f"  {entry['path']}")
        if entry["already_ingested"]:
            lines.append("    already in the store (same content hash): nothing added")
            continue
        edges = entry["edges"]
        rows = [
            ("format", entry["format"]),
            ("nodes", f"{entry['nodes']} new, {entry['map_nodes']} in map "
                      f"({entry['frontier_nodes']} frontier)"),
            ("edges", ", ".join(f"{k} {v}" for k, v in edges.items())),
            ("images", entry["images"]),
            ("5 Hz samples", entry["samples"]),
            ("distance", f"{entry['distance_m']:.1f} m"),
            ("duration", f"{entry['duration_s']:.1f} s"),
            ("heading from", entry["heading_source"]),
            ("skipped", ", ".join(f"{k}: {v}" for k, v in entry["skipped"].items()) or "nothing"),
            ("header - bag time", ", ".join(
                f"{t} {s:+.3f} s" for t, s in entry["time_offsets_s"].items()) or "-"),
        ]  # fmt: skip
        width = max(len(name) for name, _ in rows)
        lines += [f"    {name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines) + "\n"
