"""Benchmark planning: the explorer's replan and its full node tick at 400 m² and 1 ha; A*.

Run by hand::

    PYTHONPATH=. .venv/bin/python benchmarks/bench_plan.py
    PYTHONPATH=. .venv/bin/python benchmarks/bench_plan.py --quick      # 2,000-node tick, no km²
    PYTHONPATH=. .venv/bin/python benchmarks/bench_plan.py --skip-km2   # without the 1 km² replan

``replan``: :func:`topomap.planning.explore.plan_next` (active frontiers, the zone-clipped planning
graph, reachability, kinematic selection, A*) from the last node of a lawnmower drive with lanes
1 m apart (nodes 1 m apart) that leaves the top 4 m of the zone unexplored (one row of frontier
cells), every neighbour and frontier edge predicted traversable except a random 20 %
(untraversable): on the paper's 20 m x 20 m zone (10 x 10 cells of λ = 2 m, 320 lawnmower
nodes) and on 1 ha, 100 m x 100 m (50 x 50 cells, 9,600 nodes), p50/p95/max over repeats and
the ratio of the p95s. Target: p95 < 10 ms at 1 ha. Also (``--skip-km2`` skips it) a 1 km² zone
(500 x 500 cells) half explored with lanes 2 m apart (250,000 nodes).

``tick``: the explorer's node tick (``robot.explorer.Explorer._add_node`` and ``_store_growth``,
then its Replan), with the real code on a real SQLite store in a temporary folder, timed at every
node while a map grows node by node along a 1 m lawnmower of the zone (from the zone's centre,
then from a corner): :meth:`~topomap.graph.MapBuilder.add_node` and ``update_frontiers``, three
224 x 224 JPEGs (:func:`topomap.codec.encode_jpeg`, the sim Husky's cameras), ``snapshot``,
:meth:`~topomap.store.Store.extend_recording`, :meth:`~topomap.store.Store.add_predictions` for
the new edges (probabilities from a fixed rule, not a network: Trav_θ's own time is not in it),
the map read back with the model and threshold, and ``plan_next``. The read is
:meth:`~topomap.store.Store.refresh_map` (the rows added since the previous read), which the
explorer's Replan should use instead of :meth:`~topomap.store.Store.load_map` (a whole read:
O(map) per node); every 1,000 nodes a whole ``load_map`` is timed apart (not in the tick) and
checked equal to it. Printed: p50/p99/max of the 400 m² zone (400 nodes) and of the 1 ha zone
per decade of map size (to ``--tick-nodes``, 10^4 by default), the ratio of the p99s to the
400 m² one, the phases of the last 1,000 ticks, the whole ``load_map`` times, and the store's
growth per 1,000 nodes (it must be linear). Target: p99 < 100 ms at 10^4 nodes. ``--profile``
prints cProfile's top functions (by own time) of the 1 ha growth.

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
import cProfile
import hashlib
import itertools
import math
import pstats
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import cv2
import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from topomap.codec import ImageArray, encode_jpeg
from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin
from topomap.graph import BuiltMap, MapBuilder, build_map
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.astar import (
    build_adjacency,
    choose_landmarks,
    plan_path,
    plan_path_reference,
)
from topomap.planning.explore import ExploreConfig, PlanRequest, nearest_visited_node, plan_next
from topomap.robot_config import load_robot_config
from topomap.store import LiveMap, Store
from topomap.store.records import ImageRecord, RecordingWrite

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

ROBOT_CONFIG = Path(__file__).resolve().parents[1] / "data" / "robots" / "sim-husky.yaml"
"""The simulated Husky: three cameras, d = 1 m, r = 3 m."""


def lawnmower(size_m: float, lane_m: float, covered_m: float) -> FloatArray:
    """(n, 2) points 1 m apart along lanes ``lane_m`` apart over a size_m x size_m square.

    The square is centred on the origin; the lanes run along x, boustrophedon, from the bottom
    edge up to ``covered_m`` above it (the rest stays unexplored: frontier cells along it).
    """
    half = size_m / 2.0
    xs = np.arange(-half + 0.5, half, 1.0)
    ys = np.arange(-half + lane_m / 2.0, -half + covered_m, lane_m)
    points = [
        np.stack([xs if k % 2 == 0 else xs[::-1], np.full(len(xs), y)], axis=1)
        for k, y in enumerate(ys)
    ]
    return np.concatenate(points)


def headings(xy: FloatArray) -> FloatArray:
    """(n,) yaw of each point of a path (n, 2) toward the next (the last keeps the one before)."""
    step = np.diff(xy, axis=0)
    yaw = np.arctan2(step[:, 1], step[:, 0])
    return np.concatenate([yaw, yaw[-1:]]) if len(yaw) else np.zeros(len(xy))


def zone_config(size_m: float) -> FrontierConfig:
    """The frontier grid of a size_m x size_m zone of λ = 2 m cells (the paper's λ)."""
    return FrontierConfig(cell_size_m=2.0, zone_cells=round(size_m / 2.0))


def explored_map(size_m: float, lane_m: float, covered_m: float, seed: int) -> TopoMap:
    """A size_m x size_m zone explored by :func:`lawnmower`, around a first node at its centre.

    Neighbour and frontier edges are traversable except a random 20 % (untraversable).
    """
    xy = np.concatenate([[[0.0, 0.0]], lawnmower(size_m, lane_m, covered_m)])
    n = len(xy)
    built = build_map(
        np.column_stack([xy, np.zeros(n)]),
        quaternion_from_yaw(headings(xy)),
        np.arange(n, dtype=np.int64),
        MapConfig(),
        cameras=(),
        segments=np.concatenate([[0], np.ones(n - 1, np.int64)]),  # the centre: a put-back
        frontiers=zone_config(size_m),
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


class Timings(NamedTuple):
    """Times of one measured step (s), with what the map held."""

    label: str
    times: FloatArray
    """(k,) seconds per repeat or tick."""
    detail: str

    def line(self, quantiles: tuple[float, ...]) -> str:
        """'p50 1.23 ms, p95 ... , max ...' over the times."""
        parts = [f"p{q:g} {np.percentile(self.times, q) * 1e3:.2f} ms" for q in quantiles]
        return ", ".join([*parts, f"max {self.times.max() * 1e3:.2f} ms"])


def time_replan(size_m: float, lane_m: float, covered_m: float, repeats: int) -> Timings:
    """:func:`plan_next` ``repeats`` times from the last lawnmower node of :func:`explored_map`."""
    topo = explored_map(size_m, lane_m, covered_m, seed=0)
    frontiers = zone_config(size_m)
    xy = topo.positions[topo.visited_mask][-1, :2]
    start = nearest_visited_node(topo, xy)
    assert start is not None
    config = ExploreConfig()
    plan_next(PlanRequest(topo, frontiers, start, xy, 0.3, config))  # numba: compile or load
    times = np.empty(repeats)
    decision = None
    for k in range(repeats):
        t0 = time.perf_counter()
        decision = plan_next(PlanRequest(topo, frontiers, start, xy, 0.3, config))
        times[k] = time.perf_counter() - t0
    assert decision is not None and not decision.is_done
    visited = int(topo.visited_mask.sum())
    detail = (
        f"{visited:,} visited nodes ({topo.num_nodes:,} in all), {topo.num_edges:,} edges, "
        f"{len(decision.active):,} active frontiers"
    )
    return Timings(f"{size_m:g} m x {size_m:g} m", times, detail)


def print_replans(args: argparse.Namespace) -> None:
    """The replan on 400 m² and 1 ha (lanes 1 m apart, the top 4 m unexplored), and on 1 km²."""
    small = time_replan(20.0, 1.0, 16.0, repeats=args.repeats)
    hectare = time_replan(100.0, 1.0, 96.0, repeats=args.repeats)
    for case in (small, hectare):
        print(f"replan {case.label}: {case.detail}; {case.line((50, 95))}")
    ratio = np.percentile(hectare.times, 95) / np.percentile(small.times, 95)
    print(f"replan 1 ha / 400 m²: p95 x{ratio:.1f} (target: 1 ha p95 < 10 ms)")
    if not args.skip_km2:
        km2 = time_replan(1000.0, 2.0, 500.0, repeats=3)
        print(f"replan {km2.label} (lanes 2 m, half explored): {km2.detail}; {km2.line((50,))}")


LOAD_EVERY = 1000
"""Every this many nodes the tick's read is checked against a whole load_map (timed apart)."""
RULE_MODEL = "bench-rule"
"""The benchmark's stand-in for Trav_θ in the store."""


def camera_frames(count: int, rng: np.random.Generator) -> list[ImageArray]:
    """``count`` random-ish (224, 224, 3) frames: smooth colour blobs plus pixel noise."""
    frames = []
    for _ in range(count):
        coarse = rng.integers(0, 256, (14, 14, 3), dtype=np.uint8)
        smooth = cv2.resize(coarse, (224, 224), interpolation=cv2.INTER_CUBIC).astype(np.int16)
        noisy = smooth + rng.integers(-12, 13, smooth.shape, dtype=np.int16)
        frames.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return frames


def rule_scores(
    built: BuiltMap, first_new_node: int, camera_names: tuple[str, ...]
) -> tuple[dict[int, float], list[tuple[int, str, int, float]]]:
    """Edge and image probabilities for the edges of the new nodes, from a fixed rule.

    As the explorer's scorers do: one row per visibility row of a new edge, and each seen edge
    gets the largest of its images' probabilities. The rule: 0.1 for one pair in five (by the
    node indices), else 0.9.
    """
    topo, vis = built.topo, built.visibility
    new_edges = np.flatnonzero(np.maximum(topo.edges[:, 0], topo.edges[:, 1]) >= first_new_node)
    pairs = topo.edges[new_edges].tolist()
    edge_of = {(a, b): int(e) for e, (a, b) in zip(new_edges.tolist(), pairs, strict=True)}
    rows = np.flatnonzero(np.maximum(vis.viewer, vis.target) >= first_new_node)
    viewers, targets = vis.viewer[rows], vis.target[rows]
    lo, hi = np.minimum(viewers, targets), np.maximum(viewers, targets)
    probabilities = np.where((lo * 7919 + hi) % 5 == 0, 0.1, 0.9)
    edge_p: dict[int, float] = {}
    image_p: list[tuple[int, str, int, float]] = []
    for viewer, camera, target, a, b, p in zip(
        viewers.tolist(),
        vis.camera[rows].tolist(),
        targets.tolist(),
        lo.tolist(),
        hi.tolist(),
        probabilities.tolist(),
        strict=True,
    ):
        edge = edge_of[(a, b)]
        image_p.append((viewer, camera_names[camera], target, p))
        edge_p[edge] = max(edge_p.get(edge, 0.0), p)
    return edge_p, image_p


PHASES = ("add_node", "encode", "snapshot", "extend", "predict", "refresh_map", "plan")
"""The parts of a tick, in order."""


class TickRun(NamedTuple):
    """Every tick of one growth: its time per phase and the map it ended with."""

    label: str
    phases: FloatArray
    """(ticks, len(PHASES)) seconds."""
    visited: IndexArray
    """(ticks,) visited nodes after the tick."""
    store_bytes: list[tuple[int, int]]
    """(visited nodes, store file bytes, WAL included) every 1,000 nodes."""
    full_loads: list[tuple[int, float]]
    """(visited nodes, seconds) of a whole :meth:`Store.load_map`, every ``LOAD_EVERY`` nodes."""

    @property
    def totals(self) -> FloatArray:
        """(ticks,) seconds per tick."""
        total: FloatArray = self.phases.sum(axis=1)
        return total


def store_size(path: Path) -> int:
    """Bytes of a SQLite store with its WAL."""
    wal = path.with_name(path.name + "-wal")
    return path.stat().st_size + (wal.stat().st_size if wal.exists() else 0)


def grow_map(size_m: float, nodes: int, folder: Path) -> TickRun:
    """Grow a map node by node along a 1 m lawnmower of the zone, as the explorer's node tick.

    The first node is the zone's centre; the lawnmower starts at a corner (a put-back, not
    linked to the centre). Each tick: :meth:`MapBuilder.add_node`, ``update_frontiers``,
    three JPEGs, ``snapshot``, :meth:`Store.extend_recording`, :meth:`Store.add_predictions`
    of the new edges (:func:`rule_scores`), :meth:`Store.refresh_map` with the model and
    threshold (the incremental :meth:`Store.load_map`; every ``LOAD_EVERY`` nodes a whole
    ``load_map`` is timed apart and checked equal), :func:`plan_next` from the nearest visited
    node.
    """
    robot = load_robot_config(ROBOT_CONFIG)
    cameras = tuple(c.model() for c in robot.cameras)
    names = robot.camera_names
    frontiers = zone_config(size_m)
    xy = np.concatenate([[[0.0, 0.0]], lawnmower(size_m, 1.0, size_m)])[:nodes]
    yaw = headings(xy)
    quaternions = quaternion_from_yaw(yaw)
    frames = camera_frames(8, np.random.default_rng(3))
    path = folder / f"tick-{size_m:g}.sqlite"
    store = Store.open(path)
    map_id = store.get_or_create_map(
        "bench", f"tick-{size_m:g}", GeoOrigin(47.0, 8.0, 400.0), robot
    ).id
    store.register_model(RULE_MODEL, "trav", "", {})
    builder = MapBuilder(robot.map, cameras, frontiers)
    config = ExploreConfig()
    recording_id: int | None = None
    live: LiveMap | None = None
    loads: list[tuple[int, float]] = []
    phases = np.zeros((len(xy), len(PHASES)))
    visited = np.zeros(len(xy), np.int64)
    sizes: list[tuple[int, int]] = []
    for k in range(len(xy)):
        shots = []
        for c in range(len(names)):
            frame = frames[(3 * k + c) % len(frames)].copy()
            frame[0, :8, 0] = np.frombuffer(np.int64(3 * k + c).tobytes(), np.uint8)  # unique
            shots.append(frame)
        stamp_ns = k * 1_000_000_000
        first = builder.num_nodes
        marks = [time.perf_counter()]
        node = builder.add_node(
            np.array([xy[k, 0], xy[k, 1], 0.0]), quaternions[k], stamp_ns, connect_previous=k > 1
        ).node
        builder.update_frontiers()
        marks.append(time.perf_counter())
        records = [
            ImageRecord(node, name, stamp_ns, encode_jpeg(shot), "jpeg", 224, 224)
            for name, shot in zip(names, shots, strict=True)
        ]
        marks.append(time.perf_counter())
        built = builder.snapshot()
        marks.append(time.perf_counter())
        write = RecordingWrite(
            sha256=hashlib.sha256(f"bench-tick:{size_m}".encode()).hexdigest(),
            path=f"bench:tick-{size_m:g}",
            format="explore",
            summary={"nodes": k + 1},
            built=built,
            first_new_node=first,
            images=records,
            samples=(),
            cameras=cameras,
        )
        if recording_id is None:
            recording_id = store.add_recording(map_id, write).id
        else:
            store.extend_recording(recording_id, write)
        marks.append(time.perf_counter())
        edge_p, image_p = rule_scores(built, first, names)
        store.add_predictions(map_id, RULE_MODEL, edge_p, image_p, is_update=True)
        marks.append(time.perf_counter())
        live = store.refresh_map(map_id, live, model=RULE_MODEL, threshold=0.5)
        marks.append(time.perf_counter())
        topo = live.topo
        start = nearest_visited_node(topo, xy[k])
        assert start is not None
        plan_next(PlanRequest(topo, frontiers, start, xy[k], float(yaw[k]), config))
        marks.append(time.perf_counter())
        phases[k] = np.diff(marks)
        visited[k] = k + 1
        if (k + 1) % LOAD_EVERY == 0 or k + 1 == len(xy):
            t0 = time.perf_counter()
            full = store.load_map(map_id, model=RULE_MODEL, threshold=0.5)
            loads.append((k + 1, time.perf_counter() - t0))
            assert np.array_equal(full.edge_states, topo.edge_states)
            assert np.array_equal(full.positions, topo.positions)
            assert np.array_equal(full.edges, topo.edges)
        if (k + 1) % 1000 == 0:
            sizes.append((k + 1, store_size(path)))
    store.close()
    return TickRun(f"{size_m:g} m x {size_m:g} m", phases, visited, sizes, loads)


def print_ticks(args: argparse.Namespace) -> None:
    """The full node tick on 400 m² (400 nodes) and 1 ha (to ``args.tick_nodes``), per decade."""
    with tempfile.TemporaryDirectory(prefix="bench-plan-") as folder:
        small = grow_map(20.0, 400, Path(folder))
        if args.profile:
            profiler = cProfile.Profile()
            profiler.enable()
        hectare = grow_map(100.0, args.tick_nodes, Path(folder))
        if args.profile:
            profiler.disable()
            pstats.Stats(profiler).sort_stats("tottime").print_stats(30)
    base = np.percentile(small.totals, 99)
    print(f"tick {small.label}, {len(small.totals)} nodes: {_tick_line(small.totals)}")
    bins = [(1, 100), (101, 1000), (1001, 10_000)]
    for low, high in bins:
        mask = (hectare.visited >= low) & (hectare.visited <= high)
        if not mask.any():
            continue
        totals = hectare.totals[mask]
        print(
            f"tick {hectare.label}, nodes {low:,}-{min(high, int(hectare.visited[mask].max())):,}"
            f": {_tick_line(totals)}; p99 x{np.percentile(totals, 99) / base:.1f} of 400 m²"
        )
    last = hectare.visited > hectare.visited[-1] - 1000
    print(
        f"tick {hectare.label}, the last 1,000 ticks (to {int(hectare.visited[-1]):,} nodes): "
        f"{_tick_line(hectare.totals[last])} (target p99 < 100 ms at 10^4 nodes)"
    )
    medians = np.median(hectare.phases[last], axis=0) * 1e3
    print(
        "  their p50 per phase: "
        + ", ".join(f"{name} {ms:.2f} ms" for name, ms in zip(PHASES, medians, strict=True))
    )
    if hectare.full_loads:
        print(
            "  whole Store.load_map instead of refresh_map (same map, checked equal; not in the "
            "tick times): "
            + ", ".join(f"{ms * 1e3:.0f} ms at {n:,}" for n, ms in hectare.full_loads)
        )
    if hectare.store_bytes:
        steps = np.diff([0, *(b for _, b in hectare.store_bytes)]) / 2**20
        print(
            "store size per 1,000 nodes (MiB): "
            + ", ".join(f"{s:.1f}" for s in steps)
            + f"; {hectare.store_bytes[-1][1] / 2**20:.0f} MiB at "
            f"{hectare.store_bytes[-1][0]:,} nodes"
        )


def _tick_line(times: FloatArray) -> str:
    p50, p99 = np.percentile(times, [50, 99]) * 1e3
    return f"p50 {p50:.1f} ms, p99 {p99:.1f} ms, max {times.max() * 1e3:.1f} ms"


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
    parser.add_argument(
        "--quick", action="store_true", help="a 2,000-node tick and no 1 km² replan"
    )
    parser.add_argument("--skip-tick", action="store_true", help="skip the full-tick growth")
    parser.add_argument("--tick-nodes", type=int, default=10_000, help="1 ha growth, nodes")
    parser.add_argument("--repeats", type=int, default=50, help="replans per zone")
    parser.add_argument("--profile", action="store_true", help="cProfile the 1 ha growth")
    parser.add_argument("--nodes", type=int, default=100_000, help="A* graph, nodes")
    parser.add_argument("--queries", type=int, default=20, help="A* queries")
    args = parser.parse_args()
    if args.quick:
        args.skip_km2 = True
        args.tick_nodes = min(args.tick_nodes, 2_000)
    print_replans(args)
    if not args.skip_tick:
        print_ticks(args)
    time_astar(args.nodes, args.queries)


if __name__ == "__main__":
    main()
