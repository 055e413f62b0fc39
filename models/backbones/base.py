"""The PatchEncoder protocol: an image backbone that returns one feature vector per patch."""

from __future__ import annotations

import hashlib
from typing import Protocol, runtime_checkable

import torch

IMAGE_SIZE_PX = 224
"""Side of the square RGB images every backbone takes (16 x 16 patches of 14 px)."""
PATCH_GRID = 16
"""Patches per side at ``IMAGE_SIZE_PX``."""
NUM_PATCHES = PATCH_GRID * PATCH_GRID
"""Patch tokens per image (256)."""

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@runtime_checkable
class PatchEncoder(Protocol):
    """Maps images to patch tokens: ``(B, 3, 224, 224)`` RGB in [0, 1] -> ``(B, 256, C)``.

    Implementations normalise the pixels themselves, so callers always pass plain RGB in [0, 1].
    """

    @property
    def name(self) -> str:
        """The backbone's registry name, e.g. ``'dinov2-s14'`` or ``'small'``."""
        ...

    @property
    def embed_dim(self) -> int:
        """C, the width of each patch token."""
        ...

    @property
    def version(self) -> str:
        """A digest of the weights: feature caches are keyed by it."""
        ...

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """Patch tokens of a batch.

        Args:
            images: (B, 3, 224, 224) float RGB in [0, 1].

        Returns:
            (B, 256, C) tokens in row-major patch order (row 0 is the top of the image).
        """
        ...


def weights_digest(module: torch.nn.Module) -> str:
    """A 16-hex-digit digest of a module's parameters and buffers (names, shapes, values)."""
    digest = hashlib.sha256()
    for key, tensor in sorted(module.state_dict().items()):
        digest.update(key.encode())
        digest.update(str(tuple(tensor.shape)).encode())
        digest.update(tensor.detach().to(torch.float32).contiguous().cpu().numpy().tobytes())
    return digest.hexdigest()[:16]


def normalise_images(images: torch.Tensor) -> torch.Tensor:
    """ImageNet mean/std normalisation of (B, 3, H, W) RGB in [0, 1]."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=images.dtype, device=images.device)
    std = torch.tensor(IMAGENET_STD, dtype=images.dtype, device=images.device)
    return (images - mean[:, None, None]) / std[:, None, None]
