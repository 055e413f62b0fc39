"""Commands that run a trained Trav_θ: ``predict trav``, ``eval trav``, ``export trav``.

The ``topomap`` console script registers them; torch loads inside each command, so
``topomap --help`` stays fast.
"""

from __future__ import annotations

import json as jsonlib
import logging
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from models.shipped import feature_cache_root

if TYPE_CHECKING:
    from topomap.store import Store

logger = logging.getLogger(__name__)


def split_names(text: str) -> list[str]:
    """The names of a comma-separated option (``--maps a,b``), blanks dropped."""
    return [part.strip() for part in text.split(",") if part.strip()]


def annotator_names(text: str) -> list[str] | None:
    """``--annotators``: the names given, or None for every human."""
    return split_names(text) or None


def predict_trav(
    db: str,
    model: Path,
    *,
    map: str = "",
    name: str = "",
    weights: Path | None = None,
    cache: Path | None = None,
) -> None:
    """Write Trav_θ's image- and edge-level predictions into the store.

    They feed the labeling app's uncertainty and disagreement queues and ``load_map(model=)``.
    Example: ``topomap predict trav --db runs/forest.sqlite --model runs/trav1 --map site4``.

    Args:
        db: Store path or database URL.
        model: Checkpoint folder.
        map: Maps to score, comma-separated (default every map).
        name: Model name in the store (default the checkpoint folder's name).
        weights: DINOv2 weights, if not at the path recorded in the checkpoint.
        cache: Feature cache folder (default MODEL/cache; for a shipped model the user's
            cache, ~/.cache/topomap/features/NAME).
    """
    from models.trav.checkpoint import read_checkpoint_config
    from models.trav.predict import TravPredictor
    from models.trav.scoring import predict_map, write_predictions
    from topomap.store import Store
    from topomap.store.lineage import folder_metrics

    predictor = TravPredictor.from_checkpoint(
        model, backbone_weights=weights, cache_root=cache or feature_cache_root(model)
    )
    config = read_checkpoint_config(model)
    data = config.get("data")
    model_name = name or model.resolve().name
    with Store.open(db, create=False) as store:
        snapshot = _local_snapshot(store, data if isinstance(data, dict) else {})
        names = split_names(map) or [m.name for m in store.list_maps()]
        for map_name in names:
            prediction = predict_map(store, map_name, predictor)
            write_predictions(
                store,
                map_name,
                model_name,
                prediction,
                checkpoint=str(model.resolve()),
                config=config | {"metrics": folder_metrics(model) or {}},
                label_snapshot_id=snapshot,
                parent=parent_of(config),
            )
            n_trav = sum(p >= 0.5 for p in prediction.edge_probabilities.values())
            print(  # noqa: T201
                f"{map_name}: {len(prediction.edge_probabilities)} edges scored "
                f"({n_trav} traversable), {len(prediction.image_probabilities)} images-goals"
            )


def parent_of(config: dict[str, object]) -> str | None:
    """The parent model a checkpoint's config.json records (``lineage.parent.name``), if any."""
    lineage = config.get("lineage")
    parent = lineage.get("parent") if isinstance(lineage, dict) else None
    name = parent.get("name") if isinstance(parent, dict) else None
    return str(name) if name else None


def _local_snapshot(store: Store, provenance: dict[str, object]) -> int | None:
    """The checkpoint's label snapshot when it was trained from this store, else None.

    A model trained elsewhere (a shipped one) records a snapshot id of its own store, which
    means nothing here: this store holds its training maps only if it is that store.
    """
    snapshot = provenance.get("label_snapshot_id")
    maps = provenance.get("maps")
    if not isinstance(snapshot, int) or not isinstance(maps, dict) or not maps:
        return None
    here = {info.name: info.site for info in store.list_maps()}
    trained_here = all(
        isinstance(m, dict) and here.get(name) == m.get("site") for name, m in maps.items()
    )
    if not trained_here:
        logger.info(
            "the model was trained from another store: its label snapshot %d is not recorded",
            snapshot,
        )
        return None
    return snapshot


def eval_trav(
    db: str,
    model: Path,
    *,
    maps: str,
    annotators: str = "",
    out: Path | None = None,
    weights: Path | None = None,
    threshold: float | None = None,
    json: bool = False,
) -> None:
    """Evaluate Trav_θ on labelled maps: FP rate, balanced accuracy, accuracy, F1, confusion.

    FP rate (untraversable edges called traversable) and balanced accuracy lead: most edges are
    traversable, so accuracy alone reads 94 % for a model that calls every edge traversable.
    Confusion matrices go to PNG and JSON. Edge-level metrics follow Definition 2 (image-level
    ones are in the JSON too). Example:
    ``topomap eval trav --db runs/sim.sqlite --model runs/trav1 --maps site4 --annotators
    oracle --json``.

    Args:
        db: Store path or database URL.
        model: Checkpoint folder.
        maps: Maps to evaluate, comma-separated.
        annotators: Whose labels are the truth (default every human; 'oracle' in simulation).
        out: Folder for <map>.png and <map>.json (default MODEL/eval).
        weights: DINOv2 weights, if not at the path recorded in the checkpoint.
        threshold: Probability at and above which an edge counts as traversable (default: the
            checkpoint's, chosen on its validation maps for an FP rate <= 5 %, else 0.5).
        json: Print one JSON object per map (fp_rate, balanced_accuracy, accuracy, f1,
            confusion).
    """
    from models.datasets.label_choice import require_labels
    from models.datasets.trav import Split, export_trav_dataset, load_trav_index
    from models.trav.evaluate import save_evaluation
    from models.trav.predict import TravPredictor, evaluate_index
    from topomap.store import Store

    with Store.open(db, create=False) as store:  # before the model loads: fail fast
        require_labels(store, split_names(maps), annotator_names(annotators))
    predictor = TravPredictor.from_checkpoint(
        model, backbone_weights=weights, cache_root=feature_cache_root(model)
    )
    folder = out or model / "eval"
    if threshold is None:
        from models.trav.checkpoint import STATS_FILE

        stats_path = model / STATS_FILE
        stats = jsonlib.loads(stats_path.read_text()) if stats_path.is_file() else {}
        threshold = float(stats.get("threshold", 0.5))
        logger.info("threshold %.3f (from %s)", threshold, stats_path)
    with tempfile.TemporaryDirectory() as tmp, Store.open(db, create=False) as store:
        names = split_names(maps)
        export_trav_dataset(
            store,
            {n: Split.TEST for n in names},
            Path(tmp) / "eval",
            annotators=annotator_names(annotators),
        )
        index = load_trav_index(Path(tmp) / "eval")
        for name in names:
            evaluation = evaluate_index(predictor, index.select(maps=[name]), name, threshold)
            _, png_path = save_evaluation(evaluation, folder)
            if json:
                print(jsonlib.dumps(evaluation.to_dict()))  # noqa: T201
            else:
                e = evaluation.edge
                print(  # noqa: T201
                    f"{name}: {e.n} edges, FP rate {e.fp_rate:.1%}, balanced accuracy "
                    f"{e.balanced_accuracy:.3f}, accuracy {e.accuracy:.1%}, F1 {e.f1:.3f} "
                    f"-> {png_path}"
                )


def export_trav(
    model: Path,
    *,
    format: Literal["onnx", "torchscript"] = "onnx",
    out: Path | None = None,
    weights: Path | None = None,
) -> None:
    """Export Trav_θ for the robot (ONNX for TensorRT, or TorchScript), checked against torch.

    Example: ``topomap export trav --model runs/trav1 --format onnx``.

    Args:
        model: Checkpoint folder.
        format: ``onnx`` or ``torchscript``.
        out: Output file (default MODEL/trav.onnx or MODEL/trav.pt).
        weights: DINOv2 weights, if not at the path recorded in the checkpoint.
    """
    from models.trav.export import ExportFormat
    from models.trav.export import export_trav as export

    fmt = ExportFormat(format)
    target = out or model / ("trav.onnx" if fmt is ExportFormat.ONNX else "trav.pt")
    export(model, target, fmt, backbone_weights=weights)
    print(f"wrote {target} (matches torch to 1e-4)")  # noqa: T201
