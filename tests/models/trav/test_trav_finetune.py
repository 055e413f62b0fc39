"""Fine-tuning Trav_θ (--init), its lineage, held-out validation sites and the fitness verdict."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np
import pytest
from trav_factories import add_map, label_map, sim_robot

from models.datasets.trav import assign_splits, load_trav_index
from models.datasets.trav import export_trav_dataset as export
from models.shipped import SHIPPED_TRAV
from models.trav.cli import train_trav as train_trav_cmd
from models.trav.config import PAPER_HEAD, BackboneKind, TrainConfig, TravConfig
from models.trav.finetune import (
    FINETUNE_EPOCHS,
    FINETUNE_LEARNING_RATE,
    finetune_train_config,
    init_trav_config,
    resolve_init,
)
from models.trav.inference_cli import eval_trav, predict_trav
from models.trav.train import train_trav
from topomap.cli import main
from topomap.errors import ConfigError
from topomap.model import Traversability
from topomap.store import LabelRecord, Store

T, U = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE
SMALL = TravConfig(
    backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32, hidden_layers=1,
    freeze_backbone=False, **PAPER_HEAD,
)  # fmt: skip


@pytest.fixture
def db(tmp_path: Path) -> Path:
    """Three labelled maps on two sites."""
    path = tmp_path / "store.sqlite"
    robot = sim_robot()
    with Store.open(path) as store:
        for site, name, seed in (("north", "n1", 1), ("north", "n2", 2), ("south", "s1", 3)):
            label_map(store, add_map(store, robot, site, name, seed))
    return path


def _base(db: Path, root: Path, maps: list[str], train: TrainConfig) -> Path:
    """A tiny Trav_θ trained anew on ``maps`` (no validation), as a parent to fine-tune."""
    with Store.open(db) as store:
        export(store, assign_splits(maps), root / "base-data")
    train_trav(root / "base-data", root / "base", SMALL, train)
    return root / "base"


@pytest.mark.slow
def test_fine_tuning_records_parent_and_snapshot(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = _base(db, tmp_path, ["n1"], TrainConfig(epochs=1, batch_size=16))
    with Store.open(db) as store:
        store.register_model("base", "trav", str(base), {})
    tuned = tmp_path / "tuned"
    train_trav_cmd(
        str(db), tuned, maps="n1", init="base", train=TrainConfig(epochs=1, batch_size=16)
    )
    config = json.loads((tuned / "config.json").read_text())
    stats = json.loads((tuned / "stats.json").read_text())
    snapshot = config["data"]["label_snapshot_id"]
    assert isinstance(snapshot, int)
    for lineage in (config["lineage"], stats["lineage"]):
        assert lineage["parent"]["name"] == "base"
        assert lineage["parent"]["path"] == str(base.resolve())
        assert lineage["label_snapshot_id"] == snapshot
    assert config["trav"] == SMALL.to_dict()  # the architecture comes from the init model
    assert config["train"]["epochs"] == 1  # given
    assert config["train"]["learning_rate"] == FINETUNE_LEARNING_RATE  # the fine-tuning default
    # one training map: nothing to hold out, and the verdict says it was not judged
    assert stats["validation"]["how"] == "none" and stats["fitness"]["is_fit"] is None
    with Store.open(db) as store:
        model = store.get_model("tuned")
        assert (model.parent, model.label_snapshot_id) == ("base", snapshot)
        assert model.path == str(tuned.resolve())
    capsys.readouterr()
    assert main(["models", "--db", str(db)]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()}
    assert rows["tuned"][:4] == ["tuned", "trav", "base", str(snapshot)]
    assert rows["base"][2:4] == ["-", "-"]
    # eval leads with the FP rate and the balanced accuracy
    eval_trav(str(db), tuned, maps="n2")
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.match(r"n2: \d+ edges, FP rate [\d.]+%, balanced accuracy [\d.]+, accuracy", line)


@pytest.mark.slow
def test_a_model_fine_tuned_on_labels_it_contradicts_moves_toward_them(
    db: Path, tmp_path: Path
) -> None:
    base = _base(db, tmp_path, ["n1"], TrainConfig(epochs=4, batch_size=16, learning_rate=3e-3))
    predict_trav(str(db), base, map="n1", name="before")
    with Store.open(db) as store:
        info = store.get_map("n1")
        before = store.edge_predictions(info.id, "before")
        standing = {lab.edge_index: lab.state for lab in store.labels(info.id)}
        # the edges the base model is surest of, flipped
        flipped = sorted(standing, key=lambda e: -abs(before[e] - 0.5))[:6]
        new = {e: U if standing[e] is T else T for e in flipped}
        store.add_labels(info.id, [LabelRecord(e, s, "alice") for e, s in new.items()])
    tuned = tmp_path / "tuned"
    train_trav_cmd(
        str(db), tuned, maps="n1", init=str(base),
        train=TrainConfig(epochs=6, batch_size=16, learning_rate=3e-3),
    )  # fmt: skip
    predict_trav(str(db), tuned, map="n1", name="after")
    with Store.open(db) as store:
        after = store.edge_predictions(info.id, "after")
        # predict trav registered the base folder as 'before': the lineage names it so
        assert store.get_model("tuned").parent == store.get_model("after").parent == "before"
        # predict trav registers the folder's headline metrics too (for when it moves)
        assert store.get_model("after").config["metrics"]["threshold"] == 0.5
    toward = np.array([(after[e] - before[e]) * (1 if new[e] is T else -1) for e in flipped])
    assert toward.mean() > 0.1, toward
    assert (toward > 0).sum() >= 4, toward


@pytest.mark.slow
def test_held_out_site_validates_and_an_inseparable_model_is_unfit(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, capsys: pytest.CaptureFixture[str]
) -> None:
    # Two sites with the same images and edges but opposite labels: no model can separate
    # the classes of one after learning the other.
    db = tmp_path / "store.sqlite"
    robot = sim_robot()
    with Store.open(db) as store:
        labels = label_map(store, add_map(store, robot, "north", "a", seed=1))
        other = add_map(store, robot, "south", "b", seed=1)
        store.add_labels(
            other.id, [LabelRecord(e, U if s is T else T, "alice") for e, s in labels.items()]
        )
    base = _base(db, tmp_path, ["a"], TrainConfig(epochs=3, batch_size=16, learning_rate=3e-3))
    tuned = tmp_path / "tuned"
    with caplog.at_level(logging.INFO):
        train_trav_cmd(str(db), tuned, maps="a,b", init=str(base), train=TrainConfig(batch_size=16))
    stats = json.loads((tuned / "stats.json").read_text())
    held = stats["validation"]
    assert held["how"] == "held-out" and len(held["maps"]) == 1
    # the held-out site is a whole map: every sample of it validates, none trains
    index = load_trav_index(tuned / "dataset")
    splits = {m: info["split"] for m, info in index.info["maps"].items()}
    assert splits == {held["maps"][0]: "val", ({"a", "b"} - set(held["maps"])).pop(): "train"}
    for name, split in splits.items():
        assert set(index.select(maps=[name]).columns["split"].tolist()) == {split}
    assert "held out site(s)" in caplog.text
    # fine-tuning defaults: FINETUNE_EPOCHS epochs, each validated on the held-out site
    assert len(stats["history"]) == FINETUNE_EPOCHS
    assert stats["fitness"]["is_fit"] is False and stats["warnings"]
    assert stats["fitness"]["auc"] < 0.8 or stats["fitness"]["fp_rate_at_half_recall"] > 0.2
    assert "NOT FIT TO DRIVE" in caplog.text
    assert "WARNING: NOT FIT TO DRIVE" in capsys.readouterr().out
    with Store.open(db) as store:
        assert store.get_model("tuned").config["metrics"]["is_fit_to_drive"] is False


@pytest.mark.slow
def test_the_shipped_model_fine_tunes_by_name(db: Path, tmp_path: Path) -> None:
    tuned = tmp_path / "from-shipped"
    train_trav_cmd(
        str(db), tuned, maps="n1,s1", val_maps="s1", init="trav-sim",
        train=TrainConfig(epochs=1, batch_size=16),
    )  # fmt: skip
    config = json.loads((tuned / "config.json").read_text())
    shipped = json.loads((SHIPPED_TRAV / "config.json").read_text())
    assert config["lineage"]["parent"]["name"] == "trav-sim"
    assert config["trav"] == shipped["trav"]
    stats = json.loads((tuned / "stats.json").read_text())
    assert stats["validation"] == {"how": "given", "maps": ["s1"]}
    assert stats["fitness"]["is_fit"] in (True, False)  # judged on s1


def test_init_flags_that_contradict_the_init_model_are_refused(db: Path, tmp_path: Path) -> None:
    shipped = resolve_init("trav-sim", None)
    assert shipped.name == "trav-sim" and shipped.trav.backbone is BackboneKind.SMALL
    assert init_trav_config(shipped, TravConfig(), None, None) == shipped.trav
    assert init_trav_config(shipped, TravConfig(), "small", None) == shipped.trav
    with pytest.raises(ConfigError, match=r"drop --backbone dinov2-s14 \(it has small\)"):
        init_trav_config(shipped, TravConfig(), "dinov2-s14", None)
    with pytest.raises(ConfigError, match=r"--trav.hidden-dim 32 \(it has 512\)"):
        init_trav_config(shipped, TravConfig(hidden_dim=32), None, None)
    with pytest.raises(ConfigError, match=r"--weights w.safetensors \(its small backbone"):
        init_trav_config(shipped, TravConfig(), None, Path("w.safetensors"))
    with pytest.raises(ConfigError, match=r"--init nope: .*shipped model \(.*trav-sim"):
        resolve_init("nope", None)
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=r"architecture and backbone come from the init"):
        train_trav_cmd(str(db), out, init="trav-sim", backbone="dinov2-s14")
    assert not out.exists()  # refused before the export
    with Store.open(db) as store:
        store.register_model("bc-x", "bc", str(tmp_path), {})
        with pytest.raises(ConfigError, match=r"'bc-x' is a bc model"):
            resolve_init("bc-x", store)
        store.register_model("moved", "trav", str(tmp_path / "gone"), {})
        with pytest.raises(ConfigError, match=r"lives at .*gone, which is not a folder"):
            resolve_init("moved", store)
        store.register_model("shipped-here", "trav", str(SHIPPED_TRAV), {})
        assert resolve_init(str(SHIPPED_TRAV), store).name == "shipped-here"
    assert resolve_init(str(SHIPPED_TRAV), None).name == "trav-sim"


def test_fine_tuning_defaults_apply_only_where_none_were_given() -> None:
    defaults = finetune_train_config(TrainConfig())
    assert (defaults.epochs, defaults.learning_rate) == (FINETUNE_EPOCHS, FINETUNE_LEARNING_RATE)
    given = finetune_train_config(TrainConfig(epochs=3, learning_rate=1e-2, batch_size=8))
    assert (given.epochs, given.learning_rate, given.batch_size) == (3, 1e-2, 8)


def test_help_states_the_fine_tuning_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["train", "trav", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert (
        f"default to {FINETUNE_EPOCHS} and {FINETUNE_LEARNING_RATE:.0e}".replace("e-0", "e-")
        in text
    )
