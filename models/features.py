"""On-disk caches of per-image features: backbone tokens and Trav_θ's 2560-d conv output.

An image's backbone tokens depend only on the image bytes and the backbone weights, so they are
computed once and stored as float16 ``.npy`` files under
``<root>/<namespace>/<sha[:2]>/<sha256>.npy``, where the namespace names the backbone and its
weights digest (``tokens-dinov2-s14-<version>``). Training, evaluation and scoring all read them.
When the 1x1 convs are fixed too (scoring a trained model), their (2560,) output per image is
cached the same way under ``reduced-<model digest>``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from models.backbones.base import PatchEncoder
from models.trav.config import Precision

logger = logging.getLogger(__name__)


class FeatureCache:
    """float16 arrays keyed by image content hash within one namespace."""

    def __init__(self, root: Path, namespace: str) -> None:
        self.root = root
        self.namespace = namespace
        self.folder = root / namespace

    def path(self, sha: str) -> Path:
        """File of one image's features."""
        return self.folder / sha[:2] / f"{sha}.npy"

    def get(self, sha: str) -> npt.NDArray[np.float16] | None:
        """The cached array, or None when absent."""
        path = self.path(sha)
        if not path.is_file():
            return None
        array: npt.NDArray[np.float16] = np.load(path).astype(np.float16, copy=False)
        return array

    def put(self, sha: str, array: npt.NDArray[np.generic]) -> None:
        """Store one array as float16 (atomically: written aside, then renamed)."""
        path = self.path(sha)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with tmp.open("wb") as f:
            np.save(f, np.asarray(array, dtype=np.float16))
        tmp.replace(path)


def tokens_namespace(encoder: PatchEncoder) -> str:
    """Cache namespace of a backbone's tokens: name and weights digest."""
    return f"tokens-{encoder.name}-{encoder.version}"


def encode_images(
    encoder: PatchEncoder, images: torch.Tensor, precision: Precision
) -> torch.Tensor:
    """Tokens of a batch under no_grad, optionally in bfloat16 autocast.

    Args:
        encoder: the backbone (in eval mode).
        images: (B, 3, 224, 224) RGB in [0, 1].
        precision: fp32, or bf16 autocast (CPU).

    Returns:
        (B, 256, C) float32.
    """
    autocast = (
        torch.autocast("cpu", dtype=torch.bfloat16)
        if precision is Precision.BF16
        else nullcontext()
    )
    with torch.no_grad(), autocast:
        return encoder.encode(images).to(torch.float32)


def images_to_tensor(images: Sequence[npt.NDArray[np.uint8]]) -> torch.Tensor:
    """(224, 224, 3) uint8 RGB arrays -> (B, 3, 224, 224) float in [0, 1]."""
    stacked = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2)
    return stacked.to(torch.float32) / 255.0


def cached_tokens(
    encoder: PatchEncoder,
    cache: FeatureCache,
    shas: Sequence[str],
    load_image: Callable[[str], npt.NDArray[np.uint8]],
    *,
    precision: Precision = Precision.BF16,
    batch_size: int = 16,
    on_progress: Callable[[int], None] | None = None,
) -> torch.Tensor:
    """Tokens of every image, computing only those not cached yet.

    Args:
        encoder: the backbone.
        cache: where tokens live (its namespace must belong to ``encoder``).
        shas: image content hashes, in output order.
        load_image: sha -> (224, 224, 3) RGB uint8.
        precision: arithmetic for images not cached yet.
        batch_size: images per forward pass.
        on_progress: called with the number of images just handled.

    Returns:
        (N, 256, C) float16.
    """
    found: dict[str, npt.NDArray[np.float16]] = {}
    missing: list[str] = []
    for sha in dict.fromkeys(shas):
        cached = cache.get(sha)
        if cached is None:
            missing.append(sha)
        else:
            found[sha] = cached
    if on_progress is not None and found:
        on_progress(len(found))
    for start in range(0, len(missing), batch_size):
        batch = missing[start : start + batch_size]
        tokens = encode_images(encoder, images_to_tensor([load_image(s) for s in batch]), precision)
        for sha, array in zip(batch, tokens.numpy(), strict=True):
            cache.put(sha, array)
            found[sha] = array.astype(np.float16)
        if on_progress is not None:
            on_progress(len(batch))
    logger.info("tokens of %d images: %d from cache %s, %d computed", len(found),
                len(found) - len(missing), cache.folder, len(missing))  # fmt: skip
    return torch.from_numpy(np.stack([found[s] for s in shas]))
