"""The π_θ inference contract (chunk -> first action) and its checkpoint folder.

``forward(batch) -> (loss, metrics)`` for training (masked MSE over the chunk);
``predict_chunk(obs) -> (B, ℓ, 2)`` under ``torch.no_grad()``; ``select_action(obs) -> (B, 2)``
executes only the first action of each chunk (LeRobot's ``n_action_steps = 1``, MPC style);
``reset()`` on each new goal.

A checkpoint is a folder of ``config.json`` (format version and :class:`BCConfig`),
``weights.safetensors`` (the whole network, backbone included) and ``stats.json``. Folders
written before safetensors hold ``weights.pt`` instead, which still loads.
"""

from __future__ import annotations

import contextlib
import json
import logging
import pickle
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import cast

import torch
from torch import nn

from models.backbones.dinov2 import load_state_strictly
from models.policy.config import BCConfig
from models.policy.network import PolicyNetwork, Stats, build_backbone
from topomap.errors import CheckpointError

logger = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1
"""Version of the checkpoint folder layout."""
WEIGHTS_FILE = "weights.safetensors"
LEGACY_WEIGHTS_FILE = "weights.pt"
"""What :func:`save_policy` wrote before safetensors (still read)."""
OBS_KEYS = ("delta_poses", "past_actions", "obs_is_pad", "past_action_is_pad", "goal_robot")
"""Low-dimensional observation keys every call takes (besides ``images`` or ``codes``)."""


@contextlib.contextmanager
def autocast_context(precision: str) -> Iterator[None]:
    """CPU bfloat16 autocast for 'bf16', nothing for 'fp32'."""
    if precision == "bf16":
        with torch.autocast("cpu", dtype=torch.bfloat16):
            yield
    else:
        yield


class BCPolicy(nn.Module):
    """π_θ with the training and inference contract."""

    def __init__(self, config: BCConfig, backbone: nn.Module, stats: Stats | None = None) -> None:
        super().__init__()
        self.config = config
        self.network = PolicyNetwork(config, backbone, stats)
        self.stats: dict[str, dict[str, list[float]]] = {
            k: {kk: list(vv) for kk, vv in v.items()} for k, v in (stats or {}).items()
        }
        self.last_chunk: torch.Tensor | None = None
        """The chunk :meth:`select_action` last predicted, (B, ℓ, 2)."""

    def _chunk(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        lowdim = [obs[k] for k in OBS_KEYS]
        if "codes" in obs:
            return self.network.fuse(obs["codes"], *lowdim)
        if "tokens" in obs:  # cached tokens of a frozen backbone: (B, h, M, P, C)
            tokens = obs["tokens"]
            b, h, m = tokens.shape[:3]
            codes = self.network.encoder.from_tokens(tokens.reshape(b * h * m, *tokens.shape[3:]))
            return self.network.fuse(codes.reshape(b, h, m, -1), *lowdim)
        images = obs["images"]
        b, h, m = images.shape[:3]
        with autocast_context(self.config.precision if not self.training else "fp32"):
            codes = self.network.encode_images(images.reshape(b * h * m, *images.shape[3:]))
        return self.network.fuse(codes.to(torch.float32).reshape(b, h, m, -1), *lowdim)

    def forward(self, batch: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Masked MSE between the predicted chunk and ``batch['actions']`` (B, ℓ, 2).

        Returns:
            The loss and metrics: ``loss``, ``mse_v`` and ``mse_omega`` (per action component,
            over unpadded steps) and ``mse_first`` (of a_t only, what the robot executes).
        """
        predicted = self._chunk(batch)
        keep = (~batch["action_is_pad"]).to(predicted.dtype)[:, :, None]  # (B, ℓ, 1)
        error = (predicted - batch["actions"]) ** 2 * keep
        count = keep.sum().clamp_min(1.0)
        loss = error.sum() / count
        with torch.no_grad():
            per = error.sum(dim=(0, 1)) / count
            first = (error[:, 0].sum() / keep[:, 0].sum().clamp_min(1.0)) / 2
        return loss, {
            "loss": float(loss.detach()),
            "mse_v": float(per[0]),
            "mse_omega": float(per[1]),
            "mse_first": float(first),
        }

    @torch.no_grad()
    def predict_chunk(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The action chunk a_{t:t+ℓ}: (B, ℓ, 2) v m/s, omega rad/s.

        Args:
            obs: ``images`` (B, h, M, 3, S, S), cached backbone ``tokens`` (B, h, M, P, C) or
                precomputed ``codes`` (B, h, M, D), and
                ``delta_poses`` (B, h, 12), ``past_actions`` (B, h - 1, 2), ``obs_is_pad``
                (B, h), ``past_action_is_pad`` (B, h - 1), ``goal_robot`` (B, 3).
        """
        return self._chunk(obs)

    @torch.no_grad()
    def select_action(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """a_t, the first action of a freshly predicted chunk: (B, 2)."""
        chunk = self.predict_chunk(obs)
        self.last_chunk = chunk
        return chunk[:, 0]

    def reset(self) -> None:
        """Forget the last chunk (call on each new goal)."""
        self.last_chunk = None


def save_policy(policy: BCPolicy, folder: Path, extra: Mapping[str, object] | None = None) -> None:
    """Write ``policy`` as a checkpoint folder (created if needed; files replaced)."""
    folder.mkdir(parents=True, exist_ok=True)
    config = {
        "checkpoint_version": CHECKPOINT_VERSION,
        "kind": "bc",
        "config": policy.config.to_dict(),
        **(extra or {}),
    }
    from safetensors.torch import save_file

    tmp = folder / f"{WEIGHTS_FILE}.tmp"
    state = {k: v.detach().contiguous() for k, v in policy.network.state_dict().items()}
    save_file(state, str(tmp))
    tmp.replace(folder / WEIGHTS_FILE)
    (folder / LEGACY_WEIGHTS_FILE).unlink(missing_ok=True)
    (folder / "stats.json").write_text(json.dumps(policy.stats, indent=2))
    (folder / "config.json").write_text(json.dumps(config, indent=2))


def read_policy_config(folder: Path) -> tuple[BCConfig, dict[str, object]]:
    """The config of a checkpoint folder and the rest of its ``config.json``.

    Raises:
        CheckpointError: the folder or file is missing, or of another version or kind.
    """
    path = folder / "config.json"
    if not path.is_file():
        raise CheckpointError(f"{folder}: no config.json; not a BC checkpoint folder")
    data = json.loads(path.read_text())
    version = data.get("checkpoint_version")
    if version != CHECKPOINT_VERSION or data.get("kind") != "bc":
        raise CheckpointError(
            f"{path}: checkpoint_version={version!r}, kind={data.get('kind')!r}; expected "
            f"{CHECKPOINT_VERSION}, 'bc'"
        )
    return BCConfig.from_dict(cast(dict[str, object], data["config"])), data


def load_policy(folder: Path, weights: Path | None = None) -> BCPolicy:
    """A policy from a checkpoint folder, in eval mode, loaded with ``strict=True``.

    Args:
        folder: the checkpoint folder.
        weights: DINOv2 weights, to build the backbone's module tree before loading (the
            checkpoint then overwrites them with its own copy).

    Raises:
        CheckpointError: missing files, another version, or keys that do not match (listed).
    """
    config, _ = read_policy_config(folder)
    weights_path = folder / WEIGHTS_FILE
    if not weights_path.is_file():
        weights_path = folder / LEGACY_WEIGHTS_FILE
    if not weights_path.is_file():
        raise CheckpointError(f"{folder}: no {WEIGHTS_FILE} (nor an older {LEGACY_WEIGHTS_FILE})")
    stats_path = folder / "stats.json"
    stats = json.loads(stats_path.read_text()) if stats_path.is_file() else None
    if config.backbone == "dinov2-s14" and weights is None:
        from models.backbones.dinov2 import DinoV2Encoder

        backbone: nn.Module = DinoV2Encoder()
    else:
        backbone = build_backbone(config, weights)
    policy = BCPolicy(config, backbone, stats or None)
    try:
        state = _read_weights(weights_path)
    except (RuntimeError, OSError, ValueError) as err:
        raise CheckpointError(f"{weights_path}: cannot read: {err}") from err
    load_state_strictly(policy.network, state, weights_path)
    policy.eval()
    logger.info("loaded BC policy from %s (%s backbone)", folder, config.backbone)
    return policy


def _read_weights(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a weights file, safetensors or (older folders) a torch pickle."""
    if path.name == LEGACY_WEIGHTS_FILE:
        try:
            state: dict[str, torch.Tensor] = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as err:
            raise ValueError(str(err).splitlines()[0]) from err
        return state
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(path), device="cpu")
    except SafetensorError as err:
        raise ValueError(str(err)) from err
