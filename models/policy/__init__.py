"""The goal-conditioned behaviour-cloning controller π_θ (configs; torch parts in submodules)."""

from models.policy.config import BCConfig, TrainConfig

__all__ = ["BCConfig", "TrainConfig"]
