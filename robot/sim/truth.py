"""Ground-truth traversability of a site for a Husky-sized skid-steer robot; safe-path queries."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt, gaussian_filter, label

from robot.sim.site import Site
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class Hazard(IntEnum):
    """Why a grid vertex cannot hold any part of the robot."""

    NONE = 0
    OBSTACLE = 1
    """Inside a tree trunk, a fallen log or a rock."""
    WATER = 2
    SLOPE = 3
    """Ground steeper than the robot can climb."""


@dataclass(frozen=True, slots=True)
class FootprintConfig:
    """The robot that the ground truth is for (a Clearpath Husky by default)."""

    length_m: float = 0.99
    width_m: float = 0.67
    margin_m: float = 0.08
    """Extra clearance kept from every hazard."""
    max_slope_deg: float = 20.0
    """Steepest ground the robot drives on, averaged over about its footprint."""

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "max_slope_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"FootprintConfig.{name}={value!r} must be positive")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ConfigError(f"FootprintConfig.margin_m={self.margin_m!r} must be >= 0")

    @property
    def clearance_m(self) -> float:
        """Smallest distance from the robot's centre to a hazard: half its width plus margin.

        A skid-steer robot passes a gap lengthwise, so its width sets what fits; the driver keeps
        more room where it can (see :mod:`robot.sim.driver`).
        """
        return self.width_m / 2.0 + self.margin_m


@dataclass(frozen=True, slots=True)
class TruthGrid:
    """Where the robot's centre may safely be, on the site's vertex grid."""

    hazard: npt.NDArray[np.int8]
    """(ny, nx) :class:`Hazard` codes of each vertex."""
    clearance_m: FloatArray
    """(ny, nx) distance from each vertex to the nearest hazard."""
    traversable: BoolArray
    """(ny, nx) true where the robot's centre can be: clearance at least the footprint's."""
    cell_m: float
    footprint: FootprintConfig

    def cell_of(self, xy: FloatArray) -> npt.NDArray[np.int64]:
        """(N, 2) grid (row, column) of points (N, 2), clamped into the grid."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        ny, nx = self.traversable.shape
        col = np.clip(np.rint(p[:, 0] / self.cell_m), 0, nx - 1).astype(np.int64)
        row = np.clip(np.rint(p[:, 1] / self.cell_m), 0, ny - 1).astype(np.int64)
        return np.stack([row, col], axis=1)

    def is_traversable(self, xy: FloatArray) -> BoolArray:
        """Whether the robot's centre can be at points (N, 2), (N,); off the site is not."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        ny, nx = self.traversable.shape
        inside = (
            (p[:, 0] >= 0)
            & (p[:, 1] >= 0)
            & (p[:, 0] <= (nx - 1) * self.cell_m)
            & (p[:, 1] <= (ny - 1) * self.cell_m)
        )
        rc = self.cell_of(p)
        result: BoolArray = inside & self.traversable[rc[:, 0], rc[:, 1]]
        return result

    def hazard_at(self, xy: FloatArray) -> npt.NDArray[np.int8]:
        """:class:`Hazard` codes (N,) at points (N, 2)."""
        rc = self.cell_of(xy)
        codes: npt.NDArray[np.int8] = self.hazard[rc[:, 0], rc[:, 1]]
        return codes


def _segment_distance(
    px: FloatArray, py: FloatArray, x0: float, y0: float, x1: float, y1: float
) -> FloatArray:
    dx, dy = x1 - x0, y1 - y0
    length_sq = dx * dx + dy * dy
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / max(length_sq, 1e-12), 0.0, 1.0)
    dist: FloatArray = np.hypot(px - (x0 + t * dx), py - (y0 + t * dy))
    return dist


def slope_deg(site: Site, footprint: FootprintConfig) -> FloatArray:
    """(ny, nx) ground slope, from heights smoothed over about a quarter of the footprint."""
    sigma_cells = max(footprint.width_m / 4.0 / site.cell_m, 0.5)
    smooth = gaussian_filter(site.heights_m, sigma_cells, mode="nearest")
    gy, gx = np.gradient(smooth, site.cell_m)
    slope: FloatArray = np.degrees(np.arctan(np.hypot(gx, gy)))
    return slope


def compute_truth(site: Site, footprint: FootprintConfig | None = None) -> TruthGrid:
    """Ground truth from the site's geometry: obstacles, water and too-steep ground.

    Brush is drivable and adds no hazard. A vertex is traversable when no hazard lies within
    ``footprint.clearance_m`` of it.
    """
    footprint = footprint or FootprintConfig()
    ny, nx = site.heights_m.shape
    cell = site.cell_m
    hazard = np.zeros((ny, nx), dtype=np.int8)
    hazard[slope_deg(site, footprint) > footprint.max_slope_deg] = Hazard.SLOPE

    def window(
        x0: float, y0: float, x1: float, y1: float
    ) -> tuple[tuple[slice, slice], FloatArray, FloatArray]:
        """The grid block over a bounding box, with its vertices' x and y."""
        c0, c1 = max(0, math.floor(x0 / cell)), min(nx, math.ceil(x1 / cell) + 1)
        r0, r1 = max(0, math.floor(y0 / cell)), min(ny, math.ceil(y1 / cell) + 1)
        gx, gy = np.meshgrid(np.arange(c0, c1) * cell, np.arange(r0, r1) * cell)
        return (slice(r0, r1), slice(c0, c1)), gx, gy

    def mark_disc(x: float, y: float, radius: float, code: Hazard) -> None:
        block, gx, gy = window(x - radius, y - radius, x + radius, y + radius)
        hazard[block][np.hypot(gx - x, gy - y) <= radius] = code

    for w in site.water:
        mark_disc(w.x_m, w.y_m, w.radius_m, Hazard.WATER)
    for t in site.trees:
        mark_disc(t.x_m, t.y_m, t.radius_m, Hazard.OBSTACLE)
    for r in site.rocks:
        mark_disc(r.x_m, r.y_m, r.radius_m, Hazard.OBSTACLE)
    for g in site.logs:
        block, gx, gy = window(
            min(g.x0_m, g.x1_m) - g.radius_m, min(g.y0_m, g.y1_m) - g.radius_m,
            max(g.x0_m, g.x1_m) + g.radius_m, max(g.y0_m, g.y1_m) + g.radius_m,
        )  # fmt: skip
        near = _segment_distance(gx, gy, g.x0_m, g.y0_m, g.x1_m, g.y1_m) <= g.radius_m
        hazard[block][near] = Hazard.OBSTACLE
    free = hazard == Hazard.NONE
    clearance = (
        distance_transform_edt(free) * site.cell_m
        if not free.all()
        else np.full(free.shape, np.inf)
    )
    clearance = np.asarray(clearance, dtype=np.float64)
    traversable = clearance >= footprint.clearance_m
    logger.debug("truth for %s: %.1f%% traversable", site.name, 100.0 * float(traversable.mean()))
    return TruthGrid(
        hazard=hazard,
        clearance_m=clearance,
        traversable=traversable,
        cell_m=site.cell_m,
        footprint=footprint,
    )


def has_safe_path(
    truth: TruthGrid,
    start_xy: FloatArray,
    goal_xy: FloatArray,
    allowed: BoolArray | None = None,
    snap_m: float = 0.3,
    window: tuple[slice, slice] | None = None,
) -> bool:
    """Whether the robot can drive from ``start_xy`` (2,) to ``goal_xy`` (2,) on safe ground.

    Args:
        truth: The site's ground truth.
        start_xy: Start, site frame metres.
        goal_xy: Goal, site frame metres.
        allowed: (ny, nx) where the path may go besides being traversable (e.g. a camera's
            view); everywhere when None.
        snap_m: Start and goal count as reached from any safe allowed vertex this close, which
            absorbs GPS noise in node positions.
        window: (rows, cols) slices of the grid that ``allowed`` covers (its shape is theirs):
            nothing outside them is allowed, and only they are searched.
    """
    rows, cols = window if window is not None else (slice(None), slice(None))
    traversable = truth.traversable[rows, cols]
    ok = traversable if allowed is None else traversable & allowed
    labels, _ = label(ok, structure=np.ones((3, 3), dtype=bool))
    ny, nx = ok.shape
    snap = max(1, math.ceil(snap_m / truth.cell_m))
    rc = truth.cell_of(np.stack([start_xy, goal_xy]))
    rc -= np.array([rows.start or 0, cols.start or 0])

    def reached(row: int, col: int) -> set[int]:
        ys, xs = np.mgrid[row - snap : row + snap + 1, col - snap : col + snap + 1]
        near = np.hypot(ys - row, xs - col) * truth.cell_m <= snap_m + 1e-9
        ys, xs = ys[near], xs[near]
        inside = (ys >= 0) & (ys < ny) & (xs >= 0) & (xs < nx)
        found = labels[ys[inside], xs[inside]]
        return {int(v) for v in found if v > 0}

    start = reached(int(rc[0, 0]), int(rc[0, 1]))
    goal = reached(int(rc[1, 0]), int(rc[1, 1]))
    return bool(start & goal)
