from __future__ import annotations

import threading
from pathlib import Path

import pytest
from store_factories import ORIGIN, l_shaped_map, recording_write

from topomap.errors import StoreError
from topomap.model import EdgeKind, Traversability, Visibility
from topomap.robot_config import RobotConfig
from topomap.store import LabelRecord, Store

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def _store(tmp_path: Path, robot: RobotConfig) -> tuple[Store, int, list[int]]:
    store = Store.open(tmp_path / "s.sqlite")
    info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
    store.add_recording(info.id, recording_write(robot, l_shaped_map(robot)))
    topo = store.load_map(info.id)
    visible = [
        e
        for e in range(topo.num_edges)
        if topo.edge_kinds[e] != EdgeKind.DRIVEN.code
        and topo.edge_visibility[e] != Visibility.NONE.code
    ]
    return store, info.id, visible


def test_leases_never_hand_one_edge_to_two_annotators(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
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
    store, map_id, edges = _store(tmp_path, robot)
    store.add_labels(map_id, [LabelRecord(edges[0], T, "ann")])
    store.add_labels(map_id, [LabelRecord(edges[1], T, "oracle")])  # the oracle's don't count
    assert store.labelled_among(map_id, edges[:3]) == {edges[0]}
    assert store.acquire_lease(map_id, edges[:3], "bob", 60.0, skip_labelled=True) == edges[1]
    assert store.acquire_lease(map_id, edges[:1], "cid", 60.0, skip_labelled=True) is None
    assert store.acquire_lease(map_id, edges[:1], "cid", 60.0) == edges[0]  # DISAGREEMENT
    store.close()


def test_concurrent_leases_from_threads_are_disjoint(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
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


def test_snapshot_reproduces_labels_after_more_arrive(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
    [keep, undo_later] = store.add_labels(
        map_id, [LabelRecord(edges[0], U, "ann"), LabelRecord(edges[1], T, "ann")]
    )
    snapshot = store.snapshot_labels("first training run")
    store.add_labels(map_id, [LabelRecord(edges[2], T, "ann")])
    store.retract_label(undo_later)
    assert [lbl.id for lbl in store.labels(map_id, snapshot_id=snapshot)] == [keep, undo_later]
    assert [lbl.edge_index for lbl in store.labels(map_id)] == [edges[0], edges[2]]
    assert store.labelled_edges(map_id) == {edges[0], edges[2]}
    with pytest.raises(StoreError, match="no label snapshot 999"):
        store.labels(map_id, snapshot_id=999)
    store.close()


def test_predictions_feed_resolved_states_below_labels(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
    store.register_model("trav-small-1", "trav", "runs/a", {"backbone": "small"})
    assert store.register_model("trav-small-1", "trav", "runs/a", {}) == 1
    store.add_predictions(map_id, "trav-small-1", {edges[0]: 0.9, edges[1]: 0.2})
    topo = store.load_map(map_id, model="trav-small-1")
    assert topo.edge(edges[0]).state is T and topo.edge(edges[1]).state is U
    store.add_labels(map_id, [LabelRecord(edges[0], U, "ann")])
    assert store.load_map(map_id, model="trav-small-1").edge(edges[0]).state is U
    # New predictions replace the model's old ones.
    store.add_predictions(map_id, "trav-small-1", {edges[1]: 0.7}, [(0, "front", 1, 0.8)])
    assert store.edge_predictions(map_id, "trav-small-1") == {edges[1]: 0.7}
    assert store.image_predictions(map_id, "trav-small-1") == [(0, "front", 1, 0.8)]
    assert store.stats(map_id).predictions == {"trav-small-1": 1}
    with pytest.raises(
        StoreError, match=r"no model 'nope' in the store; models: \['trav-small-1'\]"
    ):
        store.load_map(map_id, model="nope")
    store.close()


def test_runtime_marks_override_everything(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
    store.add_labels(map_id, [LabelRecord(edges[0], T, "ann")])
    store.add_runtime_mark(map_id, edges[0], U, "bc_timeout")
    assert store.load_map(map_id).edge(edges[0]).state is U
    with pytest.raises(StoreError, match="has no edge 99999"):
        store.add_runtime_mark(map_id, 99999, U, "intervention")
    store.close()


def test_image_lookup_names_what_exists(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, _ = _store(tmp_path, robot)
    assert store.image(map_id, 2, "front").camera == "front"
    with pytest.raises(StoreError, match=r"node 2 has no 'rear' image; it has \["):
        store.image(map_id, 2, "rear")
    store.close()


def test_prediction_update_keeps_the_other_predictions(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _store(tmp_path, robot)
    store.register_model("m", "trav", "runs/m", {})
    store.add_predictions(map_id, "m", {edges[0]: 0.9, edges[1]: 0.2}, [(0, "front", 1, 0.8)])
    store.add_predictions(
        map_id, "m", {edges[1]: 0.6, edges[2]: 0.1}, [(0, "front", 1, 0.3)], is_update=True
    )
    assert store.edge_predictions(map_id, "m") == {edges[0]: 0.9, edges[1]: 0.6, edges[2]: 0.1}
    assert store.image_predictions(map_id, "m") == [(0, "front", 1, 0.3)]
    store.close()
