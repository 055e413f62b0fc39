"""Configuration of Trav_θ, the image-level traversability network, and of its training."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from enum import Enum
from types import MappingProxyType
from typing import TYPE_CHECKING

from topomap.errors import ConfigError

if TYPE_CHECKING:
    from models.backbones.small import SmallLayout


class GoalEncoding(Enum):
    """How the target node enters the network."""

    CAMERA_XYZ = "camera-xyz"
    """The paper: the 3-D goal (x, y, z) in the camera's optical frame, metres (3 inputs)."""
    PATCH_DEPTH = "patch-depth"
    """The reference release: a 16 x 16 one-hot of the patch the goal projects to, holding its
    depth in metres (256 inputs)."""

    @property
    def width(self) -> int:
        """Number of network inputs the encoding takes."""
        return 3 if self is GoalEncoding.CAMERA_XYZ else 256


class BackboneKind(Enum):
    """Which PatchEncoder produces the patch tokens."""

    DINOV2_S14 = "dinov2-s14"
    """DINOv2 ViT-S/14 from local weights (frozen, 384-d tokens)."""
    SMALL = "small"
    """The small CNN of ``models/backbones/small.py``, from the weights pre-trained on simulator
    renderings (by default ``data/backbones/small-sim-deep.safetensors``); trained further with
    the head unless frozen."""


class Precision(Enum):
    """Arithmetic of the backbone's forward pass on CPU."""

    FP32 = "fp32"
    BF16 = "bf16"
    """bfloat16 autocast: about 3x faster on this CPU; tokens agree to ~1e-2 relative."""


PAPER_HEAD: Mapping[str, bool] = MappingProxyType(
    {"has_goal_pooling": False, "has_flat_features": True, "has_target_kind": False}
)
"""The head fields of the paper's network, which checkpoints older than those fields have."""


@dataclass(frozen=True, slots=True)
class TravConfig:
    """Architecture of Trav_θ: 1x1 convs per patch, flatten, concatenate the goal, MLP."""

    backbone: BackboneKind = BackboneKind.DINOV2_S14
    """The patch encoder."""
    embed_dim: int = 384
    """C, the width of the backbone's patch tokens (384 for ViT-S/14)."""
    reduce_dims: tuple[int, ...] = (100, 100, 10)
    """Output widths of the three 1x1 convs; the last times 256 patches is the flattened width."""
    goal_encoding: GoalEncoding = GoalEncoding.PATCH_DEPTH
    """How the goal is fed (``camera-xyz`` is the paper's, ``patch-depth`` the release's)."""
    hidden_dim: int = 512
    """Width of the MLP's hidden layers."""
    hidden_layers: int = 2
    """Hidden-to-hidden layers of the MLP (besides its input and output layers)."""
    freeze_backbone: bool | None = None
    """Keep the backbone fixed (its tokens can then be cached); False trains it too. None: the
    backbone's own default, frozen for DINOv2 and trained with the head for ``small`` (read
    :attr:`is_backbone_frozen`, never this field)."""
    small_embed_dim: int = 64
    """Token width of the small backbone (used when ``backbone`` is ``small``)."""
    small_stem_width: int = 32
    """The small backbone's stem channels (its :class:`~models.backbones.small.SmallLayout`)."""
    small_fine_blocks: int = 0
    """The small backbone's residual blocks on its 7 px grid."""
    small_blocks: int = 2
    """The small backbone's residual blocks on the 14 px patch grid."""
    has_goal_pooling: bool = True
    """Also give the MLP what the image shows at and before the goal: the reduced features of
    the 3 x 3 patches around the goal's patch and their maximum and minimum over the goal's
    route (its patch column from the goal's row down to the image's bottom edge, where the
    ground under the robot is). Needs ``patch-depth`` (the goal's patch is read from it). On:
    the best head on the simulated validation sites; False is the paper's network (and that of
    checkpoints older than this field, see :data:`PAPER_HEAD`)."""
    has_flat_features: bool = False
    """Give the MLP the flattened per-patch features (the paper's 2560, True); False keeps only
    the goal encoding and, with ``has_goal_pooling``, the pooled features."""
    pool_radius: int = 1
    """Goal pooling reads the (2 r + 1) x (2 r + 1) patches around the goal's: 1 is 3 x 3."""
    has_target_kind: bool = True
    """Also tell the MLP whether the target is a frontier node (one more goal input after the
    encoding: 1 frontier, 0 visited). A visited target is ground the robot stood on, so only
    the way there is in question; a frontier target may itself stand in a hazard. On: the best
    on the simulated validation sites; False is the paper's network (and that of checkpoints
    older than this field)."""

    def __post_init__(self) -> None:
        if self.has_goal_pooling and self.goal_encoding is not GoalEncoding.PATCH_DEPTH:
            raise ConfigError(
                f"has_goal_pooling needs goal_encoding='patch-depth', not "
                f"{self.goal_encoding.value!r} (the paper's head: has_goal_pooling=False, "
                f"has_flat_features=True; --trav.no-has-goal-pooling --trav.has-flat-features)"
            )
        if self.pool_radius < 1:
            raise ConfigError(f"pool_radius={self.pool_radius} must be >= 1")
        if not (self.has_flat_features or self.has_goal_pooling):
            raise ConfigError(
                "has_flat_features=False needs has_goal_pooling=True: the MLP would see no image "
                "(--trav.has-flat-features)"
            )
        if len(self.reduce_dims) != 3 or min(self.reduce_dims) < 1:
            raise ConfigError(f"reduce_dims={self.reduce_dims} must be three positive widths")
        if self.hidden_dim < 1 or self.hidden_layers < 0:
            raise ConfigError(
                f"hidden_dim={self.hidden_dim} must be >= 1 and hidden_layers="
                f"{self.hidden_layers} >= 0"
            )
        if self.embed_dim < 1:
            raise ConfigError(f"embed_dim={self.embed_dim} must be >= 1")

    @property
    def is_backbone_frozen(self) -> bool:
        """Whether the backbone stays fixed: ``freeze_backbone``, or the backbone's default."""
        if self.freeze_backbone is None:
            return self.backbone is not BackboneKind.SMALL
        return self.freeze_backbone

    @property
    def small_layout(self) -> SmallLayout:
        """The small backbone's layout that the ``small_*`` fields give."""
        from models.backbones.small import SmallLayout

        return SmallLayout(
            self.small_embed_dim, self.small_stem_width, self.small_fine_blocks, self.small_blocks
        )

    def with_small_layout(self, layout: SmallLayout) -> TravConfig:
        """This config on a small backbone of ``layout`` (its token width as ``embed_dim``)."""
        return replace(
            self,
            embed_dim=layout.embed_dim,
            small_embed_dim=layout.embed_dim,
            small_stem_width=layout.stem_width,
            small_fine_blocks=layout.fine_blocks,
            small_blocks=layout.blocks,
        )

    @property
    def flat_dim(self) -> int:
        """Width of the flattened per-patch features (2560 with the paper's 10 per patch)."""
        return self.reduce_dims[-1] * 256

    @property
    def goal_dim(self) -> int:
        """Width of the goal input: the encoding's, plus one with ``has_target_kind``."""
        return self.goal_encoding.width + int(self.has_target_kind)

    @property
    def pooled_patches(self) -> int:
        """Patches around the goal that goal pooling reads: (2 r + 1)^2."""
        return (2 * self.pool_radius + 1) ** 2

    @property
    def pooled_dim(self) -> int:
        """Width of the goal-pooled features (0 without goal pooling).

        The patches around the goal plus the route's max and min, each ``reduce_dims[-1]``
        wide: 110 with 3 x 3 patches and the paper's 10 channels.
        """
        return (self.pooled_patches + 2) * self.reduce_dims[-1] if self.has_goal_pooling else 0

    @property
    def mlp_input_dim(self) -> int:
        """Width of the MLP's input: flat features (if kept), goal input, pooled features."""
        flat = self.flat_dim if self.has_flat_features else 0
        return flat + self.goal_dim + self.pooled_dim

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        out = asdict(self)
        out["freeze_backbone"] = self.is_backbone_frozen
        out["backbone"] = self.backbone.value
        out["goal_encoding"] = self.goal_encoding.value
        out["reduce_dims"] = list(self.reduce_dims)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> TravConfig:
        """Inverse of :meth:`to_dict`.

        A head field the data lacks is the paper's (:data:`PAPER_HEAD`): the checkpoints written
        before the field had that head.

        Raises:
            ConfigError: unknown fields or values.
        """
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown TravConfig fields {unknown}; known: {sorted(known)}")
        values = dict(PAPER_HEAD) | dict(data)
        try:
            if "backbone" in values:
                values["backbone"] = BackboneKind(values["backbone"])
            if "goal_encoding" in values:
                values["goal_encoding"] = GoalEncoding(values["goal_encoding"])
        except ValueError as err:
            raise ConfigError(f"TravConfig: {err}") from err
        if "reduce_dims" in values:
            dims = values["reduce_dims"]
            if not isinstance(dims, list | tuple):
                raise ConfigError(f"reduce_dims={dims!r} must be a list")
            values["reduce_dims"] = tuple(int(d) for d in dims)
        return cls(**values)  # type: ignore[arg-type]  # fields checked above


@dataclass(frozen=True, slots=True)
class TrainConfig:
    """How Trav_θ is trained (defaults follow the reference release, CPU-sized epochs)."""

    epochs: int = 20
    """Passes over the training split."""
    batch_size: int = 64
    """Samples per optimiser step (per process under torchrun)."""
    learning_rate: float = 1e-3
    """AdamW learning rate."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    goal_noise_m: float = 0.1
    """Std of the Gaussian noise added to the goal position (metres, each axis) in training."""
    brightness: float = 0.4
    """Colour jitter: brightness factor drawn from [1 - b, 1 + b] (images only, not caches)."""
    contrast: float = 0.2
    """Colour jitter: contrast factor range half-width."""
    saturation: float = 0.2
    """Colour jitter: saturation factor range half-width."""
    balance_classes: bool = True
    """Weight the loss by inverse class frequency of the training split."""
    precision: Precision = Precision.BF16
    """Backbone arithmetic when computing frozen tokens for the cache."""
    seed: int = 0
    """Seed of every random choice in training."""
    extra: dict[str, str] = field(default_factory=dict)
    """Free-form notes recorded with the run (e.g. the command line)."""

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(f"epochs={self.epochs} and batch_size={self.batch_size} must be >= 1")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate={self.learning_rate} must be > 0")
        if min(self.goal_noise_m, self.brightness, self.contrast, self.saturation) < 0:
            raise ConfigError("goal_noise_m, brightness, contrast and saturation must be >= 0")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        out = asdict(self)
        out["precision"] = self.precision.value
        return out
