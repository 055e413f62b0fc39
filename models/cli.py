"""Commands for Trav_θ: train, predict, evaluate, export the dataset and the model.

The ``topomap`` console script registers them (``topomap train trav``, ...). Only config enums
are imported here; torch loads inside each command, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import json as jsonlib
import logging
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from models.trav.config import BackboneKind, GoalEncoding, Precision
from topomap.errors import ConfigError

if TYPE_CHECKING:
    from topomap.store import Store

BackboneName = Literal["dinov2-s14", "small"]
GoalEncodingName = Literal["patch-depth", "camera-xyz"]

logger = logging.getLogger(__name__)


def _names(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _annotators(text: str) -> list[str] | None:
    return _names(text) or None


def _trav_config(
    backbone: BackboneKind,
    goal_encoding: GoalEncoding,
    freeze_backbone: bool | None = None,
    *,
    weights: Path | None = None,
    goal_pooling: bool = True,
    flat_features: bool = False,
    target_kind: bool = True,
    pool_radius: int = 1,
) -> object:
    from models.trav.config import TravConfig

    pooling = goal_pooling and goal_encoding is GoalEncoding.PATCH_DEPTH
    if goal_pooling and not pooling:
        logger.info("goal pooling needs the patch-depth goal; training without it")
    flat = flat_features or not pooling
    is_small = backbone is BackboneKind.SMALL
    config = TravConfig(
        backbone=backbone,
        goal_encoding=goal_encoding,
        # small trains end to end unless told, DINOv2 stays frozen unless told
        freeze_backbone=(not is_small) if freeze_backbone is None else freeze_backbone,
        has_goal_pooling=pooling,
        has_flat_features=flat,
        has_target_kind=target_kind,
        pool_radius=pool_radius,
    )
    if not is_small:
        return config
    from models.backbones.tiny import TRAV_SMALL_WEIGHTS, read_small_layout

    return config.with_small_layout(read_small_layout(weights or TRAV_SMALL_WEIGHTS))


def train_trav_dataset(
    dataset: Path,
    out: Path,
    *,
    backbone: BackboneName = "dinov2-s14",
    weights: Path | None = None,
    goal_encoding: GoalEncodingName = "patch-depth",
    epochs: int = 20,
    batch_size: int = 64,
    learning_rate: float = 1e-3,
    seed: int = 0,
    precision: Literal["bf16", "fp32"] = "bf16",
    cache: Path | None = None,
    resume: bool = True,
    freeze_backbone: bool | None = None,
    goal_pooling: bool = True,
    flat_features: bool = False,
    target_kind: bool = True,
    pool_radius: int = 1,
) -> None:
    """Train Trav_θ on an exported dataset folder (no store needed).

    Runs unchanged under torchrun for several processes or GPUs, e.g.
    ``torchrun --nproc-per-node 4 --no-python topomap train trav-dataset --dataset data/trav
    --out runs/t1 --backbone small``.

    Args:
        dataset: Folder from ``topomap export trav-dataset``.
        out: Checkpoint folder (resumed when it holds train_state.pt).
        backbone: ``dinov2-s14`` (needs --weights) or ``small``.
        weights: DINOv2 ViT-S/14 weights: dinov2_vits14_pretrain.pth or a HF folder; for
            ``small``, a file from ``topomap train backbone`` (default: the shipped
            data/backbones/small-sim-deep.safetensors, pre-trained on simulator renderings).
        goal_encoding: ``patch-depth`` (reference release) or ``camera-xyz`` (paper).
        epochs: Passes over the training split.
        batch_size: Samples per step and process.
        learning_rate: AdamW learning rate.
        seed: Seed of every random choice.
        precision: Backbone arithmetic for the token cache.
        cache: Token cache folder (default DATASET/features).
        resume: Continue an interrupted run in OUT.
        freeze_backbone: Keep the backbone fixed and train the head on cached tokens (default:
            frozen for dinov2-s14, trained end to end for small).
        goal_pooling: Also feed the MLP the features at the goal's patches and along its route
            (patch-depth only; best on the simulated validation sites).
        flat_features: Also feed it the flattened 2560 per-patch features (the paper's; always
            on without goal pooling).
        target_kind: Also tell it whether the target is a frontier node (the robot has not
            been there) or a visited one (best on the simulated validation sites).
        pool_radius: Goal pooling reads the (2 r + 1) x (2 r + 1) patches around the goal's.
    """
    from tqdm import tqdm

    from models.datasets.trav import Split, load_trav_index
    from models.trav.config import TrainConfig, TravConfig
    from models.trav.train import EpochReport, distributed_context
    from models.trav.train import train_trav as run_training

    rank, world, _ = distributed_context()
    trav = _trav_config(
        BackboneKind(backbone),
        GoalEncoding(goal_encoding),
        freeze_backbone,
        weights=weights,
        goal_pooling=goal_pooling,
        flat_features=flat_features,
        target_kind=target_kind,
        pool_radius=pool_radius,
    )
    assert isinstance(trav, TravConfig)
    config = TrainConfig(
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        seed=seed,
        precision=Precision(precision),
    )
    total = load_trav_index(dataset).select(Split.TRAIN).size
    bar = tqdm(total=-(-total // world) * epochs, unit="sample", disable=rank != 0)

    def report(r: EpochReport) -> None:
        val = (
            f", val acc {r.val_image.accuracy:.3f} (edges {r.val_edge.accuracy:.3f})"
            if r.val_image and r.val_edge
            else ""
        )
        bar.write(f"epoch {r.epoch}: loss {r.train_loss:.4f}{val} in {r.seconds:.1f} s")

    def advance(n: int) -> None:
        bar.update(n)

    result = run_training(
        dataset,
        out,
        trav,
        config,
        backbone_weights=weights,
        cache_root=cache,
        resume=resume,
        on_epoch=report,
        on_batch=advance,
    )
    bar.close()
    if rank == 0:
        print(
            f"checkpoint {result.checkpoint} (best epoch {result.best_epoch}, "
            f"{result.world_size} process(es))"
        )


def train_trav(
    db: str,
    out: Path,
    *,
    maps: str = "",
    val_maps: str = "",
    annotators: str = "",
    backbone: BackboneName = "dinov2-s14",
    weights: Path | None = None,
    goal_encoding: GoalEncodingName = "patch-depth",
    epochs: int = 20,
    batch_size: int = 64,
    learning_rate: float = 1e-3,
    seed: int = 0,
    resume: bool = True,
    freeze_backbone: bool | None = None,
    goal_pooling: bool = True,
    flat_features: bool = False,
    target_kind: bool = True,
    pool_radius: int = 1,
) -> None:
    """Train Trav_θ on the labelled edges of maps in the store.

    Exports the maps to OUT/dataset (recording a label snapshot), then trains; OUT becomes a
    checkpoint folder with config.json, weights.safetensors and stats.json. Example:
    ``topomap train trav --db runs/forest.sqlite --out runs/trav1 --backbone small
    --maps site1,site2 --val-maps site3``.

    Args:
        db: Store path or database URL.
        out: Run folder.
        maps: Training maps, comma-separated (default every map with labels).
        val_maps: Validation maps, comma-separated (validated each epoch).
        annotators: Whose labels count, comma-separated (default every human; 'oracle' for the
            simulator's ground truth).
        backbone: ``dinov2-s14`` (needs --weights) or ``small``.
        weights: DINOv2 ViT-S/14 weights file or folder; for ``small``, a file from
            ``topomap train backbone`` (default: the shipped
            data/backbones/small-sim-deep.safetensors, pre-trained on simulator renderings).
        goal_encoding: ``patch-depth`` or ``camera-xyz``.
        epochs: Passes over the training split.
        batch_size: Samples per step and process.
        learning_rate: AdamW learning rate.
        seed: Seed of every random choice.
        resume: Continue an interrupted run in OUT (its dataset export is reused).
        freeze_backbone: Keep the backbone fixed and train the head on cached tokens (default:
            frozen for dinov2-s14, trained end to end for small).
        goal_pooling: Also feed the MLP the features at the goal's patches and along its route
            (patch-depth only; best on the simulated validation sites).
        flat_features: Also feed it the flattened 2560 per-patch features (the paper's; always
            on without goal pooling).
        target_kind: Also tell it whether the target is a frontier node (the robot has not
            been there) or a visited one (best on the simulated validation sites).
        pool_radius: Goal pooling reads the (2 r + 1) x (2 r + 1) patches around the goal's.
    """
    from torch import distributed as dist

    from models.datasets.label_choice import require_labels
    from models.datasets.trav import assign_splits, export_trav_dataset
    from models.trav.train import distributed_context
    from topomap.store import Store

    if backbone == "dinov2-s14" and weights is None:
        raise ConfigError("--backbone dinov2-s14 needs --weights FILE; or use --backbone small")
    rank, _, _ = distributed_context()
    dataset = out / "dataset"
    if rank == 0 and not (resume and (dataset / "info.json").is_file()):
        with Store.open(db, create=False) as store:
            who = _annotators(annotators)
            given = [n for n in _names(maps) if n not in _names(val_maps)]
            if _names(maps) and not given:
                raise ConfigError(f"--maps {maps!r}: every map is also in --val-maps")
            others = [m for m in store.list_maps() if m.name not in _names(val_maps)]
            names = given or [m.name for m in others]
            require_labels(store, names, who)
            if not given:
                names = [m.name for m in others if store.labelled_edges(m.id, who)]
            export_trav_dataset(
                store, assign_splits(names, _names(val_maps)), dataset, annotators=who
            )
    if dist.is_initialized():
        dist.barrier()
    train_trav_dataset(
        dataset,
        out,
        backbone=backbone,
        weights=weights,
        goal_encoding=goal_encoding,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        seed=seed,
        resume=resume,
        freeze_backbone=freeze_backbone,
        goal_pooling=goal_pooling,
        flat_features=flat_features,
        target_kind=target_kind,
        pool_radius=pool_radius,
    )


def export_trav_dataset(
    db: str,
    out: Path,
    *,
    maps: str,
    val_maps: str = "",
    test_maps: str = "",
    annotators: str = "",
    snapshot: int | None = None,
) -> None:
    """Export Trav_θ samples to a self-contained folder (images, Parquet index, info.json).

    Example: ``topomap export trav-dataset --db runs/forest.sqlite --maps a,b --val-maps c
    --out data/trav``.

    Args:
        db: Store path or database URL.
        out: Folder to create.
        maps: Training maps, comma-separated.
        val_maps: Validation maps, comma-separated.
        test_maps: Test maps (their sites must not be training sites), comma-separated.
        annotators: Whose labels count (default every human; 'oracle' for simulator truth).
        snapshot: Label snapshot id to reproduce (default: snapshot the labels now).
    """
    from models.datasets.label_choice import require_labels
    from models.datasets.trav import assign_splits
    from models.datasets.trav import export_trav_dataset as export
    from topomap.store import Store

    with Store.open(db, create=False) as store:
        splits = assign_splits(_names(maps), _names(val_maps), _names(test_maps))
        require_labels(store, list(splits), _annotators(annotators))
        summary = export(
            store, splits, out, annotators=_annotators(annotators), label_snapshot_id=snapshot
        )
    print(
        f"{summary.samples} samples from {summary.images} images in {out} "
        f"(label snapshot {summary.label_snapshot_id})"
    )
    for split, counts in summary.balance.items():
        print(
            f"  {split}: {counts['traversable']} traversable, "
            f"{counts['untraversable']} untraversable"
        )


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
        cache: Feature cache folder (default MODEL/cache).
    """
    from models.checkpoint import read_checkpoint_config
    from models.trav.predict import TravPredictor
    from models.trav.scoring import predict_map, write_predictions
    from topomap.store import Store

    predictor = TravPredictor.from_checkpoint(
        model, backbone_weights=weights, cache_root=cache or model / "cache"
    )
    config = read_checkpoint_config(model)
    data = config.get("data")
    model_name = name or model.resolve().name
    with Store.open(db, create=False) as store:
        snapshot = _local_snapshot(store, data if isinstance(data, dict) else {})
        names = _names(map) or [m.name for m in store.list_maps()]
        for map_name in names:
            prediction = predict_map(store, map_name, predictor)
            write_predictions(
                store,
                map_name,
                model_name,
                prediction,
                checkpoint=str(model.resolve()),
                config=config,
                label_snapshot_id=snapshot,
            )
            n_trav = sum(p >= 0.5 for p in prediction.edge_probabilities.values())
            print(
                f"{map_name}: {len(prediction.edge_probabilities)} edges scored "
                f"({n_trav} traversable), {len(prediction.image_probabilities)} images-goals"
            )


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
    """Evaluate Trav_θ on labelled maps: confusion matrices (PNG + JSON), accuracy, F1, FP rate.

    Edge-level metrics follow Definition 2 (image-level ones are in the JSON too). Example:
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
        json: Print one JSON object per map (accuracy, f1, fp_rate, confusion).
    """
    from models.datasets.label_choice import require_labels
    from models.datasets.trav import Split, export_trav_dataset, load_trav_index
    from models.trav.evaluate import save_evaluation
    from models.trav.predict import TravPredictor, evaluate_index
    from topomap.store import Store

    with Store.open(db, create=False) as store:  # before the model loads: fail fast
        require_labels(store, _names(maps), _annotators(annotators))
    predictor = TravPredictor.from_checkpoint(
        model, backbone_weights=weights, cache_root=model / "cache"
    )
    folder = out or model / "eval"
    if threshold is None:
        from models.checkpoint import STATS_FILE

        stats_path = model / STATS_FILE
        stats = jsonlib.loads(stats_path.read_text()) if stats_path.is_file() else {}
        threshold = float(stats.get("threshold", 0.5))
        logger.info("threshold %.3f (from %s)", threshold, stats_path)
    with tempfile.TemporaryDirectory() as tmp, Store.open(db, create=False) as store:
        names = _names(maps)
        export_trav_dataset(
            store,
            {n: Split.TEST for n in names},
            Path(tmp) / "eval",
            annotators=_annotators(annotators),
        )
        index = load_trav_index(Path(tmp) / "eval")
        for name in names:
            evaluation = evaluate_index(predictor, index.select(maps=[name]), name, threshold)
            _, png_path = save_evaluation(evaluation, folder)
            if json:
                print(jsonlib.dumps(evaluation.to_dict()))
            else:
                e = evaluation.edge
                print(
                    f"{name}: {e.n} edges, accuracy {e.accuracy:.1%}, F1 {e.f1:.3f}, "
                    f"FP rate {e.fp_rate:.1%} -> {png_path}"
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
    from models.export import ExportFormat
    from models.export import export_trav as export

    fmt = ExportFormat(format)
    target = out or model / ("trav.onnx" if fmt is ExportFormat.ONNX else "trav.pt")
    export(model, target, fmt, backbone_weights=weights)
    print(f"wrote {target} (matches torch to 1e-4)")


COMMANDS = {
    "train.trav": train_trav,
    "train.trav-dataset": train_trav_dataset,
    "predict.trav": predict_trav,
    "eval.trav": eval_trav,
    "export.trav-dataset": export_trav_dataset,
    "export.trav": export_trav,
}
"""Command name (dots separate words) -> function, for the entry-point registration."""


if __name__ == "__main__":
    import tyro

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    tyro.extras.subcommand_cli_from_dict(
        {k.replace(".", "-"): v for k, v in COMMANDS.items()}  # type: ignore[arg-type]  # tyro stub
    )


def train_backbone(
    data: Path,
    out: Path,
    *,
    epochs: int = 6,
    batch_size: int = 32,
    learning_rate: float = 2e-3,
    embed_dim: int = 64,
    stem_width: int = 32,
    fine_blocks: int = 0,
    blocks: int = 2,
    val_sites: int = 8,
    seed: int = 0,
) -> None:
    """Pre-train the small backbone on simulator renderings (``topomap sim backbone-data``).

    A SmallEncoder with per-patch linear heads learns the scene classes, the solid-scene depth
    and whether each patch's ground is safe; the encoder of the epoch best on the held-out
    sites is saved as safetensors (OUT) with its metadata and metrics (OUT with ``.json``).
    Examples, the shipped weights: ``topomap sim backbone-data --sites 5000-5059 --poses 40
    --out runs/bb`` then ``topomap train backbone --data runs/bb --out
    data/backbones/small-sim.safetensors --epochs 12`` (π_θ's); ``topomap sim backbone-data
    --sites 5000-5179 --out runs/bb180`` then ``topomap train backbone --data runs/bb180 --out
    data/backbones/small-sim-deep.safetensors --embed-dim 96 --stem-width 48 --fine-blocks 2
    --blocks 4 --epochs 8`` (Trav_θ's).

    Args:
        data: Folder from ``topomap sim backbone-data``.
        out: Weights file to write (.safetensors).
        epochs: Passes over the training sites.
        batch_size: Images per step.
        learning_rate: Peak AdamW learning rate.
        embed_dim: Token width C.
        stem_width: Channels of the 7 px stem.
        fine_blocks: Residual 3 x 3 blocks on the 7 px grid (before the 14 px patchify).
        blocks: Residual 3 x 3 blocks on the 14 px patch grid.
        val_sites: The last sites (by seed) held out for validation.
        seed: Seed of the initialisation, the order and the augmentation.
    """
    from tqdm import tqdm

    from models.backbones.pretrain import EpochReport, PretrainConfig, pretrain_backbone

    config = PretrainConfig(
        embed_dim=embed_dim,
        stem_width=stem_width,
        fine_blocks=fine_blocks,
        blocks=blocks,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        val_sites=val_sites,
        seed=seed,
        init_seed=seed,
    )
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out {out} must end in .safetensors")
    bar = tqdm(unit="image", desc="train backbone")

    def report(r: EpochReport) -> None:
        shown = ", ".join(f"{k} {v:.4f}" for k, v in r.metrics.items())
        bar.write(f"epoch {r.epoch}: {shown} in {r.seconds:.0f} s")

    def advance(n: int) -> None:
        bar.update(n)

    result = pretrain_backbone(data, out, config, on_batch=advance, on_epoch=report)
    bar.close()
    print(
        f"small backbone {result.path} (best epoch {result.best_epoch}, version "
        f"{result.encoder.version}): "
        + ", ".join(f"{k} {v:.4f}" for k, v in result.metrics.items())
    )
