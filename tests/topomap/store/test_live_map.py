"""topomap.store.live_map: reading a growing map again from what changed gives load_map's map."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from store_factories import ORIGIN, jpeg

from topomap.config import FrontierConfig
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import MapBuilder
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.robot_config import RobotConfig
from topomap.store import ORACLE_ANNOTATOR, LabelRecord, LiveMap, Store
from topomap.store.records import ImageRecord, RecordingWrite

T, U = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE


def assert_same_map(a: TopoMap, b: TopoMap) -> None:
    for name in (
        "positions",
        "orientations",
        "node_kinds",
        "stamps_ns",
        "edges",
        "edge_kinds",
        "edge_states",
        "edge_visibility",
    ):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


class Growth:
    """A map grown node by node into a store, as the explorer does, with a rule's predictions."""

    def __init__(self, store: Store, robot: RobotConfig, name: str = "live") -> None:
        self.store, self.robot = store, robot
        self.cameras = [c.model() for c in robot.cameras]
        self.map_id = store.get_or_create_map("gault", name, ORIGIN, robot).id
        self.builder = MapBuilder(robot.map, self.cameras, FrontierConfig(zone_cells=5))
        self.recording: int | None = None
        self.name = name
        store.register_model("m", "trav", "runs/m", {})

    def add(self, xy: tuple[float, float], yaw: float) -> list[int]:
        """Add a node at ``xy`` and store it; returns the new edges (predicted 0.9 or 0.2)."""
        first = self.builder.num_nodes
        node = self.builder.add_node(
            np.array([*xy, 0.0]), quaternion_from_yaw(np.array([yaw]))[0], first * 10**9
        ).node
        self.builder.update_frontiers()
        built = self.builder.snapshot()
        images = [
            ImageRecord(node, c.name, first * 10**9, jpeg(node * 10 + k), "jpeg", 32, 24)
            for k, c in enumerate(self.cameras)
        ]
        write = RecordingWrite(
            sha256=hashlib.sha256(self.name.encode()).hexdigest(),
            path=f"explore:{self.name}",
            format="explore",
            summary={},
            built=built,
            first_new_node=first,
            images=images,
            samples=(),
            cameras=self.cameras,
        )
        if self.recording is None:
            self.recording = self.store.add_recording(self.map_id, write).id
        else:
            self.store.extend_recording(self.recording, write)
        new = np.flatnonzero(built.topo.edges.max(axis=1) >= first).tolist()
        rows = [
            (int(v), self.cameras[int(c)].name, int(t), 0.3)
            for v, c, t in zip(
                built.visibility.viewer, built.visibility.camera, built.visibility.target,
                strict=True,
            )
            if max(v, t) >= first
        ]  # fmt: skip
        probabilities = {e: (0.2 if e % 3 == 0 else 0.9) for e in new}
        self.store.add_predictions(self.map_id, "m", probabilities, rows, is_update=True)
        return [int(e) for e in new]


def open_edge(topo: TopoMap, edges: list[int]) -> int:
    return next(e for e in edges if topo.edge_kinds[e] != EdgeKind.DRIVEN.code)


def test_refresh_map_follows_a_growing_map_as_load_map(tmp_path: Path, robot: RobotConfig) -> None:
    store = Store.open(tmp_path / "s.sqlite")
    growth = Growth(store, robot)
    live: LiveMap | None = None
    for k in range(14):
        new = growth.add((float(k % 7), float(k // 7) * 1.5), 0.0 if k < 7 else np.pi)
        topo = store.load_map(growth.map_id, model="m", threshold=0.5)
        if k == 4:  # a person labels an edge while the robot runs; another takes it back
            ids = store.add_labels(growth.map_id, [LabelRecord(open_edge(topo, new), T, "ann")])
            store.add_labels(growth.map_id, [LabelRecord(new[0], U, ORACLE_ANNOTATOR)])
        if k == 8:
            store.retract_label(ids[0])
        if k == 10:  # a goal timeout marks an edge; a later prediction does not undo it
            store.add_runtime_mark(growth.map_id, new[-1], U, "goal_timeout")
            store.add_predictions(growth.map_id, "m", {new[-1]: 0.95}, is_update=True)
        live = store.refresh_map(growth.map_id, live, model="m", threshold=0.5)
        assert_same_map(live.topo, store.load_map(growth.map_id, model="m", threshold=0.5))
    assert live is not None
    assert live.topo.num_nodes > 14  # frontier nodes too
    assert set(np.unique(live.topo.edge_states)) >= {T.code, U.code}
    store.close()


def test_refresh_map_reads_everything_again_when_predictions_were_dropped(
    tmp_path: Path, robot: RobotConfig
) -> None:
    store = Store.open(tmp_path / "s.sqlite")
    growth = Growth(store, robot)
    for k in range(5):
        new = growth.add((float(k), 0.0), 0.0)
    live = store.refresh_map(growth.map_id, model="m")
    # A full replacement by fewer predictions deletes the others without a new row for them.
    store.add_predictions(growth.map_id, "m", {new[0]: 0.1})
    live = store.refresh_map(growth.map_id, live, model="m")
    assert_same_map(live.topo, store.load_map(growth.map_id, model="m"))
    assert int(live.is_predicted.sum()) == 1
    assert live.witness_id > 0
    store.close()


def test_refresh_map_with_other_arguments_or_another_map_stays_load_map(
    tmp_path: Path, robot: RobotConfig
) -> None:
    store = Store.open(tmp_path / "s.sqlite")
    first, second = Growth(store, robot, "one"), Growth(store, robot, "two")
    for k in range(4):
        first.add((float(k), 0.0), 0.0)
    live = store.refresh_map(first.map_id, model="m")
    for k in range(3):  # the same model predicts on another map meanwhile
        second.add((float(k), 5.0), 0.0)
    first.add((4.0, 0.0), 0.0)
    live = store.refresh_map(first.map_id, live, model="m")
    assert_same_map(live.topo, store.load_map(first.map_id, model="m"))
    for threshold, annotators in ((0.95, None), (0.95, ("ann",))):
        live = store.refresh_map(
            first.map_id, live, model="m", threshold=threshold, annotators=annotators
        )
        expected = store.load_map(
            first.map_id, model="m", threshold=threshold, annotators=annotators
        )
        assert_same_map(live.topo, expected)
    without_model = store.refresh_map(first.map_id, live)
    assert_same_map(without_model.topo, store.load_map(first.map_id))
    other = store.refresh_map(second.map_id, live, model="m")
    assert_same_map(other.topo, store.load_map(second.map_id, model="m"))
    store.close()
