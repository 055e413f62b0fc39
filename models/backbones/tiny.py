"""A small convolutional patch encoder with the PatchEncoder interface (not DINOv2).

It has no pre-trained weights: it starts from a seeded random initialisation and is trained here,
end to end with Trav_θ's head on the labelled images (``freeze_backbone=False``). It exists so that
tests, the demo and the simulator run on a CPU in seconds; it is never presented as DINOv2.
"""

from __future__ import annotations

import logging

import torch
from torch import nn
from torch.nn import functional

from models.backbones.base import normalise_images, weights_digest

logger = logging.getLogger(__name__)

NAME = "small"


class _Residual(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(width, width, kernel_size=3, padding=1)
        self.norm = nn.GroupNorm(8, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = x + functional.gelu(self.norm(self.conv(x)))
        return out


class SmallEncoder(nn.Module):
    """A 7 px stem, a 14 px patchify and two residual 3 x 3 blocks.

    Shapes: (B, 3, 224, 224) -> stem conv 7/7 (B, 32, 32, 32) -> conv 2/2 (B, C, 16, 16)
    -> 2 x residual 3 x 3 (B, C, 16, 16) -> (B, 256, C). About 50 MFLOP per image.
    """

    def __init__(self, embed_dim: int = 64, *, seed: int = 0) -> None:
        super().__init__()
        if embed_dim % 8 != 0:
            raise ValueError(f"embed_dim={embed_dim} must be a multiple of 8")
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(seed)
            self.stem = nn.Conv2d(3, 32, kernel_size=7, stride=7)
            self.patchify = nn.Conv2d(32, embed_dim, kernel_size=2, stride=2)
            self.blocks = nn.Sequential(_Residual(embed_dim), _Residual(embed_dim))
        self._embed_dim = embed_dim

    @property
    def name(self) -> str:
        """Registry name."""
        return NAME

    @property
    def embed_dim(self) -> int:
        """Token width C."""
        return self._embed_dim

    @property
    def version(self) -> str:
        """Digest of the current weights (changes whenever training changes them)."""
        return weights_digest(self)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, 224, 224) RGB in [0, 1] -> (B, 256, C)."""
        x = functional.gelu(self.stem(normalise_images(images)))
        x = self.blocks(self.patchify(x))
        assert isinstance(x, torch.Tensor)
        return x.flatten(2).transpose(1, 2)
