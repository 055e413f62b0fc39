"""Store subcommands of ``topomap``: export geojson, import folder, db upgrade, models."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Annotated

import tyro

from topomap.geometry.geodesy import GeoOrigin
from topomap.resources import data_file
from topomap.store.records import RecordingWrite

logger = logging.getLogger(__name__)

DEFAULT_ROBOT = data_file("robots", "husky-oakd.yaml")
"""The paper's robot with the reference release's calibration, shipped with topomap."""


def export_geojson(db: str, map: str, out: Path | None = None) -> None:
    """Write a map's nodes and edges (with resolved state) as GeoJSON in WGS84.

    Examples:
        topomap export geojson --db runs/forest.sqlite --map site-a
        topomap export geojson --db runs/forest.sqlite --map site-a --out site-a.geojson

    Args:
        db: The store (SQLite path or database URL).
        map: Name of the map to export.
        out: Output file (default: MAP.geojson in the current folder).
    """
    from topomap.store.geojson import save_geojson
    from topomap.store.store import Store

    target = out or Path(f"{map}.geojson")
    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        topo = store.load_map(info.id)
    save_geojson(target, info, topo)
    logger.info("wrote %d nodes and %d edges to %s", topo.num_nodes, topo.num_edges, target)


def import_folder(
    folder: tyro.conf.Positional[Path],
    db: str,
    robot: Path = DEFAULT_ROBOT,
    site: str = "imported",
    map: str | None = None,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> None:
    """Import a map folder in the reference release's layout (map.json, nodes/, edges/).

    Node positions are taken as ENU metres around ``origin``; the release's edge states and
    visibility are kept, and where each end appears in the other's images is computed with
    the robot config's cameras, scaled to the stored images. Importing the same folder twice
    adds nothing.

    Examples:
        topomap import folder maps/gault-2023-09 --db runs/forest.sqlite
        topomap import folder maps/site_a --db runs/forest.sqlite --map site-a \
            --origin 45.53 -73.15 120

    Args:
        folder: The map folder.
        db: The store (SQLite path or database URL); created if missing.
        robot: Robot config whose cameras took the images.
        site: Site to put the map in.
        map: Map name (default: the folder's name).
        origin: Latitude (deg), longitude (deg) and height (m) of the folder's frame origin.
    """
    from topomap.ingest.reference_folder import read_reference_folder
    from topomap.robot_config import load_robot_config
    from topomap.store.store import Store

    config = load_robot_config(robot)
    name = map or folder.resolve().name
    reference = read_reference_folder(folder, config)
    with Store.open(db) as store:
        if (found := store.find_recording(reference.sha256)) is not None:
            logger.info(
                "%s is already in the store (map id %d); nothing to do", folder, found.map_id
            )
            return
        info = store.get_or_create_map(site, name, GeoOrigin(*origin), config)
        store.add_recording(
            info.id,
            RecordingWrite(
                sha256=reference.sha256,
                path=str(folder.resolve()),
                format="reference-folder",
                summary={
                    "nodes": reference.built.topo.num_nodes,
                    "edges": reference.built.topo.num_edges,
                    "duplicate_edges": reference.duplicate_edges,
                },
                built=reference.built,
                first_new_node=0,
                images=reference.images,
                samples=(),
                cameras=reference.cameras,
            ),
        )
    logger.info(
        "imported %s as map %r: %d nodes, %d edges, %d images",
        folder,
        name,
        reference.built.topo.num_nodes,
        reference.built.topo.num_edges,
        len(reference.images),
    )


def db_upgrade(db: str) -> None:
    """Migrate a store to the schema version this topomap uses.

    Examples:
        topomap db upgrade --db runs/forest.sqlite

    Args:
        db: The store (SQLite path or database URL).
    """
    from topomap.store.store import Store

    Store.open(db, create=False, upgrade=True).close()


def list_models(db: str, json_output: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """List the store's models: kind, parent (lineage), label snapshot, metrics and path.

    A model enters the store when ``topomap train trav`` trains it from the store, when
    ``topomap predict trav`` writes its predictions, or when the explorer scores with it. Its
    metrics (validation FP rate, balanced accuracy, accuracy, AUC, threshold; "NOT FIT TO
    DRIVE" when training judged so) come from its folder's stats.json and metrics.json where
    the folder is reachable, else from what was registered.

    Examples:
        topomap models --db runs/forest.sqlite
        topomap models --db runs/forest.sqlite --json

    Args:
        db: The store (SQLite path or database URL).
        json_output: Print one JSON list of models instead of a table.
    """
    from topomap.store.lineage import format_table, summarise_model
    from topomap.store.store import Store

    with Store.open(db, create=False) as store:
        summaries = [summarise_model(m) for m in store.list_models()]
    if json_output:
        print(json.dumps([s.to_dict() for s in summaries], indent=2))  # noqa: T201
        return
    if not summaries:
        print(f"{store.target}: no models")  # noqa: T201
        return
    for line in format_table(summaries):
        print(line)  # noqa: T201
