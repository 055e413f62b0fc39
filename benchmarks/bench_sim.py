"""Simulated seconds per wall second of the simulated Husky with three cameras at 5 Hz.

Run by hand:  .venv/bin/python benchmarks/bench_sim.py [--seconds 60] [--site 7]

Times, in the same run and on the same site:
  baseline  rendering alone: three 224x224 cameras per tick, nothing else
  no-cams   driver + base + sensors, no cameras
  sim       driver + base + sensors + three cameras + JPEG encoding (no file)
  record    the whole `topomap sim record` path, writing a ROS 2 mcap recording
and prints each as a real-time factor (simulated s / wall s; target >= 1x for `record`) and
as a ratio to the baseline's time per tick.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per case")
    parser.add_argument("--site", type=int, default=7)
    parser.add_argument("--size", type=float, default=20.0)
    args = parser.parse_args()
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
    site = generate_site(args.site, SiteConfig(size_x_m=args.size, size_y_m=args.size))
    truth = compute_truth(site)
    ticks = round(args.seconds * robot.control_hz)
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
    print(f"site {site.name}, {sim_s:.0f} simulated s per case ({ticks} ticks at 5 Hz), 224x224")
    print(f"{'case':28s} {'wall s':>8s} {'ms/tick':>8s} {'x real time':>12s} {'vs baseline':>12s}")
    for name, wall in results.items():
        print(
            f"{name:28s} {wall:8.2f} {1000 * wall / ticks:8.1f} {sim_s / wall:11.2f}x "
            f"{wall / baseline:11.2f}x"
        )
    print(f"recording size: {size_mb:.1f} MB ({size_mb / sim_s * 60:.1f} MB per minute)")


if __name__ == "__main__":
    main()
