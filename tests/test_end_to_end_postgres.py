"""The README's pipeline on a PostgreSQL store: every command with ``--db postgresql://...``.

A simulated recording is ingested, labelled by a person (through the labeling app's session
code) and by the simulator's oracle, Trav_θ is trained on the oracle's labels and scores the
map, the dataset and the labels are exported, and a short exploration writes a second map.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from labeltool.session import ClientSession, Labeler, MapContext, StoreLeases
from topomap.cli import main
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.resources import data_file
from topomap.store.store import Store

pytestmark = [pytest.mark.slow, pytest.mark.postgres]

SITE = "sim-7-20x20"
T, U = Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run one topomap command; returns what it printed."""
    capsys.readouterr()
    assert main(list(argv)) == 0, argv
    return capsys.readouterr().out


def _label_as_a_person(db: str) -> tuple[int, int]:
    """Label two edges, undo the second and label it again; returns the two edges."""
    with Store.open(db, create=False) as store:
        info = store.get_map(SITE)
        built = store.load_built(info.id)
        assert built is not None
        labeler = Labeler(store, StoreLeases(store))
        session = ClientSession(1, "ann", MapContext(info, built.topo), QueueKind.FRONTIER)
        first = labeler.next_edge(session)
        result = labeler.submit(session, T)
        assert first is not None and result is not None and result[1] is not None
        second = result[1]
        assert labeler.submit(session, T) is not None
        assert labeler.undo(session) == second and session.current_edge == second
        assert labeler.submit(session, U) is not None
        labeler.release(session)
        standing = [(s.edge_index, s.state, s.annotator) for s in store.labels(info.id)]
        assert standing == [(first, T, "ann"), (second, U, "ann")]
        assert len(store.labels(info.id, include_retracted=True)) == 3
    return first, second


def test_the_readme_pipeline_runs_on_a_postgres_store(
    fresh_postgres_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = fresh_postgres_url
    robot = str(data_file("robots", "sim-husky.yaml"))
    recording = tmp_path / "rec"
    _run(capsys, "sim", "record", "--site", "7", "--minutes", "0.3", "--out", str(recording),
         "--no-picture")  # fmt: skip
    _run(capsys, "ingest", str(recording), "--db", db, "--robot", robot)
    stats = json.loads(_run(capsys, "stats", "--db", db, "--json"))[SITE]
    assert stats["site"] == SITE and stats["recordings"] == 1 and stats["nodes"] > 3
    assert stats["labels"] == {}

    first, second = _label_as_a_person(db)

    oracle = json.loads(_run(capsys, "sim", "label", "--db", db, "--map", SITE, "--json"))
    n_oracle = sum(oracle["labels"].values())
    assert oracle["labels"][T.value] > 0 and oracle["labels"][U.value] >= 0

    run = tmp_path / "trav"
    _run(capsys, "train", "trav", "--db", db, "--out", str(run), "--maps", SITE,
         "--annotators", "oracle", "--backbone", "small", "--train.epochs", "1",
         "--train.batch-size", "16")  # fmt: skip
    assert (run / "weights.safetensors").is_file()
    _run(capsys, "predict", "trav", "--db", db, "--model", str(run), "--map", SITE,
         "--name", "trav-pg")  # fmt: skip

    dataset = tmp_path / "dataset"
    _run(capsys, "export", "trav-dataset", "--db", db, "--out", str(dataset), "--maps", SITE,
         "--annotators", "oracle")  # fmt: skip
    assert json.loads((dataset / "info.json").read_text())["label_snapshot_id"] is not None

    report = json.loads(
        _run(capsys, "explore", "--db", db, "--out", str(tmp_path / "explore"), "--sim", "5",
             "--oracle", "--size", "10x10", "--max-minutes", "0.5", "--no-mcap", "--json")
    )  # fmt: skip
    assert report["nodes"] > 0

    labels_csv = tmp_path / "labels.csv"
    _run(capsys, "export", "labels", "--db", db, "--map", SITE, "--out", str(labels_csv))
    with labels_csv.open() as f:
        rows = list(csv.DictReader(f))
    by_ann = {(int(r["edge_index"]), r["state"]) for r in rows if r["annotator"] == "ann"}
    assert by_ann == {(first, T.value), (second, U.value)}

    every = json.loads(_run(capsys, "stats", "--db", db, "--json"))
    assert set(every) == {SITE, "explore-sim-5-10x10-kinematic"}
    final = every[SITE]
    assert final["labels"]["ann"] == {T.value: 1, U.value: 1}
    assert sum(final["labels"]["oracle"].values()) == n_oracle == len(rows) - 2
    assert final["predictions"]["trav-pg"] > 0
    assert every["explore-sim-5-10x10-kinematic"]["nodes"] == report["nodes"]
