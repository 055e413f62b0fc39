"""Model lineage in the store (schema 0003) and `topomap models`."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from store_factories import ORIGIN

from topomap.cli import main
from topomap.errors import StoreError
from topomap.robot_config import RobotConfig
from topomap.store.lineage import (
    format_metrics,
    headline_metrics,
    model_named,
    summarise_model,
)
from topomap.store.store import Store


def _model_folder(root: Path, name: str, *, auc: float, fp: float, is_fit: bool) -> Path:
    folder = root / name
    folder.mkdir()
    best = {
        "val_edge_auc": auc,
        "val_edge_at_threshold": {"fp_rate": fp, "balanced_accuracy": 0.7, "accuracy": 0.9},
    }
    stats = {"best": best, "threshold": 0.8, "fitness": {"is_fit": is_fit, "reasons": []}}
    (folder / "stats.json").write_text(json.dumps(stats))
    return folder


def test_a_0002_store_upgrades_to_model_parents_and_keeps_its_models(
    tmp_path: Path, robot: RobotConfig
) -> None:
    db = tmp_path / "old.sqlite"
    with Store.open(db) as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.register_model("trav-a", "trav", "/models/a", {"kind": "trav"})
    con = sqlite3.connect(db)  # back to schema 0002, as a store made before model lineage
    con.execute("ALTER TABLE models DROP COLUMN parent")
    con.execute("UPDATE alembic_version SET version_num = '0002'")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match=r"schema version '0002'.*db upgrade"):
        Store.open(db)
    assert main(["db", "upgrade", "--db", str(db)]) == 0
    with Store.open(db, create=False) as store:
        old = store.get_model("trav-a")
        assert (old.path, old.parent, old.config) == ("/models/a", None, {"kind": "trav"})
        store.register_model("trav-b", "trav", "/models/b", {}, parent="trav-a")
        assert store.get_model("trav-b").parent == "trav-a"
        assert [m.name for m in store.list_models()] == ["trav-a", "trav-b"]


def test_register_model_keeps_parent_and_snapshot(tmp_path: Path, robot: RobotConfig) -> None:
    with Store.open(tmp_path / "s.sqlite") as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        snapshot = store.snapshot_labels("for trav-b")
        store.register_model(
            "trav-b", "trav", "/m/b", {}, label_snapshot_id=snapshot, parent="/m/a"
        )
        model = store.get_model("trav-b")
        assert (model.parent, model.label_snapshot_id, model.kind) == ("/m/a", snapshot, "trav")
        with pytest.raises(StoreError, match=r"no model 'trav-c' .*\['trav-b'\]"):
            store.get_model("trav-c")


def test_models_command_lists_lineage_snapshot_and_metrics(
    tmp_path: Path, robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "s.sqlite"
    base = _model_folder(tmp_path, "base", auc=0.55, fp=0.6, is_fit=False)
    tuned = _model_folder(tmp_path, "tuned", auc=0.93, fp=0.04, is_fit=True)
    with Store.open(db) as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.register_model("base", "trav", str(base), {})
        store.register_model("tuned", "trav", str(tuned), {}, parent="base")
        # a folder that is gone: its metrics come from what was registered
        store.register_model(
            "gone", "trav", str(tmp_path / "gone"), {"metrics": {"val_auc": 0.81}}, parent="tuned"
        )
    capsys.readouterr()
    assert main(["models", "--db", str(db)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["name", "kind", "parent", "snapshot"]
    rows = {line.split()[0]: line for line in lines[1:]}
    assert rows["tuned"].split()[:3] == ["tuned", "trav", "base"]
    assert "FP 4.0%" in rows["tuned"] and "AUC 0.930" in rows["tuned"]
    assert "NOT FIT TO DRIVE" in rows["base"] and str(base) in rows["base"]
    assert rows["gone"].split()[2] == "tuned" and "AUC 0.810" in rows["gone"]
    assert main(["models", "--db", str(db), "--json"]) == 0
    listed = {m["name"]: m for m in json.loads(capsys.readouterr().out)}
    assert listed["tuned"]["parent"] == "base" and listed["base"]["parent"] is None
    assert listed["tuned"]["metrics"]["val_fp_rate"] == 0.04
    assert listed["base"]["metrics"]["is_fit_to_drive"] is False
    assert (listed["gone"]["metrics_source"], listed["tuned"]["metrics_source"]) == (
        "store",
        "folder",
    )


def test_models_command_on_a_store_without_models(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "s.sqlite"
    Store.open(db).close()
    assert main(["models", "--db", str(db)]) == 0
    assert "no models" in capsys.readouterr().out


def test_headline_metrics_of_the_shipped_models() -> None:
    root = Path(__file__).resolve().parents[3] / "data" / "models"
    trav = summarise_model_at(root / "trav-sim")
    assert 0 < trav["val_fp_rate"] < 0.1 and trav["val_auc"] > 0.9  # type: ignore[operator]
    assert "FP" in format_metrics(trav) and "NOT FIT" not in format_metrics(trav)
    bc = summarise_model_at(root / "bc-sim")
    assert 0 < bc["val_success_rate"] <= 1  # type: ignore[operator]


def summarise_model_at(folder: Path) -> dict[str, float | bool | None]:
    stats = json.loads((folder / "stats.json").read_text())
    metrics = json.loads((folder / "metrics.json").read_text())
    return headline_metrics(stats, metrics)


def test_summary_without_any_metrics_says_none(tmp_path: Path) -> None:
    from topomap.store.records import ModelInfo

    model = ModelInfo("m", "bc", str(tmp_path / "nowhere"), None, None, {}, 0)
    summary = summarise_model(model)
    assert (summary.metrics, summary.metrics_source) == ({}, "none")
    assert format_metrics(summary.metrics) == "-"


def test_model_named_takes_a_store_name_or_the_folder_predict_trav_scored_with(
    tmp_path: Path, robot: RobotConfig
) -> None:
    moved = _model_folder(tmp_path, "trav-v1", auc=0.9, fp=0.05, is_fit=True)
    other = _model_folder(tmp_path, "elsewhere", auc=0.9, fp=0.05, is_fit=True)
    with Store.open(tmp_path / "s.sqlite") as store:
        store.get_or_create_map("gault", "site-a", ORIGIN, robot)
        store.register_model("trav-v1", "trav", str(moved), {})  # as predict trav names it
        store.register_model("custom", "trav", str(other), {})  # predict trav --name custom
        store.register_model("trav:trav-sim", "trav", "/gone/trav-sim", {})  # the explorer
        models = store.list_models()
    assert model_named(models, "custom") == "custom"
    assert model_named(models, str(other)) == "custom"  # by the registered path
    assert model_named(models, str(moved)) == "trav-v1"
    assert model_named(models, "trav-sim") == "trav:trav-sim"  # a shipped name, as explored
    with pytest.raises(StoreError, match=r"--model nope: no such model.*custom.*predict trav"):
        model_named(models, "nope")
