"""``topomap label`` and ``topomap review``: typed command functions (viser imported inside)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

QueueName = Literal["frontier", "uncertain", "disagreement", "all", "frontier-paths"]


def label(
    db: str,
    map: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    annotator: str = "annotator",
    queue: QueueName = "frontier",
    token: str | None = None,
    model: str | None = None,
    lease_s: float = 300.0,
) -> None:
    """Open the edge-labeling web app on a store.

    Examples:
        topomap label --db runs/forest.sqlite --annotator alice
        topomap label --db runs/forest.sqlite --map site-a --queue uncertain --model trav-v1
        topomap label --db postgresql://lab@db/topomap --host 0.0.0.0 --token "$TOKEN"

    Args:
        db: The store (SQLite path or database URL).
        map: Map to open first (default: the first by name); each browser can switch.
        host: Address to bind. Anything but loopback requires --token.
        port: Port to serve on.
        annotator: Name stored with each label (each browser can change it).
        queue: Which edges come first: frontier, uncertain, disagreement, all or
            frontier-paths (the model's edges on the robot's paths to the frontiers).
        token: Access token every browser must enter before it sees any data.
        model: Model whose predictions drive the uncertain/disagreement queues and review.
        lease_s: Seconds an offered edge stays reserved for its annotator.
    """
    from labeltool.app import AppConfig, LabelApp
    from topomap.queue import QueueKind
    from topomap.store.store import Store

    config = AppConfig(
        host=host,
        port=port,
        map=map,
        annotator=annotator,
        queue=QueueKind.parse(queue),
        token=token,
        model=model,
        lease_s=lease_s,
    )
    with Store.open(db, create=False) as store:
        app = LabelApp(store, config)
        print(f"labeling app at {app.url} (Ctrl-C to stop)", flush=True)
        try:
            app.serve_forever()
        except KeyboardInterrupt:
            logger.info("stopping")
        finally:
            app.stop()


def review(db: str, map: str, out: Path, model: str | None = None, threshold: float = 0.5) -> None:
    """Write a map's label review: confusion matrix model vs human (PNG + JSON), Cohen's kappa.

    Examples:
        topomap review --db runs/forest.sqlite --map test-a --out runs/review-a --model trav-v1

    Args:
        db: The store (SQLite path or database URL).
        map: The map to review.
        out: Directory for review.json and confusion.png.
        model: Model whose edge predictions are compared with the human labels.
        threshold: Probability at or above which the model says traversable.
    """
    from labeltool.review import build_review, save_review
    from labeltool.session import read_predictions
    from topomap.store.store import Store

    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"threshold={threshold} must be in (0, 1)")
    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        probabilities = read_predictions(store, info.id, model) if model else None
        result = build_review(info.name, store.labels(info.id), model, probabilities, threshold)
    for path in save_review(result, out):
        print(f"wrote {path}")


def export_labels(db: str, map: str, out: Path) -> None:
    """Write a map's labels (every standing label, with annotator and time) as CSV or Parquet.

    Examples:
        topomap export labels --db runs/forest.sqlite --map site-a --out labels.parquet

    Args:
        db: The store (SQLite path or database URL).
        map: The map.
        out: A .csv or .parquet file.
    """
    from labeltool.labels_io import save_labels
    from topomap.store.store import Store

    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        built = store.load_built(info.id)
        if built is None:
            print(f"map {map!r} has no nodes")
            return
        count = save_labels(out, built.topo, store.labels(info.id))
    print(f"wrote {count} labels to {out}")


def import_labels(db: str, map: str, path: Path) -> None:
    """Add labels from a CSV or Parquet file written by `topomap export labels` (or by hand).

    Examples:
        topomap import labels --db runs/forest.sqlite --map site-a --path labels.csv

    Args:
        db: The store (SQLite path or database URL).
        map: The map.
        path: A .csv or .parquet file with edge_index, a, b, state, annotator[, comment].
    """
    from labeltool.labels_io import load_labels
    from topomap.store.store import Store

    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        built = store.load_built(info.id)
        if built is None:
            print(f"map {map!r} has no nodes")
            return
        records = load_labels(path, built.topo)
        store.add_labels(info.id, records)
    print(f"imported {len(records)} labels into map {map!r}")


def main() -> None:
    """``python -m labeltool.cli ...``: the label command alone (as the tests run it)."""
    import tyro

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    tyro.cli(label)


if __name__ == "__main__":
    main()
