"""A small convolutional patch encoder with the PatchEncoder interface (not DINOv2).

Its shipped weights, ``data/backbones/small-sim.safetensors`` (:data:`SMALL_SIM_WEIGHTS`), were
pre-trained here on simulator renderings (``topomap sim backbone-data`` then ``topomap train
backbone``, :mod:`models.backbones.pretrain`) to predict, per 14 px patch, the scene classes,
the solid-scene depth and whether the ground in the patch is safe for the robot. They know only
the simulator's forests: nothing about real images. ``build_backbone`` of Trav_θ and π_θ loads
them for ``small`` by default; ``SmallEncoder(...)`` itself is the seeded random initialisation
(for tests that want one). The encoder exists so that tests, the demo and the simulator run on a
CPU in seconds; it is never presented as DINOv2.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional

from models.backbones.base import normalise_images, weights_digest
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

NAME = "small"
SMALL_SIM_WEIGHTS = (
    Path(__file__).resolve().parents[2] / "data" / "backbones" / "small-sim.safetensors"
)
"""The small encoder pre-trained on simulator renderings, shipped with the repository."""
WEIGHTS_FORMAT = "topomap-small-encoder-1"
"""``format`` of the metadata that :func:`save_small_encoder` writes."""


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


def save_small_encoder(
    encoder: SmallEncoder, path: Path, metadata: Mapping[str, object] | None = None
) -> None:
    """Write the encoder's weights as safetensors with JSON metadata (embed_dim, format, ...).

    ``metadata`` (JSON-serialisable) is stored under the ``topomap`` key next to ``format`` and
    ``embed_dim``.
    """
    from safetensors.torch import save_file

    info = {**(metadata or {}), "format": WEIGHTS_FORMAT, "embed_dim": encoder.embed_dim}
    state = {k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(path), metadata={"topomap": json.dumps(info, sort_keys=True)})


def read_small_metadata(path: Path) -> dict[str, object]:
    """The JSON metadata of a small-encoder weights file.

    Raises:
        ConfigError: the file is missing, not safetensors, or not a small encoder's.
    """
    from safetensors import SafetensorError, safe_open

    if not path.is_file():
        raise ConfigError(
            f"small backbone weights {path} not found; make them with 'topomap train backbone', "
            f"or pass --weights FILE"
        )
    try:
        with safe_open(str(path), framework="pt") as f:
            raw = (f.metadata() or {}).get("topomap")
    except (SafetensorError, OSError) as err:
        raise ConfigError(f"small backbone weights {path}: not a safetensors file ({err})") from err
    try:
        info = json.loads(raw) if raw is not None else None
    except json.JSONDecodeError:
        info = None
    if not isinstance(info, dict) or info.get("format") != WEIGHTS_FORMAT:
        raise ConfigError(
            f"small backbone weights {path}: metadata 'topomap' {raw!r} is not of format "
            f"{WEIGHTS_FORMAT!r} (written by 'topomap train backbone')"
        )
    return info


def load_small_encoder(path: Path, embed_dim: int | None = None) -> SmallEncoder:
    """A :class:`SmallEncoder` with the weights in ``path`` (strict: every tensor must fit).

    Args:
        path: File from :func:`save_small_encoder`.
        embed_dim: Token width the caller needs; None takes the file's.

    Raises:
        ConfigError: missing or unreadable file, another embed_dim, or tensors whose names or
            shapes do not fit the encoder (listed).
    """
    from safetensors.torch import load_file

    info = read_small_metadata(path)
    found = info.get("embed_dim")
    if not isinstance(found, int) or found % 8 != 0 or found <= 0:
        raise ConfigError(f"small backbone weights {path}: embed_dim {found!r} is not valid")
    if embed_dim is not None and found != embed_dim:
        raise ConfigError(
            f"small backbone weights {path} give {found}-wide tokens but embed_dim={embed_dim} "
            f"is configured"
        )
    encoder = SmallEncoder(found)
    state = load_file(str(path))
    expected = encoder.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(
        f"{k}: {tuple(state[k].shape)} (expected {tuple(v.shape)})"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    )
    if missing or unexpected or wrong:
        raise ConfigError(
            f"small backbone weights {path} do not fit SmallEncoder({found}): missing "
            f"{missing}, unexpected {unexpected}, wrong shapes {wrong}"
        )
    encoder.load_state_dict(state, strict=True)
    logger.debug("loaded small backbone %s (version %s)", path, encoder.version)
    return encoder
