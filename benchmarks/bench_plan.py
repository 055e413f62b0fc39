"""Benchmark planning: one explorer replan on 400 m² and 1 km² maps; A* vs networkx at 10^5 nodes.

Run by hand::

    PYTHONPATH=. .venv/bin/python benchmarks/bench_plan.py
    PYTHONPATH=. .venv/bin/python benchmarks/bench_plan.py --skip-km2   # the quick part only

``replan``: :func:`topomap.planning.explore.plan_next` (active frontiers, the zone-clipped planning
graph, reachability, kinematic selection, A*) on a map half explored by a lawnmower drive, with
every neighbour and frontier edge predicted traversable except a random 20 % (untraversable).
The 400 m² map is the paper's 20 m x 20 m zone (10 x 10 cells of 2 m); the 1 km² map is a
1000 m x 1000 m zone (500 x 500 cells). Target: replan < 10 ms on 400 m².

``astar``: :func:`topomap.planning.astar.plan_path` (the compiled numba loop) and
:func:`~topomap.planning.astar.plan_path_reference` (pure Python, heapq) against
``networkx.astar_path`` with the same Euclidean heuristic on the same random geometric graph
(10^5 nodes at 1 per m², radius-1.6 m neighbours), all timed in this run over the same
start/goal pairs, every path length checked against networkx's. Target: compiled >= 10x
networkx. Building the CSR adjacency (once per map change) and numba's compile or cache load
(once per process) are timed separately.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import build_map
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.astar import (
    build_adjacency,
    choose_landmarks,
    plan_path,
    plan_path_reference,
)
from topomap.planning.explore import ExploreConfig, PlanRequest, nearest_visited_node, plan_next


def lawnmower(size_m: float, lane_m: float, fraction: float) -> np.ndarray:
    """(n, 2) points 1 m apart along a lawnmower over the lower ``fraction`` of a square."""
    half = size_m / 2.0 - 1.0
    lanes = np.arange(-half, -half + fraction * 2 * half + 1e-9, lane_m)
    points: list[np.ndarray] = []
    xs = np.arange(-half, half + 1e-9, 1.0)
    for k, y in enumerate(lanes):
        row = xs if k % 2 == 0 else xs[::-1]
        points.append(np.stack([row, np.full(len(row), y)], axis=1))
    return np.concatenate(points)


def explored_map(size_m: float, seed: int) -> TopoMap:
    """A half-explored map of a size_m x size_m zone centred on its first node."""
    xy = lawnmower(size_m, lane_m=2.0, fraction=0.5)
    xy = np.concatenate([[[0.0, 0.0]], xy - xy[0] + [0.0, 0.0]]) if False else xy
    n = len(xy)
    positions = np.column_stack([xy, np.zeros(n)])
    yaw = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    # Anchor the zone on the map centre: the first node must be the centre of the zone.
    positions = np.concatenate([[[0.0, 0.0, 0.0]], positions])
    yaw = np.concatenate([[0.0], yaw])
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=round(size_m / 2.0))
    built = build_map(
        positions,
        quaternion_from_yaw(yaw),
        np.arange(n + 1, dtype=np.int64),
        MapConfig(),
        cameras=(),
        segments=np.concatenate([[0], np.ones(n, np.int64)]),
        frontiers=frontiers,
    )
    topo = built.topo
    rng = np.random.default_rng(seed)
    states = topo.edge_states.copy()
    open_edges = topo.edge_kinds != EdgeKind.DRIVEN.code
    blocked = rng.uniform(size=topo.num_edges) < 0.2
    states[open_edges] = np.where(
        blocked[open_edges], Traversability.UNTRAVERSABLE.code, Traversability.TRAVERSABLE.code
    )
    return topo.with_edge_states(states)


def time_replan(size_m: float, repeats: int) -> None:
    topo = explored_map(size_m, seed=0)
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=round(size_m / 2.0))
    xy = topo.positions[topo.visited_mask][-1, :2]
    start = nearest_visited_node(topo, xy)
    assert start is not None
    config = ExploreConfig()
    times = []
    decision = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        decision = plan_next(PlanRequest(topo, frontiers, start, xy, 0.3, config))
        times.append(time.perf_counter() - t0)
    assert decision is not None and not decision.is_done
    best, median = min(times), float(np.median(times))
    target = " (target < 10 ms)" if size_m <= 20 else ""
    print(
        f"replan {size_m:g} m x {size_m:g} m: {topo.num_nodes:,} nodes, {topo.num_edges:,} edges, "
        f"{len(decision.active):,} active frontiers; median {median * 1e3:.2f} ms, "
        f"best {best * 1e3:.2f} ms{target}"
    )


def geometric_graph(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n nodes uniformly at 1 per m² (a 1 m-spaced map) with edges up to 1.6 m long."""
    rng = np.random.default_rng(seed)
    side = math.sqrt(n) * 1.0
    xy = rng.uniform(0, side, (n, 2))
    positions = np.column_stack([xy, rng.normal(0, 0.1, n)])
    pairs = cKDTree(xy).query_pairs(1.6, output_type="ndarray")
    return positions, np.sort(pairs, axis=1).astype(np.int64)


def time_astar(n: int, queries: int) -> None:
    positions, edges = geometric_graph(n, seed=1)
    t0 = time.perf_counter()
    adjacency = build_adjacency(positions, edges)
    t_build = time.perf_counter() - t0
    lengths = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    graph = nx.Graph()
    graph.add_weighted_edges_from(
        (int(a), int(b), float(w)) for (a, b), w in zip(edges, lengths, strict=True)
    )
    pos = [tuple(p) for p in positions.tolist()]

    def heuristic(u: int, v: int) -> float:
        a, b = pos[u], pos[v]
        return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)

    t0 = time.perf_counter()
    landmarks = choose_landmarks(adjacency, count=8)
    t_landmarks = time.perf_counter() - t0
    rng = np.random.default_rng(2)
    labels = adjacency.components()
    biggest = np.bincount(labels).argmax()
    members = np.flatnonzero(labels == biggest)
    pairs = rng.choice(members, (queries, 2))
    t0 = time.perf_counter()
    plan_path(adjacency, int(pairs[0, 0]), int(pairs[0, 1]))  # compile, or load numba's cache
    t_compile = time.perf_counter() - t0
    times = dict.fromkeys(("networkx", "reference", "compiled", "compiled_alt"), 0.0)
    for s, g in pairs.tolist():
        t0 = time.perf_counter()
        nodes = nx.astar_path(graph, s, g, heuristic=heuristic, weight="weight")
        times["networkx"] += time.perf_counter() - t0
        found = {}
        for name, plan, marks in (
            ("reference", plan_path_reference, None),
            ("compiled", plan_path, None),
            ("compiled_alt", plan_path, landmarks),
        ):
            t0 = time.perf_counter()
            found[name] = plan(adjacency, s, g, marks)
            times[name] += time.perf_counter() - t0
        nx_len = sum(graph[u][v]["weight"] for u, v in itertools.pairwise(nodes))
        for ours in found.values():
            assert ours is not None
            assert abs(nx_len - ours.length_m) < 1e-6 * max(1.0, nx_len), (nx_len, ours.length_m)
    per = 1e3 / queries
    theirs = times["networkx"]
    print(
        f"A* on {n:,} nodes / {len(edges):,} edges, {queries} random queries, equal costs "
        f"checked, ms per query: networkx {theirs * per:.1f}; ours, same Euclidean heuristic: "
        f"pure-Python reference {times['reference'] * per:.1f} "
        f"({theirs / times['reference']:.1f}x), compiled {times['compiled'] * per:.2f} "
        f"({theirs / times['compiled']:.1f}x; target >= 10x); compiled with 8 ALT landmarks "
        f"{times['compiled_alt'] * per:.2f} ({theirs / times['compiled_alt']:.1f}x). "
        f"Once per graph: CSR {t_build * 1e3:.0f} ms, landmarks {t_landmarks * 1e3:.0f} ms; "
        f"once per process: numba compile or cache load {t_compile * 1e3:.0f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-km2", action="store_true", help="skip the 1 km² replan")
    parser.add_argument("--nodes", type=int, default=100_000)
    parser.add_argument("--queries", type=int, default=20)
    args = parser.parse_args()
    time_replan(20.0, repeats=50)
    if not args.skip_km2:
        time_replan(1000.0, repeats=3)
    time_astar(args.nodes, args.queries)


if __name__ == "__main__":
    main()
