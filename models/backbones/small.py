"""A small convolutional patch encoder with the PatchEncoder interface (not DINOv2).

Two weights files ship, pre-trained here on simulator renderings (``topomap sim backbone-data``
then ``topomap train backbone``, :mod:`models.backbones.pretrain`) to predict, per 14 px patch,
the scene classes, the solid-scene depth and whether the ground in the patch is safe for the
robot: ``data/backbones/small-sim.safetensors`` (:data:`SMALL_SIM_WEIGHTS`; the default
:class:`SmallLayout`, 64-wide tokens, 52 sites; π_θ's) and ``small-sim-deep.safetensors``
(:data:`SMALL_SIM_DEEP_WEIGHTS`; 96-wide, 2 + 4 residual blocks, 172 sites; Trav_θ's, whose
frontier edges need the finer ground it sees). They know only the simulator's forests: nothing
about real images. A weights file records its layout; for ``small``, Trav_θ's
``build_backbone`` loads by default the shipped file of its configured layout and π_θ's loads
``small-sim``; ``SmallEncoder(...)`` itself is the seeded random initialisation (for tests that
want one). The encoder exists so that tests, the demo and the simulator run on a CPU in seconds;
it is never presented as DINOv2.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional

from models.backbones.base import normalise_images, weights_digest
from topomap.errors import ConfigError
from topomap.resources import data_file

logger = logging.getLogger(__name__)

NAME = "small"
SMALL_SIM_WEIGHTS = data_file("backbones", "small-sim.safetensors")
"""The small encoder pre-trained on simulator renderings, shipped with the repository."""
SMALL_SIM_DEEP_WEIGHTS = SMALL_SIM_WEIGHTS.with_name("small-sim-deep.safetensors")
"""A deeper, wider small encoder (96-wide tokens, 2 + 4 residual blocks) pre-trained on the
same kind of renderings of more sites, shipped with the repository."""
TRAV_SMALL_WEIGHTS = SMALL_SIM_DEEP_WEIGHTS
"""The small encoder Trav_θ trains on unless ``--weights`` names another (π_θ keeps
:data:`SMALL_SIM_WEIGHTS`)."""
SHIPPED_SMALL_WEIGHTS = (SMALL_SIM_WEIGHTS, SMALL_SIM_DEEP_WEIGHTS)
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


@dataclass(frozen=True, slots=True)
class SmallLayout:
    """The shape of a :class:`SmallEncoder`; weights files record it (older files: the defaults)."""

    embed_dim: int = 64
    """C, the token width."""
    stem_width: int = 32
    """Channels of the 7 px stem (the 32 x 32 grid)."""
    fine_blocks: int = 0
    """Residual 3 x 3 blocks on the 32 x 32 grid, before the 14 px patchify."""
    blocks: int = 2
    """Residual 3 x 3 blocks on the 16 x 16 patch grid."""

    def __post_init__(self) -> None:
        for name in ("embed_dim", "stem_width"):
            value = getattr(self, name)
            if value <= 0 or value % 8 != 0:
                raise ConfigError(f"SmallLayout.{name}={value} must be a positive multiple of 8")
        if self.fine_blocks < 0 or self.blocks < 0:
            raise ConfigError(
                f"SmallLayout fine_blocks={self.fine_blocks} and blocks={self.blocks} must be >= 0"
            )

    @classmethod
    def from_metadata(cls, info: Mapping[str, object], source: Path) -> SmallLayout:
        """The layout a weights file's metadata records; keys it lacks take the defaults.

        Raises:
            ConfigError: a value that is not a valid integer (named with ``source``).
        """
        values: dict[str, int] = {}
        for name in ("embed_dim", "stem_width", "fine_blocks", "blocks"):
            if name not in info:
                continue
            value = info[name]
            if not isinstance(value, int) or isinstance(value, bool):
                raise ConfigError(f"small backbone weights {source}: {name} {value!r} is not valid")
            values[name] = value
        try:
            return cls(**values)
        except ConfigError as err:
            raise ConfigError(f"small backbone weights {source}: {err}") from err


class SmallEncoder(nn.Module):
    """A 7 px stem, optional residual blocks at 7 px, a 14 px patchify, residual 3 x 3 blocks.

    Shapes: (B, 3, 224, 224) -> stem conv 7/7 (B, S, 32, 32) -> ``fine_blocks`` x residual
    3 x 3 (B, S, 32, 32) -> conv 2/2 (B, C, 16, 16) -> ``blocks`` x residual 3 x 3
    (B, C, 16, 16) -> (B, 256, C). The default layout (S 32, C 64, 0 + 2 blocks) is about
    50 MFLOP per image.
    """

    def __init__(
        self, embed_dim: int = 64, *, seed: int = 0, layout: SmallLayout | None = None
    ) -> None:
        super().__init__()
        layout = layout or SmallLayout(embed_dim)
        if layout.embed_dim != embed_dim:
            raise ConfigError(f"embed_dim={embed_dim} differs from the layout's {layout.embed_dim}")
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(seed)
            self.stem = nn.Conv2d(3, layout.stem_width, kernel_size=7, stride=7)
            self.fine = nn.Sequential(
                *(_Residual(layout.stem_width) for _ in range(layout.fine_blocks))
            )
            self.patchify = nn.Conv2d(layout.stem_width, embed_dim, kernel_size=2, stride=2)
            self.blocks = nn.Sequential(*(_Residual(embed_dim) for _ in range(layout.blocks)))
        self._embed_dim = embed_dim
        self.layout = layout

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
        x = self.fine(functional.gelu(self.stem(normalise_images(images))))
        x = self.blocks(self.patchify(x))
        assert isinstance(x, torch.Tensor)
        return x.flatten(2).transpose(1, 2)


def save_small_encoder(
    encoder: SmallEncoder, path: Path, metadata: Mapping[str, object] | None = None
) -> None:
    """Write the encoder's weights as safetensors with JSON metadata (embed_dim, format, ...).

    ``metadata`` (JSON-serialisable) is stored under the ``topomap`` key next to ``format`` and
    the encoder's :class:`SmallLayout` fields.
    """
    from safetensors.torch import save_file

    info = {**(metadata or {}), "format": WEIGHTS_FORMAT, **asdict(encoder.layout)}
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


def read_small_layout(path: Path) -> SmallLayout:
    """The :class:`SmallLayout` a weights file records (older files: the defaults).

    Raises:
        ConfigError: the file is missing, not a small encoder's, or records a bad value.
    """
    return SmallLayout.from_metadata(read_small_metadata(path), path)


def shipped_small_weights(layout: SmallLayout) -> Path:
    """The shipped weights file of ``layout`` (the default when no ``--weights`` is given).

    Raises:
        ConfigError: no shipped file has that layout (the shipped ones are listed).
    """
    shipped = {path: read_small_layout(path) for path in SHIPPED_SMALL_WEIGHTS}
    for path, found in shipped.items():
        if found == layout:
            return path
    listed = ", ".join(f"{path.name}: {found}" for path, found in shipped.items())
    raise ConfigError(
        f"no shipped small-backbone weights have the layout {layout} ({listed}); pass "
        f"--weights FILE from 'topomap train backbone'"
    )


def load_small_encoder(
    path: Path, embed_dim: int | None = None, layout: SmallLayout | None = None
) -> SmallEncoder:
    """A :class:`SmallEncoder` with the weights in ``path`` (strict: every tensor must fit).

    Args:
        path: File from :func:`save_small_encoder`.
        embed_dim: Token width the caller needs; None takes the file's.
        layout: The whole layout the caller needs; None takes the file's.

    Raises:
        ConfigError: missing or unreadable file, another embed_dim or layout, or tensors whose
            names or shapes do not fit the encoder (listed).
    """
    from safetensors.torch import load_file

    found = read_small_layout(path)
    if embed_dim is None and layout is not None:
        embed_dim = layout.embed_dim
    if embed_dim is not None and found.embed_dim != embed_dim:
        raise ConfigError(
            f"small backbone weights {path} give {found.embed_dim}-wide tokens but "
            f"embed_dim={embed_dim} is configured"
        )
    if layout is not None and found != layout:
        raise ConfigError(
            f"small backbone weights {path} have the layout {found} but {layout} is configured"
        )
    encoder = SmallEncoder(found.embed_dim, layout=found)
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
