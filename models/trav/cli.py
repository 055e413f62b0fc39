"""Commands that train Trav_θ: ``train trav``, ``train trav-dataset``, ``export trav-dataset``.

The ``topomap`` console script registers them (``topomap train trav``, ...); those that run a
trained Trav_θ (``predict trav``, ``eval trav``, ``export trav``) are in
:mod:`models.trav.inference_cli`. The architecture and the optimisation are nested configs,
``--trav.*`` (:class:`TravConfig`) and ``--train.*`` (:class:`TrainConfig`), as ``train bc``'s
``--policy.*`` and ``--train.*``; their dataclass defaults are the recommended ones. Only
configs are imported here; torch loads inside each command, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import tyro

from models.trav.config import BackboneKind, TrainConfig, TravConfig
from models.trav.inference_cli import (
    annotator_names,
    eval_trav,
    export_trav,
    predict_trav,
    split_names,
)
from topomap.errors import ConfigError

BackboneName = Literal["dinov2-s14", "small"]
TravArgs = Annotated[TravConfig, tyro.conf.EnumChoicesFromValues]
"""``--trav.*``: enums spelt by their values (``--trav.goal-encoding camera-xyz``)."""
TrainArgs = Annotated[TrainConfig, tyro.conf.EnumChoicesFromValues]
"""``--train.*``: enums spelt by their values (``--train.precision fp32``)."""

logger = logging.getLogger(__name__)

_TRAV = TravConfig()
_TRAIN = TrainConfig()


def _trav_config(trav: TravConfig, backbone: BackboneName, weights: Path | None) -> TravConfig:
    """``trav`` on ``--backbone``; a small backbone takes its layout from its weights file."""
    kind = BackboneKind(backbone)
    if trav.backbone is not _TRAV.backbone and trav.backbone is not kind:
        raise ConfigError(
            f"--trav.backbone {trav.backbone.value} differs from --backbone {backbone}: "
            f"give the backbone with --backbone"
        )
    config = replace(trav, backbone=kind)
    if kind is not BackboneKind.SMALL:
        return config
    from models.backbones.small import TRAV_SMALL_WEIGHTS, read_small_layout

    source = weights or TRAV_SMALL_WEIGHTS
    layout = read_small_layout(source)
    if config.small_layout not in (_TRAV.small_layout, layout):
        raise ConfigError(
            f"--trav.small-* give {config.small_layout}, but {source} holds {layout}: the small "
            f"backbone's layout comes from its weights file"
        )
    return config.with_small_layout(layout)


def train_trav_dataset(
    dataset: Path,
    out: Path,
    *,
    backbone: BackboneName = "dinov2-s14",
    weights: Path | None = None,
    cache: Path | None = None,
    resume: bool = True,
    trav: TravArgs = _TRAV,
    train: TrainArgs = _TRAIN,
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
            data/backbones/small-sim-deep.safetensors, pre-trained on simulator renderings),
            whose layout the --trav.small-* fields take.
        cache: Token cache folder (default DATASET/features).
        resume: Continue an interrupted run in OUT.
        trav: Architecture (by default the best head on the simulated validation sites: goal
            pooling and the target kind, no flat features; --trav.freeze-backbone default:
            frozen for dinov2-s14, trained end to end for small).
        train: Optimisation (--train.precision: backbone arithmetic for the token cache).
    """
    from tqdm import tqdm

    from models.datasets.trav import Split, load_trav_index
    from models.trav.train import EpochReport, distributed_context
    from models.trav.train import train_trav as run_training

    rank, world, _ = distributed_context()
    config = _trav_config(trav, backbone, weights)
    total = load_trav_index(dataset).select(Split.TRAIN).size
    bar = tqdm(total=-(-total // world) * train.epochs, unit="sample", disable=rank != 0)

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
        config,
        train,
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
    resume: bool = True,
    trav: TravArgs = _TRAV,
    train: TrainArgs = _TRAIN,
) -> None:
    """Train Trav_θ on the labelled edges of maps in the store.

    Exports the maps to OUT/dataset (recording a label snapshot), then trains; OUT becomes a
    checkpoint folder with config.json, weights.safetensors and stats.json. Examples:
    ``topomap train trav --db runs/forest.sqlite --out runs/trav1 --backbone small
    --maps site1,site2 --val-maps site3``; ``topomap train trav --db runs/forest.sqlite --out
    runs/paper --backbone small --trav.has-flat-features --trav.no-has-goal-pooling
    --trav.no-has-target-kind --train.epochs 10`` (the paper's head).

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
            data/backbones/small-sim-deep.safetensors, pre-trained on simulator renderings),
            whose layout the --trav.small-* fields take.
        resume: Continue an interrupted run in OUT (its dataset export is reused).
        trav: Architecture (by default the best head on the simulated validation sites: goal
            pooling and the target kind, no flat features; --trav.freeze-backbone default:
            frozen for dinov2-s14, trained end to end for small).
        train: Optimisation.
    """
    from torch import distributed as dist

    from models.datasets.label_choice import require_labels
    from models.datasets.trav import assign_splits, export_trav_dataset
    from models.trav.train import distributed_context
    from topomap.store import Store

    if backbone == "dinov2-s14" and weights is None:
        raise ConfigError("--backbone dinov2-s14 needs --weights FILE; or use --backbone small")
    _trav_config(trav, backbone, weights)  # a bad config fails before the export
    rank, _, _ = distributed_context()
    dataset = out / "dataset"
    if rank == 0 and not (resume and (dataset / "info.json").is_file()):
        with Store.open(db, create=False) as store:
            who = annotator_names(annotators)
            given = [n for n in split_names(maps) if n not in split_names(val_maps)]
            if split_names(maps) and not given:
                raise ConfigError(f"--maps {maps!r}: every map is also in --val-maps")
            others = [m for m in store.list_maps() if m.name not in split_names(val_maps)]
            chosen = given or [m.name for m in others]
            require_labels(store, chosen, who)
            if not given:
                chosen = [m.name for m in others if store.labelled_edges(m.id, who)]
            export_trav_dataset(
                store, assign_splits(chosen, split_names(val_maps)), dataset, annotators=who
            )
    if dist.is_initialized():
        dist.barrier()
    train_trav_dataset(
        dataset, out, backbone=backbone, weights=weights, resume=resume, trav=trav, train=train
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
        splits = assign_splits(split_names(maps), split_names(val_maps), split_names(test_maps))
        require_labels(store, list(splits), annotator_names(annotators))
        summary = export(
            store, splits, out, annotators=annotator_names(annotators), label_snapshot_id=snapshot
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
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    tyro.extras.subcommand_cli_from_dict(
        {k.replace(".", "-"): v for k, v in COMMANDS.items()}  # type: ignore[arg-type]  # tyro stub
    )
