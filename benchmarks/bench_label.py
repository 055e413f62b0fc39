"""Labeling app speed: label -> next edge sent (p50/p95) and queue selection on 10^5 edges.

Run by hand from the repository root:
``PYTHONPATH=. .venv/bin/python benchmarks/bench_label.py``.
Targets: p95 < 150 ms per label at 640x480 and 4056x3040, queue < 5 ms. Baselines timed
in the same run: full-size JPEG decode (no libjpeg reduction) for the latency, a per-edge
Python loop for the queue.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "labeltool"))

from site_factory import ORIGIN, camera_image, sim_robot, write_site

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


def main() -> None:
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
