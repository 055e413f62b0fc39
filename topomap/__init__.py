"""topomap: traversability-aware topological maps for off-trail ground robots (pure core)."""

from __future__ import annotations

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import (
    CheckpointError,
    ConfigError,
    RecordingError,
    RobotConfigError,
    StoreError,
    TopomapError,
)
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility

__all__ = [
    "CheckpointError",
    "ConfigError",
    "EdgeKind",
    "FrontierConfig",
    "MapConfig",
    "NodeKind",
    "RecordingError",
    "RobotConfigError",
    "StoreError",
    "TopoMap",
    "TopomapError",
    "Traversability",
    "Visibility",
]
