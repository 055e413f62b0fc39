"""Training of Trav_θ from an exported dataset, on a CPU or under torchrun (DDP).

With a frozen backbone the patch tokens of every image come from the feature cache (computed
once, bf16 autocast by default) and only the head trains; colour jitter then has no effect and
goal-position noise is the augmentation. With the small backbone the whole network trains on the
images, with colour jitter. Launched by ``torchrun`` the same call runs DistributedDataParallel
(gloo on CPU, NCCL on GPUs): each process takes its share of each epoch and rank 0 writes.
The output folder is a checkpoint (see :mod:`models.trav.checkpoint`) plus ``train_state.pt``, from
which an interrupted run resumes. A run may start from another checkpoint's weights (fine-tuning,
:mod:`models.trav.finetune`); its config.json and stats.json then name that parent
(``lineage``). At the end the checkpointed epoch is judged on the validation edges
(:mod:`models.trav.fitness`): stats.json's ``fitness`` says whether the model separates the
classes well enough to drive, and ``warnings`` why not.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import torch
from torch import distributed as dist
from torch import nn
from torch.nn import functional
from torch.nn.parallel import DistributedDataParallel

from models.backbones.base import PatchEncoder
from models.datasets.samples import TravSamples
from models.datasets.trav import DatasetError, Split, TravIndex, load_trav_index
from models.features import FeatureCache, cached_tokens, tokens_namespace
from models.trav.checkpoint import load_trav_checkpoint, model_state, save_trav_checkpoint
from models.trav.config import TrainConfig, TravConfig
from models.trav.evaluate import (
    BinaryMetrics,
    binary_metrics,
    edge_keys,
    edge_level,
    evaluate_samples,
    fp_rate_at_recall,
    roc_auc,
    threshold_for_fp_rate,
)
from models.trav.finetune import InitModel
from models.trav.fitness import Fitness, judge_fitness
from models.trav.network import TRAVERSABLE_CLASS, TravModel, build_backbone
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

STATE_FILE = "train_state.pt"
SELECTION = "val-edge-accuracy-at-fp-threshold"
"""How the checkpointed epoch is chosen (recorded in train_state.pt): the best accuracy on the
validation edges at that epoch's FP-limited threshold (ties: the higher balanced accuracy)."""
MAX_FP_RATE = 0.05
"""Each epoch records the threshold (>= 0.5) that keeps the validation edges' FP rate below."""


@dataclass(frozen=True, slots=True)
class EpochReport:
    """One finished epoch."""

    epoch: int
    train_loss: float
    val_image: BinaryMetrics | None
    val_edge: BinaryMetrics | None
    seconds: float


@dataclass(frozen=True, slots=True)
class TrainResult:
    """A finished run."""

    checkpoint: Path
    history: list[dict[str, object]]
    world_size: int
    best_epoch: int
    fitness: Fitness | None = None
    """The checkpointed epoch's verdict on the validation edges (None on ranks other than 0)."""


def distributed_context() -> tuple[int, int, torch.device]:
    """(rank, world size, device), joining the process group when torchrun launched us."""
    if not dist.is_initialized() and dist.is_torchelastic_launched():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if not dist.is_initialized():
        return 0, 1, torch.device("cuda" if torch.cuda.is_available() else "cpu")
    rank, world = dist.get_rank(), dist.get_world_size()
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", "0"))  # set by torchrun
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local)
    return rank, world, torch.device("cpu")


def _class_weights(labels: np.ndarray, balance: bool) -> torch.Tensor:
    counts = np.bincount(labels, minlength=2).astype(np.float64)
    if not balance or counts.min() == 0:
        return torch.ones(2)
    return torch.tensor(counts.sum() / (2 * counts), dtype=torch.float32)


class _Batches:
    """Tokens or images of a split, feeding the model one batch at a time."""

    def __init__(
        self,
        samples: TravSamples,
        tokens: torch.Tensor | None,
        device: torch.device,
    ) -> None:
        self.samples = samples
        self.tokens = tokens
        self.device = device


def _probabilities(model: nn.Module, batches: _Batches, batch_size: int) -> np.ndarray:
    """(S,) probability traversable of every sample, in sample order, without augmentation."""
    samples = batches.samples
    out = np.zeros(len(samples))
    model.eval()
    with torch.no_grad():
        for items in samples.image_batches(batch_size):
            inputs, _ = _batch_inputs(batches, items)
            logits = model(*inputs)
            out[items] = torch.softmax(logits.float(), 1)[:, TRAVERSABLE_CLASS].cpu().numpy()
    model.train()
    return out


def _batch_inputs(
    batches: _Batches, items: list[int]
) -> tuple[tuple[torch.Tensor, ...], torch.Tensor]:
    """(model inputs, labels) of samples ``items``: each image's tokens or pixels once."""
    device = batches.device
    if batches.tokens is not None:
        images, image_of, goal, labels = batches.samples.collate_goals(items)
        tokens = batches.tokens[images].to(device, torch.float32)
        return (tokens, goal.to(device), image_of.to(device)), labels.to(device)
    pixels, image_of, goal, labels = batches.samples.collate_by_image(items)
    return (pixels.to(device), goal.to(device), image_of.to(device)), labels.to(device)


def _epoch_batches(
    train: _Batches, batch_size: int, rank: int, world: int
) -> Iterator[tuple[tuple[torch.Tensor, ...], torch.Tensor]]:
    """(model inputs, labels) of one epoch's batches, samples grouped by image.

    Each image's tokens (cached, frozen backbone) or pixels (trained backbone) enter once per
    batch, with every goal in it, so the backbone and the 1x1 convs run once per image.
    """
    for items in train.samples.image_batches(batch_size, rank, world):
        yield _batch_inputs(train, items)


def _tokens_for(
    samples: TravSamples,
    encoder: PatchEncoder,
    cache_root: Path,
    config: TrainConfig,
    rank: int,
) -> torch.Tensor:
    cache = FeatureCache(cache_root, tokens_namespace(encoder))
    if rank == 0:
        tokens = cached_tokens(
            encoder,
            cache,
            samples.image_shas,
            samples.index.load_image,
            precision=config.precision,
        )
    if dist.is_initialized():
        dist.barrier()
    if rank != 0:
        tokens = cached_tokens(
            encoder,
            cache,
            samples.image_shas,
            samples.index.load_image,
            precision=config.precision,
        )
    return tokens


def train_trav(
    dataset: Path,
    out: Path,
    trav: TravConfig,
    config: TrainConfig,
    *,
    backbone_weights: Path | None = None,
    cache_root: Path | None = None,
    resume: bool = True,
    init: InitModel | None = None,
    meta: dict[str, object] | None = None,
    on_epoch: Callable[[EpochReport], None] | None = None,
    on_batch: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train Trav_θ on the training split of an exported dataset; validate on its val split.

    Args:
        dataset: Folder written by :func:`models.datasets.trav.export_trav_dataset`.
        out: Checkpoint folder: the epoch with the best balanced accuracy on the validation
            edges (the last epoch without a validation split).
        trav: Architecture.
        config: Optimisation and augmentation.
        backbone_weights: DINOv2 weights when ``trav.backbone`` is ``dinov2-s14``.
        cache_root: Token cache folder (default ``<dataset>/features``).
        resume: Continue from ``out/train_state.pt`` when present.
        init: Fine-tune: start from this checkpoint's weights (its architecture must be
            ``trav``); config.json and stats.json record it as the parent.
        meta: More provenance for config.json (e.g. the store and maps; its ``validation``
            is copied into stats.json too).
        on_epoch: Called on rank 0 after each epoch.
        on_batch: Called on rank 0 with the number of samples of each finished batch.

    Raises:
        DatasetError: no training samples.
        ConfigError: a resumed state of another configuration, or an ``init`` checkpoint of
            another architecture than ``trav``.
    """
    rank, world, device = distributed_context()
    index = load_trav_index(dataset)
    train_index = index.select(Split.TRAIN)
    val_index = index.select(Split.VAL)
    if train_index.size == 0:
        raise DatasetError(f"{dataset}: no samples in the 'train' split")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = (
            TravModel(trav, build_backbone(trav, backbone_weights))
            if init is None
            else _initial_model(init, trav, backbone_weights)
        )
    model.to(device)
    frozen = trav.is_backbone_frozen
    train_samples, val_samples = (
        TravSamples(
            split_index,
            trav.goal_encoding,
            with_images=not frozen,
            augment=augment,
            config=config,
            has_target_kind=trav.has_target_kind,
        )
        for split_index, augment in ((train_index, True), (val_index, False))
    )
    encoder = cast(PatchEncoder, model.backbone)
    cache_root = cache_root or dataset / "features"
    if frozen:
        model.backbone.eval()
        train = _Batches(
            train_samples, _tokens_for(train_samples, encoder, cache_root, config, rank), device
        )
        val = _Batches(
            val_samples,
            _tokens_for(val_samples, encoder, cache_root, config, rank) if val_index.size else None,
            device,
        )
        trained: nn.Module = model.head
    else:
        train = _Batches(train_samples, None, device)
        val = _Batches(val_samples, None, device)
        trained = model
    optimiser = torch.optim.AdamW(
        [p for p in trained.parameters() if p.requires_grad],
        lr=config.learning_rate,
        weight_decay=config.weight_decay,
    )
    history: list[dict[str, object]] = []
    start_epoch, best_score, best_epoch = 0, -1.0, -1
    state_path = out / STATE_FILE
    run_config: dict[str, dict[str, object]] = {"trav": trav.to_dict(), "train": config.to_dict()}
    if init is not None:
        run_config["init"] = {"path": str(init.path)}
    lineage = _lineage(index, init)
    meta = {"lineage": lineage} | (meta or {})
    if resume and state_path.is_file():
        state = torch.load(state_path, map_location=device, weights_only=True)
        if _without_epochs(state["run_config"]) != _without_epochs(run_config):
            raise ConfigError(
                f"{state_path}: was written by another configuration; use a new --out or "
                "--no-resume"
            )
        model.load_state_dict(state["model"], strict=False)
        optimiser.load_state_dict(state["optimiser"])
        history, start_epoch = list(state["history"]), int(state["epoch"]) + 1
        if state.get("criterion") == SELECTION:
            best_score, best_epoch = float(state["best_score"]), int(state["best_epoch"])
        logger.info("resuming %s at epoch %d", out, start_epoch)
    ddp: nn.Module = trained
    if world > 1:
        ddp = DistributedDataParallel(
            trained, device_ids=[device.index] if device.type == "cuda" else None
        )
    weights = _class_weights(train_samples.labels, config.balance_classes).to(device)
    if rank == 0:
        logger.info(
            "training on %d samples (%d images), validating on %d; world size %d",
            train_index.size,
            len(train_samples.image_shas),
            val_index.size,
            world,
        )
    for epoch in range(start_epoch, config.epochs):
        began = time.perf_counter()
        train_samples.set_epoch(epoch)
        ddp.train()
        if frozen:
            model.backbone.eval()
        total, count = 0.0, 0
        for inputs, labels in _epoch_batches(train, config.batch_size, rank, world):
            logits = ddp(*inputs)
            loss = functional.cross_entropy(logits, labels, weight=weights)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]  # torch stub
            optimiser.step()
            total += float(loss.detach()) * len(labels)
            count += len(labels)
            if on_batch is not None and rank == 0:
                on_batch(len(labels))
        summed = torch.tensor([total, float(count)], dtype=torch.float64)
        if world > 1:
            dist.all_reduce(summed)
        train_loss = float(summed[0]) / max(float(summed[1]), 1.0)
        val_image = val_edge = val_at_threshold = None
        threshold, val_auc, val_fp_half = 0.5, None, None
        if val_index.size:
            probs = _probabilities(trained, val, config.batch_size)
            val_edges = edge_keys(
                val_index.columns["map"], val_index.columns["edge_index"].astype(np.int64)
            )
            evaluation = evaluate_samples("val", val_edges, val_samples.labels, probs)
            val_image, val_edge = evaluation.image, evaluation.edge
            _, edge_labels, edge_probs = edge_level(val_edges, val_samples.labels, probs)
            threshold = threshold_for_fp_rate(edge_labels, edge_probs, MAX_FP_RATE)
            val_auc = roc_auc(edge_labels, edge_probs)
            val_fp_half = fp_rate_at_recall(edge_labels, edge_probs, 0.5)
            val_at_threshold = binary_metrics(edge_labels, (edge_probs >= threshold).astype(int))
        report = EpochReport(epoch, train_loss, val_image, val_edge, time.perf_counter() - began)
        history.append(
            {
                "epoch": epoch,
                "train_loss": train_loss,
                "val_image": val_image.to_dict() if val_image else None,
                "val_edge": val_edge.to_dict() if val_edge else None,
                "threshold": threshold,
                "val_edge_at_threshold": val_at_threshold.to_dict() if val_at_threshold else None,
                "val_edge_auc": val_auc,
                "val_edge_fp_rate_at_half_recall": val_fp_half,
                "seconds": report.seconds,
            }
        )
        # Labels are mostly traversable, so plain accuracy at 0.5 would crown a constant
        # "traversable"; at the FP-limited threshold it weighs what the robot will run with.
        score = (
            val_at_threshold.accuracy + 1e-3 * val_at_threshold.balanced_accuracy
            if val_at_threshold is not None
            else float(epoch)
        )
        if rank == 0:
            if score > best_score:
                best_score, best_epoch = score, epoch
                _save(
                    out,
                    model,
                    backbone_weights,
                    index,
                    run_config,
                    meta,
                    history,
                    world,
                    best_epoch,
                )
            torch.save(
                {
                    "run_config": run_config,
                    "model": model_state(model),
                    "optimiser": optimiser.state_dict(),
                    "history": history,
                    "epoch": epoch,
                    "best_score": best_score,
                    "best_epoch": best_epoch,
                    "criterion": SELECTION,
                },
                state_path,
            )
            if on_epoch is not None:
                on_epoch(report)
    fitness = None
    if rank == 0:
        fitness = _write_stats(out, index, history, world, best_epoch, meta)
    if world > 1:
        dist.barrier()
    return TrainResult(out, history, world, best_epoch, fitness)


def _initial_model(init: InitModel, trav: TravConfig, backbone_weights: Path | None) -> TravModel:
    """The init checkpoint's model, to fine-tune; its architecture must be ``trav``."""
    loaded = load_trav_checkpoint(init.path, backbone_weights=backbone_weights)
    if loaded.model.config != trav:
        raise ConfigError(
            f"{init.path}: its architecture {loaded.model.config.to_dict()} differs from the "
            f"run's {trav.to_dict()}; a fine-tuning run keeps the init model's"
        )
    logger.info("fine-tuning from %s (%s)", init.name, init.path)
    return loaded.model


def _lineage(index: TravIndex, init: InitModel | None) -> dict[str, object]:
    """Where the model comes from: its parent (None when trained anew) and its label snapshot."""
    return {
        "parent": init.to_dict() if init is not None else None,
        "label_snapshot_id": index.info.get("label_snapshot_id"),
    }


def _without_epochs(run_config: dict[str, dict[str, object]]) -> dict[str, dict[str, object]]:
    """The run config that a resumed run must share (it may run more epochs)."""
    return run_config | {"train": {k: v for k, v in run_config["train"].items() if k != "epochs"}}


def _provenance(index: TravIndex) -> dict[str, object]:
    return {
        "dataset": str(index.root.resolve()),
        "label_snapshot_id": index.info.get("label_snapshot_id"),
        "annotators": index.info.get("annotators"),
        "maps": {
            name: {"site": m["site"], "split": m["split"]}
            for name, m in cast(dict[str, dict[str, object]], index.info["maps"]).items()
        },
        "balance": index.info.get("balance"),
    }


def _save(
    out: Path,
    model: TravModel,
    backbone_weights: Path | None,
    index: TravIndex,
    run_config: dict[str, dict[str, object]],
    meta: dict[str, object] | None,
    history: list[dict[str, object]],
    world: int,
    best_epoch: int,
) -> None:
    save_trav_checkpoint(
        out,
        model,
        backbone_weights=backbone_weights,
        meta={"train": run_config["train"], "data": _provenance(index)} | (meta or {}),
        stats={
            "history": history,
            "world_size": world,
            "best_epoch": best_epoch,
            # eval's default threshold, already right should the run stop before its end
            "threshold": next((h["threshold"] for h in history if h["epoch"] == best_epoch), 0.5),
            "lineage": (meta or {}).get("lineage"),
        },
    )


def _write_stats(
    out: Path,
    index: TravIndex,
    history: list[dict[str, object]],
    world: int,
    best_epoch: int,
    meta: dict[str, object],
) -> Fitness:
    """Write the finished run's stats.json, with the verdict on its validation; the verdict."""
    import json

    best = next((h for h in history if h["epoch"] == best_epoch), None)
    fitness = judge_fitness(best)
    if fitness.is_fit is False:
        logger.warning(
            "%s is NOT FIT TO DRIVE: %s; label more untraversable edges, fine-tune from a "
            "trained model (--init), or validate on other maps",
            out,
            "; ".join(fitness.reasons),
        )
    elif fitness.is_fit is None:
        logger.warning("%s: fitness to drive not judged: %s", out, "; ".join(fitness.reasons))
    stats = {
        "history": history,
        "world_size": world,
        "best_epoch": best_epoch,
        "best": best,
        "threshold": best["threshold"] if best else 0.5,
        "data": _provenance(index),
        "lineage": meta.get("lineage"),
        "validation": {
            "maps": sorted(
                name
                for name, m in cast(dict[str, dict[str, object]], index.info["maps"]).items()
                if m["split"] == Split.VAL.value
            )
        }
        | cast(dict[str, object], meta.get("validation") or {}),
        "fitness": fitness.to_dict(),
        "warnings": list(fitness.reasons),
    }
    (out / "stats.json").write_text(json.dumps(stats, indent=2, default=str))
    return fitness
