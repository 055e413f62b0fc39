from __future__ import annotations

from pathlib import Path

import pytest
from trav_factories import add_map, label_map, sim_robot

from models.datasets.label_choice import require_labels
from models.trav.cli import export_trav_dataset
from models.trav.cli import train_trav as train_trav_cmd
from models.trav.inference_cli import eval_trav
from topomap.errors import ConfigError
from topomap.store import ORACLE_ANNOTATOR, Store


def _oracle_store(path: Path) -> tuple[Path, int]:
    """Three maps labelled by the oracle only; returns the store and the number of labels."""
    robot = sim_robot()
    count = 0
    with Store.open(path) as store:
        for k, name in enumerate(("a", "b", "c")):
            info = add_map(store, robot, f"sim-{k}-20x20", name, seed=k)
            count += len(label_map(store, info, ORACLE_ANNOTATOR))
    return path, count


def test_train_trav_on_oracle_only_maps_says_what_it_excluded(tmp_path: Path) -> None:
    db, count = _oracle_store(tmp_path / "s.sqlite")
    expected = rf"{count:,} oracle labels on 3 maps were excluded; pass --annotators oracle"
    with pytest.raises(ConfigError, match=rf"no labels by humans on maps a, b, c: {expected}"):
        train_trav_cmd(str(db), tmp_path / "run", maps="a,b,c", backbone="small")
    with pytest.raises(ConfigError, match=expected):  # no --maps: every map is a candidate
        train_trav_cmd(str(db), tmp_path / "run2", backbone="small")
    with pytest.raises(ConfigError, match=expected):
        export_trav_dataset(str(db), tmp_path / "data", maps="a", val_maps="b,c")
    with pytest.raises(ConfigError, match=r"1 map"):
        eval_trav(str(db), tmp_path / "no-model-needed", maps="a")  # checked before loading
    assert not (tmp_path / "run" / "dataset").exists()


def test_require_labels_names_other_annotators_and_unlabelled_maps(tmp_path: Path) -> None:
    robot = sim_robot()
    with Store.open(tmp_path / "s.sqlite") as store:
        labelled = add_map(store, robot, "site", "labelled")
        n = len(label_map(store, labelled, "bob"))
        add_map(store, robot, "site", "bare", seed=1)
        require_labels(store, ["labelled"], None)  # bob is a human
        require_labels(store, ["labelled", "bare"], ["bob"])
        with pytest.raises(ConfigError, match=rf"no labels by alice on maps labelled: {n} bob"):
            require_labels(store, ["labelled"], ["alice"])
        with pytest.raises(ConfigError, match=r"no labels on maps bare; label edges with"):
            require_labels(store, ["bare"], None)
