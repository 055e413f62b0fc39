"""topomap.store.leases: edges leased to one annotator at a time."""

from __future__ import annotations

import threading
from pathlib import Path

from store_factories import site_store

from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store import LabelRecord, Store

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_leases_never_hand_one_edge_to_two_annotators(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    first = store.acquire_lease(map_id, edges[:3], "ann", 60.0)
    second = store.acquire_lease(map_id, edges[:3], "bob", 60.0)
    assert first == edges[0] and second == edges[1]
    assert store.acquire_lease(map_id, edges[:1], "ann", 60.0) == edges[0]  # renewal
    assert store.acquire_lease(map_id, edges[:2], "cid", 60.0) is None
    store.release_lease(map_id, edges[0], "ann")
    assert store.acquire_lease(map_id, edges[:2], "cid", 60.0) == edges[0]
    # An expired lease is free again.
    assert store.acquire_lease(map_id, [edges[2]], "ann", 0.0) == edges[2]
    assert store.acquire_lease(map_id, [edges[2]], "bob", 60.0) == edges[2]
    store.close()


def test_lease_can_pass_over_edges_labelled_since_the_queue_was_ranked(
    tmp_path: Path, robot: RobotConfig
) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    store.add_labels(map_id, [LabelRecord(edges[0], T, "ann")])
    store.add_labels(map_id, [LabelRecord(edges[1], T, "oracle")])  # the oracle's don't count
    assert store.labelled_among(map_id, edges[:3]) == {edges[0]}
    assert store.acquire_lease(map_id, edges[:3], "bob", 60.0, skip_labelled=True) == edges[1]
    assert store.acquire_lease(map_id, edges[:1], "cid", 60.0, skip_labelled=True) is None
    assert store.acquire_lease(map_id, edges[:1], "cid", 60.0) == edges[0]  # DISAGREEMENT
    store.close()


def test_concurrent_leases_from_threads_are_disjoint(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = site_store(tmp_path, robot)
    got: dict[str, list[int]] = {"a": [], "b": []}

    def worker(name: str) -> None:
        own = Store.open(store.url)
        for _ in range(len(edges) // 2):
            edge = own.acquire_lease(map_id, edges, name, 600.0)
            if edge is not None and edge not in got[name]:
                got[name].append(edge)
                own.add_labels(map_id, [LabelRecord(edge, T, name)])
                edges_left = [e for e in edges if e not in got["a"] + got["b"]]
                if not edges_left:
                    break
        own.close()

    threads = [threading.Thread(target=worker, args=(n,)) for n in got]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not set(got["a"]) & set(got["b"])
    store.close()
