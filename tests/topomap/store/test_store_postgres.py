"""A subset of the store suite against a throwaway PostgreSQL server (Debian's postgresql).

The server and its ``postgres_url`` database are shared by the session (``tests/conftest.py``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from store_factories import ORIGIN, l_shaped_map, recording_write

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store.records import LabelRecord, MapInfo
from topomap.store.store import Store

pytestmark = pytest.mark.postgres


@pytest.fixture
def store(postgres_url: str) -> Iterator[Store]:
    with Store.open(postgres_url) as s:
        yield s


@pytest.fixture
def pg_map(store: Store, robot: RobotConfig, request: pytest.FixtureRequest) -> MapInfo:
    """A map of its own for each test (the database is shared by the session)."""
    name = request.node.name
    info = store.get_or_create_map("pg-site", name, ORIGIN, robot)
    store.add_recording(info.id, recording_write(robot, l_shaped_map(robot), tag=name))
    return info


def test_recording_round_trip_on_postgres(
    store: Store, robot: RobotConfig, pg_map: MapInfo
) -> None:
    built = l_shaped_map(robot)
    info = pg_map
    loaded = store.load_built(info.id)
    assert loaded is not None
    assert loaded.topo.num_nodes == built.topo.num_nodes
    assert (loaded.topo.edges == built.topo.edges).all()
    assert len(loaded.visibility) == len(built.visibility)
    images = store.node_images(info.id, 0)
    assert [i.camera for i in images] == [c.name for c in robot.cameras]


def test_labels_resolve_and_retract_on_postgres(store: Store, pg_map: MapInfo) -> None:
    info = pg_map
    topo = store.load_map(info.id)
    edge = next(e for e in range(topo.num_edges) if topo.edge(e).kind.value != "driven")
    ids = store.add_labels(info.id, [LabelRecord(edge, Traversability.UNTRAVERSABLE, "ann")])
    assert store.load_map(info.id).edge(edge).state is Traversability.UNTRAVERSABLE
    store.retract_label(ids[0])
    assert store.labels(info.id) == []
    assert store.load_map(info.id).edge(edge).state is topo.edge(edge).state


def test_duplicate_recording_rejected_on_postgres(
    store: Store, robot: RobotConfig, pg_map: MapInfo
) -> None:
    again = recording_write(robot, l_shaped_map(robot), tag=pg_map.name)
    with pytest.raises(StoreError, match="is already in the store"):
        store.add_recording(pg_map.id, again)
    assert len(store.recordings(pg_map.id)) == 1


def test_leases_are_exclusive_across_connections_on_postgres(
    store: Store, postgres_url: str, pg_map: MapInfo
) -> None:
    info = pg_map
    candidates = [1, 2, 3]
    with Store.open(postgres_url) as other:
        first = store.acquire_lease(info.id, candidates, "ann", 60.0)
        second = other.acquire_lease(info.id, candidates, "bob", 60.0)
        assert (first, second) == (1, 2)
        assert store.acquire_lease(info.id, candidates, "ann", 60.0) == 1  # renewal
        other.release_lease(info.id, 2, "bob")
        assert store.acquire_lease(info.id, [2], "cy", 60.0) == 2


def test_predictions_and_snapshots_on_postgres(store: Store, pg_map: MapInfo) -> None:
    info = pg_map
    store.register_model("pg-model", "trav", "/models/pg", {}, None)
    store.add_predictions(info.id, "pg-model", {1: 0.25, 2: 0.75})
    assert store.edge_predictions(info.id, "pg-model") == {1: 0.25, 2: 0.75}
    store.add_labels(info.id, [LabelRecord(2, Traversability.TRAVERSABLE, "ann")])
    snapshot = store.snapshot_labels("before bob")
    store.add_labels(info.id, [LabelRecord(3, Traversability.TRAVERSABLE, "bob")])
    assert [s.annotator for s in store.labels(info.id, snapshot_id=snapshot)] == ["ann"]


def test_stats_command_reads_a_postgres_url(
    postgres_url: str, pg_map: MapInfo, capsys: pytest.CaptureFixture[str]
) -> None:
    from topomap.cli import main

    assert main(["stats", "--db", postgres_url, "--map", pg_map.name, "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats[pg_map.name]["nodes"] == 12 and stats[pg_map.name]["site"] == "pg-site"
