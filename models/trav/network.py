"""Trav_θ as torch modules: per-patch 1x1 convs, flatten, goal, MLP -> two logits.

Shapes, B images with C-wide tokens and a W-wide goal encoding::

    tokens (B, 256, C) --transpose--> (B, C, 256)
      --1x1 conv C->100, ReLU, 1x1 conv 100->100, ReLU, 1x1 conv 100->10--> (B, 10, 256)
      --flatten (channel-major, as (B, 10, 16, 16).reshape)--> (B, 2560)
      --concat goal (B, W)--> (B, 2560 + W) --MLP--> (B, 2) logits
      (class 0 untraversable, class 1 traversable)
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import cast

import torch
from torch import nn

from models.backbones.base import NUM_PATCHES, PATCH_GRID, PatchEncoder
from models.trav.config import BackboneKind, GoalEncoding, TravConfig
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

TRAVERSABLE_CLASS = 1
"""Index of the 'traversable' logit."""


def encode_goal(
    goal_camera_m: torch.Tensor,
    pixel_uv: torch.Tensor,
    image_wh: torch.Tensor,
    encoding: GoalEncoding,
) -> torch.Tensor:
    """The goal as network input.

    Args:
        goal_camera_m: (B, 3) target node in the camera's optical frame (z forward), metres.
        pixel_uv: (B, 2) where the target projects in the original image, pixels (OpenCV).
        image_wh: (B, 2) width and height of the original image, pixels.
        encoding: which encoding.

    Returns:
        (B, 3) for ``camera-xyz``; (B, 256) for ``patch-depth``: zero but for the patch (row-major
        over the 16 x 16 grid) that holds the pixel, which holds the goal's depth z in metres.
    """
    if encoding is GoalEncoding.CAMERA_XYZ:
        return goal_camera_m.to(torch.float32)
    cell = torch.floor(pixel_uv * PATCH_GRID / image_wh).to(torch.int64).clamp(0, PATCH_GRID - 1)
    index = cell[:, 1] * PATCH_GRID + cell[:, 0]
    out = torch.zeros(goal_camera_m.shape[0], NUM_PATCHES, dtype=torch.float32)
    out[torch.arange(goal_camera_m.shape[0]), index] = goal_camera_m[:, 2].to(torch.float32)
    return out


class TravHead(nn.Module):
    """The trainable part of Trav_θ on top of the patch tokens."""

    def __init__(self, config: TravConfig) -> None:
        super().__init__()
        c1, c2, c3 = config.reduce_dims
        self.reduce = nn.Sequential(
            nn.Conv1d(config.embed_dim, c1, kernel_size=1),
            nn.ReLU(),
            nn.Conv1d(c1, c2, kernel_size=1),
            nn.ReLU(),
            nn.Conv1d(c2, c3, kernel_size=1),
        )
        layers: list[nn.Module] = [
            nn.Linear(config.flat_dim + config.goal_encoding.width, config.hidden_dim),
            nn.ReLU(),
        ]
        for _ in range(config.hidden_layers):
            layers += [nn.Linear(config.hidden_dim, config.hidden_dim), nn.ReLU()]
        layers.append(nn.Linear(config.hidden_dim, 2))
        self.mlp = nn.Sequential(*layers)
        self.flat_dim = config.flat_dim

    def reduce_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, 256, C) tokens -> (B, 2560) flattened per-patch features."""
        return cast(torch.Tensor, self.reduce(tokens.transpose(1, 2))).flatten(1)

    def classify(self, reduced: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, 2560) features and (B, W) goals -> (B, 2) logits."""
        return cast(torch.Tensor, self.mlp(torch.cat([reduced, goal], dim=1)))

    def forward(
        self, tokens: torch.Tensor, goal: torch.Tensor, image_of: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, 256, C) tokens and (B, W) goals -> (B, 2) logits.

        With ``image_of`` (B,), ``tokens`` holds U distinct images (U, 256, C) and goal b is in
        image ``image_of[b]``: the 1x1 convs then run once per distinct image.
        """
        reduced = self.reduce_tokens(tokens)
        if image_of is not None:
            reduced = reduced[image_of]
        return self.classify(reduced, goal)

    def project_images(self, reduced: torch.Tensor) -> torch.Tensor:
        """The image half of the MLP's first layer, once per image: (N, 2560) -> (N, H).

        Scoring many goals per image then costs only the goal half and the later layers
        (:meth:`classify_projected`); the result equals :meth:`classify` up to rounding.
        """
        first = cast(nn.Linear, self.mlp[0])
        return reduced @ first.weight[:, : self.flat_dim].T + first.bias

    def classify_projected(self, projected: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, H) rows of :meth:`project_images` and (B, W) goals -> (B, 2) logits."""
        first = cast(nn.Linear, self.mlp[0])
        x = projected + goal @ first.weight[:, self.flat_dim :].T
        for layer in list(self.mlp)[1:]:
            x = layer(x)
        return x


class TravModel(nn.Module):
    """Backbone + head: (B, 3, 224, 224) RGB in [0, 1] and (B, W) goals -> (B, 2) logits."""

    def __init__(self, config: TravConfig, backbone: nn.Module) -> None:
        super().__init__()
        if not isinstance(backbone, PatchEncoder):
            raise TypeError(f"{type(backbone).__name__} is not a PatchEncoder")
        if backbone.embed_dim != config.embed_dim:
            raise ConfigError(
                f"TravConfig.embed_dim={config.embed_dim} but the {backbone.name} backbone "
                f"gives {backbone.embed_dim}-wide tokens"
            )
        self.config = config
        self.backbone = backbone
        self.head = TravHead(config)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """Patch tokens (B, 256, C); without gradient when the backbone is frozen."""
        encoder = cast(PatchEncoder, self.backbone)
        if self.config.freeze_backbone:
            with torch.no_grad():
                return encoder.encode(images)
        return encoder.encode(images)

    def forward(
        self, images: torch.Tensor, goal: torch.Tensor, image_of: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Logits (B, 2) of goals (B, W) in images (B, 3, 224, 224).

        With ``image_of`` (B,), ``images`` holds U distinct images (U, 3, 224, 224) and goal b
        is in image ``image_of[b]``: the backbone then runs once per distinct image.
        """
        return cast(torch.Tensor, self.head(self.encode(images), goal, image_of))


def build_backbone(
    config: TravConfig, weights: Path | None, *, is_random_init: bool = False
) -> nn.Module:
    """The PatchEncoder that ``config`` names.

    Args:
        config: architecture.
        weights: DINOv2 weights (file or Hugging Face folder), required for ``dinov2-s14``; for
            ``small``, a file from ``topomap train backbone`` (default: the shipped
            ``data/backbones/small-sim.safetensors``, pre-trained on simulator renderings).
        is_random_init: ``small`` only: the seeded random initialisation instead of any weights
            file (for tests; a Trav_θ checkpoint then overwrites them anyway).

    Raises:
        ConfigError: DINOv2 without weights, an embed_dim that does not fit the backbone, or a
            small-backbone weights file that is missing or whose tensors do not fit.
        CheckpointError: unreadable or mismatched DINOv2 weights.
    """
    if config.backbone is BackboneKind.DINOV2_S14:
        if weights is None:
            raise ConfigError(
                "backbone 'dinov2-s14' needs --weights FILE (dinov2_vits14_pretrain.pth or a "
                "facebook/dinov2-small folder); nothing is downloaded. Use --backbone small "
                "for the small CNN."
            )
        from models.backbones.dinov2 import load_dinov2

        return load_dinov2(weights)
    from models.backbones.tiny import SMALL_SIM_WEIGHTS, SmallEncoder, load_small_encoder

    if config.embed_dim != config.small_embed_dim:
        raise ConfigError(
            f"backbone 'small' gives {config.small_embed_dim}-wide tokens but embed_dim="
            f"{config.embed_dim}"
        )
    if is_random_init:
        return SmallEncoder(config.small_embed_dim)
    return load_small_encoder(weights or SMALL_SIM_WEIGHTS, config.small_embed_dim)
