"""Configuration of the goal-conditioned behaviour-cloning policy π_θ and of its training.

Paper symbols (Sec. III-C) map to fields once, here:

* h → :attr:`BCConfig.history_len` (observations o_{t-h+1:t}, past actions a_{t-h+1:t-1});
* l → :attr:`BCConfig.goal_horizon_steps` (hindsight goals τ(t+k) with k in 1..l);
* ℓ → :attr:`BCConfig.action_horizon` (the predicted chunk a_{t:t+ℓ}; only a_t is executed).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Self

from topomap.errors import ConfigError
from topomap.robot_config import RobotConfig

BACKBONES = ("small", "dinov2-s14")
"""Backbone names the policy accepts (see ``models/backbones``)."""
PRECISIONS = ("fp32", "bf16")
"""Arithmetic of the image encoder on CPU."""
DELTA_POSE_DIM = 12
"""A velocity enters as the 3 x 4 delta pose it causes over one control period, flattened."""
GOAL_DIM = 3
"""The goal τ(t+k) in the robot frame at t: x forward, y left, z up, metres."""
ACTION_DIM = 2
"""(v m/s, omega rad/s)."""
DINOV2_IMAGE_PX = 224
"""Image side the ViT-S/14 backbone takes (its 16 x 16 patch grid)."""


@dataclass(frozen=True, slots=True)
class BCConfig:
    """Architecture of π_θ and the robot quantities it is bound to."""

    history_len: int = 5
    """h: frames of history the policy sees (the current one included)."""
    goal_horizon_steps: int = 25
    """l: hindsight goals are drawn 1..l control steps ahead (the paper's 25: 5 s at 5 Hz). The
    simulated evaluation (``benchmarks/eval_bc_sim.py``) trains with 40: its goals, 3-6 m away,
    lie up to 8 s ahead at the expert's speeds."""
    action_horizon: int = 5
    """ℓ: actions per predicted chunk; the controller executes the first (MPC style)."""
    cameras: tuple[str, ...] = ("left", "front", "right")
    """Cameras whose images the shared encoder sees, in this order."""
    control_hz: float = 5.0
    """Rate of observations and actions."""
    v_min_mps: float = 0.0
    v_max_mps: float = 1.0
    omega_min_radps: float = -1.0
    omega_max_radps: float = 1.0
    backbone: str = "small"
    """'small' (a CNN pre-trained on simulator renderings) or 'dinov2-s14' (weights from a file)."""
    embed_dim: int = 64
    """C, width of the backbone's patch tokens (64 for 'small' as built here, 384 for ViT-S/14)."""
    freeze_backbone: bool = True
    """Keep the backbone fixed (always true for DINOv2; the paper trains only the reduction).
    The default 'small' backbone is pre-trained on simulator renderings; frozen, its tokens are
    cached once per dataset, and it drove better than fine-tuning it (``eval_bc_sim.py``)."""
    image_size_px: int = 112
    """Side of the square images fed to the backbone (112 px: 8 x 8 patches of 14 px)."""
    reduce_dims: tuple[int, ...] = (64, 16)
    """1x1 conv widths per patch, as Trav_θ's dimension reduction (last x patches = flat width)."""
    code_dim: int = 128
    """Width of one image's code after the reduction (a linear layer on the flattened patches)."""
    hidden_dim: int = 512
    """Width of the fusion MLP's hidden layers."""
    hidden_layers: int = 2
    """Hidden layers of the fusion MLP."""
    dropout: float = 0.2
    """Dropout probability on the fusion MLP's input and hidden layers (training only)."""
    has_motion_history: bool = False
    """Feed the h delta poses (measured velocities) and the h - 1 past actions to the fusion
    MLP. False masks both out (zeroed, past actions flagged as padding), in training and at run
    time alike, so that π_θ cannot copy its last command and must steer from the images and
    the goal; the input width stays the same. Off by default: with it on, closed-loop
    success on the validation sites was lower (``benchmarks/eval_bc_sim.py``)."""
    precision: str = "fp32"
    """'bf16' runs the image encoder under CPU bfloat16 autocast at inference."""
    seed: int = 0
    """Seed of the weight initialisation."""

    def __post_init__(self) -> None:
        if self.history_len < 1:
            raise ConfigError(f"BCConfig.history_len={self.history_len} must be >= 1")
        if self.goal_horizon_steps < 1:
            raise ConfigError(f"BCConfig.goal_horizon_steps={self.goal_horizon_steps} must be >= 1")
        if self.action_horizon < 1:
            raise ConfigError(f"BCConfig.action_horizon={self.action_horizon} must be >= 1")
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"BCConfig.cameras={self.cameras!r} must be non-empty and unique")
        if not (math.isfinite(self.control_hz) and self.control_hz > 0):
            raise ConfigError(f"BCConfig.control_hz={self.control_hz!r} must be positive")
        if not (self.v_min_mps < self.v_max_mps and self.omega_min_radps < self.omega_max_radps):
            raise ConfigError(
                f"action space v in [{self.v_min_mps}, {self.v_max_mps}] m/s, omega in "
                f"[{self.omega_min_radps}, {self.omega_max_radps}] rad/s must be non-empty"
            )
        if self.backbone not in BACKBONES:
            raise ConfigError(f"BCConfig.backbone={self.backbone!r}; choose one of {BACKBONES}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"BCConfig.precision={self.precision!r}; choose one of {PRECISIONS}")
        if self.backbone == "dinov2-s14" and self.embed_dim != 384:
            raise ConfigError(f"backbone 'dinov2-s14' gives 384-wide tokens, not {self.embed_dim}")
        if self.backbone == "dinov2-s14" and self.image_size_px != DINOV2_IMAGE_PX:
            raise ConfigError(
                f"backbone 'dinov2-s14' takes {DINOV2_IMAGE_PX} px images (16 x 16 patches), not "
                f"image_size_px={self.image_size_px}"
            )
        if self.image_size_px < 28 or self.image_size_px % 28:
            raise ConfigError(
                f"BCConfig.image_size_px={self.image_size_px} must be a positive multiple of 28"
            )
        if not self.reduce_dims or min(self.reduce_dims) < 1:
            raise ConfigError(f"BCConfig.reduce_dims={self.reduce_dims!r} must be positive")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"BCConfig.dropout={self.dropout} must be in [0, 1)")
        if min(self.code_dim, self.hidden_dim) < 1 or self.hidden_layers < 0:
            raise ConfigError(
                f"code_dim={self.code_dim}, hidden_dim={self.hidden_dim} must be >= 1 and "
                f"hidden_layers={self.hidden_layers} >= 0"
            )

    @property
    def period_s(self) -> float:
        """One control period."""
        return 1.0 / self.control_hz

    @property
    def num_cameras(self) -> int:
        """Images per observation."""
        return len(self.cameras)

    @property
    def is_backbone_frozen(self) -> bool:
        """True when the backbone is not trained (DINOv2 always is frozen)."""
        return self.freeze_backbone or self.backbone == "dinov2-s14"

    def with_robot(self, robot: RobotConfig) -> Self:
        """This config bound to ``robot``'s action space, control rate and camera names.

        Raises:
            ConfigError: a camera of this config is not on the robot.
        """
        names = [c.name for c in robot.cameras]
        missing = [c for c in self.cameras if c not in names]
        if missing:
            raise ConfigError(f"robot {robot.name!r} has no camera(s) {missing}; cameras: {names}")
        limits = robot.limits
        return type(self).from_dict(
            {
                **self.to_dict(),
                "control_hz": robot.control_hz,
                "v_min_mps": limits.v_min_mps,
                "v_max_mps": limits.v_max_mps,
                "omega_min_radps": limits.omega_min_radps,
                "omega_max_radps": limits.omega_max_radps,
            }
        )

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dictionary."""
        out = asdict(self)
        out["cameras"] = list(self.cameras)
        out["reduce_dims"] = list(self.reduce_dims)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> Self:
        """The config of :meth:`to_dict` output.

        Raises:
            ConfigError: unknown fields, or values that do not validate.
        """
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown BCConfig field(s) {unknown}; known: {sorted(known)}")
        values = dict(data)
        for key in ("cameras", "reduce_dims"):
            if key in values and isinstance(values[key], list):
                values[key] = tuple(values[key])  # type: ignore[arg-type]  # JSON lists
        try:
            return cls(**values)  # type: ignore[arg-type]  # validated in __post_init__
        except TypeError as err:
            raise ConfigError(f"BCConfig: {err}") from err


@dataclass(frozen=True, slots=True)
class TrainConfig:
    """How π_θ is trained."""

    epochs: int = 3
    """Passes over the windows (the best epoch by validation loss is kept; with a frozen backbone
    it was the first or second)."""
    batch_size: int = 64
    learning_rate: float = 5e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    """Share of episodes held out for validation (whole episodes, never single frames)."""
    seed: int = 0
    include_flagged: bool = False
    """Train on episodes marked with an intervention or a collision too."""
    num_workers: int = 0
    """DataLoader worker processes."""
    past_action_dropout: float = 0.0
    """Augmentation: share of training windows whose past actions are hidden (marked as padding),
    so the policy cannot just repeat its last command (the copycat problem of BC with history)."""
    backbone_lr_scale: float = 1.0
    """The trained backbone's learning rate is ``learning_rate`` times this (e.g. 0.1 to
    fine-tune a pre-trained backbone gently while the reduction and fusion layers learn at the
    full rate); unused when the backbone is frozen."""
    min_goal_m: float = 0.0
    """Hindsight goals are drawn among the offsets k whose future position is at least this far
    from the robot (0: every k in 1..l). A deployed controller stops at its goal radius and never
    sees a closer goal; goals on top of a waiting or turning robot teach it to stop near one."""
    goal_noise_m: float = 0.0
    """Augmentation: standard deviation of Gaussian noise on the training goals' x and y."""
    detour_weight: float = 0.0
    """Hindsight goals reached by a detour (path over 1.1 times the straight line, goal at
    least 1.5 m away: an obstacle in between) are drawn 1 + this times as often as others."""

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(
                f"TrainConfig epochs={self.epochs} and batch_size={self.batch_size} must be >= 1"
            )
        if not (self.learning_rate > 0 and self.weight_decay >= 0):
            raise ConfigError(
                f"TrainConfig learning_rate={self.learning_rate} must be > 0 and "
                f"weight_decay={self.weight_decay} >= 0"
            )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"TrainConfig.val_fraction={self.val_fraction} must be in [0, 1)")
        if not (math.isfinite(self.backbone_lr_scale) and self.backbone_lr_scale > 0):
            raise ConfigError(
                f"TrainConfig.backbone_lr_scale={self.backbone_lr_scale!r} must be positive"
            )
        for name in ("min_goal_m", "goal_noise_m", "detour_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"TrainConfig.{name}={value!r} must be >= 0")
        if not 0.0 <= self.past_action_dropout <= 1.0:
            raise ConfigError(
                f"TrainConfig.past_action_dropout={self.past_action_dropout} must be in [0, 1]"
            )

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dictionary."""
        return asdict(self)
