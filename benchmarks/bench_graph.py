"""Benchmark map building: batch, incremental, rebuild-per-insert and brute force; frontiers.

Run by hand::

    PYTHONPATH=. .venv/bin/python benchmarks/bench_graph.py        # 1e3 .. 1e6 nodes
    PYTHONPATH=. .venv/bin/python benchmarks/bench_graph.py --sizes 1000 10000 --limit-s 20

Nodes follow a random walk with 1 m steps and smoothly changing heading (an AR(1) yaw rate),
so their density is that of a robot driving around (about 4 edges per node). Each size reports:

* ``batch``: :func:`topomap.graph.build_map` with the three husky-oakd cameras at 640x480,
  and without cameras (``edges``), the difference being the visibility computation;
* ``incremental``: :class:`topomap.graph.MapBuilder`, one ``add_node`` per node, with cameras;
* ``rebuild``: the reference release's way, a scipy ``KDTree`` of all nodes rebuilt at every
  insert, then ``query_ball_point`` (edges only);
* ``brute``: all distances to earlier nodes at every insert, O(N^2) (edges only).

Slow methods run only while their predicted time (from the previous size) stays under
``--limit-s``; beyond it they print "skipped". Ratios are against the batch path's edge-only
time of the same run. Then frontier computation is timed on a 10^4-node map.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.signal import lfilter
from scipy.spatial import KDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.frontiers import FrontierGrid, GridExtent, active_frontier_nodes, find_frontiers
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import MapBuilder, build_map
from topomap.robot_config import load_robot_config

ROOT = Path(__file__).resolve().parents[1]


def random_walk(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n, 3), quaternions (n, 4) and stamps (n,) of a smooth 1 m-step random walk.

    The yaw rate is an AR(1) process (0.9 memory, 0.03 rad noise per step), so the walk turns
    smoothly and rarely circles: about 3.5-4 neighbour pairs within 3 m per node.
    """
    rng = np.random.default_rng(seed)
    yaw_rate = lfilter([1.0], [1.0, -0.9], rng.normal(0.0, 0.03, n))
    yaw = np.cumsum(yaw_rate)
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    z = np.cumsum(rng.normal(0.0, 0.02, n))
    stamps = np.arange(n, dtype=np.int64) * 1_000_000_000
    return np.column_stack([xy, z]), quaternion_from_yaw(yaw), stamps


def rebuild_edges(xy: np.ndarray, radius_m: float) -> int:
    """Edge count, rebuilding a KDTree of all nodes at every insert (the reference release)."""
    count = 0
    for i in range(1, len(xy)):
        tree = KDTree(xy[: i + 1])
        count += len(tree.query_ball_point(xy[i], radius_m)) - 1
    return count


def brute_edges(xy: np.ndarray, radius_m: float) -> int:
    """Edge count from all distances to earlier nodes at every insert."""
    count = 0
    r2 = radius_m * radius_m
    for i in range(1, len(xy)):
        d = xy[:i] - xy[i]
        count += int(np.count_nonzero(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= r2))
    return count


def incremental(
    positions: np.ndarray,
    orientations: np.ndarray,
    stamps: np.ndarray,
    config: MapConfig,
    cameras: list[CameraModel],
) -> int:
    builder = MapBuilder(config, cameras)
    for i in range(len(positions)):
        builder.add_node(positions[i], orientations[i], int(stamps[i]))
    return builder.snapshot().topo.num_edges  # the snapshot projects the new pairs


CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def timed(
    clock: Callable[[], float], function: Callable[..., object], *args: object, **kwargs: object
) -> float:
    """Seconds one call of ``function(*args, **kwargs)`` takes on ``clock``."""
    start = clock()
    function(*args, **kwargs)
    return clock() - start


def best_of(
    clock: Callable[[], float],
    repeats: int,
    function: Callable[..., object],
    *args: object,
    **kwargs: object,
) -> float:
    """The fastest of ``repeats`` calls, in seconds."""
    return min(timed(clock, function, *args, **kwargs) for _ in range(repeats))


class Gate:
    """Runs a method only while its predicted time stays under the limit."""

    def __init__(self, limit_s: float, exponent: float) -> None:
        self.limit_s = limit_s
        self.exponent = exponent
        self.last: tuple[int, float] | None = None

    def allows(self, n: int) -> bool:
        if self.last is None:
            return True
        last_n, last_s = self.last
        return bool(last_s * (n / last_n) ** self.exponent <= self.limit_s)

    def record(self, n: int, seconds: float) -> None:
        self.last = (n, seconds)


def fmt(seconds: float | None) -> str:
    return "skipped" if seconds is None else f"{seconds:9.3f}"


def ratio(seconds: float | None, base: float) -> str:
    return "" if seconds is None else f"{seconds / base:8.1f}x"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10**3, 10**4, 10**5, 10**6])
    parser.add_argument("--limit-s", type=float, default=60.0, help="skip methods predicted slower")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robot", type=Path, default=ROOT / "data" / "robots" / "husky-oakd.yaml")
    parser.add_argument("--frontier-nodes", type=int, default=10**4)
    parser.add_argument(
        "--clock", choices=sorted(CLOCKS), default="wall",
        help="wall time, or this process's CPU time (steadier on a shared machine)",
    )  # fmt: skip
    args = parser.parse_args()
    clock = CLOCKS[args.clock]

    config = MapConfig()
    cameras = [spec.model().scaled(640, 480) for spec in load_robot_config(args.robot).cameras]
    gates = {
        "incremental": Gate(args.limit_s, 1.1),
        "rebuild": Gate(args.limit_s, 2.1),
        "brute": Gate(args.limit_s, 2.0),
    }
    print(f"map building, d = {config.node_spacing_m} m, r = {config.neighbour_radius_m} m, "
          f"{len(cameras)} cameras {cameras[0].width}x{cameras[0].height}, "
          f"{args.clock} seconds")  # fmt: skip
    header = (
        f"{'nodes':>9} {'edges':>9} {'vis rows':>9} | {'batch':>9} {'edges':>9} {'visib.':>9} | "
        f"{'increm.':>9} {'ratio':>9} | {'rebuild':>9} {'ratio':>9} | {'brute':>9} {'ratio':>9}"
    )
    print(header)
    print("-" * len(header))
    warm = random_walk(100, args.seed)
    build_map(*warm, config, cameras)
    for n in args.sizes:
        positions, orientations, stamps = random_walk(n, args.seed)
        xy = positions[:, :2]
        batch_s = timed(clock, build_map, positions, orientations, stamps, config, cameras)
        edges_s = timed(clock, build_map, positions, orientations, stamps, config, [])
        built = build_map(positions, orientations, stamps, config, cameras)
        edge_count, vis_rows = built.topo.num_edges, len(built.visibility)
        del built
        methods: dict[str, tuple[Callable[..., int], tuple[object, ...]]] = {
            "incremental": (incremental, (positions, orientations, stamps, config, cameras)),
            "rebuild": (rebuild_edges, (xy, config.neighbour_radius_m)),
            "brute": (brute_edges, (xy, config.neighbour_radius_m)),
        }
        results: dict[str, float | None] = {}
        for name, (function, function_args) in methods.items():
            gate = gates[name]
            if not gate.allows(n):
                results[name] = None
                continue
            start = clock()
            count = function(*function_args)
            results[name] = seconds = clock() - start
            gate.record(n, seconds)
            # Same number of edges: the 1 m DRIVEN edges all lie within r, so all are pairs.
            if count != edge_count:
                raise RuntimeError(f"{name} found {count} edges, build_map {edge_count}")
        print(
            f"{n:>9} {edge_count:>9} {vis_rows:>9} | {fmt(batch_s)} {fmt(edges_s)} "
            f"{fmt(batch_s - edges_s)} | {fmt(results['incremental'])} "
            f"{ratio(results['incremental'], batch_s):>9} | {fmt(results['rebuild'])} "
            f"{ratio(results['rebuild'], edges_s):>9} | {fmt(results['brute'])} "
            f"{ratio(results['brute'], edges_s):>9}"
        )
    print("ratios: incremental vs batch with visibility; rebuild and brute vs batch edges only")

    n = args.frontier_nodes
    positions, orientations, stamps = random_walk(n, args.seed)
    frontiers = FrontierConfig()
    print(f"\nfrontiers of a {n}-node map (best of 5)")
    for extent in GridExtent:
        grid = FrontierGrid.around(positions[0, :2], frontiers, extent)
        plain = build_map(positions, orientations, stamps, config, [])
        full = build_map(
            positions, orientations, stamps, config, [], frontiers=frontiers, extent=extent
        )
        cells_s = best_of(clock, 5, find_frontiers, positions, grid)
        active_s = best_of(clock, 5, active_frontier_nodes, full.topo, frontiers, extent)
        with_s = best_of(clock, 5, build_map, positions, orientations, stamps, config, [],
            frontiers=frontiers, extent=extent,
        )  # fmt: skip
        without_s = best_of(clock, 5, build_map, positions, orientations, stamps, config, [])
        builder = MapBuilder.from_built(plain, config, [], frontiers, extent)
        update_s = timed(clock, builder.update_frontiers)
        again_s = timed(clock, builder.update_frontiers)
        print(
            f"  {extent.value:>8}: {full.topo.num_nodes - n:>5} frontier nodes | cells from "
            f"scratch {cells_s * 1e3:6.2f} ms | active_frontier_nodes {active_s * 1e3:6.2f} ms | "
            f"build_map frontier stage {(with_s - without_s) * 1e3:6.2f} ms | "
            f"update_frontiers first {update_s * 1e3:6.2f} ms, again {again_s * 1e3:5.2f} ms"
        )
    print("targets: 1e5 nodes < 2 s, 1e6 < 30 s, frontiers of 1e4 nodes < 50 ms")


if __name__ == "__main__":
    main()
