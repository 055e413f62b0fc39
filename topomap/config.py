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
    inset_m: float = 0.6
    """A frontier node sits this far inside its cell's border, at the point of that inset square
    nearest the visited nodes (likely drivable, and reaching it within the explorer's arrival
    radius, 0.5 m, puts the robot in the cell). λ/2 or more puts every frontier node at its cell's
    centre, the paper's placement."""
    max_candidates: int = 4
    """Frontier nodes a cell may get: when its node cannot be reached, the cell gets another one
    at a different point (the old one is retired), until this many were tried; then the cell is
    given up. 1: never retry."""
    border_inset_m: float = 0.2
    """The second candidate of a cell sits only this far inside the border, nearest the visited
    nodes: for cells where just a strip along one side is drivable. The explorer counts a
    frontier node as reached only with the robot inside its cell."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell_size_m) and self.cell_size_m > 0):
            raise ConfigError(f"cell_size_m={self.cell_size_m!r} must be a positive number")
        if self.zone_cells < 1:
            raise ConfigError(f"zone_cells={self.zone_cells!r} must be >= 1")
        if not (math.isfinite(self.inset_m) and self.inset_m >= 0.0):
            raise ConfigError(f"inset_m={self.inset_m!r} must be a number >= 0")
        if not (math.isfinite(self.border_inset_m) and self.border_inset_m >= 0.0):
            raise ConfigError(f"border_inset_m={self.border_inset_m!r} must be a number >= 0")
        if self.max_candidates < 1:
            raise ConfigError(f"max_candidates={self.max_candidates!r} must be >= 1")

    @property
    def effective_inset_m(self) -> float:
        """:attr:`inset_m`, at most λ/2 (where the inset square shrinks to the centre)."""
        return min(self.inset_m, self.cell_size_m / 2.0)

    @property
    def zone_size_m(self) -> float:
        """Side of the square zone, R·λ."""
        return self.zone_cells * self.cell_size_m
