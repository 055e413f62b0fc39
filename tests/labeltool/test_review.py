"""labeltool.review: agreement between annotators and the confusion against a model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from labeltool.review import build_review, cohen_kappa, confusion_matrix, save_review
from topomap.model import Traversability
from topomap.store.records import LabelRecord
from topomap.store.store import Store

T, U, X = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN


def test_kappa_matches_hand_computation() -> None:
    a = {0: T, 1: T, 2: U, 3: U, 4: T}
    b = {0: T, 1: U, 2: U, 3: U, 4: T, 9: T}
    n, observed, kappa = cohen_kappa(a, b)
    # p_o = 4/5; p_e = (3*2 + 2*3) / 25 = 12/25; kappa = (0.8 - 0.48) / 0.52
    assert (n, observed) == (5, pytest.approx(0.8))
    assert kappa == pytest.approx(0.32 / 0.52)
    assert cohen_kappa({0: T}, {1: T}) == (0, None, None)


def test_confusion_matrix_rows_human_columns_model(tmp_path: Path) -> None:
    cm = confusion_matrix({0: T, 1: T, 2: U, 3: X}, {0: 0.9, 1: 0.2, 2: 0.1, 3: 0.9})
    assert cm.counts.tolist() == [[1, 1], [0, 1]]
    assert cm.accuracy == pytest.approx(2 / 3)


def test_review_writes_png_and_json(site_db: tuple[Path, int], tmp_path: Path) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        store.add_labels(map_id, [LabelRecord(1, T, "ann"), LabelRecord(1, U, "bob"),
                                  LabelRecord(2, U, "ann"), LabelRecord(2, U, "bob")])  # fmt: skip
        review = build_review("forest-a", store.labels(map_id), "m", {1: 0.9, 2: 0.8})
    paths = save_review(review, tmp_path / "out")
    assert [p.name for p in paths] == ["review.json", "confusion.png"]
    data = json.loads(paths[0].read_text())
    assert data["agreement"][0]["annotators"] == ["ann", "bob"]
    assert data["agreement"][0]["observed"] == 0.5
    assert data["confusion"]["counts"] == [[0, 0], [2, 0]]  # edge 1 ties -> untraversable
    assert paths[1].read_bytes()[:4] == b"\x89PNG"
