"""Configuration of map building and frontiers, with the paper's numbers as defaults.

Paper symbols are mapped once, here: d -> ``MapConfig.node_spacing_m``, r ->
``MapConfig.neighbour_radius_m``, λ -> ``FrontierConfig.cell_size_m``, R ->
``FrontierConfig.zone_cells``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from topomap.errors import ConfigError


@dataclass(frozen=True, slots=True)
class MapConfig:
    """How a stream of poses and images becomes a topological map (paper Sec. III-A)."""

    node_spacing_m: float = 1.0
    """d: straight-line distance from the last node after which a new node is created."""
    neighbour_radius_m: float = 3.0
    """r: nodes closer than this (horizontal distance) are joined by an edge."""
    image_tolerance_s: float = 0.1
    """Largest gap between a node's time and the image used for it, per camera."""

    def __post_init__(self) -> None:
        for name in ("node_spacing_m", "neighbour_radius_m", "image_tolerance_s"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(f"{name}={value!r} must be a finite number")
        if not 0 < self.node_spacing_m < self.neighbour_radius_m:
            raise ConfigError(
                f"node_spacing_m={self.node_spacing_m} must be > 0 and below "
                f"neighbour_radius_m={self.neighbour_radius_m}"
            )
        if self.image_tolerance_s < 0:
            raise ConfigError(f"image_tolerance_s={self.image_tolerance_s} must be >= 0")


@dataclass(frozen=True, slots=True)
class FrontierConfig:
    """The occupancy grid that yields frontier nodes (paper Sec. III-D)."""

    cell_size_m: float = 2.0
    """λ: side of one square occupancy cell."""
    zone_cells: int = 10
    """R: the zone to explore is R x R cells centred on the map's first node (10 x 2 m = 20 m)."""
    diagonal_neighbours: bool = True
    """Whether a free cell touching an occupied cell only at a corner is a frontier too."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell_size_m) and self.cell_size_m > 0):
            raise ConfigError(f"cell_size_m={self.cell_size_m!r} must be a positive number")
        if self.zone_cells < 1:
            raise ConfigError(f"zone_cells={self.zone_cells!r} must be >= 1")

    @property
    def zone_size_m(self) -> float:
        """Side of the square zone, R·λ."""
        return self.zone_cells * self.cell_size_m
