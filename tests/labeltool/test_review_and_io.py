from __future__ import annotations

import json
from pathlib import Path

import pytest

from labeltool.auth import TokenGate, check_token_policy
from labeltool.labels_io import LabelFileError, load_labels, save_labels
from labeltool.review import build_review, cohen_kappa, confusion_matrix, save_review
from labeltool.session import ClientSession, Labeler, LeaseBook, MapContext
from topomap.errors import ConfigError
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


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_labels_round_trip_through_file(
    site_db: tuple[Path, int], tmp_path: Path, suffix: str
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        topo = store.load_map(map_id)
        store.add_labels(
            map_id, [LabelRecord(5, T, "ann", "clear, path"), LabelRecord(7, X, "bob")]
        )
        path = tmp_path / f"labels{suffix}"
        assert save_labels(path, topo, store.labels(map_id)) == 2
        records = load_labels(path, topo)
    assert records == [LabelRecord(5, T, "ann", "clear, path"), LabelRecord(7, X, "bob")]


def test_label_import_rejects_wrong_end_nodes(site_db: tuple[Path, int], tmp_path: Path) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        topo = store.load_map(map_id)
    a, b = (int(x) for x in topo.edges[5])
    path = tmp_path / "bad.csv"
    path.write_text(f"edge_index,a,b,state,annotator\n5,{a},{b + 1},traversable,ann\n")
    with pytest.raises(LabelFileError, match=rf"bad.csv: row 2: edge 5 joins nodes \({a}, {b}\)"):
        load_labels(path, topo)
    path.write_text(f"edge_index,a,b,state,annotator\n5,{a},{b},maybe,ann\n")
    with pytest.raises(LabelFileError, match="row 2: state: 'maybe' is not a Traversability"):
        load_labels(path, topo)


def test_token_required_off_loopback() -> None:
    check_token_policy("127.0.0.1", None)
    with pytest.raises(ConfigError, match=r"--host '0.0.0.0' is reachable .* --token is required"):
        check_token_policy("0.0.0.0", None)
    gate = TokenGate("s3cret-token")
    assert gate.accepts("s3cret-token") and not gate.accepts("s3cret-tokeN")


def test_lease_goes_to_one_holder_until_expiry() -> None:
    now = [0.0]
    book = LeaseBook(clock=lambda: now[0])
    assert book.acquire(1, [4, 5], "a", 10.0) == 4
    assert book.acquire(1, [4, 5], "b", 10.0) == 5
    assert book.acquire(1, [4, 5], "c", 10.0) is None
    now[0] = 11.0
    assert book.acquire(1, [4, 5], "c", 10.0) == 4


def test_labeler_submit_commits_and_undo_reopens(site_db: tuple[Path, int]) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        built = store.load_built(map_id)
        assert built is not None
        session = ClientSession(1, "ann", MapContext(store.get_map("forest-a"), built.topo))
        labeler = Labeler(store, LeaseBook(labelled=store.labelled_among))
        first = labeler.next_edge(session)
        result = labeler.submit(session, U, "rock")
        assert result is not None and result[1] != first
        assert [(s.edge_index, s.state, s.comment) for s in store.labels(map_id)] == [
            (first, U, "rock")
        ]
        assert labeler.undo(session) == first
        assert store.labels(map_id) == []
        assert labeler.status(session).by_annotator == 0
