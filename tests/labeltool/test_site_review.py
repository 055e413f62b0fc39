"""Per-site confusion matrices (paper Fig. 5) on a hand-made store, and `topomap review`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from review_factory import MODEL, judgeable_edges, write_reviewed_site
from site_factory import write_site

from labeltool.cli import review
from labeltool.site_review import site_confusions
from topomap.errors import ConfigError, StoreError
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import ORACLE_ANNOTATOR, Store

T, U = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE


@pytest.fixture
def two_sites(tmp_path: Path) -> Path:
    """site-a: forest-a (review_factory: [[1, 0], [3, 1]]) and forest-b ([[1, 0], [0, 1]]);
    site-b: meadow ([[0, 1], [0, 0]])."""
    db = tmp_path / "sites.sqlite"
    write_reviewed_site(db)
    forest_b = write_site(db, map_name="forest-b")
    meadow = write_site(db, map_name="meadow", site="site-b")
    with Store.open(db) as store:
        f = judgeable_edges(store.load_map(forest_b), 3)
        store.add_predictions(forest_b, MODEL, {f[0]: 0.7, f[1]: 0.3, f[2]: 0.1})
        store.add_labels(forest_b, [LabelRecord(f[0], T, "alice"), LabelRecord(f[1], U, "bob"),
                                    LabelRecord(f[2], T, ORACLE_ANNOTATOR)])  # fmt: skip
        g = judgeable_edges(store.load_map(meadow), 1)
        store.add_predictions(meadow, MODEL, {g[0]: 0.2})
        store.add_labels(meadow, [LabelRecord(g[0], T, "carol")])
    return db


def test_each_site_pools_its_maps_and_leaves_the_oracle_out(two_sites: Path) -> None:
    with Store.open(two_sites) as store:
        sites = site_confusions(store, store.list_maps(), MODEL)
    assert [(s.site, s.maps, s.confusion.counts.tolist()) for s in sites] == [
        ("site-a", ("forest-a", "forest-b"), [[2, 0], [3, 2]]),
        ("site-b", ("meadow",), [[0, 1], [0, 0]]),
    ]
    a, b = (s.confusion for s in sites)
    assert (a.total, a.accuracy, a.fp_rate, a.balanced_accuracy) == (
        7, pytest.approx(4 / 7), pytest.approx(3 / 5), pytest.approx((1 + 2 / 5) / 2)
    )  # fmt: skip
    assert (b.accuracy, b.fp_rate, b.balanced_accuracy) == (0.0, None, None)


def test_review_command_prints_per_site_text(
    two_sites: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    review(str(two_sites), model=MODEL)
    out = capsys.readouterr().out
    assert "model trav-test, threshold 0.50 (rows human, columns model)" in out
    assert (
        "site site-a (maps forest-a, forest-b): 7 edges, accuracy 57.1%, FP rate 60.0%, "
        "balanced accuracy 0.70" in out
    )
    assert "site site-b (maps meadow): 1 edges, accuracy 0.0%, FP rate n/a" in out
    rows = [line.split() for line in out.splitlines() if line.startswith("  human ")]
    assert rows[:2] == [["human", "traversable", "2", "0"], ["human", "untraversable", "3", "2"]]
    assert "alice / bob: 2 common edges, agreement 0.50, kappa" in out  # forest-a's annotators


def test_review_takes_the_checkpoint_folder_predict_trav_scored_with(
    two_sites: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "checkpoints" / MODEL  # predict trav names a model by its folder
    folder.mkdir(parents=True)
    review(str(two_sites), model=str(folder))
    assert "model trav-test, threshold 0.50" in capsys.readouterr().out
    with pytest.raises(StoreError, match=r"--model .*nope: no such model.*trav-test"):
        review(str(two_sites), model=str(tmp_path / "nope"))


def test_review_command_json_and_files(
    two_sites: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    review(str(two_sites), model=MODEL, site="site-b", out=tmp_path / "out", json_output=True)
    data = json.loads(capsys.readouterr().out)
    assert data["model"] == MODEL and data["threshold"] == 0.5
    assert [(s["site"], s["maps"], s["counts"]) for s in data["sites"]] == [
        ("site-b", ["meadow"], [[0, 1], [0, 0]])
    ]
    assert data["sites"][0]["fp_rate"] is None
    assert [m["map"] for m in data["maps"]] == ["meadow"]
    written = json.loads((tmp_path / "out" / "sites.json").read_text())
    assert written["sites"] == data["sites"]
    assert (tmp_path / "out" / "confusion-by-site.png").read_bytes()[:4] == b"\x89PNG"


def test_review_command_names_what_exists(two_sites: Path) -> None:
    with pytest.raises(ConfigError, match=r"no site 'site-z'; sites: \['site-a', 'site-b'\]"):
        review(str(two_sites), site="site-z")
    with pytest.raises(ConfigError, match=r"map 'meadow' is on site 'site-b', not 'site-a'"):
        review(str(two_sites), map="meadow", site="site-a")
