"""Training of π_θ on an exported BC dataset: masked MSE, validation, resumable checkpoints.

An output folder holds the best checkpoint by validation loss (``config.json``,
``weights.safetensors``, ``stats.json``), ``train_config.json`` (both configs, the dataset path),
``metrics.jsonl`` (one line per epoch), ``epochs/NN/`` (each epoch's checkpoint, to choose
one by closed-loop success instead of by the loss) and ``last/`` (the latest epoch's weights
and optimiser state, from which a rerun resumes).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import torch
from torch.utils.data import DataLoader

from models.backbones.base import PatchEncoder
from models.datasets.bc import (
    BCDatasetFiles,
    BCWindows,
    load_bc_dataset,
    split_episodes_for_validation,
)
from models.policy.config import BCConfig, TrainConfig
from models.policy.network import build_backbone
from models.policy.policy import BCPolicy, load_policy, save_policy
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class TrainResult:
    """What a training run achieved."""

    out_dir: Path
    epochs_run: int
    best_val_loss: float
    last_train_loss: float
    train_windows: int
    val_windows: int
    seconds: float


def cache_tokens(
    files: BCDatasetFiles, policy: BCPolicy, folder: Path, batch_size: int = 64
) -> dict[str, npt.NDArray[np.float16]]:
    """Patch tokens of every frame of a frozen backbone, computed once and kept on disk.

    The cache lives in ``folder / <backbone version>`` as one ``(N, P, C)`` float16 array per
    camera; a cache of the same backbone version is reused.

    Raises:
        ConfigError: the policy's backbone is trained (its tokens change every step).
    """
    if not policy.config.is_backbone_frozen:
        raise ConfigError("token caching needs a frozen backbone (freeze_backbone=True)")
    encoder = policy.network.encoder
    version = cast(PatchEncoder, encoder.backbone).version
    target = folder / version
    out: dict[str, npt.NDArray[np.float16]] = {}
    for camera in policy.config.cameras:
        path = target / f"{camera}.npy"
        images = files.images[camera]
        if path.is_file():
            cached = np.load(path, mmap_mode="r")
            if len(cached) == len(images):
                out[camera] = cached
                continue
        target.mkdir(parents=True, exist_ok=True)
        rows: list[npt.NDArray[np.float16]] = []
        with torch.no_grad():
            for start in range(0, len(images), batch_size):
                chunk = np.ascontiguousarray(
                    images[start : start + batch_size].transpose(0, 3, 1, 2)
                )
                rows.append(encoder.tokens(torch.from_numpy(chunk)).numpy().astype(np.float16))
        tmp = target / f"{camera}.tmp.npy"
        np.save(tmp, np.concatenate(rows))
        tmp.replace(path)
        out[camera] = np.load(path, mmap_mode="r")
        logger.info("cached %d token sets of camera %s in %s", len(images), camera, path)
    return out


def parameter_groups(policy: BCPolicy, train: TrainConfig) -> list[dict[str, object]]:
    """The optimiser's parameter groups (frozen parameters are in neither).

    The trained backbone learns at ``backbone_lr_scale`` times ``learning_rate``, the reduction
    and fusion layers at ``learning_rate``.
    """
    backbone = {id(p) for p in policy.network.encoder.backbone.parameters()}
    trained = [p for p in policy.parameters() if p.requires_grad]
    rest = [p for p in trained if id(p) not in backbone]
    tuned = [p for p in trained if id(p) in backbone]
    groups: list[dict[str, object]] = [{"params": rest, "lr": train.learning_rate}]
    if tuned:
        groups.append({"params": tuned, "lr": train.learning_rate * train.backbone_lr_scale})
    return groups


def _without_epochs(train: dict[str, object]) -> dict[str, object]:
    """The settings that must match to resume; fields newer than the run take their defaults."""
    full = {**TrainConfig().to_dict(), **train}
    return {k: v for k, v in full.items() if k != "epochs"}


def _evaluate(policy: BCPolicy, loader: DataLoader[dict[str, torch.Tensor]]) -> dict[str, float]:
    policy.eval()
    totals: dict[str, float] = {}
    count = 0
    with torch.no_grad():
        for batch in loader:
            _, metrics = policy(batch)
            n = len(batch["actions"])
            for key, value in metrics.items():
                totals[key] = totals.get(key, 0.0) + value * n
            count += n
    return {k: v / max(count, 1) for k, v in totals.items()}


def train_bc_policy(
    dataset_dir: Path,
    out_dir: Path,
    config: BCConfig,
    train: TrainConfig,
    *,
    weights: Path | None = None,
    resume: bool = True,
    on_batch: Callable[[int, float], None] | None = None,
) -> TrainResult:
    """Train π_θ on the folder ``dataset_dir`` and write checkpoints under ``out_dir``.

    Args:
        dataset_dir: an exported BC dataset (see :func:`models.datasets.bc.export_bc_dataset`).
        out_dir: run folder; an earlier run there with the same configs is resumed.
        config: architecture (cameras must be in the dataset).
        train: optimisation settings.
        weights: DINOv2 weights for the ``dinov2-s14`` backbone.
        resume: continue from ``out_dir/last`` when present.
        on_batch: called with (batches done this epoch, batch loss), for progress bars.

    Raises:
        ConfigError: ``out_dir`` holds a run with other configs, or there is nothing to train on.
        BCDatasetError: the dataset folder is unusable.
    """
    started = time.perf_counter()
    files = load_bc_dataset(dataset_dir)
    if int(files.info["image_size_px"]) != config.image_size_px:  # type: ignore[call-overload]  # JSON int
        raise ConfigError(
            f"{dataset_dir}: images are {files.info['image_size_px']} px but "
            f"BCConfig.image_size_px={config.image_size_px}"
        )
    train_eps, val_eps = split_episodes_for_validation(files, train.val_fraction, train.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_config = {
        "policy": config.to_dict(),
        "train": train.to_dict(),
        "dataset": str(dataset_dir),
        "train_episodes": train_eps,
        "val_episodes": val_eps,
    }
    config_path = out_dir / "train_config.json"
    last = out_dir / "last"
    start_epoch = 0
    best = math.inf
    generator = torch.Generator().manual_seed(train.seed)
    if resume and (last / "train_state.pt").is_file() and config_path.is_file():
        earlier = json.loads(config_path.read_text())
        if earlier["policy"] != run_config["policy"] or _without_epochs(earlier["train"]) != (
            _without_epochs(train.to_dict())
        ):
            raise ConfigError(
                f"{out_dir}: holds a run with other settings ({config_path}); choose a new "
                f"--out or pass --no-resume"
            )
        policy = load_policy(last, weights)
        state = torch.load(last / "train_state.pt", map_location="cpu", weights_only=True)
        start_epoch = int(state["epoch"])
        best = float(state["best_val_loss"])
        logger.info("resuming %s at epoch %d (best val loss %.4f)", out_dir, start_epoch, best)
    else:
        policy = BCPolicy(config, build_backbone(config, weights), files.stats)
        state = None
    config_path.write_text(json.dumps(run_config, indent=2))
    tokens = cache_tokens(files, policy, out_dir / "tokens") if config.is_backbone_frozen else None
    train_set = BCWindows(
        files, config, train_eps, include_flagged=train.include_flagged, seed=train.seed,
        tokens=tokens, past_action_dropout=train.past_action_dropout,
        min_goal_m=train.min_goal_m, goal_noise_m=train.goal_noise_m,
        detour_weight=train.detour_weight,
    )  # fmt: skip
    val_set = BCWindows(
        files, config, val_eps, include_flagged=False, seed=train.seed + 1, tokens=tokens,
        min_goal_m=train.min_goal_m,
    )  # fmt: skip
    if len(train_set) == 0:
        raise ConfigError(f"{dataset_dir}: no training windows in episodes {train_eps}")
    optimiser = torch.optim.AdamW(
        parameter_groups(policy, train), lr=train.learning_rate, weight_decay=train.weight_decay
    )
    if state is not None:
        optimiser.load_state_dict(state["optimiser"])
    train_loader = DataLoader(
        train_set, batch_size=train.batch_size, shuffle=True, generator=generator,
        num_workers=train.num_workers, drop_last=len(train_set) > train.batch_size,
    )  # fmt: skip
    val_loader = DataLoader(val_set, batch_size=train.batch_size, num_workers=train.num_workers)
    train_loss = math.nan
    for epoch in range(start_epoch, train.epochs):
        policy.train()
        train_set.set_epoch(epoch)
        total, count = 0.0, 0
        for i, batch in enumerate(train_loader):
            loss, _ = policy(batch)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch["actions"])
            count += len(batch["actions"])
            if on_batch is not None:
                on_batch(i + 1, float(loss.detach()))
        train_loss = total / max(count, 1)
        val = _evaluate(policy, val_loader) if len(val_set) else {"loss": train_loss}
        record = {
            "epoch": epoch + 1,
            "train_loss": train_loss,
            **{f"val_{k}": v for k, v in val.items()},
        }
        with (out_dir / "metrics.jsonl").open("a") as stream:
            stream.write(json.dumps(record) + "\n")
        logger.info(
            "epoch %d/%d: train loss %.4f, val loss %.4f", epoch + 1, train.epochs, train_loss,
            val["loss"],
        )  # fmt: skip
        extra = {"dataset": str(dataset_dir), "epoch": epoch + 1, "val_loss": val["loss"]}
        if val["loss"] < best:
            best = val["loss"]
            save_policy(policy, out_dir, extra)
        save_policy(policy, last, extra)
        save_policy(policy, out_dir / "epochs" / f"{epoch + 1:02d}", extra)
        torch.save(
            {"epoch": epoch + 1, "best_val_loss": best, "optimiser": optimiser.state_dict()},
            last / "train_state.pt",
        )
    seconds = time.perf_counter() - started
    logger.info("trained %s: best val loss %.4f in %.0f s", out_dir, best, seconds)
    return TrainResult(
        out_dir, train.epochs - start_epoch, best, train_loss, len(train_set), len(val_set), seconds
    )
