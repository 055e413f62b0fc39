"""Trav_θ end to end: store -> export -> train (CPU, DDP) -> predictions in the store -> eval."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import cast

import numpy as np
import pytest
import torch
from trav_factories import add_map, label_map, sim_robot

from models.datasets.samples import TravSamples
from models.datasets.trav import Split, assign_splits, load_trav_index
from models.datasets.trav import export_trav_dataset as export
from models.trav.cli import export_trav_dataset
from models.trav.cli import train_trav as train_trav_cmd
from models.trav.config import PAPER_HEAD, BackboneKind, GoalEncoding, TrainConfig, TravConfig
from models.trav.evaluate import (
    binary_metrics,
    edge_keys,
    edge_level,
    evaluate_samples,
    roc_auc,
    threshold_for_fp_rate,
)
from models.trav.inference_cli import eval_trav, predict_trav
from models.trav.predict import combine_edges
from models.trav.train import train_trav
from topomap.errors import ConfigError
from topomap.model import EdgeKind, Traversability, combine_image_probabilities
from topomap.store import Store

SMALL = TravConfig(
    backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32, hidden_layers=1,
    freeze_backbone=False, **PAPER_HEAD,
)  # fmt: skip
FROZEN_SMALL = TravConfig(
    backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32, hidden_layers=1,
    freeze_backbone=True, **PAPER_HEAD,
)  # fmt: skip


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three labelled maps on two sites (module scope: tests only read the labels)."""
    path = tmp_path_factory.mktemp("trav") / "store.sqlite"
    robot = sim_robot()
    with Store.open(path) as store:
        for site, name, seed in (("north", "n1", 1), ("north", "n2", 2), ("south", "s1", 3)):
            label_map(store, add_map(store, robot, site, name, seed))
    return path


@pytest.fixture(scope="module")
def dataset(db: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "trav"
    with Store.open(db) as store:
        export(store, assign_splits(["n1", "n2"], ["s1"]), out)
    return out


@pytest.mark.slow
def test_training_writes_a_checkpoint_and_resumes(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    config = TrainConfig(epochs=1, batch_size=16)
    first = train_trav(dataset, out, SMALL, config)
    assert {p.name for p in out.iterdir()} >= {
        "config.json",
        "weights.safetensors",
        "stats.json",
        "train_state.pt",
    }
    assert len(first.history) == 1 and first.world_size == 1
    written = json.loads((out / "config.json").read_text())
    index = load_trav_index(dataset)
    assert written["data"]["label_snapshot_id"] == index.info["label_snapshot_id"]
    assert written["data"]["maps"]["s1"] == {"site": "south", "split": "val"}
    assert written["trav"]["backbone"] == "small"
    resumed = train_trav(dataset, out, SMALL, TrainConfig(epochs=2, batch_size=16))
    assert [h["epoch"] for h in resumed.history] == [0, 1]
    assert resumed.history[0] == first.history[0]
    with pytest.raises(ConfigError, match=r"another configuration"):
        train_trav(dataset, out, SMALL, TrainConfig(epochs=2, batch_size=8))


@pytest.mark.slow
def test_frozen_backbone_trains_from_the_token_cache(dataset: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    result = train_trav(
        dataset,
        tmp_path / "run",
        FROZEN_SMALL,
        TrainConfig(epochs=3, batch_size=8, learning_rate=3e-3),
        cache_root=cache,
    )
    n_images = len(set(load_trav_index(dataset).select(Split.TRAIN).columns["image_sha256"]))
    n_val = len(set(load_trav_index(dataset).select(Split.VAL).columns["image_sha256"]))
    assert len(list(cache.rglob("*.npy"))) == n_images + n_val
    losses = [float(str(h["train_loss"])) for h in result.history]
    assert losses[-1] < losses[0]


@pytest.mark.slow
def test_predictions_go_into_the_store_by_definition_2(db: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train_trav_cmd(
        db, run, maps="n1", val_maps="s1", backbone="small",
        train=TrainConfig(epochs=1, batch_size=16),
    )  # fmt: skip
    assert (run / "dataset" / "info.json").is_file()
    predict_trav(db, run, map="n2,s1", name="trav-test")
    with Store.open(db) as store:
        info = store.get_map("n2")
        edges = store.edge_predictions(info.id, "trav-test")
        images = store.image_predictions(info.id, "trav-test")
        built = store.load_built(info.id)
        assert built is not None
        seen = {
            tuple(sorted((int(a), int(b))))
            for a, b in zip(built.visibility.viewer, built.visibility.target, strict=True)
        }
        expected = {e for e, (a, b) in enumerate(built.topo.edges.tolist()) if (a, b) in seen}
        assert set(edges) == expected and len(images) == len(built.visibility.viewer)
        for e, p in edges.items():
            a, b = built.topo.edges[e]
            own = [q for v, _, t, q in images if {v, t} == {int(a), int(b)}]
            assert p == pytest.approx(max(own))
        resolved = store.load_map(info.id, model="trav-test", annotators=["nobody"])
        for e, p in edges.items():
            if built.topo.edge_kinds[e] != EdgeKind.DRIVEN.code:
                want = Traversability.TRAVERSABLE if p >= 0.5 else Traversability.UNTRAVERSABLE
                assert resolved.edge_states[e] == want.code
        predict_trav(db, run, map="n2", name="trav-test")  # replaces, does not duplicate
        assert len(store.image_predictions(info.id, "trav-test")) == len(images)


@pytest.mark.slow
def test_eval_writes_confusion_png_and_json(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    train_trav_cmd(db, run, maps="n1", backbone="small", train=TrainConfig(epochs=1, batch_size=16))
    capsys.readouterr()
    trav = json.loads((run / "config.json").read_text())["trav"]
    # the command's defaults: the best head on the simulated validation sites
    assert trav["has_goal_pooling"] and not trav["has_flat_features"] and trav["has_target_kind"]
    # and the shipped deeper small backbone, whose layout the config records
    assert (trav["small_embed_dim"], trav["small_fine_blocks"], trav["small_blocks"]) == (96, 2, 4)
    eval_trav(db, run, maps="n2,s1", json=True)
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert [d["map"] for d in lines] == ["n2", "s1"]
    for d in lines:
        assert set(d) >= {"accuracy", "f1", "fp_rate", "confusion", "image"}
        assert sum(map(sum, d["confusion"])) == d["n"] > 0
        assert (run / "eval" / f"{d['map']}.png").stat().st_size > 1000
        assert json.loads((run / "eval" / f"{d['map']}.json").read_text()) == d


def test_export_command_reports_balance(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    export_trav_dataset(db, tmp_path / "ds", maps="n1", test_maps="s1")
    out = capsys.readouterr().out
    assert "train:" in out and "test:" in out and "untraversable" in out
    with pytest.raises(ConfigError, match=r"not empty"):
        export_trav_dataset(db, tmp_path / "ds", maps="n1")


def test_metrics_and_definition_2_by_hand() -> None:
    labels = np.array([1, 1, 0, 0, 0, 1])
    predicted = np.array([1, 0, 1, 0, 0, 1])
    m = binary_metrics(labels, predicted)
    assert m.confusion == ((2, 1), (1, 2))
    assert m.accuracy == pytest.approx(4 / 6) and m.fp_rate == pytest.approx(1 / 3)
    assert m.f1 == pytest.approx(2 * 2 / (2 * 2 + 1 + 1))
    assert m.balanced_accuracy == pytest.approx((2 / 3 + 2 / 3) / 2)
    constant = binary_metrics(labels, np.ones(6, np.int64))
    assert constant.accuracy == 0.5 and constant.balanced_accuracy == 0.5
    edges, edge_labels, probs = edge_level(
        np.array([5, 5, 2, 2, 7]), np.array([1, 1, 0, 0, 1]), np.array([0.1, 0.8, 0.3, 0.2, 0.4])
    )
    assert edges.tolist() == [2, 5, 7] and edge_labels.tolist() == [0, 1, 1]
    assert probs.tolist() == [0.3, 0.8, 0.4]


def test_edge_label_is_traversable_when_any_image_label_is() -> None:
    # Image-level labels differ between the images of one edge; in either sample order the
    # edge is traversable (Definition 2), as the oracle's edge label says.
    for order in ([0, 1, 2, 3], [3, 2, 1, 0]):
        edge_index = np.array([4, 4, 9, 9])[order]
        labels = np.array([1, 0, 0, 0])[order]
        probs = np.array([0.2, 0.9, 0.6, 0.1])[order]
        edges, edge_labels, edge_probs = edge_level(edge_index, labels, probs)
        assert edges.tolist() == [4, 9] and edge_labels.tolist() == [1, 0]
        assert edge_probs.tolist() == [0.9, 0.6]


def test_scoring_and_metrics_combine_edges_as_the_core_does() -> None:
    # Definition 2 on probabilities lives in topomap.model; the map scoring (combine_edges)
    # and the metrics (edge_level) give its numbers.
    rng = np.random.default_rng(3)
    edge_index = rng.integers(0, 30, 200)
    probs = rng.uniform(0.0, 1.0, 200)
    labels = rng.integers(0, 2, 200)
    core_edges, core_best = combine_image_probabilities(edge_index, probs)
    by_loop: dict[int, float] = {}
    for edge, p in zip(edge_index.tolist(), probs.tolist(), strict=True):
        by_loop[edge] = max(p, by_loop.get(edge, -1.0))
    assert (
        combine_edges(edge_index, probs)
        == by_loop
        == dict(zip(core_edges.tolist(), core_best.tolist(), strict=True))
    )
    edges, edge_labels, edge_probs = edge_level(edge_index, labels, probs)
    assert edges.tolist() == core_edges.tolist() and edge_probs.tolist() == core_best.tolist()
    assert edge_labels.tolist() == [int(labels[edge_index == e].max()) for e in edges.tolist()]


def test_evaluation_gives_frontier_and_visited_edges_apart() -> None:
    edge_index = np.array([3, 3, 8, 1, 1, 6])
    labels = np.array([0, 0, 1, 0, 1, 0])
    probs = np.array([0.7, 0.2, 0.9, 0.6, 0.1, 0.3])
    frontier = np.array([False, False, True, True, True, True])
    evaluation = evaluate_samples("m", edge_index, labels, probs, 0.5, frontier)
    assert evaluation.by_target is not None
    visited, front = evaluation.by_target["visited"], evaluation.by_target["frontier"]
    assert visited.confusion == ((0, 1), (0, 0))  # edge 3: untraversable, called traversable
    assert front.confusion == ((1, 0), (0, 2))  # edges 1 (any image traversable), 6, 8
    assert visited.n + front.n == evaluation.edge.n == 4
    assert set(evaluation.to_dict()["by_target"]) == {"visited", "frontier"}  # type: ignore[arg-type]
    assert evaluate_samples("m", edge_index, labels, probs).by_target is None


def test_edge_keys_tell_the_same_edge_index_of_two_maps_apart() -> None:
    keys = edge_keys(np.array(["a", "b", "a", "b", "a"]), np.array([0, 0, 3, 0, 0]))
    assert keys[0] == keys[4] and keys[1] == keys[3]
    assert len({int(keys[0]), int(keys[1]), int(keys[2])}) == 3


@pytest.mark.slow
def test_validation_counts_the_edges_of_each_map(db: Path, tmp_path: Path) -> None:
    out = tmp_path / "two-val"
    with Store.open(db) as store:
        export(store, assign_splits(["n1"], ["n2", "s1"]), out)
    val = load_trav_index(out).select(Split.VAL)
    pairs = set(zip(val.columns["map"].tolist(), val.columns["edge_index"].tolist(), strict=True))
    result = train_trav(
        out,
        tmp_path / "run",
        FROZEN_SMALL,
        TrainConfig(epochs=1, batch_size=16),
        cache_root=tmp_path / "cache",
    )
    val_edge = cast(dict[str, int], result.history[0]["val_edge"])
    assert val_edge["n"] == len(pairs) > len(set(val.columns["edge_index"].tolist()))


def test_roc_auc_counts_the_pairs_a_traversable_sample_wins() -> None:
    rng = np.random.default_rng(4)
    labels = rng.integers(0, 2, 60)
    probs = np.round(rng.random(60), 1)  # ties on purpose
    pos, neg = probs[labels == 1], probs[labels == 0]
    wins = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    assert roc_auc(labels, probs) == pytest.approx(wins / (len(pos) * len(neg)))
    assert roc_auc(np.array([1, 1, 0]), np.array([0.9, 0.8, 0.1])) == 1.0
    assert roc_auc(np.ones(3, np.int64), np.array([0.1, 0.2, 0.3])) == 0.5


@pytest.mark.slow
def test_torchrun_two_gloo_processes(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddp"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RANK", "WORLD_SIZE"))}
    env["OMP_NUM_THREADS"] = "1"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc-per-node=2",
            "--standalone",
            "-m",
            "models.trav.cli",
            "train-trav-dataset",
            "--dataset",
            str(dataset),
            "--out",
            str(out),
            "--backbone",
            "small",
            "--train.epochs",
            "1",
            "--train.batch-size",
            "8",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=Path(__file__).parents[3],
    )
    assert done.returncode == 0, done.stderr[-3000:]
    stats = json.loads((out / "stats.json").read_text())
    assert stats["world_size"] == 2
    assert "2 process(es)" in done.stdout


def test_threshold_keeps_the_fp_rate_under_the_limit() -> None:
    labels = np.array([0] * 20 + [1] * 5)
    probs = np.concatenate([np.linspace(0.0, 0.95, 20), np.full(5, 0.99)])
    t = threshold_for_fp_rate(labels, probs, 0.05)
    fp = binary_metrics(labels, (probs >= t).astype(np.int64)).fp_rate
    assert fp <= 0.05 and 0.85 < t <= 0.95
    assert binary_metrics(labels, (probs >= 0.85).astype(np.int64)).fp_rate > 0.05
    assert threshold_for_fp_rate(labels, np.zeros(25), 0.05) == 0.5
    assert threshold_for_fp_rate(np.ones(3, np.int64), np.ones(3), 0.05) == 0.5


def test_goals_collate_like_images_without_decoding(dataset: Path) -> None:
    index = load_trav_index(dataset).select(Split.TRAIN)
    samples = TravSamples(
        index, GoalEncoding.PATCH_DEPTH, with_images=True, augment=True, config=TrainConfig()
    )
    items = samples.image_batches(8)[0]
    pixels, image_of, goal, labels = samples.collate_by_image(items)
    images, image_of_2, goal_2, labels_2 = samples.collate_goals(items)
    assert pixels.shape[0] == len(images) == len(set(images.tolist()))
    assert torch.equal(image_of, image_of_2) and torch.equal(goal, goal_2)
    assert torch.equal(labels, labels_2)
    assert [samples.image_shas[i] for i in images[image_of].tolist()] == [
        index.columns["image_sha256"][i] for i in items
    ]


@pytest.mark.slow
def test_checkpoint_keeps_the_best_accuracy_at_the_fp_threshold(
    dataset: Path, tmp_path: Path
) -> None:
    result = train_trav(
        dataset,
        tmp_path / "run",
        FROZEN_SMALL,
        TrainConfig(epochs=3, batch_size=8, learning_rate=3e-3),
        cache_root=tmp_path / "cache",
    )
    scores = [
        cast(dict[str, float], h["val_edge_at_threshold"])["accuracy"] for h in result.history
    ]
    assert scores[result.best_epoch] == max(scores)
    stats = json.loads((tmp_path / "run" / "stats.json").read_text())
    best = result.history[result.best_epoch]
    assert stats["threshold"] == best["threshold"]
    at_threshold = cast(dict[str, float], best["val_edge_at_threshold"])
    assert at_threshold["fp_rate"] <= 0.05
