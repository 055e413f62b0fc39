"""Trav_θ checkpoints: a folder of config.json, weights.safetensors and stats.json.

``config.json`` holds the format version, the architecture (:class:`TravConfig`), the backbone's
name, weights digest and (for DINOv2) the weights file it was trained on, plus the training
config and dataset provenance. ``weights.safetensors`` holds the head, and the backbone too when
it was trained (the small CNN); a frozen DINOv2 is re-read from its own file and must have the
recorded digest. Loading checks the version and every key (``strict=True``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import torch

from models.backbones.base import PatchEncoder
from models.backbones.dinov2 import load_state_strictly
from models.trav.config import BackboneKind, TravConfig
from models.trav.network import TravModel, build_backbone
from topomap.errors import CheckpointError, ConfigError

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.safetensors"
STATS_FILE = "stats.json"


@dataclass(frozen=True, slots=True)
class LoadedTrav:
    """A checkpoint read back."""

    model: TravModel
    """In eval mode."""
    config: dict[str, object]
    """The whole config.json."""
    stats: dict[str, object]
    """The whole stats.json."""
    path: Path


def _stores_backbone(config: TravConfig) -> bool:
    return config.backbone is BackboneKind.SMALL or not config.is_backbone_frozen


def model_state(model: TravModel) -> dict[str, torch.Tensor]:
    """The tensors a checkpoint keeps: the head, and the backbone unless it is a frozen DINOv2."""
    state = model.state_dict()
    if not _stores_backbone(model.config):
        state = {k: v for k, v in state.items() if not k.startswith("backbone.")}
    return {k: v.detach().contiguous().clone() for k, v in state.items()}


def save_trav_checkpoint(
    path: Path,
    model: TravModel,
    *,
    backbone_weights: Path | None,
    meta: dict[str, object],
    stats: dict[str, object],
) -> None:
    """Write a checkpoint folder (created if needed; files replaced).

    Args:
        path: The folder.
        model: The trained model.
        backbone_weights: The DINOv2 file the model was trained on (None for ``small``).
        meta: More JSON for config.json (training config, dataset, label snapshot id).
        stats: JSON for stats.json (metrics per epoch, class balance).
    """
    from safetensors.torch import save_file

    path.mkdir(parents=True, exist_ok=True)
    encoder = cast(PatchEncoder, model.backbone)  # checked in TravModel
    config = {
        "format_version": FORMAT_VERSION,
        "kind": "trav",
        "trav": model.config.to_dict(),
        "backbone": {
            "name": encoder.name,
            "version": encoder.version,
            "weights": str(backbone_weights.resolve()) if backbone_weights else None,
        },
    } | meta
    save_file(model_state(model), str(path / WEIGHTS_FILE))
    (path / CONFIG_FILE).write_text(json.dumps(config, indent=2, default=str))
    (path / STATS_FILE).write_text(json.dumps(stats, indent=2, default=str))
    logger.info("saved Trav checkpoint to %s", path)


def read_checkpoint_config(path: Path) -> dict[str, object]:
    """config.json of a checkpoint folder, version-checked.

    Raises:
        CheckpointError: missing folder/file or another format version or kind.
    """
    config_path = path / CONFIG_FILE
    if not config_path.is_file():
        raise CheckpointError(f"{path}: not a checkpoint folder (no {CONFIG_FILE})")
    config = json.loads(config_path.read_text())
    if not isinstance(config, dict):
        raise CheckpointError(f"{config_path}: not a JSON object")
    if config.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{config_path}: format_version={config.get('format_version')!r}, expected "
            f"{FORMAT_VERSION}"
        )
    if config.get("kind") != "trav":
        raise CheckpointError(f"{config_path}: kind={config.get('kind')!r}, expected 'trav'")
    return config


def load_trav_checkpoint(path: Path, *, backbone_weights: Path | None = None) -> LoadedTrav:
    """Rebuild the model of a checkpoint folder.

    Args:
        path: The folder.
        backbone_weights: DINOv2 weights to use instead of the recorded path (same digest).

    Raises:
        CheckpointError: bad version, missing/unexpected keys, or DINOv2 weights whose digest
            differs from the one trained on.
    """
    from safetensors.torch import load_file

    config = read_checkpoint_config(path)
    try:
        trav = TravConfig.from_dict(dict(config["trav"]))  # type: ignore[call-overload]
    except (ConfigError, KeyError, TypeError) as err:
        raise CheckpointError(f"{path / CONFIG_FILE}: bad 'trav' section: {err}") from err
    backbone_meta = config.get("backbone")
    if not isinstance(backbone_meta, dict):
        raise CheckpointError(f"{path / CONFIG_FILE}: no 'backbone' section")
    weights = backbone_weights
    if weights is None and backbone_meta.get("weights"):
        weights = Path(str(backbone_meta["weights"]))
    if trav.backbone is BackboneKind.SMALL:  # its weights are in the checkpoint
        backbone = build_backbone(trav, None, is_random_init=True)
    else:
        backbone = build_backbone(trav, weights)
    model = TravModel(trav, backbone)
    weights_path = path / WEIGHTS_FILE
    if not weights_path.is_file():
        raise CheckpointError(f"{path}: missing {WEIGHTS_FILE}")
    state = load_file(str(weights_path))
    if _stores_backbone(trav):
        load_state_strictly(model, state, weights_path)
    else:
        load_state_strictly(model.head, _strip(state, "head.", weights_path), weights_path)
        version = cast(PatchEncoder, backbone).version
        if version != backbone_meta.get("version"):
            raise CheckpointError(
                f"{weights}: DINOv2 weights digest {version} differs from "
                f"{backbone_meta.get('version')} that {path} was trained on"
            )
    model.eval()
    stats_path = path / STATS_FILE
    stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
    return LoadedTrav(model=model, config=config, stats=stats, path=path)


def _strip(state: dict[str, torch.Tensor], prefix: str, source: Path) -> dict[str, torch.Tensor]:
    foreign = sorted(k for k in state if not k.startswith(prefix))
    if foreign:
        raise CheckpointError(f"{source}: unexpected keys {foreign}")
    return {k[len(prefix) :]: v for k, v in state.items()}
