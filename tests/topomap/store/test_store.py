from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from store_factories import ORIGIN, jpeg, l_shaped_map, recording_write

from topomap.cli import main
from topomap.errors import StoreError
from topomap.model import EdgeKind, Traversability, Visibility
from topomap.robot_config import RobotConfig
from topomap.store.records import ImageRecord, LabelRecord
from topomap.store.store import ORACLE_ANNOTATOR, Store

T, U, K = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def _counts(db: Path) -> dict[str, int]:
    con = sqlite3.connect(db)
    try:
        tables = [
            "nodes",
            "edges",
            "images",
            "image_blobs",
            "visibility",
            "samples",
            "recordings",
            "labels",
        ]
        return {t: con.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in tables}
    finally:
        con.close()


def test_recording_round_trip(tmp_path: Path, robot: RobotConfig) -> None:
    built = l_shaped_map(robot)
    write = recording_write(robot, built)
    db = tmp_path / "store.sqlite"
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        rec = store.add_recording(info.id, write)
        assert store.find_recording(write.sha256) == rec
    with Store.open(db, create=False) as store:
        info = store.get_map("site-a")
        assert info.origin == ORIGIN
        assert [c.name for c in info.cameras] == ["left", "front", "right"]
        loaded = store.load_built(info.id)
        assert loaded is not None
        for field in dataclasses.fields(built.topo):
            np.testing.assert_array_equal(
                getattr(loaded.topo, field.name), getattr(built.topo, field.name)
            )
        for field in ("viewer", "camera", "target", "pixel"):
            np.testing.assert_array_equal(
                getattr(loaded.visibility.sorted(), field),
                getattr(built.visibility.sorted(), field),
            )
        images = store.node_images(info.id, 3)
        assert [i.camera for i in images] == ["left", "front", "right"]
        assert images[1].data == write.images[3 * 3 + 1].data
        samples = store.samples(rec.id)
        assert len(samples) == 10
        assert samples[3].image_stamps_ns == {"front": 600_000_000}
        np.testing.assert_allclose(samples[3].position, [0.6, 0, 0])
    counts = _counts(db)
    assert counts["visibility"] == len(built.visibility) > 0
    assert counts["images"] == 3 * int(built.topo.visited_mask.sum())


def test_same_recording_is_refused_and_store_unchanged(tmp_path: Path, robot: RobotConfig) -> None:
    db = tmp_path / "store.sqlite"
    built = l_shaped_map(robot)
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.add_recording(info.id, recording_write(robot, built))
        before = _counts(db)
        with pytest.raises(
            StoreError, match=r"/recordings/a.mcap \(sha256 .*\) is already in the store"
        ):
            store.add_recording(info.id, recording_write(robot, built))
    assert _counts(db) == before


def test_failed_write_rolls_back_everything(tmp_path: Path, robot: RobotConfig) -> None:
    db = tmp_path / "store.sqlite"
    built = l_shaped_map(robot)
    write = recording_write(robot, built)
    # An image of a node that does not exist violates a foreign key after nodes, edges and
    # other images were already inserted in the same transaction.
    bad = dataclasses.replace(
        write, images=[*write.images, ImageRecord(999, "front", 0, jpeg(1), "jpeg", 32, 24)]
    )
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        before = _counts(db)
        with pytest.raises(StoreError, match="write rejected"):
            store.add_recording(info.id, bad)
        assert store.find_recording(write.sha256) is None
        assert store.load_built(info.id) is None
    assert _counts(db) == before


def test_other_schema_version_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "store.sqlite"
    Store.open(db).close()
    con = sqlite3.connect(db)
    con.execute("UPDATE alembic_version SET version_num = '0000'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=r"has schema version '0000'; this topomap expects '0004'"):
        Store.open(db)


def test_a_0001_store_upgrades_to_image_labels_and_keeps_its_maps(
    tmp_path: Path, robot: RobotConfig
) -> None:
    db = tmp_path / "old.sqlite"
    with Store.open(db) as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
    con = sqlite3.connect(db)  # back to the first schema, as a store made before image labels
    con.execute("DROP TABLE image_labels")
    con.execute("ALTER TABLE models DROP COLUMN parent")  # schema 0003's
    con.execute("UPDATE alembic_version SET version_num = '0001'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=r"schema version '0001'.*db upgrade"):
        Store.open(db)
    assert main(["db", "upgrade", "--db", str(db)]) == 0
    with Store.open(db, create=False) as store:
        info = store.get_map("site-a")
        assert store.image_labels(info.id) == []


def test_missing_store_and_foreign_database(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match=r"no store at .*nope.sqlite"):
        Store.open(tmp_path / "nope.sqlite", create=False)
    other = tmp_path / "other.sqlite"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="is not a topomap store"):
        Store.open(other)


def test_unknown_map_lists_maps(tmp_path: Path, robot: RobotConfig) -> None:
    with Store.open(tmp_path / "s.sqlite") as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        with pytest.raises(StoreError, match=r"no map 'site-b' .*maps present: \['site-a'\]"):
            store.get_map("site-b")


def _labelled_store(tmp_path: Path, robot: RobotConfig) -> tuple[Store, int, list[int]]:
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
    assert len(visible) >= 4
    return store, info.id, visible


def test_latest_label_per_annotator_and_majority(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _labelled_store(tmp_path, robot)
    e0, e1, e2, e3 = edges[:4]
    store.add_labels(
        map_id, [LabelRecord(e0, U, "ann"), LabelRecord(e0, T, "ann")]
    )  # ann changed mind
    store.add_labels(
        map_id, [LabelRecord(e1, T, "ann"), LabelRecord(e1, U, "bob")]
    )  # tie -> unsafe
    store.add_labels(map_id, [LabelRecord(e2, K, "ann")])  # can't tell abstains
    store.add_labels(map_id, [LabelRecord(e3, U, ORACLE_ANNOTATOR)])  # oracle is not human
    topo = store.load_map(map_id)
    assert topo.edge(e0).state is T
    assert topo.edge(e1).state is U
    assert topo.edge(e2).state is K
    assert topo.edge(e3).state is K
    assert store.load_map(map_id, annotators=[ORACLE_ANNOTATOR]).edge(e3).state is U
    assert store.label_counts(map_id) == {T: 2, U: 1, K: 1}
    assert len(store.labels(map_id)) == 6
    store.close()


def test_retracted_label_no_longer_counts_but_is_kept(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _labelled_store(tmp_path, robot)
    [first] = store.add_labels(map_id, [LabelRecord(edges[0], U, "ann")])
    [second] = store.add_labels(map_id, [LabelRecord(edges[0], T, "ann")])
    store.retract_label(second)
    assert store.load_map(map_id).edge(edges[0]).state is U
    assert [lbl.id for lbl in store.labels(map_id, include_retracted=True)] == [first, second]
    with pytest.raises(StoreError, match="no standing label with id 12345"):
        store.retract_label(12345)
    with pytest.raises(StoreError, match="has no edge 100000"):
        store.add_labels(map_id, [LabelRecord(100_000, T, "ann")])
    store.close()


def test_stats_count_nodes_edges_and_labels(tmp_path: Path, robot: RobotConfig) -> None:
    store, map_id, edges = _labelled_store(tmp_path, robot)
    store.add_labels(map_id, [LabelRecord(edges[0], U, "ann")])
    stats = store.stats(map_id)
    topo = store.load_map(map_id)
    assert stats.nodes == 12
    assert stats.frontier_nodes == int(topo.frontier_mask.sum()) > 0
    assert stats.edges["driven"] == {"traversable": 11}
    assert sum(sum(v.values()) for v in stats.edges.values()) == topo.num_edges
    assert stats.labels == {"ann": {"untraversable": 1}}
    assert stats.recordings == 1
    store.close()


def test_second_recording_appends_to_the_map(tmp_path: Path, robot: RobotConfig) -> None:
    from topomap.geometry.frames import quaternion_from_yaw
    from topomap.graph import MapBuilder

    store = Store.open(tmp_path / "s.sqlite")
    info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
    store.add_recording(info.id, recording_write(robot, l_shaped_map(robot), "a"))
    first = store.load_built(info.id)
    assert first is not None
    builder = MapBuilder.from_built(
        first, robot.map, [c.model() for c in robot.cameras], robot.frontiers
    )
    for k in range(4):
        builder.add_node(
            np.array([0.0, 1.5 + k, 0.0]),
            quaternion_from_yaw(np.pi / 2),
            10**12 + k,
            connect_previous=k > 0,
        )
    builder.update_frontiers()
    second = builder.snapshot()
    store.add_recording(info.id, recording_write(robot, second, "b", first.topo.num_nodes))
    loaded = store.load_built(info.id)
    assert loaded is not None
    np.testing.assert_array_equal(loaded.topo.edges, second.topo.edges)
    assert loaded.topo.num_nodes == second.topo.num_nodes
    assert len(store.recordings(info.id)) == 2
    store.close()


def test_failed_first_write_leaves_no_empty_map(tmp_path: Path, robot: RobotConfig) -> None:
    from topomap.store import NewMap

    db = tmp_path / "store.sqlite"
    write = recording_write(robot, l_shaped_map(robot))
    bad = dataclasses.replace(
        write, images=[*write.images, ImageRecord(999, "front", 0, jpeg(1), "jpeg", 32, 24)]
    )
    with Store.open(db) as store:
        with pytest.raises(StoreError, match="write rejected"):
            store.add_recording(NewMap("gault", "site-a", ORIGIN, robot), bad)
        assert store.list_maps() == []
        info = store.add_recording(NewMap("gault", "site-a", ORIGIN, robot), write)
        assert store.get_map("site-a").id == info.map_id


def test_live_recording_grows_in_steps(tmp_path: Path, robot: RobotConfig) -> None:
    from topomap.geometry.frames import quaternion_from_yaw
    from topomap.graph import MapBuilder

    cameras = [c.model() for c in robot.cameras]
    builder = MapBuilder(robot.map, cameras, robot.frontiers)
    with Store.open(tmp_path / "s.sqlite") as store:
        recording_id = None
        first = 0
        for k in range(5):
            builder.add_node(np.array([float(k), 0.0, 0.0]), quaternion_from_yaw(0.0), k)
            builder.update_frontiers()
            built = builder.snapshot()
            write = dataclasses.replace(
                recording_write(robot, built, "run-1", first), summary={"nodes": k + 1}
            )
            if recording_id is None:
                info = store.get_or_create_map("gault", "explored", ORIGIN, robot)
                recording_id = store.add_recording(info.id, write).id
            else:
                store.extend_recording(recording_id, write)
            first = built.topo.num_nodes
        [recording] = store.recordings(store.get_map("explored").id)
        assert recording.summary == {"nodes": 5}
        assert len(store.samples(recording.id)) == 50
        loaded = store.load_built(recording.map_id)
        assert loaded is not None
        np.testing.assert_array_equal(loaded.topo.edges, built.topo.edges)
        with pytest.raises(StoreError, match="no recording with id 99"):
            store.extend_recording(99, write)


def test_a_0003_store_upgrades_to_the_image_index_and_keeps_its_predictions(
    tmp_path: Path, robot: RobotConfig
) -> None:
    db = tmp_path / "old.sqlite"
    with Store.open(db) as store:
        info = store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.add_recording(info.id, recording_write(robot, l_shaped_map(robot)))
        store.register_model("m", "trav", "runs/m", {})
        store.add_predictions(info.id, "m", {0: 0.9}, [(0, "front", 1, 0.8)])
    con = sqlite3.connect(db)  # as a store made before schema 0004
    con.execute("DROP INDEX ix_predictions_model_image")
    con.execute("UPDATE alembic_version SET version_num = '0003'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=r"schema version '0003'.*db upgrade"):
        Store.open(db)
    assert main(["db", "upgrade", "--db", str(db)]) == 0
    con = sqlite3.connect(db)
    indexes = {row[1] for row in con.execute("PRAGMA index_list('predictions')")}
    con.close()
    assert "ix_predictions_model_image" in indexes
    with Store.open(db, create=False) as store:
        store.add_predictions(info.id, "m", {}, [(0, "front", 1, 0.3)], is_update=True)
        assert store.image_predictions(info.id, "m") == [(0, "front", 1, 0.3)]
        assert store.edge_predictions(info.id, "m") == {0: 0.9}
