"""Commands that train Trav_θ: ``train trav``, ``train trav-dataset``, ``export trav-dataset``.

The ``topomap`` console script registers them (``topomap train trav``, ...); those that run a
trained Trav_θ (``predict trav``, ``eval trav``, ``export trav``) are in
:mod:`models.trav.inference_cli`. The architecture and the optimisation are nested configs,
``--trav.*`` (:class:`TravConfig`) and ``--train.*`` (:class:`TrainConfig`), as ``train bc``'s
``--policy.*`` and ``--train.*``; their dataclass defaults are the recommended ones. Only
configs are imported here; torch loads inside each command, so ``topomap --help`` stays fast.
``--init MODEL`` fine-tunes from a checkpoint (:mod:`models.trav.finetune`).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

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

if TYPE_CHECKING:
    from models.trav.finetune import InitModel
    from topomap.store import Store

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


def _fine_tuning(
    spec: str,
    store: Store | None,
    trav: TravConfig,
    backbone: BackboneName | None,
    weights: Path | None,
    train: TrainConfig,
) -> tuple[InitModel, TravConfig, Path | None, TrainConfig]:
    """(init model, its architecture, backbone weights, fine-tuning optimisation) of --init."""
    from models.trav.finetune import finetune_train_config, init_trav_config, resolve_init

    init = resolve_init(spec, store)
    config = init_trav_config(init, trav, backbone, weights)
    kept = None if config.backbone is BackboneKind.SMALL else weights or init.backbone_weights
    return init, config, kept, finetune_train_config(train)


def train_trav_dataset(
    dataset: Path,
    out: Path,
    *,
    init: str = "",
    backbone: BackboneName | None = None,
    weights: Path | None = None,
    cache: Path | None = None,
    resume: bool = True,
    trav: TravArgs = _TRAV,
    train: TrainArgs = _TRAIN,
) -> None:
    """Train Trav_θ on an exported dataset folder (no store needed).

    Runs unchanged under torchrun for several processes or GPUs, e.g.
    ``torchrun --nproc-per-node 4 --no-python topomap train trav-dataset --dataset data/trav
    --out runs/t1 --backbone small``. Fine-tune the shipped model:
    ``topomap train trav-dataset --dataset data/trav --out runs/t2 --init trav-sim``.

    Args:
        dataset: Folder from ``topomap export trav-dataset``.
        out: Checkpoint folder (resumed when it holds train_state.pt).
        init: Fine-tune from this Trav_θ: a checkpoint folder or a shipped model's name (as
            for ``train trav``; default: train anew).
        backbone: ``dinov2-s14`` (the default; needs --weights) or ``small``; with --init,
            the init model's.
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
    chosen: InitModel | None = None
    if init:
        chosen, config, weights, train = _fine_tuning(init, None, trav, backbone, weights, train)
    else:
        config = _trav_config(trav, backbone or "dinov2-s14", weights)
    _run_training(dataset, out, config, train, weights, cache, resume, chosen, None)


def _run_training(
    dataset: Path,
    out: Path,
    config: TravConfig,
    train: TrainConfig,
    weights: Path | None,
    cache: Path | None,
    resume: bool,
    init: InitModel | None,
    meta: dict[str, object] | None,
) -> None:
    """Train with a progress bar and a line per epoch; report the checkpoint and its fitness."""
    from tqdm import tqdm

    from models.datasets.trav import Split, load_trav_index
    from models.trav.train import EpochReport, distributed_context
    from models.trav.train import train_trav as run_training

    rank, world, _ = distributed_context()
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
        init=init,
        meta=meta,
        on_epoch=report,
        on_batch=advance,
    )
    bar.close()
    if rank == 0:
        print(
            f"checkpoint {result.checkpoint} (best epoch {result.best_epoch}, "
            f"{result.world_size} process(es))"
        )
        if result.fitness is not None and result.fitness.is_fit is False:
            print(f"WARNING: NOT FIT TO DRIVE: {'; '.join(result.fitness.reasons)}")


def train_trav(
    db: str,
    out: Path,
    *,
    maps: str = "",
    val_maps: str = "",
    annotators: str = "",
    init: str = "",
    name: str = "",
    backbone: BackboneName | None = None,
    weights: Path | None = None,
    resume: bool = True,
    trav: TravArgs = _TRAV,
    train: TrainArgs = _TRAIN,
) -> None:
    """Train Trav_θ on the labelled edges of maps in the store, anew or from a model (--init).

    Exports the maps to OUT/dataset (recording a label snapshot), then trains; OUT becomes a
    checkpoint folder with config.json, weights.safetensors and stats.json, and the model is
    registered in the store (``topomap models`` lists it). Without --val-maps about 20 % of the
    training maps are held out as whole sites (whole maps when all share one site; none with a
    single map) to choose the epoch and the threshold. At the end the model is judged on them:
    stats.json's ``fitness`` and the log say NOT FIT TO DRIVE when it cannot separate the
    classes (AUC < 0.8, or FP rate > 20 % at every threshold keeping half the traversable
    edges), and the explorer warns when it loads such a model. Examples:
    ``topomap train trav --db runs/forest.sqlite --out runs/trav1 --backbone small
    --maps site1,site2 --val-maps site3``; ``topomap train trav --db runs/forest.sqlite --out
    runs/paper --backbone small --trav.has-flat-features --trav.no-has-goal-pooling
    --trav.no-has-target-kind --train.epochs 10`` (the paper's head). With little data,
    fine-tune the shipped model instead: ``topomap train trav --db runs/forest.sqlite --out
    runs/trav2 --maps site1,site2 --init trav-sim``.

    Args:
        db: Store path or database URL.
        out: Run folder.
        maps: Training maps, comma-separated (default every map with labels).
        val_maps: Validation maps, comma-separated (validated each epoch; default: sites held
            out of the training maps).
        annotators: Whose labels count, comma-separated (default every human; 'oracle' for the
            simulator's ground truth).
        init: Fine-tune from this Trav_θ: a checkpoint folder (data/models/trav-sim), a
            shipped model's name (trav-sim) or a model's name in the store. Its architecture
            and backbone are kept (--backbone, --weights for small and --trav.* must agree or
            be left out); --train.epochs and --train.learning-rate then default to 8 and 3e-4
            (other values given win). The new model records its parent and label snapshot.
        name: The model's name in the store (default OUT's folder name).
        backbone: ``dinov2-s14`` (the default; needs --weights) or ``small``; with --init,
            the init model's.
        weights: DINOv2 ViT-S/14 weights file or folder (with --init: default the one it was
            trained on); for ``small``, a file from ``topomap train backbone`` (default: the
            shipped data/backbones/small-sim-deep.safetensors, pre-trained on simulator
            renderings), whose layout the --trav.small-* fields take.
        resume: Continue an interrupted run in OUT (its dataset export is reused).
        trav: Architecture (by default the best head on the simulated validation sites: goal
            pooling and the target kind, no flat features; --trav.freeze-backbone default:
            frozen for dinov2-s14, trained end to end for small).
        train: Optimisation.
    """
    from torch import distributed as dist

    from models.trav.train import distributed_context
    from topomap.store import Store

    chosen: InitModel | None = None
    if init:
        with Store.open(db, create=False) as store:
            chosen, config, weights, train = _fine_tuning(
                init, store, trav, backbone, weights, train
            )
    else:
        if (backbone or "dinov2-s14") == "dinov2-s14" and weights is None:
            raise ConfigError("--backbone dinov2-s14 needs --weights FILE; or use --backbone small")
        config = _trav_config(trav, backbone or "dinov2-s14", weights)  # fails before export
    rank, _, _ = distributed_context()
    dataset = out / "dataset"
    meta: dict[str, object] | None = None
    if rank == 0 and not (resume and (dataset / "info.json").is_file()):
        with Store.open(db, create=False) as store:
            meta = {"validation": _export(store, dataset, maps, val_maps, annotators, train.seed)}
    if dist.is_initialized():
        dist.barrier()
    _run_training(dataset, out, config, train, weights, None, resume, chosen, meta)
    if rank == 0:
        with Store.open(db, create=False) as store:
            _register(store, out, name or out.resolve().name, chosen)


def _export(
    store: Store, dataset: Path, maps: str, val_maps: str, annotators: str, seed: int
) -> dict[str, object]:
    """Export the training maps (and validation maps, given or held out); how val was chosen."""
    from models.datasets.holdout import hold_out_validation
    from models.datasets.label_choice import require_labels
    from models.datasets.trav import assign_splits, export_trav_dataset

    who = annotator_names(annotators)
    given = [n for n in split_names(maps) if n not in split_names(val_maps)]
    if split_names(maps) and not given:
        raise ConfigError(f"--maps {maps!r}: every map is also in --val-maps")
    others = [m for m in store.list_maps() if m.name not in split_names(val_maps)]
    chosen = given or [m.name for m in others]
    require_labels(store, chosen, who)
    if not given:
        chosen = [m.name for m in others if store.labelled_edges(m.id, who)]
    validation: dict[str, object] = {"how": "given", "maps": split_names(val_maps)}
    val = split_names(val_maps)
    if not val:
        site_of = {m.name: m.site for m in store.list_maps() if m.name in chosen}
        held = hold_out_validation(site_of, seed=seed)
        (logger.info if held.val else logger.warning)("no --val-maps: %s", held.note)
        chosen, val = [m for m in chosen if m in held.train], list(held.val)
        validation = {"how": "held-out" if val else "none", "maps": val, "note": held.note}
    export_trav_dataset(store, assign_splits(chosen, val), dataset, annotators=who)
    return validation


def _register(store: Store, out: Path, name: str, init: InitModel | None) -> None:
    """Register the trained model in the store it was trained from, with its lineage."""
    from models.trav.checkpoint import read_checkpoint_config
    from topomap.store.lineage import folder_metrics

    config = read_checkpoint_config(out)
    path = str(out.resolve())
    known = {m.name: m for m in store.list_models()}
    if name in known and known[name].path != path:
        logger.warning(
            "the store already has a model %r (at %s); %s is not registered: pass --name",
            name,
            known[name].path,
            out,
        )
        return
    data = config.get("data")
    snapshot = data.get("label_snapshot_id") if isinstance(data, dict) else None
    store.register_model(
        name,
        "trav",
        path,
        config | {"metrics": folder_metrics(out) or {}},
        label_snapshot_id=snapshot if isinstance(snapshot, int) else None,
        parent=init.name if init is not None else None,
    )
    logger.info("registered %s as model %r in %s", out, name, store.target)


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
