"""π_θ as torch modules: a shared image encoder and an MLP that fuses history and goal.

Shapes, B windows of h frames from M cameras, S px images, P patches of C-wide tokens::

    images (B, h, M, 3, S, S) uint8 --reshape--> (B h M, 3, S, S) --/255, backbone--> (B h M, P, C)
      --1x1 convs C -> 100 -> 100 -> 10 (Trav_θ's reduction)--> (B h M, 10 P) --linear--> codes
      (B h M, D) --reshape--> (B, h M D)

    fusion input (B, h M D + 12 h + 2 (h - 1) + h + (h - 1) + 3):
      codes | normalised delta poses (B, h, 12) | normalised past actions (B, h - 1, 2) |
      padding flags (B, h), (B, h - 1) | normalised goal (B, 3)
      --MLP--> (B, 2 ℓ) --sigmoid, scale to [v_min, v_max] x [omega_min, omega_max]--> (B, ℓ, 2)

Image codes depend on one image only, so the runtime encodes each frame once and reuses its code
over the h steps it stays in the window (:meth:`PolicyNetwork.encode_images`,
:meth:`PolicyNetwork.fuse`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import cast

import torch
from torch import nn

from models.backbones.base import PatchEncoder
from models.policy.config import ACTION_DIM, DELTA_POSE_DIM, GOAL_DIM, BCConfig
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

Stats = Mapping[str, Mapping[str, list[float]]]
"""'delta_pose' / 'action' / 'goal' -> 'mean' / 'std' lists, as the dataset's stats.json."""


def build_backbone(
    config: BCConfig, weights: Path | None = None, *, is_random_init: bool = False
) -> nn.Module:
    """The PatchEncoder that ``config.backbone`` names.

    Args:
        config: the policy config.
        weights: DINOv2 ViT-S/14 weights (file or Hugging Face folder), required for
            ``dinov2-s14``; for ``small``, a file from ``topomap train backbone`` (default: the
            shipped ``data/backbones/small-sim.safetensors``, pre-trained on simulator
            renderings, when its width is ``config.embed_dim``; for another width there are
            no pre-trained weights and the seeded random initialisation is used, with a
            warning).
        is_random_init: ``small`` only: the random initialisation seeded by ``config.seed``
            instead of any weights file (for tests; a policy checkpoint overwrites it anyway).

    Raises:
        ConfigError: DINOv2 without weights; a small-backbone weights file that is missing or
            whose tensors or embed_dim do not fit.
        CheckpointError: unreadable or mismatched DINOv2 weights.
    """
    if config.backbone == "dinov2-s14":
        if weights is None:
            raise ConfigError(
                "backbone 'dinov2-s14' needs --weights FILE (dinov2_vits14_pretrain.pth or a "
                "facebook/dinov2-small folder); nothing is downloaded"
            )
        from models.backbones.dinov2 import load_dinov2

        return load_dinov2(weights)
    from models.backbones.small import (
        SMALL_SIM_WEIGHTS,
        SmallEncoder,
        load_small_encoder,
        read_small_metadata,
    )

    if weights is None and not is_random_init:
        shipped = read_small_metadata(SMALL_SIM_WEIGHTS).get("embed_dim")
        if shipped != config.embed_dim:
            logger.warning(
                "no pre-trained small backbone of width %d (%s has %s): using the seeded "
                "random initialisation",
                config.embed_dim,
                SMALL_SIM_WEIGHTS,
                shipped,
            )
            is_random_init = True
    if is_random_init:
        return SmallEncoder(config.embed_dim, seed=config.seed)
    return load_small_encoder(weights or SMALL_SIM_WEIGHTS, config.embed_dim)


class ImageEncoder(nn.Module):
    """Backbone, Trav_θ-style 1x1 conv reduction and a linear code: (N, 3, S, S) -> (N, D)."""

    def __init__(self, config: BCConfig, backbone: nn.Module) -> None:
        super().__init__()
        if not isinstance(backbone, PatchEncoder):
            raise TypeError(f"{type(backbone).__name__} is not a PatchEncoder")
        if backbone.embed_dim != config.embed_dim:
            raise ConfigError(
                f"BCConfig.embed_dim={config.embed_dim} but the {backbone.name} backbone gives "
                f"{backbone.embed_dim}-wide tokens"
            )
        self.backbone = backbone
        self.is_frozen = config.is_backbone_frozen
        if self.is_frozen:
            backbone.requires_grad_(False)
        with torch.no_grad():
            probe = torch.zeros(1, 3, config.image_size_px, config.image_size_px)
            num_patches = int(backbone.encode(probe).shape[1])
        dims = (config.embed_dim, *config.reduce_dims)
        layers: list[nn.Module] = []
        for i in range(len(dims) - 1):
            # A 1x1 conv over the patches is a linear layer on each token; nn.Linear on the
            # last axis computes the same and its backward is ~3x faster on CPU than Conv1d's.
            layers.append(nn.Linear(dims[i], dims[i + 1]))
            if i < len(dims) - 2:
                layers.append(nn.ReLU())
        self.reduce = nn.Sequential(*layers)
        self.code = nn.Linear(dims[-1] * num_patches, config.code_dim)
        self.num_patches = num_patches

    def tokens(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) uint8 or float in [0, 1] -> (N, P, C) backbone patch tokens."""
        pixels = images.to(torch.float32) / 255.0 if images.dtype == torch.uint8 else images
        encoder = cast(PatchEncoder, self.backbone)
        if self.is_frozen:
            with torch.no_grad():
                return encoder.encode(pixels)
        return encoder.encode(pixels)

    def from_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """(N, P, C) patch tokens (e.g. from a cache of a frozen backbone) -> (N, D) codes."""
        reduced = cast(torch.Tensor, self.reduce(tokens.to(torch.float32)))  # (N, P, 10)
        return torch.relu(self.code(reduced.transpose(1, 2).flatten(1)))  # channel-major

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) uint8 or float in [0, 1] -> (N, D) codes."""
        return self.from_tokens(self.tokens(images))


class PolicyNetwork(nn.Module):
    """π_θ(o_{t-h+1:t}, a_{t-h+1:t-1}, g) = a_{t:t+ℓ}; see the module docstring for shapes."""

    def __init__(self, config: BCConfig, backbone: nn.Module, stats: Stats | None = None) -> None:
        super().__init__()
        self.config = config
        self.encoder = ImageEncoder(config, backbone)
        h, m = config.history_len, config.num_cameras
        width = (
            h * m * config.code_dim
            + h * DELTA_POSE_DIM
            + (h - 1) * ACTION_DIM
            + h
            + (h - 1)
            + GOAL_DIM
        )

        # Dropout layers only when asked for, so that checkpoints without dropout keep their keys.
        def dense(width_in: int) -> list[nn.Module]:
            drop = [nn.Dropout(config.dropout)] if config.dropout > 0 else []
            return [*drop, nn.Linear(width_in, config.hidden_dim), nn.ReLU()]

        layers = dense(width)
        for _ in range(config.hidden_layers):
            layers += dense(config.hidden_dim)
        layers.append(nn.Linear(config.hidden_dim, config.action_horizon * ACTION_DIM))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("action_low", torch.tensor([config.v_min_mps, config.omega_min_radps]))
        self.register_buffer(
            "action_high", torch.tensor([config.v_max_mps, config.omega_max_radps])
        )
        for key, dim in (
            ("delta_pose", DELTA_POSE_DIM),
            ("action", ACTION_DIM),
            ("goal", GOAL_DIM),
        ):
            mean = torch.zeros(dim)
            std = torch.ones(dim)
            if stats is not None:
                mean = torch.tensor(stats[key]["mean"], dtype=torch.float32)
                std = torch.tensor(stats[key]["std"], dtype=torch.float32)
                if mean.shape != (dim,) or std.shape != (dim,):
                    raise ConfigError(
                        f"stats[{key!r}] has mean {tuple(mean.shape)}, std {tuple(std.shape)}; "
                        f"expected ({dim},)"
                    )
            self.register_buffer(f"{key}_mean", mean)
            self.register_buffer(f"{key}_std", std)

    def _buffer(self, name: str) -> torch.Tensor:
        return cast(torch.Tensor, getattr(self, name))

    def encode_images(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) images -> (N, D) codes (one image at a time, any batching)."""
        return cast(torch.Tensor, self.encoder(images))

    def fuse(
        self,
        codes: torch.Tensor,
        delta_poses: torch.Tensor,
        past_actions: torch.Tensor,
        obs_is_pad: torch.Tensor,
        past_action_is_pad: torch.Tensor,
        goal_robot: torch.Tensor,
    ) -> torch.Tensor:
        """The action chunk from image codes and the low-dimensional inputs.

        Args:
            codes: (B, h, M, D) image codes.
            delta_poses: (B, h, 12) flattened 3 x 4 motions of each period (zero where padded).
            past_actions: (B, h - 1, 2) commands a_{t-h+1:t-1} (zero where padded).
            obs_is_pad: (B, h) bool, true for history before the episode start.
            past_action_is_pad: (B, h - 1) bool.
            goal_robot: (B, 3) goal in the robot frame at t, metres.

        Returns:
            (B, ℓ, 2) actions (v m/s, omega rad/s) inside the action space.
        """
        b = codes.shape[0]
        obs_keep = (~obs_is_pad).to(codes.dtype)
        if not self.config.has_motion_history:
            past_action_is_pad = torch.ones_like(past_action_is_pad)
        act_keep = (~past_action_is_pad).to(codes.dtype)
        codes = codes * obs_keep[:, :, None, None]
        deltas = (delta_poses - self._buffer("delta_pose_mean")) / self._buffer("delta_pose_std")
        motion_keep = obs_keep if self.config.has_motion_history else torch.zeros_like(obs_keep)
        deltas = deltas * motion_keep[:, :, None]
        actions = (past_actions - self._buffer("action_mean")) / self._buffer("action_std")
        actions = actions * act_keep[:, :, None]
        goal = (goal_robot - self._buffer("goal_mean")) / self._buffer("goal_std")
        x = torch.cat(
            [
                codes.reshape(b, -1),
                deltas.reshape(b, -1),
                actions.reshape(b, -1),
                obs_is_pad.to(codes.dtype),
                past_action_is_pad.to(codes.dtype),
                goal,
            ],
            dim=1,
        )
        raw = cast(torch.Tensor, self.mlp(x)).reshape(b, self.config.action_horizon, ACTION_DIM)
        low, high = self._buffer("action_low"), self._buffer("action_high")
        return low + (high - low) * torch.sigmoid(raw)

    def forward(
        self,
        images: torch.Tensor,
        delta_poses: torch.Tensor,
        past_actions: torch.Tensor,
        obs_is_pad: torch.Tensor,
        past_action_is_pad: torch.Tensor,
        goal_robot: torch.Tensor,
    ) -> torch.Tensor:
        """(B, h, M, 3, S, S) images and the inputs of :meth:`fuse` -> (B, ℓ, 2) actions."""
        b, h, m = images.shape[:3]
        codes = self.encode_images(images.reshape(b * h * m, *images.shape[3:]))
        return self.fuse(
            codes.reshape(b, h, m, -1),
            delta_poses,
            past_actions,
            obs_is_pad,
            past_action_is_pad,
            goal_robot,
        )
