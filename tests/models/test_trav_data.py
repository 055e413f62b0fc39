"""Trav_θ dataset export from the store: samples, goals, labels, splits, snapshots, augmentation."""

from __future__ import annotations

import contextlib
import json
import sqlite3
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import pytest
import torch
from trav_factories import add_map, label_map, sim_robot

from models.datasets.samples import TravSamples
from models.datasets.trav import (
    DatasetError,
    Split,
    assign_splits,
    camera_models,
    export_trav_dataset,
    load_trav_index,
    resolve_labels,
)
from models.trav.config import GoalEncoding, TrainConfig
from topomap.errors import ConfigError, StoreError
from topomap.geometry.camera import project_camera
from topomap.model import Traversability
from topomap.store import ImageLabelRecord, LabelRecord, Store, StoredLabel


@pytest.fixture
def store(tmp_path: Path) -> Store:
    robot = sim_robot()
    s = Store.open(tmp_path / "store.sqlite")
    for site, name, seed in (("north", "n1", 1), ("north", "n2", 2), ("south", "s1", 3)):
        label_map(s, add_map(s, robot, site, name, seed))
    return s


def test_export_has_one_sample_per_sighting_of_a_labelled_edge(
    store: Store, tmp_path: Path
) -> None:
    out = tmp_path / "ds"
    summary = export_trav_dataset(store, {"n1": Split.TRAIN}, out)
    info = store.get_map("n1")
    built = store.load_built(info.id)
    assert built is not None
    labelled = store.labelled_edges(info.id)
    edges = {tuple(sorted(map(int, built.topo.edges[e]))): e for e in labelled}
    expected = sum(
        (min(int(a), int(b)), max(int(a), int(b))) in edges
        for a, b in zip(built.visibility.viewer, built.visibility.target, strict=True)
    )
    assert summary.samples == expected > 0
    index = load_trav_index(out)
    assert index.size == expected
    assert set(index.columns["edge_index"].tolist()) == labelled
    assert len(list((out / "images").iterdir())) == summary.images
    table = pq.read_table(out / "index.parquet")
    assert table.num_rows == expected
    written = json.loads((out / "info.json").read_text())
    assert written["format_version"] == 2
    assert written["label_snapshot_id"] == summary.label_snapshot_id is not None
    assert written["maps"]["n1"]["cameras"][0]["name"] == "left"


def test_export_marks_the_samples_whose_target_is_a_frontier_node(
    store: Store, tmp_path: Path
) -> None:
    info = add_map(store, sim_robot(), "east", "f1", 4, has_frontiers=True)
    label_map(store, info)
    export_trav_dataset(store, {"f1": Split.TRAIN}, tmp_path / "ds")
    index = load_trav_index(tmp_path / "ds")
    built = store.load_built(info.id)
    assert built is not None
    targets = index.columns["target"].astype(np.int64)
    is_frontier = index.columns["target_is_frontier"]
    assert np.array_equal(is_frontier, built.topo.frontier_mask[targets])
    assert 0 < is_frontier.sum() < index.size  # both kinds of target are exported
    viewers = index.columns["viewer"].astype(np.int64)
    assert built.topo.visited_mask[viewers].all()  # a frontier node has no images
    samples = TravSamples(
        index, GoalEncoding.PATCH_DEPTH, with_images=False, augment=False,
        config=TrainConfig(), has_target_kind=True,
    )  # fmt: skip
    goals = torch.stack([samples[i]["goal"] for i in range(index.size)])
    assert goals.shape == (index.size, 257)
    assert torch.equal(goals[:, 256], torch.from_numpy(is_frontier.astype(np.float32)))
    assert torch.equal((goals[:, :256] != 0).sum(dim=1), torch.ones(index.size, dtype=torch.int64))


def test_goal_projects_to_the_stored_pixel(store: Store, tmp_path: Path) -> None:
    export_trav_dataset(store, {"n1": Split.TRAIN, "s1": Split.VAL}, tmp_path / "ds")
    index = load_trav_index(tmp_path / "ds")
    cameras = camera_models(index)
    cols = index.columns
    for i in range(index.size):
        goal = np.array([cols["goal_x_m"][i], cols["goal_y_m"][i], cols["goal_z_m"][i]])
        pixel, visible = project_camera(cameras[(cols["map"][i], cols["camera"][i])], goal[None])
        assert visible[0] and goal[2] > 0
        np.testing.assert_allclose(pixel[0], [cols["u_px"][i], cols["v_px"][i]], atol=1e-6)


def test_labels_and_class_balance_match_the_store(store: Store, tmp_path: Path) -> None:
    summary = export_trav_dataset(store, assign_splits(["n1", "n2"], ["s1"]), tmp_path / "ds")
    index = load_trav_index(tmp_path / "ds")
    for name in ("n1", "n2", "s1"):
        info = store.get_map(name)
        truth = resolve_labels(store.labels(info.id), None)
        part = index.select(maps=[name])
        for edge, label in zip(part.columns["edge_index"], part.columns["label"], strict=True):
            assert label == int(truth[int(edge)] is Traversability.TRAVERSABLE)
    train = index.select(Split.TRAIN).columns["label"]
    assert summary.balance["train"] == {
        "traversable": int(train.sum()),
        "untraversable": int(len(train) - train.sum()),
    }
    assert summary.balance["train"]["untraversable"] > 0
    assert set(index.select(Split.VAL).columns["map"]) == {"s1"}


def test_test_site_must_not_be_a_training_site(store: Store, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"sites \['north'\] hold both training and test"):
        export_trav_dataset(store, assign_splits(["n1"], test_maps=["n2"]), tmp_path / "ds")
    with pytest.raises(ConfigError, match=r"\['s1'\] are in both val_maps and test_maps"):
        assign_splits(["n1"], ["s1"], ["s1"])


def test_no_leakage_a_map_in_two_splits_is_refused(store: Store, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    export_trav_dataset(store, assign_splits(["n1"], test_maps=["s1"]), out)
    table = pq.read_table(out / "index.parquet").to_pydict()
    assert {m for m, s in zip(table["map"], table["split"], strict=True) if s == "train"} == {"n1"}
    table["split"][0] = "test" if table["split"][0] == "train" else "train"
    import pyarrow as pa

    pq.write_table(pa.table(table), out / "index.parquet")
    with pytest.raises(DatasetError, match=r"maps in several splits"):
        load_trav_index(out)


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_a_failed_export_leaves_no_folder_and_a_good_one_untouched(
    store: Store, tmp_path: Path
) -> None:
    exports = tmp_path / "exports"
    good = export_trav_dataset(store, {"n1": Split.TRAIN}, exports / "good").root
    before = _tree(good)
    # s1's images now live in files, and those files are gone: the export fails part-way,
    # after n1's images were copied into its folder.
    with contextlib.closing(sqlite3.connect(tmp_path / "store.sqlite")) as db, db:
        db.execute(
            "UPDATE images SET blob_sha256 = NULL, path = ? WHERE map_id = ?",
            (str(tmp_path / "gone.jpg"), store.get_map("s1").id),
        )
    with pytest.raises(FileNotFoundError, match=r"gone\.jpg"):
        export_trav_dataset(store, {"n1": Split.TRAIN, "s1": Split.VAL}, exports / "new")
    with pytest.raises(ConfigError, match=r"good: export folder is not empty"):
        export_trav_dataset(store, {"n1": Split.TRAIN}, good)
    assert sorted(p.name for p in exports.iterdir()) == ["good"]
    assert _tree(good) == before
    assert load_trav_index(good).size > 0


def test_snapshot_reproduces_the_labels_of_an_earlier_export(store: Store, tmp_path: Path) -> None:
    first = export_trav_dataset(store, {"n1": Split.TRAIN}, tmp_path / "a")
    info = store.get_map("n1")
    edge = sorted(store.labelled_edges(info.id))[1]
    before = resolve_labels(store.labels(info.id), None)[edge]
    flipped = (
        Traversability.UNTRAVERSABLE
        if before is Traversability.TRAVERSABLE
        else Traversability.TRAVERSABLE
    )
    store.add_labels(info.id, [LabelRecord(edge, flipped, "alice")])
    again = export_trav_dataset(
        store, {"n1": Split.TRAIN}, tmp_path / "b", label_snapshot_id=first.label_snapshot_id
    )
    now = export_trav_dataset(store, {"n1": Split.TRAIN}, tmp_path / "c")
    label_of = {
        name: dict(
            zip(
                load_trav_index(tmp_path / name).columns["edge_index"].tolist(),
                load_trav_index(tmp_path / name).columns["label"].tolist(),
                strict=True,
            )
        )
        for name in "abc"
    }
    assert label_of["a"] == label_of["b"]
    assert label_of["c"][edge] == int(flipped is Traversability.TRAVERSABLE)
    assert now.label_snapshot_id != first.label_snapshot_id == again.label_snapshot_id


def test_oracle_labels_are_used_only_when_asked(store: Store, tmp_path: Path) -> None:
    robot = sim_robot()
    info = add_map(store, robot, "sim", "sim1", 9)
    label_map(store, info, annotator="oracle")
    humans = export_trav_dataset(store, {"sim1": Split.TRAIN}, tmp_path / "h")
    oracle = export_trav_dataset(
        store, {"sim1": Split.TRAIN}, tmp_path / "o", annotators=["oracle"]
    )
    assert humans.samples == 0 < oracle.samples


def _label(i: int, edge: int, state: Traversability, who: str) -> StoredLabel:
    return StoredLabel(i, edge, state, who, "", i)


def test_resolve_labels_latest_per_annotator_then_majority() -> None:
    t, u, k = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN
    labels = [
        _label(1, 0, u, "a"),
        _label(2, 0, t, "a"),  # a changed their mind: t
        _label(3, 0, u, "b"),  # tie 1-1 -> untraversable
        _label(4, 1, t, "a"),
        _label(5, 1, t, "b"),
        _label(6, 1, u, "c"),  # 2-1 -> t
        _label(7, 2, k, "a"),  # can't tell abstains -> no label
        _label(8, 3, u, "oracle"),  # oracle excluded by default
    ]
    assert resolve_labels(labels, None) == {0: u, 1: t}
    assert resolve_labels(labels, ["oracle"]) == {3: u}


def test_samples_shapes_and_repeatable_augmentation(store: Store, tmp_path: Path) -> None:
    export_trav_dataset(store, {"n1": Split.TRAIN}, tmp_path / "ds")
    index = load_trav_index(tmp_path / "ds")
    config = TrainConfig(goal_noise_m=0.2)
    plain = TravSamples(
        index, GoalEncoding.PATCH_DEPTH, with_images=True, augment=False, config=config
    )
    augmented = TravSamples(
        index, GoalEncoding.PATCH_DEPTH, with_images=True, augment=True, config=config
    )
    item = plain[0]
    assert item["image"].shape == (3, 224, 224) and item["goal"].shape == (256,)
    assert float(item["image"].min()) >= 0.0 and float(item["image"].max()) <= 1.0
    assert float(item["goal"].max()) == pytest.approx(float(index.columns["goal_z_m"][0]))
    first = augmented[0]
    assert torch.equal(first["image"], augmented[0]["image"])
    assert not torch.equal(first["image"], item["image"])
    augmented.set_epoch(1)
    assert not torch.equal(first["image"], augmented[0]["image"])
    xyz = TravSamples(
        index, GoalEncoding.CAMERA_XYZ, with_images=False, augment=True, config=config
    )
    goals = torch.stack([xyz[i]["goal"] for i in range(len(xyz))])
    clean = torch.tensor(
        np.stack([index.columns[c] for c in ("goal_x_m", "goal_y_m", "goal_z_m")], 1),
        dtype=torch.float32,
    )
    moved = (goals - clean).norm(dim=1)
    assert "image" not in xyz[0] and goals.shape == (index.size, 3)
    assert 0.0 < float(moved.mean()) < 1.0


def test_image_batches_group_samples_by_image_and_split_across_processes(
    store: Store, tmp_path: Path
) -> None:
    export_trav_dataset(store, {"n1": Split.TRAIN, "n2": Split.TRAIN}, tmp_path / "ds")
    index = load_trav_index(tmp_path / "ds")
    samples = TravSamples(
        index, GoalEncoding.CAMERA_XYZ, with_images=True, augment=True, config=TrainConfig()
    )
    batches = samples.image_batches(8)
    flat = sorted(i for b in batches for i in b)
    assert flat == list(range(len(samples)))
    for batch in batches:
        seen = {int(samples.image_of[i]) for i in batch}
        assert all(
            sum(int(samples.image_of[i]) == im for i in batch)
            == int((samples.image_of == im).sum())
            for im in seen
        )
    images, image_of, goal, labels = samples.collate_by_image(batches[0])
    assert images.shape == (len(set(image_of.tolist())), 3, 224, 224)
    assert goal.shape == (len(batches[0]), 3) and labels.shape == (len(batches[0]),)
    first, second = samples.image_batches(8, 0, 2), samples.image_batches(8, 1, 2)
    assert len(first) == len(second) > 0
    assert not {i for x in first for i in x} & {i for x in second for i in x}


def test_an_image_label_overrides_its_edge_label_for_that_image_only(
    store: Store, tmp_path: Path
) -> None:
    info = store.get_map("n1")
    built = store.load_built(info.id)
    assert built is not None
    edge_label = resolve_labels(store.labels(info.id), None)
    topo, vis = built.topo, built.visibility
    # The first sighting of a traversable labelled edge: mark that one view blocked.
    ends = {tuple(sorted(map(int, topo.edges[e]))): e for e in edge_label}
    k, edge = next(
        (k, ends[key])
        for k in range(len(vis.viewer))
        if (key := tuple(sorted((int(vis.viewer[k]), int(vis.target[k]))))) in ends
        and edge_label[ends[key]] is Traversability.TRAVERSABLE
    )
    viewer, camera = int(vis.viewer[k]), info.cameras[int(vis.camera[k])].name
    store.add_image_labels(
        info.id,
        [ImageLabelRecord(edge, viewer, camera, Traversability.UNTRAVERSABLE, "alice")],
    )
    for use, out in ((True, "img"), (False, "edge")):
        export_trav_dataset(store, {"n1": Split.TRAIN}, tmp_path / out, use_image_labels=use)
    for out, blocked in (("img", 0), ("edge", 1)):
        cols = load_trav_index(tmp_path / out).columns
        rows = np.nonzero(cols["edge_index"] == edge)[0]
        assert len(rows) >= 1
        for i in rows:
            own = int(cols["viewer"][i]) == viewer and cols["camera"][i] == camera
            assert cols["label"][i] == (blocked if own else 1)
    info_json = json.loads((tmp_path / "img" / "info.json").read_text())
    assert info_json["maps"]["n1"]["image_labelled_samples"] == 1


def test_image_labels_round_trip_snapshot_and_errors(store: Store) -> None:
    info = store.get_map("n1")
    built = store.load_built(info.id)
    assert built is not None
    a, b = (int(x) for x in built.topo.edges[0])
    first = store.snapshot_labels("before")
    ids = store.add_image_labels(
        info.id, [ImageLabelRecord(0, a, "front", Traversability.TRAVERSABLE, "oracle")]
    )
    stored = store.image_labels(info.id)
    assert [(s.id, s.edge_index, s.viewer_index, s.camera, s.state) for s in stored] == [
        (ids[0], 0, a, "front", Traversability.TRAVERSABLE)
    ]
    assert store.image_labels(info.id, snapshot_id=first) == []
    assert len(store.image_labels(info.id, snapshot_id=store.snapshot_labels())) == 1
    outsider = next(n for n in range(built.topo.num_nodes) if n not in (a, b))
    with pytest.raises(StoreError, match=rf"node {outsider} is not an end of edge 0"):
        store.add_image_labels(
            info.id, [ImageLabelRecord(0, outsider, "front", Traversability.TRAVERSABLE, "x")]
        )
    with pytest.raises(StoreError, match=r"no image of node \d+ from camera 'rear'"):
        store.add_image_labels(
            info.id, [ImageLabelRecord(0, a, "rear", Traversability.TRAVERSABLE, "x")]
        )
    with pytest.raises(StoreError, match="has no edge 99999"):
        store.add_image_labels(
            info.id, [ImageLabelRecord(99999, a, "front", Traversability.TRAVERSABLE, "x")]
        )
    assert len(store.image_labels(info.id)) == 1  # the failed writes added nothing
