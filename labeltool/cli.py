"""``topomap label`` and ``topomap review``: typed command functions (viser imported inside)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from topomap.errors import ConfigError

if TYPE_CHECKING:
    from topomap.store.records import MapInfo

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
        model: Model whose predictions drive the uncertain/disagreement queues and review: its
            name in the store, or the checkpoint folder (or shipped name) ``predict trav
            --model`` scored the maps with.
        lease_s: Seconds an offered edge stays reserved for its annotator.
    """
    from dataclasses import replace

    from labeltool.app import AppConfig, LabelApp
    from topomap.queue import QueueKind
    from topomap.store.lineage import model_named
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
        if model is not None:
            config = replace(config, model=model_named(store.list_models(), model))
        app = LabelApp(store, config)
        print(f"labeling app at {app.url} (Ctrl-C to stop)", flush=True)
        try:
            app.serve_forever()
        except KeyboardInterrupt:
            logger.info("stopping")
        finally:
            app.stop()


def review(
    db: str,
    map: str | None = None,
    out: Path | None = None,
    model: str | None = None,
    threshold: float = 0.5,
    site: str | None = None,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Review labels: per-site confusion matrices model vs human (paper Fig. 5), Cohen's kappa.

    Prints, per site, the model's confusion matrix against the people's majority labels (rows
    human, columns model) with accuracy, FP rate and balanced accuracy, and per map the kappa
    between each pair of annotators. The simulator's oracle labels are not people's and are
    left out.

    Examples:
        topomap review --db runs/forest.sqlite --model trav-v1
        topomap review --db runs/forest.sqlite --site test-site --model trav-v1 --json
        topomap review --db runs/forest.sqlite --map test-a --out runs/review-a --model trav-v1

    Args:
        db: The store (SQLite path or database URL).
        map: Review this map only (default: every map, or those of --site).
        out: Directory to write into: with --map, that map's review.json and confusion.png; with
            a model, sites.json and confusion-by-site.png.
        model: Model whose edge predictions are compared with the human labels: its name in
            the store, or the checkpoint folder ``predict trav --model`` scored the maps with.
        threshold: Probability at or above which the model says traversable.
        site: Review this site's maps only.
        json_output: Print one JSON object (model, per-site matrices, per-map reviews).
    """
    from labeltool.review import build_review, describe_kappas, save_review
    from labeltool.site_review import (
        describe_site_confusions,
        save_site_confusions,
        site_confusions,
    )
    from topomap.store.lineage import model_named
    from topomap.store.store import Store

    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"threshold={threshold} must be in (0, 1)")
    with Store.open(db, create=False) as store:
        if model is not None:
            model = model_named(store.list_models(), model)
        maps = review_scope(store.list_maps(), map, site)
        reviews = [
            build_review(
                info.name,
                store.labels(info.id),
                model,
                store.edge_predictions(info.id, model) if model else None,
                threshold,
            )
            for info in maps
        ]
        sites = site_confusions(store, maps, model, threshold) if model else []
    written = []
    if out is not None:
        if map is not None:
            written += save_review(reviews[0], out)
        if model:
            written += save_site_confusions(sites, model, out)
    if json_output:
        print(
            json.dumps(
                {
                    "model": model,
                    "threshold": threshold,
                    "sites": [s.to_dict() for s in sites],
                    "maps": [r.to_dict() for r in reviews],
                },
                indent=2,
            )
        )
        return
    if model:
        print(describe_site_confusions(sites, model))
    else:
        print("no --model: no confusion matrices (give --model NAME to compare with one)")
    for r in reviews:
        people = f"{len(r.annotators)} {'person' if len(r.annotators) == 1 else 'people'}"
        print(f"map {r.map}: {r.labelled_edges} edges labelled by {people}")
        print(describe_kappas(r))
    for path in written:
        print(f"wrote {path}")


def review_scope(maps: list[MapInfo], map: str | None, site: str | None) -> list[MapInfo]:
    """The maps ``topomap review`` covers: ``map``, else ``site``'s maps, else all.

    Raises:
        ConfigError: no such map or site (the message lists them), or a map not on ``site``.
    """
    if map is not None:
        found = [m for m in maps if m.name == map]
        if not found:
            raise ConfigError(f"no map {map!r}; maps: {sorted(m.name for m in maps)}")
        if site is not None and found[0].site != site:
            raise ConfigError(f"map {map!r} is on site {found[0].site!r}, not {site!r}")
        return found
    if site is not None:
        found = [m for m in maps if m.site == site]
        if not found:
            raise ConfigError(f"no site {site!r}; sites: {sorted({m.site for m in maps})}")
        return found
    return maps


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
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    tyro.cli(label)


if __name__ == "__main__":
    main()
