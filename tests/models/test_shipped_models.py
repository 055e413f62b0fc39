"""The models in data/models: they load, reproduce their check values, and fit the size budget."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from models.model_check import bc_check, read_check
from models.shipped import (
    SHIPPED_BC,
    SHIPPED_MODELS,
    SHIPPED_TRAV,
    feature_cache_root,
    resolve_model,
)
from topomap.cli import main
from topomap.errors import ConfigError
from topomap.store import Store

TOLERANCE = 0.02
"""Probabilities and actions may move this much between CPUs (bf16 autocast)."""
SIZE_BUDGET_BYTES = 25 * 2**20


@pytest.fixture(scope="module")
def demo_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo's store: the sample map ingested and scored by the shipped Trav_θ."""
    db = tmp_path_factory.mktemp("demo") / "demo.sqlite"
    assert main(["demo", "--db", str(db), "--no-label"]) == 0
    return db


@pytest.mark.slow
def test_demo_store_holds_the_shipped_trav_predictions_and_they_match_the_check(
    demo_store: Path,
) -> None:
    check = read_check(SHIPPED_TRAV)
    expected = {int(e): p for e, p in dict(check["edge_probabilities"]).items()}  # type: ignore[call-overload]
    with Store.open(demo_store, create=False) as store:
        info = store.get_map("sample")
        predicted = store.edge_predictions(info.id, "trav-sim")
        image_level = store.image_predictions(info.id, "trav-sim")
    assert len(expected) > 50 and predicted.keys() == expected.keys()
    assert image_level
    worst = max(abs(predicted[e] - p) for e, p in expected.items())
    assert worst <= TOLERANCE, f"edge probabilities moved by up to {worst:.4f}"


@pytest.mark.slow
def test_shipped_bc_reproduces_its_check_actions(demo_store: Path) -> None:
    expected = read_check(SHIPPED_BC)["actions"]
    with Store.open(demo_store, create=False) as store:
        got = bc_check(store, "sample", SHIPPED_BC)["actions"]
    assert isinstance(expected, list) and isinstance(got, list) and len(got) == len(expected)
    for (v, w), (v0, w0) in zip(got, expected, strict=True):
        assert abs(v - v0) <= TOLERANCE and abs(w - w0) <= TOLERANCE, (got, expected)


@pytest.mark.parametrize("folder", [SHIPPED_TRAV, SHIPPED_BC], ids=lambda p: p.name)
def test_each_shipped_model_has_its_card_metrics_and_check(folder: Path) -> None:
    for name in ("config.json", "stats.json", "weights.safetensors", "metrics.json"):
        assert (folder / name).is_file(), f"{folder} lacks {name}"
    card = (folder / "MODEL.md").read_text()
    for heading in ("## Training", "## Metrics", "## Intended use", "## Known failure modes"):
        assert heading in card
    assert "not** a model of real forest images" in card
    assert json.loads((folder / "metrics.json").read_text())


def test_the_shipped_models_stay_under_the_size_budget() -> None:
    total = sum(p.stat().st_size for p in SHIPPED_MODELS.rglob("*") if p.is_file())
    assert total <= SIZE_BUDGET_BYTES, f"data/models holds {total / 2**20:.1f} MiB"


def test_model_names_resolve_to_folders_or_say_what_ships(tmp_path: Path) -> None:
    assert resolve_model("shipped", "trav") == SHIPPED_TRAV
    assert resolve_model("shipped", "bc") == SHIPPED_BC
    assert resolve_model("bc-sim", "bc") == SHIPPED_BC
    assert resolve_model(str(tmp_path), "trav") == tmp_path
    with pytest.raises(ConfigError, match=r"--trav nothing-here: .*shipped: bc-sim, trav-sim"):
        resolve_model("nothing-here", "trav")


def test_a_shipped_model_caches_its_features_in_the_users_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert (
        feature_cache_root(SHIPPED_TRAV) == tmp_path / "xdg" / "topomap" / "features" / "trav-sim"
    )
    own = tmp_path / "runs" / "trav1"
    assert feature_cache_root(own) == own / "cache"  # a model of one's own keeps its cache


@pytest.mark.slow
def test_predict_trav_with_the_shipped_model_writes_nothing_into_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    before = sorted(p.relative_to(SHIPPED_TRAV) for p in SHIPPED_TRAV.rglob("*"))
    db = tmp_path / "demo.sqlite"
    assert main(["demo", "--db", str(db), "--no-label"]) == 0  # scores with the shipped Trav_θ
    assert main(["predict", "trav", "--db", str(db), "--model", str(SHIPPED_TRAV)]) == 0
    assert sorted(p.relative_to(SHIPPED_TRAV) for p in SHIPPED_TRAV.rglob("*")) == before
    assert any((tmp_path / "xdg" / "topomap" / "features" / "trav-sim").rglob("*"))
