"""Trav_θ as torch modules: per-patch 1x1 convs, flatten, goal, MLP -> two logits.

Shapes, B images with C-wide tokens and a W-wide goal input (the encoding's 3 or 256, plus one
column, frontier target or not, with ``TravConfig.has_target_kind``)::

    tokens (B, 256, C) --transpose--> (B, C, 256)
      --1x1 conv C->100, ReLU, 1x1 conv 100->100, ReLU, 1x1 conv 100->10--> (B, 10, 256)
      --flatten (channel-major, as (B, 10, 16, 16).reshape)--> (B, 2560)
      --concat goal (B, W)--> (B, 2560 + W) --MLP--> (B, 2) logits
      (class 0 untraversable, class 1 traversable)

With goal pooling (``TravConfig.has_goal_pooling``) the MLP also gets, per reduced channel, the
3 x 3 patches around the goal's patch and the maximum and minimum over the goal's route, the
patches of its column from its row down to the image's bottom (B, 11 x 10 = 110): the network
then reads what lies at and before the goal instead of learning where a one-hot points::

    reduced (B, 10, 16, 16) --zero pad, 9 patches around the goal--> (B, 9, 10)
                            --max, min over the route patches--> (B, 10), (B, 10)
    concat [flat (B, 2560) if kept, goal (B, W), pooled (B, 110)] --MLP--> (B, 2)
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import cast

import torch
from torch import nn
from torch.nn import functional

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
    target_is_frontier: torch.Tensor | None = None,
) -> torch.Tensor:
    """The goal as network input.

    Args:
        goal_camera_m: (B, 3) target node in the camera's optical frame (z forward), metres.
        pixel_uv: (B, 2) where the target projects in the original image, pixels (OpenCV).
        image_wh: (B, 2) width and height of the original image, pixels.
        encoding: which encoding.
        target_is_frontier: (B,) bool, for a network with ``TravConfig.has_target_kind``:
            whether each target is a frontier node; None for one without.

    Returns:
        (B, 3) for ``camera-xyz``; (B, 256) for ``patch-depth``: zero but for the patch (row-major
        over the 16 x 16 grid) that holds the pixel, which holds the goal's depth z in metres.
        With ``target_is_frontier``, one more column: 1.0 for a frontier target, else 0.0.
    """
    if encoding is GoalEncoding.CAMERA_XYZ:
        out = goal_camera_m.to(torch.float32)
    else:
        cell = torch.floor(pixel_uv * PATCH_GRID / image_wh).to(torch.int64)
        cell = cell.clamp(0, PATCH_GRID - 1)
        index = cell[:, 1] * PATCH_GRID + cell[:, 0]
        out = torch.zeros(goal_camera_m.shape[0], NUM_PATCHES, dtype=torch.float32)
        out[torch.arange(goal_camera_m.shape[0]), index] = goal_camera_m[:, 2].to(torch.float32)
    if target_is_frontier is None:
        return out
    return torch.cat([out, target_is_frontier.to(torch.float32).reshape(-1, 1)], dim=1)


def _local_index(radius: int) -> torch.Tensor:
    """(256, (2 r + 1)^2) positions of each patch's neighbourhood in the zero-padded grid.

    The grid is padded by ``radius`` on every side ((16 + 2 r)^2 cells, flattened row-major);
    neighbours are listed in row-major offset order.
    """
    side = PATCH_GRID + 2 * radius
    rows, cols = torch.meshgrid(
        torch.arange(PATCH_GRID), torch.arange(PATCH_GRID), indexing="ij"
    )  # (16, 16) each
    span = range(-radius, radius + 1)
    columns = [
        ((rows + radius + dr) * side + (cols + radius + dc)).flatten() for dr in span for dc in span
    ]  # (2 r + 1)^2 x (256,)
    return torch.stack(columns, dim=1)


def _route_mask() -> torch.Tensor:
    """(256, 256) bool: [g, p] when patch p is in goal patch g's column at or below its row."""
    rows = torch.arange(NUM_PATCHES) // PATCH_GRID
    cols = torch.arange(NUM_PATCHES) % PATCH_GRID
    return (cols[None, :] == cols[:, None]) & (rows[None, :] >= rows[:, None])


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
            nn.Linear(config.mlp_input_dim, config.hidden_dim),
            nn.ReLU(),
        ]
        for _ in range(config.hidden_layers):
            layers += [nn.Linear(config.hidden_dim, config.hidden_dim), nn.ReLU()]
        layers.append(nn.Linear(config.hidden_dim, 2))
        self.mlp = nn.Sequential(*layers)
        self.flat_dim = config.flat_dim
        self.channels = c3
        self.has_flat_features = config.has_flat_features
        self.has_goal_pooling = config.has_goal_pooling
        self.image_width = config.flat_dim if config.has_flat_features else 0
        """Columns of the MLP's first layer that take the flat features (0 when not kept)."""
        self.goal_width = config.goal_dim
        self.has_target_kind = config.has_target_kind
        self.pool_radius = config.pool_radius
        self.local_patches = config.pooled_patches
        # Fixed index tables, rebuilt on construction (not part of the checkpoint).
        local = _local_index(config.pool_radius)
        self.local_index: torch.Tensor
        self.route_mask: torch.Tensor
        self.register_buffer("local_index", local, persistent=False)
        self.register_buffer("route_mask", _route_mask(), persistent=False)
        self.table_index: torch.Tensor
        """(256, patches + 2) rows of :meth:`pooling_tables` that a goal in each patch reads."""
        padded_cells = (PATCH_GRID + 2 * config.pool_radius) ** 2
        patches = torch.arange(NUM_PATCHES)[:, None]
        self.register_buffer(
            "table_index",
            torch.cat([local, padded_cells + patches, padded_cells + NUM_PATCHES + patches], dim=1),
            persistent=False,
        )

    def reduce_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, 256, C) tokens -> (B, 2560) flattened per-patch features."""
        return cast(torch.Tensor, self.reduce(tokens.transpose(1, 2))).flatten(1)

    def goal_patch(self, goal: torch.Tensor) -> torch.Tensor:
        """(B,) row-major patch of each ``patch-depth`` goal (B, 256 or 257): where its depth is."""
        return goal[:, :NUM_PATCHES].argmax(dim=1)

    def pool_at_goal(self, reduced: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, 2560) features and (B, 256) goals -> (B, 110) pooled features (3 x 3).

        Layout: the (2 r + 1)^2 patches around the goal's (row-major offsets, 10 channels each,
        zero off the image), then the route's maximum (10) and minimum (10).
        """
        batch = reduced.shape[0]
        grid = reduced.reshape(batch, self.channels, PATCH_GRID, PATCH_GRID)
        padded = functional.pad(grid, (self.pool_radius,) * 4).flatten(2)  # (B, c, 324 for r 1)
        patch = self.goal_patch(goal)
        index = self.local_index[patch]  # (B, 9 for r 1)
        local = torch.gather(
            padded, 2, index[:, None, :].expand(batch, self.channels, self.local_patches)
        )  # (B, c, 9 for r 1)
        feats = reduced.reshape(batch, self.channels, NUM_PATCHES)
        on_route = self.route_mask[patch][:, None, :]  # (B, 1, 256)
        route_max = torch.where(on_route, feats, torch.full_like(feats, -torch.inf)).amax(2)
        route_min = torch.where(on_route, feats, torch.full_like(feats, torch.inf)).amin(2)
        return torch.cat([local.transpose(1, 2).flatten(1), route_max, route_min], dim=1)

    def pooling_tables(self, reduced: torch.Tensor) -> torch.Tensor:
        """Per image, everything :meth:`pool_at_goal` reads, for many goals per image.

        Args:
            reduced: (N, 2560) per-image features.

        Returns:
            (N, (16 + 2 r)^2 + 256 + 256, 10): the zero-padded grid (324 cells for r 1), then
            at each patch the maximum and the minimum of its column from its row down (the
            route of a goal there).
        """
        n = reduced.shape[0]
        grid = reduced.reshape(n, self.channels, PATCH_GRID, PATCH_GRID)
        padded = functional.pad(grid, (self.pool_radius,) * 4).flatten(2)  # (N, c, 324 for r 1)
        upward = grid.flip(2)  # rows from the bottom edge up
        route_max = upward.cummax(dim=2).values.flip(2).flatten(2)  # (N, c, 256)
        route_min = upward.cummin(dim=2).values.flip(2).flatten(2)
        return torch.cat([padded, route_max, route_min], dim=2).transpose(1, 2).contiguous()

    def pool_from_tables(
        self, tables: torch.Tensor, image_of: torch.Tensor, goal: torch.Tensor
    ) -> torch.Tensor:
        """:meth:`pool_at_goal` of goals (B, 256) in images ``image_of`` (B,) of ``tables``."""
        n_rows, channels = tables.shape[1], tables.shape[2]
        index = self.table_index.index_select(0, self.goal_patch(goal))  # (B, patches + 2)
        rows = (image_of[:, None] * n_rows + index).reshape(-1)
        flat = tables.reshape(-1, channels)  # a view: tables are contiguous
        return flat.index_select(0, rows).reshape(len(image_of), -1)  # (B, (patches + 2) c)

    def mlp_input(self, reduced: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, 2560) features and (B, W) goals -> (B, mlp input width)."""
        parts = [reduced] if self.has_flat_features else []
        parts.append(goal)
        if self.has_goal_pooling:
            parts.append(self.pool_at_goal(reduced, goal))
        return torch.cat(parts, dim=1)

    def classify(self, reduced: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, 2560) features and (B, W) goals -> (B, 2) logits."""
        return cast(torch.Tensor, self.mlp(self.mlp_input(reduced, goal)))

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

    def first_layer_weights(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The MLP's first layer split by input.

        Returns:
            Its columns for the flat features (H, 2560 or 0), the goal (H, W) and the pooled
            features (H, 110 or 0).
        """
        weight = cast(nn.Linear, self.mlp[0]).weight
        goal_end = self.image_width + self.goal_width
        return (
            weight[:, : self.image_width],
            weight[:, self.image_width : goal_end],
            weight[:, goal_end:],
        )

    def project_images(self, reduced: torch.Tensor) -> torch.Tensor:
        """The image half of the MLP's first layer, once per image: (N, 2560) -> (N, H).

        Scoring many goals per image then costs only the goal half and the later layers
        (:meth:`classify_projected`); the result equals :meth:`classify` up to rounding.
        Without flat features it is the layer's bias for every image.
        """
        first = cast(nn.Linear, self.mlp[0])
        image_weight, _, _ = self.first_layer_weights()
        if not self.has_flat_features:
            return first.bias.expand(reduced.shape[0], -1)
        return reduced @ image_weight.T + first.bias

    def classify_projected(
        self,
        projected: torch.Tensor,
        goal: torch.Tensor,
        pooled: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, H) rows of :meth:`project_images` and (B, W) goals -> (B, 2) logits.

        Args:
            projected: (B, H) from :meth:`project_images`.
            goal: (B, W) encoded goals.
            pooled: (B, 110) :meth:`pool_at_goal` (or :meth:`pool_from_tables`) of the same
                pairs; needed with goal pooling only.
        """
        _, goal_weight, pooled_weight = self.first_layer_weights()
        x = projected + goal @ goal_weight.T
        if self.has_goal_pooling:
            if pooled is None:
                raise ValueError("a head with goal pooling needs the pooled features")
            x = x + pooled @ pooled_weight.T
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
        if self.config.is_backbone_frozen:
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
            ``small``, a file from ``topomap train backbone`` (default: the shipped file of
            the config's small layout, pre-trained on simulator renderings).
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
    from models.backbones.small import (
        SmallEncoder,
        load_small_encoder,
        shipped_small_weights,
    )

    if config.embed_dim != config.small_embed_dim:
        raise ConfigError(
            f"backbone 'small' gives {config.small_embed_dim}-wide tokens but embed_dim="
            f"{config.embed_dim}"
        )
    layout = config.small_layout
    if is_random_init:
        return SmallEncoder(layout.embed_dim, layout=layout)
    return load_small_encoder(weights or shipped_small_weights(layout), layout=layout)
