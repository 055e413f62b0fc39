"""A subset of the store suite against a throwaway PostgreSQL server (Debian's postgresql)."""

from __future__ import annotations

import json
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from store_factories import ORIGIN, l_shaped_map, recording_write

from topomap.errors import StoreError
from topomap.model import Traversability
from topomap.robot_config import RobotConfig
from topomap.store.records import LabelRecord, MapInfo
from topomap.store.store import Store


def _pg_bin() -> Path | None:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    return found[-1].parent if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def postgres_url() -> Iterator[str]:
    bin_dir = _pg_bin()
    if bin_dir is None:
        pytest.skip("PostgreSQL is not installed (apt-get install -y postgresql)")
    pytest.importorskip("psycopg2", reason="psycopg2-binary is not installed")
    # Not under pytest's tmp dir: its 0700 parents would keep the postgres user out.
    root = Path(tempfile.mkdtemp(prefix="topomap-pg-"))
    data = root / "data"
    prefix: list[str] = []
    if os.geteuid() == 0:  # initdb refuses root: run the server as the postgres user
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user")
        shutil.chown(root, "postgres")
        prefix = ["runuser", "-u", "postgres", "--"]
    port = _free_port()
    run = lambda *args: subprocess.run([*prefix, *args], check=True, capture_output=True)  # noqa: E731
    run(str(bin_dir / "initdb"), "-D", str(data), "--auth=trust", "-U", "topomap")
    run(str(bin_dir / "pg_ctl"), "-D", str(data), "-w", "-l", str(root / "log"), "-o",
        f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start")  # fmt: skip
    try:
        run(str(bin_dir / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "topomap", "maps")
        yield f"postgresql+psycopg2://topomap@127.0.0.1:{port}/maps"
    finally:
        run(str(bin_dir / "pg_ctl"), "-D", str(data), "-w", "-m", "fast", "stop")
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def store(postgres_url: str) -> Iterator[Store]:
    with Store.open(postgres_url) as s:
        yield s


@pytest.fixture
def pg_map(store: Store, robot: RobotConfig, request: pytest.FixtureRequest) -> MapInfo:
    """A map of its own for each test (the server is shared by the module)."""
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
