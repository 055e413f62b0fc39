"""Simulated seconds per wall second of the simulated Husky with three cameras at 5 Hz.

Run by hand:  .venv/bin/python benchmarks/bench_sim.py [--seconds 60] [--site 7] [--sizes 20,100]

Times, in the same run, on site ``--site`` at each of ``--sizes`` (metres a side; the default
compares the paper's 20 m x 20 m with 1 ha):
  baseline  rendering alone: three 224x224 cameras per tick, nothing else
  no-cams   driver + base + sensors, no cameras
  sim       driver + base + sensors + three cameras + JPEG encoding (no file)
  record    the whole `topomap sim record` path, writing a ROS 2 mcap recording
and prints each as a real-time factor (simulated s / wall s; target >= 2x for `sim` at 1 ha)
and as a ratio to the baseline's time per tick. The ground truth's costs are printed per size
too: building the site and its truth grid, one oracle Definition 1 query (an image of a node
and a target 1-3 m away) and one oracle controller path (a goal 3 m away). The last table
puts every size against the first, case by case.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robot.sim.site import Site
    from robot.sim.truth import TruthGrid
    from topomap.robot_config import RobotConfig

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per case")
    parser.add_argument("--site", type=int, default=7)
    parser.add_argument(
        "--sizes", default="20,100", help="site sides in metres, compared with the first"
    )
    args = parser.parse_args()
    sizes = [float(text) for text in args.sizes.split(",")]
    per_size = {size: _bench_size(args.site, size, args.seconds) for size in sizes}
    first = sizes[0]
    print(f"\nevery size against {first:g} m (wall time per case, same run)")
    for size in sizes[1:]:
        for name, wall in per_size[size].items():
            print(f"  {size:g} m {name:28s} {wall / per_size[first][name]:6.2f}x the time")


def _bench_size(site_seed: int, size_m: float, seconds: float) -> dict[str, float]:
    """Print the cases for one site size; the wall times per case."""
    os.environ.setdefault("MUJOCO_GL", "egl")

    from robot.sim.driver import ExpertDriver
    from robot.sim.husky import SimHusky
    from robot.sim.record import RecordConfig, record_drive
    from robot.sim.render import CameraRig
    from robot.sim.site import SiteConfig, generate_site
    from robot.sim.truth import compute_truth
    from robot.sim.world import build_world
    from topomap.codec import encode_jpeg
    from topomap.robot_config import load_robot_config

    robot = load_robot_config(REPO / "data" / "robots" / "sim-husky.yaml")
    began = time.perf_counter()
    site = generate_site(site_seed, SiteConfig(size_x_m=size_m, size_y_m=size_m))
    truth = compute_truth(site)
    truth_s = time.perf_counter() - began
    oracle_ms, path_ms = _truth_queries(site, truth, robot)
    ticks = round(seconds * robot.control_hz)
    sim_s = ticks / robot.control_hz
    results: dict[str, float] = {}

    def drive(with_cameras: bool) -> float:
        world = build_world(site, robot)
        rng = np.random.default_rng(0)
        driver = ExpertDriver(truth, rng)
        with SimHusky(world, truth, robot, rng, has_cameras=with_cameras) as husky:
            husky.observe(with_cameras)  # GL context warm-up outside the timing
            began = time.perf_counter()
            report = None
            for _ in range(ticks):
                report = husky.command(*driver.act(*husky.xy_yaw, report))
                obs = husky.observe(with_cameras)
                for image in obs.images.values():
                    encode_jpeg(image)
            return time.perf_counter() - began

    world = build_world(site, robot)
    with CameraRig(world) as rig:
        rig.render()
        began = time.perf_counter()
        for _ in range(ticks):
            rig.render()
        results["baseline (render only)"] = time.perf_counter() - began
    results["no-cams (drive, sensors)"] = drive(False)
    results["sim (+3 cameras, JPEG)"] = drive(True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench"
        began = time.perf_counter()
        record_drive(site, robot, out, RecordConfig(duration_s=sim_s))
        results["record (mcap, full)"] = time.perf_counter() - began
        size_mb = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6

    baseline = results["baseline (render only)"]
    print(
        f"site {site.name} ({size_m:g} m x {size_m:g} m), {sim_s:.0f} simulated s per case "
        f"({ticks} ticks at 5 Hz), 224x224"
    )
    print(f"{'case':28s} {'wall s':>8s} {'ms/tick':>8s} {'x real time':>12s} {'vs baseline':>12s}")
    for name, wall in results.items():
        print(
            f"{name:28s} {wall:8.2f} {1000 * wall / ticks:8.1f} {sim_s / wall:11.2f}x "
            f"{wall / baseline:11.2f}x"
        )
    print(f"recording size: {size_mb:.1f} MB ({size_mb / sim_s * 60:.1f} MB per minute)")
    print(
        f"ground truth: site + truth grid {truth_s:.1f} s; oracle Definition 1 {oracle_ms:.2f} ms "
        f"per image; oracle controller path {path_ms:.1f} ms per goal\n"
    )
    return results


def _truth_queries(site: Site, truth: TruthGrid, robot: RobotConfig) -> tuple[float, float]:
    """Mean ms of one oracle Definition 1 query and of one oracle controller path."""
    from robot.backends.oracle import OracleController
    from robot.sim.husky import pose_on_terrain
    from robot.sim.oracle import image_traversable
    from topomap.geometry.geodesy import GeoOrigin

    rng = np.random.default_rng(1)
    camera = robot.camera("front").model()
    size = site.size_x_m
    queries = rng.uniform([2.0, 2.0, -3.0, 1.0], [size - 2, size - 2, 3.0, 3.0], (200, 4))
    began = time.perf_counter()
    for x, y, yaw, d in queries:
        T = pose_on_terrain(site, x, y, yaw)
        goal = np.array([x + d * np.cos(yaw), y + d * np.sin(yaw), 0.0])
        image_traversable(site, truth, T, camera, goal)
    oracle_ms = (time.perf_counter() - began) / len(queries) * 1e3
    controller = OracleController(site, truth, GeoOrigin(0.0, 0.0, 0.0))
    began = time.perf_counter()
    for x, y, yaw, _ in queries[:40]:
        goal = np.array([x + 3.0 * np.cos(yaw), y + 3.0 * np.sin(yaw)])
        controller._plan(np.array([x, y]), goal)  # the path search alone, as on a new goal
    path_ms = (time.perf_counter() - began) / 40 * 1e3
    return oracle_ms, path_ms


if __name__ == "__main__":
    main()
