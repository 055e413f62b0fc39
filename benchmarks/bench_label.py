"""Labeling app speed: label -> next edge sent (p50/p95), queue selection on 10^5 edges, and
many annotators at once on one 10^4-edge map (16 on PostgreSQL, 4 on SQLite).

Run by hand from the repository root:
``PYTHONPATH=. .venv/bin/python benchmarks/bench_label.py [--load-only] [--postgres-url URL]``.
Targets: p95 < 150 ms per label at 640x480 and 4056x3040, queue < 5 ms. Baselines timed
in the same run: full-size JPEG decode (no libjpeg reduction) for the latency, a per-edge
Python loop for the queue, one annotator alone on the same backend for the load.

The load part runs each annotator in its own thread with its own store connection, through
the labeling app's session code (lease, label, undo every 10th label; 200 labels each), then
checks the store: every acknowledged label is there, every undo retracted, no edge was held by
two annotators at once, no edge was handed out after someone had labelled it. Without
``--postgres-url`` it starts a throwaway PostgreSQL server (Debian's postgresql, default
settings, loopback only) in a temp folder, as the tests do (``tests/pg_server.py``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "labeltool"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
# The repository before tests/, whose folders are named like its packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from annotators import AnnotatorLog, check, run_annotators
from pg_server import running_postgres
from site_factory import ORIGIN, camera_image, lawnmower_map, sim_robot, write_site

from labeltool.app import AppConfig, LabelApp
from labeltool.panels import edge_view
from labeltool.render import decode_image
from labeltool.session import ClientSession, Labeler, MapContext, StoreLeases
from topomap.config import MapConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import build_map
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.queue import QueueKind, labelable_mask, rank_edges, vote_counts
from topomap.store.records import ImageRecord, LabelRecord, RecordingWrite
from topomap.store.store import Store

T = Traversability.TRAVERSABLE

LABELS = 40

LOAD_LABELS = 200
"""Labels per annotator in the load run (each stops by itself after these)."""
LOAD_UNDO_EVERY = 10
LOAD_ROWS, LOAD_ROW_LENGTH = 12, 110
"""The load map's lawnmower drive: 9,949 edges, 8,602 of them to label."""


def _latency(db: Path, map_id: int, *, is_prefetching: bool) -> list[float]:
    with Store.open(db, create=False) as store:
        app = LabelApp(store, AppConfig(port=0, annotator="bench"))
        try:
            built = store.load_built(map_id)
            assert built is not None
            context = app.context(store.get_map("forest-a"))
            session = ClientSession(0, "bench", context, queue=QueueKind.ALL, is_authorized=True)
            blank = np.zeros((10, 10, 3), np.uint8)
            image_a = app.server.gui.add_image(blank, format="jpeg", jpeg_quality=85)
            image_b = app.server.gui.add_image(blank, format="jpeg", jpeg_quality=85)
            cache = edge_view.DecodedImages(max_nodes=64 if is_prefetching else 0)
            app.labeler.next_edge(session)
            times = []
            for k in range(LABELS):
                t0 = time.perf_counter()
                result = app.labeler.submit(session, Traversability.from_code(k % 3))
                assert result is not None and result[1] is not None
                images = edge_view.render_edge(store, context, result[1], cache)
                app.labeler.status(session)
                with app.server.atomic():
                    image_a.image = images.panorama_a
                    image_b.image = images.panorama_b
                app.server.flush()
                times.append(time.perf_counter() - t0)
                if is_prefetching:
                    cache.warm(store, context, session.upcoming)  # the app does this after sending
        finally:
            app.stop()
    return times


def _decode_baseline(db: Path, map_id: int) -> float:
    """Speed-up of :func:`decode_image` over a full-size decode and resize (best of 3)."""
    with Store.open(db, create=False) as store:
        records = [r for node in range(6) for r in store.node_images(map_id, node)]
    full, reduced = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        for r in records:
            bgr = cv2.imdecode(np.frombuffer(r.data, np.uint8), cv2.IMREAD_COLOR)
            cv2.resize(bgr, (320, 240), interpolation=cv2.INTER_AREA)
        full.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for r in records:
            decode_image(r.data, 320)
        reduced.append(time.perf_counter() - t0)
    return min(full) / min(reduced)


def _store_latency_big_map(tmp: Path) -> tuple[int, list[float], dict[str, float]]:
    """Label -> next edge through the store alone (no images) on a map with ~8e4 edges."""
    robot = sim_robot()
    xs, ys, yaws = [], [], []
    for r in range(50):
        forward = r % 2 == 0
        for i in range(200):
            xs.append(float(i if forward else 199 - i))
            ys.append(2.0 * r)
            yaws.append(0.0 if forward else np.pi)
    cameras = [c.model() for c in robot.cameras]
    built = build_map(
        np.stack([xs, ys, np.zeros(len(xs))], axis=1),
        quaternion_from_yaw(np.array(yaws)),
        np.arange(len(xs), dtype=np.int64),
        MapConfig(),
        cameras,
    )
    jpeg = camera_image(0, 0, 32, 32)
    images = [
        ImageRecord(i, c.name, i, jpeg, "jpeg", 32, 32)
        for i in range(built.topo.num_nodes)
        for c in cameras
    ]
    write = RecordingWrite("f" * 64, "/big", "ros2-mcap", {}, built, 0, images, [], cameras)
    with Store.open(tmp / "big.sqlite") as store:
        info = store.get_or_create_map("s", "big", ORIGIN, robot)
        store.add_recording(info.id, write)
        context = MapContext(store.get_map("big"), built.topo)
        labeler = Labeler(store, StoreLeases(store))
        session = ClientSession(0, "bench", context, queue=QueueKind.ALL)
        labeler.next_edge(session)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            labeler.submit(session, Traversability.TRAVERSABLE)
            labeler.status(session)
            times.append(time.perf_counter() - t0)
        parts = {}
        for name, call in (
            ("add_labels", lambda: store.add_labels(info.id, [LabelRecord(9, T, "x")])),
            ("labelled_edges", lambda: store.labelled_edges(info.id)),
            ("acquire_lease", lambda: store.acquire_lease(info.id, [7], "x", 1.0)),
        ):
            t0 = time.perf_counter()
            call()
            parts[name] = (time.perf_counter() - t0) * 1000
    return built.topo.num_edges, times, parts


def _big_map(num_edges: int, rng: np.random.Generator) -> TopoMap:
    n = num_edges // 4
    a = rng.integers(0, n - 1, num_edges)
    b = np.minimum(a + rng.integers(1, 50, num_edges), n - 1)
    a = np.minimum(a, b - 1).clip(0)
    kinds = np.full(n, NodeKind.VISITED.code, np.int8)
    kinds[rng.random(n) < 0.1] = NodeKind.FRONTIER.code
    return TopoMap(
        positions=rng.normal(size=(n, 3)),
        orientations=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        node_kinds=kinds,
        stamps_ns=np.arange(n, dtype=np.int64),
        edges=np.stack([a, b], axis=1).astype(np.int64),
        edge_kinds=rng.integers(0, len(EdgeKind), num_edges).astype(np.int8),
        edge_states=np.full(num_edges, Traversability.UNKNOWN.code, np.int8),
        edge_visibility=rng.integers(0, len(Visibility), num_edges).astype(np.int8),
    )


def _queue_loop_baseline(topo: TopoMap, labelled: np.ndarray) -> list[int]:
    out = []
    frontier = []
    for e in range(topo.num_edges):
        a, b = topo.edges[e]
        if topo.edge_kinds[e] == EdgeKind.DRIVEN.code or labelled[e]:
            continue
        if topo.edge_visibility[e] == Visibility.NONE.code:
            continue
        is_fa = topo.node_kinds[a] == NodeKind.FRONTIER.code
        is_fb = topo.node_kinds[b] == NodeKind.FRONTIER.code
        if is_fa and is_fb:
            continue
        (frontier if topo.edge_kinds[e] == EdgeKind.FRONTIER.code else out).append(e)
    return frontier + out


def _load_run(db: str, sessions: int, labels: int) -> tuple[list[AnnotatorLog], float, str]:
    """``sessions`` annotators at once on a new load map; returns logs, wall s, findings."""
    name = f"load-{sessions}"
    write_site(db, rows=LOAD_ROWS, row_length=LOAD_ROW_LENGTH, image_size=(32, 24), map_name=name)
    with Store.open(db, create=False) as store:
        info = store.get_map(name)
        built = store.load_built(info.id)
        assert built is not None
        context = MapContext(info, built.topo)
        names = [f"s{sessions}-a{i}" for i in range(sessions)]
        logs, wall_s = run_annotators(db, context, names, labels, LOAD_UNDO_EVERY)
        found = check(store, info.id, logs)
    verdict = (
        f"lost {len(found.lost)}, undone but standing {len(found.not_retracted)}, "
        f"unacknowledged {len(found.unexpected)}, held by two at once {len(found.double_leases)}, "
        f"labelled edge handed out again {found.relabelled}, errors {len(found.errors)}"
    )
    for error in found.errors[:3]:
        verdict += f"\n    {error}"
    return logs, wall_s, verdict


def _load(backend: str, db: str, sessions: int) -> None:
    """One annotator alone (the baseline), then ``sessions`` at once, each on a new map."""
    rows = []
    for n, labels in ((1, LOAD_LABELS // 2), (sessions, LOAD_LABELS)):
        logs, wall_s, verdict = _load_run(db, n, labels)
        times_ms = np.array([t for log in logs for t in log.latencies_s]) * 1000
        acked = sum(len(log.acked) for log in logs)
        undone = sum(len(log.undone) for log in logs)
        rows.append((n, acked, undone, wall_s, acked / wall_s, times_ms, verdict))
    for n, acked, undone, wall_s, rate, times_ms, verdict in rows:
        print(
            f"{backend:>10} {n:>8} {acked:>7,} {undone:>6} {wall_s:7.1f} {rate:9.1f} "
            f"{np.percentile(times_ms, 50):7.0f} {np.percentile(times_ms, 95):7.0f} "
            f"{times_ms.max():7.0f}"
        )
        print(f"{'':>10} checks: {verdict}")
    print(
        f"{'':>10} {rows[1][0]} at once: {rows[1][4] / rows[0][4]:.2f}x the labels/s of one "
        f"alone, p95 {np.percentile(rows[1][5], 95) / np.percentile(rows[0][5], 95):.1f}x"
    )


def _load_map_edges() -> int:
    return lawnmower_map(sim_robot(), LOAD_ROWS, LOAD_ROW_LENGTH).topo.num_edges


def load_benchmark(postgres_url: str | None) -> None:
    """16 annotators on PostgreSQL and 4 on SQLite, on 10^4-edge maps."""
    print(
        f"\nannotators at once, each run on a new map of {_load_map_edges():,} edges, own thread "
        f"and connection each, {LOAD_LABELS} labels each, undo every {LOAD_UNDO_EVERY}th "
        f"(label -> next edge = submit + status)"
    )
    print(
        f"{'backend':>10} {'sessions':>8} {'labels':>7} {'undos':>6} {'wall s':>7} "
        f"{'labels/s':>9} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        _load("sqlite", str(Path(tmp) / "load.sqlite"), sessions=4)
    if postgres_url is not None:
        _load("postgresql", postgres_url, sessions=16)
        return
    with running_postgres() as server:
        _load("postgresql", server.create_database("load"), sessions=16)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--load-only", action="store_true", help="only the annotators at once")
    parser.add_argument(
        "--postgres-url", help="an empty PostgreSQL database (default: a throwaway server)"
    )
    args = parser.parse_args()
    if not args.load_only:
        latency_benchmark()
    load_benchmark(args.postgres_url)


def latency_benchmark() -> None:
    """One annotator's label -> next edge with images, and queue selection on 10^5 edges."""
    print("label -> next edge sent (server side, SQLite store, 3 cameras per node)")
    print(f"{'images':>12} {'cache':>9} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in ((640, 480), (4056, 3040)):
            db = Path(tmp) / f"bench-{size[0]}.sqlite"
            map_id = write_site(db, rows=3, row_length=8, image_size=size)
            for is_prefetching in (False, True):
                times_ms = np.array(_latency(db, map_id, is_prefetching=is_prefetching)) * 1000
                print(
                    f"{size[0]}x{size[1]:<7} {'prefetch' if is_prefetching else 'none':>9} "
                    f"{np.percentile(times_ms, 50):8.1f} {np.percentile(times_ms, 95):8.1f} "
                    f"{times_ms.max():8.1f}"
                )
            ratio = _decode_baseline(db, map_id)
            print(f"{'':12} reduced-size JPEG decode vs full decode + resize: {ratio:.1f}x faster")
        num_edges, times, parts = _store_latency_big_map(Path(tmp))
    times_ms = np.array(times) * 1000
    print(
        f"\nlabel -> next edge, store only (label, labelled set, lease, status), "
        f"{num_edges:,}-edge map: p50 {np.percentile(times_ms, 50):.0f} ms, "
        f"p95 {np.percentile(times_ms, 95):.0f} ms"
    )
    print("  one call each: " + ", ".join(f"{k} {v:.0f} ms" for k, v in parts.items()))
    rng = np.random.default_rng(0)
    topo = _big_map(100_000, rng)
    labelled = rng.random(topo.num_edges) < 0.3
    probabilities = np.where(rng.random(topo.num_edges) < 0.8, rng.random(topo.num_edges), np.nan)
    labels = [(int(e), f"a{e % 3}", Traversability.from_code(int(e % 2))) for e in
              np.flatnonzero(labelled)]  # fmt: skip
    votes = vote_counts(labels, topo.num_edges)
    print(f"\nqueue selection, {topo.num_edges:,} edges ({labelable_mask(topo).sum():,} labelable)")
    t0 = time.perf_counter()
    baseline = _queue_loop_baseline(topo, labelled)
    loop_s = time.perf_counter() - t0
    assert baseline == rank_edges(topo, QueueKind.FRONTIER, labelled=labelled).tolist()
    print(f"{'queue':>14} {'median ms':>10} {'vs loop':>8}")
    for queue in QueueKind:
        runs = []
        for _ in range(20):
            t0 = time.perf_counter()
            rank_edges(topo, queue, labelled=labelled, probabilities=probabilities, votes=votes)
            runs.append(time.perf_counter() - t0)
        median = float(np.median(runs))
        print(f"{queue.value:>14} {median * 1000:10.2f} {loop_s / median:7.0f}x")
    print(f"{'python loop':>14} {loop_s * 1000:10.2f}")


if __name__ == "__main__":
    main()
