"""The simulated annotator: the first N edges of a labeling queue, labelled with the ground truth.

``topomap sim label --queue`` stands in for a person at the labeling app. It ranks a map's edges
as the app does (:func:`topomap.label_queue.queue_edges`), takes the first ``limit`` of them and
labels each with the oracle's verdict (:func:`robot.sim.oracle.label_edges`), under an annotator
name of its own (default :data:`SIM_ANNOTATOR`), so the labels count as people's do: they take
edges out of the queues, vote in the store's resolution and train Trav_θ with the humans'.
Like a person in the app it labels edges only, no image-level labels.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot.sim.oracle import OracleConfig, OracleLabel, label_edges
from robot.sim.render import CameraRig
from robot.sim.site import generate_site, parse_site_name
from robot.sim.truth import compute_truth
from robot.sim.world import build_world
from topomap.errors import ConfigError, StoreError
from topomap.label_queue import queue_edges
from topomap.model import TopoMap, Traversability
from topomap.queue import QueueKind
from topomap.store import ORACLE_ANNOTATOR, LabelRecord, MapInfo, Store
from topomap.store.lineage import model_named

logger = logging.getLogger(__name__)

SIM_ANNOTATOR = "sim-annotator"
"""The simulated annotator's default name (its labels count as a person's)."""


@dataclass(frozen=True, slots=True)
class OracleRun:
    """The oracle's verdicts on some edges of a map."""

    site: str
    """The simulated site's name, e.g. sim-7-20x20."""
    labels: list[OracleLabel]
    """One per edge the oracle could judge, by edge index."""


@dataclass(frozen=True, slots=True)
class QueueLabels:
    """What the simulated annotator labelled."""

    site: str
    queue_length: int
    """Edges the queue offered before labelling."""
    labels: list[LabelRecord]
    """The labels stored, in queue order."""


def judge_edges(
    store: Store,
    info: MapInfo,
    *,
    site: str | None = None,
    config: OracleConfig | None = None,
    has_occlusion: bool = True,
    edges: Sequence[int] | None = None,
) -> OracleRun:
    """The oracle's verdicts on a stored map's edges (every non-driven one, or ``edges``).

    Args:
        store: The store.
        info: The map.
        site: Simulated site of the map (default: the map's own site name).
        config: View range and tolerances.
        has_occlusion: Render depth so that ground hidden behind solid things is out of view.
        edges: Only these edge indices; None for all.

    Raises:
        StoreError: the map has no nodes, or no cameras.
        ConfigError: the site name is not a simulated site's.
    """
    seed, site_config = parse_site_name(site or info.site)
    sim_site = generate_site(seed, site_config)
    built = store.load_built(info.id)
    if built is None:
        raise StoreError(f"{store.target}: map {info.name!r} has no nodes to label")
    if not info.cameras:
        raise StoreError(
            f"{store.target}: map {info.name!r} has no cameras (a pose-only map has no images)"
        )
    if edges is not None and len(edges) == 0:
        return OracleRun(sim_site.name, [])
    config = config or OracleConfig()
    truth = compute_truth(sim_site)
    if has_occlusion:
        first = info.cameras[0]
        rig = CameraRig(build_world(sim_site, info.robot), first.width, first.height)
        with rig:
            labels = label_edges(
                sim_site, truth, built, info.cameras, info.origin, config, rig.depth_at, edges
            )
    else:
        labels = label_edges(sim_site, truth, built, info.cameras, info.origin, config, edges=edges)
    return OracleRun(sim_site.name, labels)


def offered_edges(
    store: Store,
    map_id: int,
    topo: TopoMap,
    queue: QueueKind,
    model: str | None,
    shuffle_seed: int | None = None,
) -> list[int]:
    """The edges a map's queue offers, in the app's order.

    With ``shuffle_seed``, the same edges permuted with that seed: the random-choice baseline,
    a uniform draw from what the queue offers.
    """
    ranked = [int(e) for e in queue_edges(store, map_id, topo, queue, model)]
    if shuffle_seed is None:
        return ranked
    order = np.random.default_rng(shuffle_seed).permutation(len(ranked))
    return [ranked[i] for i in order]


def label_queue(
    store: Store,
    info: MapInfo,
    queue: QueueKind,
    *,
    model: str | None = None,
    limit: int | None = None,
    annotator: str = SIM_ANNOTATOR,
    site: str | None = None,
    config: OracleConfig | None = None,
    has_occlusion: bool = True,
    shuffle_seed: int | None = None,
) -> QueueLabels:
    """Label the first ``limit`` edges of a map's queue with the ground truth, as ``annotator``.

    An edge that no image of either end sees the other end in (the oracle has no verdict) is
    labelled "can't tell" (UNKNOWN), as a person would, so it leaves the queue too.

    Args:
        store: The store.
        info: The map.
        queue: Which queue, ranked as the labeling app ranks it.
        model: Model in the store whose predictions rank the queue (see
            :func:`topomap.label_queue.queue_edges`).
        limit: How many edges to label from the top of the queue; None for all of it.
        annotator: Name stored with each label; anything but ``oracle``.
        site: Simulated site of the map (default: the map's own site name).
        config: The oracle's view range and tolerances.
        has_occlusion: Ground hidden behind solid things is out of view.
        shuffle_seed: Draw the ``limit`` edges uniformly at random from the queue (a
            permutation with this seed) instead of taking its first ones: the random-choice
            baseline. Their labels are stored in the drawn order.

    Raises:
        ConfigError: a negative limit, the oracle's name, or a queue that needs a model
            without one.
        StoreError: the map has no nodes or cameras, or no model of that name.
    """
    if limit is not None and limit < 0:
        raise ConfigError(f"--limit {limit} must be >= 0")
    if not annotator.strip() or annotator == ORACLE_ANNOTATOR:
        raise ConfigError(
            f"--annotator {annotator!r}: the simulated annotator's labels count as a person's, "
            f"so it needs a name other than {ORACLE_ANNOTATOR!r} (e.g. {SIM_ANNOTATOR!r})"
        )
    if model is None and queue in (QueueKind.UNCERTAIN, QueueKind.FRONTIER_PATHS):
        raise ConfigError(f"--queue {queue.value} ranks by a model's predictions: give --model")
    built = store.load_built(info.id)
    if built is None:
        raise StoreError(f"{store.target}: map {info.name!r} has no nodes to label")
    offered = offered_edges(store, info.id, built.topo, queue, model, shuffle_seed)
    chosen = offered if limit is None else offered[:limit]
    run = judge_edges(
        store, info, site=site, config=config, has_occlusion=has_occlusion, edges=chosen
    )
    verdicts = {lab.edge_index: lab for lab in run.labels}
    records = []
    for rank, edge in enumerate(chosen, start=1):
        verdict = verdicts.get(edge)
        how = f"simulated annotator, {queue.value} queue #{rank}"
        if shuffle_seed is not None:
            how += f" (random draw, seed {shuffle_seed})"
        if verdict is None:
            records.append(
                LabelRecord(edge, Traversability.UNKNOWN, annotator, f"{how}: no image sees it")
            )
        else:
            records.append(
                LabelRecord(edge, verdict.state, annotator, f"{how}, {verdict.images} images")
            )
    store.add_labels(info.id, records)
    logger.info(
        "%s labelled %d of %d edges of the %s queue of map %r",
        annotator, len(records), len(offered), queue.value, info.name,
    )  # fmt: skip
    return QueueLabels(run.site, len(offered), records)


def queue_model(db: str, store: Store, info: MapInfo, spec: str) -> str:
    """The store's name of the model ``--model`` names, with its predictions on the map.

    ``spec`` is a model in the store with predictions on the map, or what ``predict trav
    --model`` takes: a checkpoint folder or a shipped model's name, found in the store as
    :func:`topomap.store.lineage.model_named` finds it (as ``label --model`` does). When the
    store has no predictions of that name on the map, the map is scored first
    (``predict trav --db DB --model FOLDER --map MAP``).

    Raises:
        ConfigError: ``spec`` is no model in the store with predictions on the map, and no
            checkpoint folder or shipped model either.
    """
    # torch loads only when a map must be scored.
    from models.shipped import resolve_model, shipped_names
    from models.trav.inference_cli import predict_trav

    try:  # a store name, or the folder or shipped name predict trav (or the explorer) used
        named: str | None = model_named(store.list_models(), spec)
    except StoreError:
        named, why = None, has_predictions(store, info, spec)[1]  # names the store's models
    if named is not None:
        has_them, why = has_predictions(store, info, named)
        if has_them:
            return named
    try:
        folder = resolve_model(spec, "trav")
    except ConfigError as err:
        raise ConfigError(
            f"--model {spec}: {why}, and it is no checkpoint folder or shipped model (shipped: "
            f"{', '.join(shipped_names()) or 'none'}); score the map first with: topomap "
            f"predict trav --db {db} --model FOLDER --map {info.name}"
        ) from err
    name = folder.resolve().name
    logger.warning(
        "no predictions of model %r on map %r in the store: scoring them first "
        "(topomap predict trav --db %s --model %s --map %s)",
        name, info.name, db, folder, info.name,
    )  # fmt: skip
    with contextlib.redirect_stdout(sys.stderr):  # stdout stays sim label's own (--json)
        predict_trav(db, folder, map=info.name)
    return name


def has_predictions(store: Store, info: MapInfo, model: str) -> tuple[bool, str]:
    """Whether the store holds ``model``'s edge predictions on the map; if not, why not."""
    try:
        if store.edge_predictions(info.id, model):
            return True, ""
    except StoreError as err:  # no model of that name in the store (the message lists them)
        return False, str(err)
    return False, f"model {model!r} has no predictions on map {info.name!r}"


__all__ = [
    "SIM_ANNOTATOR",
    "OracleRun",
    "QueueLabels",
    "has_predictions",
    "judge_edges",
    "label_queue",
    "queue_model",
]
