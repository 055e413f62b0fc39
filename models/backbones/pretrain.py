"""Pre-training of the small encoder on simulator renderings with dense per-patch targets.

The data is a folder from ``topomap sim backbone-data``: ``info.json`` and one ``site-SEED.npz``
shard per site with ``images`` (N, 224, 224, 3) uint8 and, per patch of the 16 x 16 grid,
``class_fraction`` (N, 16, 16, K), ``log_depth``, ``depth_valid``, ``safe`` and ``safe_valid``
(N, 16, 16). Three linear heads read each token::

    images (B, 3, 224, 224) --SmallEncoder--> tokens (B, 256, C)
      --linear C->K--> class logits (B, 256, K)   soft cross-entropy with class_fraction
      --linear C->1--> log depth (B, 256)         L1, weighted by depth_valid
      --linear C->1--> safe logit (B, 256)        BCE with safe, weighted by safe_valid

Validation holds out whole sites. Only the encoder is kept (:func:`save_small_encoder`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import torch
from torch import nn
from torch.nn import functional

from models.backbones.small import SmallEncoder, SmallLayout, save_small_encoder
from models.datasets.patches import PatchDataError, read_patch_info
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

TARGET_KEYS = ("class_fraction", "log_depth", "depth_valid", "safe", "safe_valid")


@dataclass(frozen=True, slots=True)
class PretrainConfig:
    """How the small encoder is pre-trained."""

    embed_dim: int = 64
    """C, the token width."""
    stem_width: int = 32
    """Channels of the encoder's 7 px stem (:class:`SmallLayout`)."""
    fine_blocks: int = 0
    """Residual blocks on the 7 px grid."""
    blocks: int = 2
    """Residual blocks on the 14 px patch grid."""
    epochs: int = 6
    batch_size: int = 32
    learning_rate: float = 2e-3
    """Peak AdamW learning rate (cosine decay over the run)."""
    weight_decay: float = 1e-4
    val_sites: int = 8
    """The last sites (by seed) held out for validation."""
    class_weight: float = 1.0
    depth_weight: float = 1.0
    safe_weight: float = 2.0
    """Safety is what Trav_θ needs most."""
    is_augmented: bool = True
    """Random horizontal flips (image and targets) and brightness in [0.8, 1.2]."""
    seed: int = 0
    init_seed: int = 0
    """Seed of the encoder's initialisation."""

    def __post_init__(self) -> None:
        _ = self.layout  # raises ConfigError for a bad width or block count
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"PretrainConfig.{name}={getattr(self, name)} must be >= 1")
        if self.val_sites < 0:
            raise ConfigError(f"val_sites={self.val_sites} must be >= 0")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ConfigError(f"learning_rate={self.learning_rate!r} must be positive")

    @property
    def layout(self) -> SmallLayout:
        """The encoder's layout."""
        return SmallLayout(self.embed_dim, self.stem_width, self.fine_blocks, self.blocks)


class PatchArrays(NamedTuple):
    """Images and targets of some sites, in memory."""

    images: npt.NDArray[np.uint8]
    """(N, 224, 224, 3)."""
    targets: dict[str, npt.NDArray[np.float16]]
    """:data:`TARGET_KEYS` -> (N, 16, 16, K) or (N, 16, 16)."""
    seeds: npt.NDArray[np.int64]
    """(N,) site seed of each image."""


class PatchData(NamedTuple):
    """A pre-training data folder: its info, digest and the training / validation arrays."""

    classes: tuple[str, ...]
    digest: str
    train: PatchArrays
    val: PatchArrays | None


def _concat(parts: list[dict[str, npt.NDArray[np.generic]]], seeds: list[int]) -> PatchArrays:
    return PatchArrays(
        images=np.concatenate([p["images"] for p in parts]).astype(np.uint8),
        targets={k: np.concatenate([p[k] for p in parts]).astype(np.float16) for k in TARGET_KEYS},
        seeds=np.concatenate(
            [
                np.full(len(p["images"]), s, dtype=np.int64)
                for p, s in zip(parts, seeds, strict=True)
            ]
        ),
    )


def load_patch_data(root: Path, val_sites: int) -> PatchData:
    """Read every shard; the last ``val_sites`` sites by seed form the validation split.

    Raises:
        PatchDataError: no or another-version ``info.json``, a missing shard or array, or fewer
            sites than ``val_sites + 1``.
    """
    info = read_patch_info(root)
    path = root / "info.json"
    shards = sorted(info.get("shards", []), key=lambda s: int(s["seed"]))
    if len(shards) < val_sites + 1:
        raise PatchDataError(
            path, f"{len(shards)} sites; need more than the {val_sites} held out for validation"
        )
    parts: list[dict[str, npt.NDArray[np.generic]]] = []
    for shard in shards:
        file = root / str(shard["file"])
        try:
            with np.load(file) as npz:
                missing = sorted({"images", *TARGET_KEYS} - set(npz.files))
                if missing:
                    raise PatchDataError(file, f"arrays {missing} missing; found {npz.files}")
                parts.append({k: npz[k] for k in ("images", *TARGET_KEYS)})
        except (OSError, ValueError) as err:
            raise PatchDataError(file, f"unreadable shard: {err}") from err
    seeds = [int(s["seed"]) for s in shards]
    cut = len(parts) - val_sites
    return PatchData(
        classes=tuple(str(c) for c in info["classes"]),
        digest=str(info.get("digest", "")),
        train=_concat(parts[:cut], seeds[:cut]),
        val=_concat(parts[cut:], seeds[cut:]) if val_sites else None,
    )


class PretrainModel(nn.Module):
    """SmallEncoder + per-patch linear heads (see the module docstring for shapes)."""

    def __init__(self, encoder: SmallEncoder, num_classes: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.classes = nn.Linear(encoder.embed_dim, num_classes)
        self.depth = nn.Linear(encoder.embed_dim, 1)
        self.safe = nn.Linear(encoder.embed_dim, 1)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-patch predictions of images (B, 3, 224, 224) RGB in [0, 1].

        Returns:
            ``class_logits`` (B, 256, K), ``log_depth`` (B, 256), ``safe_logit`` (B, 256).
        """
        tokens = self.encoder.encode(images)
        return {
            "class_logits": self.classes(tokens),
            "log_depth": self.depth(tokens).squeeze(-1),
            "safe_logit": self.safe(tokens).squeeze(-1),
        }


def pretrain_losses(
    outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor], config: PretrainConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """Weighted sum of the three losses, and each of them.

    Args:
        outputs: from :meth:`PretrainModel.forward`.
        targets: :data:`TARGET_KEYS` as float tensors flattened over patches: (B, 256, K) and
            (B, 256).
        config: the loss weights.
    """
    log_p = functional.log_softmax(outputs["class_logits"], dim=-1)
    class_loss = -(targets["class_fraction"] * log_p).sum(-1).mean()
    w_depth = targets["depth_valid"]
    depth_loss = (w_depth * (outputs["log_depth"] - targets["log_depth"]).abs()).sum() / (
        w_depth.sum().clamp_min(1.0)
    )
    w_safe = targets["safe_valid"]
    bce = functional.binary_cross_entropy_with_logits(
        outputs["safe_logit"], targets["safe"], reduction="none"
    )
    safe_loss = (w_safe * bce).sum() / w_safe.sum().clamp_min(1.0)
    total = (
        config.class_weight * class_loss
        + config.depth_weight * depth_loss
        + config.safe_weight * safe_loss
    )
    return total, {
        "class": float(class_loss.detach()),
        "depth": float(depth_loss.detach()),
        "safe": float(safe_loss.detach()),
    }


def _batch(
    arrays: PatchArrays,
    index: npt.NDArray[np.int64],
    rng: np.random.Generator | None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Images (B, 3, 224, 224) in [0, 1] and targets flattened over patches; augmented if rng."""
    images = torch.from_numpy(arrays.images[index]).permute(0, 3, 1, 2).float() / 255.0
    targets = {
        k: torch.from_numpy(arrays.targets[k][index].astype(np.float32)) for k in TARGET_KEYS
    }
    if rng is not None:
        flip = torch.from_numpy(rng.uniform(size=len(index)) < 0.5)
        images[flip] = images[flip].flip(-1)
        for k, v in targets.items():
            targets[k][flip] = v[flip].flip(2)  # patch columns: (B, 16, 16[, K])
        gain = torch.from_numpy(rng.uniform(0.8, 1.2, size=(len(index), 1, 1, 1))).float()
        images = (images * gain).clamp(0.0, 1.0)
    flat = {k: v.reshape(len(index), 256, *v.shape[3:]) for k, v in targets.items()}
    return images, flat


def evaluate_pretrain(
    model: PretrainModel, arrays: PatchArrays, config: PretrainConfig
) -> dict[str, float]:
    """Validation losses and patch metrics.

    Class accuracy is the argmax against the dominant class; safe accuracy and false-positive
    rate (unsafe patches predicted safe) count patches whose ground is mostly on the site and
    judge a patch safe when most of its ground is.
    """
    model.eval()
    sums: dict[str, float] = {}
    hits = total = tp_unsafe = n_unsafe = safe_hits = safe_total = 0.0
    count = 0
    with torch.no_grad():
        for start in range(0, len(arrays.images), 64):
            index = np.arange(start, min(start + 64, len(arrays.images)), dtype=np.int64)
            images, targets = _batch(arrays, index, None)
            outputs = model(images)
            _, parts = pretrain_losses(outputs, targets, config)
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v * len(index)
            count += len(index)
            pred = outputs["class_logits"].argmax(-1)
            hits += float((pred == targets["class_fraction"].argmax(-1)).sum())
            total += pred.numel()
            known = targets["safe_valid"] > 0.5
            is_safe = targets["safe"] > 0.5
            said_safe = outputs["safe_logit"] > 0
            safe_hits += float(((said_safe == is_safe) & known).sum())
            safe_total += float(known.sum())
            n_unsafe += float((~is_safe & known).sum())
            tp_unsafe += float((said_safe & ~is_safe & known).sum())
    metrics = {f"val_{k}_loss": v / max(count, 1) for k, v in sums.items()}
    metrics["val_class_accuracy"] = hits / max(total, 1.0)
    metrics["val_safe_accuracy"] = safe_hits / max(safe_total, 1.0)
    metrics["val_safe_fp_rate"] = tp_unsafe / max(n_unsafe, 1.0)
    metrics["val_unsafe_patches"] = n_unsafe
    return metrics


class EpochReport(NamedTuple):
    """One epoch of pre-training."""

    epoch: int
    train_loss: float
    metrics: dict[str, float]
    seconds: float


class PretrainResult(NamedTuple):
    """What :func:`pretrain_backbone` produced."""

    path: Path
    encoder: SmallEncoder
    metrics: dict[str, float]
    best_epoch: int


def pretrain_backbone(
    data: Path,
    out: Path,
    config: PretrainConfig | None = None,
    on_batch: Callable[[int], None] | None = None,
    on_epoch: Callable[[EpochReport], None] | None = None,
) -> PretrainResult:
    """Pre-train a SmallEncoder on ``data`` and save the epoch best on validation to ``out``.

    The best epoch has the lowest weighted validation loss (the last epoch without validation
    sites). ``out`` gets the safetensors weights; ``out`` with suffix ``.json`` the resolved
    config and metrics.

    Raises:
        PatchDataError: unusable data folder.
    """
    config = config or PretrainConfig()
    loaded = load_patch_data(data, config.val_sites)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = PretrainModel(
        SmallEncoder(config.embed_dim, seed=config.init_seed, layout=config.layout),
        len(loaded.classes),
    )
    optimiser = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    n = len(loaded.train.images)
    steps = config.epochs * math.ceil(n / config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=config.learning_rate, total_steps=steps, pct_start=0.1
    )
    best: tuple[float, int, dict[str, torch.Tensor], dict[str, float]] | None = None
    for epoch in range(config.epochs):
        started = time.perf_counter()
        model.train()
        order = rng.permutation(n)
        loss_sum = 0.0
        for start in range(0, n, config.batch_size):
            index = order[start : start + config.batch_size].astype(np.int64)
            images, targets = _batch(loaded.train, index, rng if config.is_augmented else None)
            loss, _ = pretrain_losses(model(images), targets, config)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            optimiser.step()
            schedule.step()
            loss_sum += float(loss.detach()) * len(index)
            if on_batch is not None:
                on_batch(len(index))
        metrics = {"train_loss": loss_sum / n}
        if loaded.val is not None:
            metrics |= evaluate_pretrain(model, loaded.val, config)
            score = (
                config.class_weight * metrics["val_class_loss"]
                + config.depth_weight * metrics["val_depth_loss"]
                + config.safe_weight * metrics["val_safe_loss"]
            )
        else:
            score = -float(epoch)
        report = EpochReport(epoch, metrics["train_loss"], metrics, time.perf_counter() - started)
        logger.info("pretrain epoch %d: %s", epoch, metrics)
        if on_epoch is not None:
            on_epoch(report)
        if best is None or score < best[0]:
            state = {k: v.detach().clone() for k, v in model.encoder.state_dict().items()}
            best = (score, epoch, state, metrics)
    assert best is not None  # epochs >= 1
    _, best_epoch, state, metrics = best
    model.encoder.load_state_dict(state)
    train_seeds = sorted({int(s) for s in loaded.train.seeds})
    val_seeds = sorted({int(s) for s in loaded.val.seeds}) if loaded.val is not None else []
    metadata = {
        "data_digest": loaded.digest,
        "classes": list(loaded.classes),
        "train_sites": f"{train_seeds[0]}-{train_seeds[-1]} ({len(train_seeds)})",
        "val_sites": f"{val_seeds[0]}-{val_seeds[-1]} ({len(val_seeds)})" if val_seeds else "",
        "images": {"train": n, "val": 0 if loaded.val is None else len(loaded.val.images)},
        "best_epoch": best_epoch,
        "metrics": {k: round(v, 5) for k, v in metrics.items()},
        "config": asdict(config),
    }
    save_small_encoder(model.encoder, out, metadata)
    out.with_suffix(".json").write_text(json.dumps(metadata, indent=2, sort_keys=True))
    logger.info(
        "saved small encoder %s (epoch %d, version %s)", out, best_epoch, model.encoder.version
    )
    return PretrainResult(out, model.encoder, metrics, best_epoch)
