"""Procedural forest sites from a seed: terrain, trees, fallen logs, brush, rocks and water."""

from __future__ import annotations

import hashlib
import logging
import math
import re
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter

from topomap.errors import ConfigError
from topomap.geometry.geodesy import GeoOrigin

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

GAULT_ORIGIN = GeoOrigin(lat_deg=45.535, lon_deg=-73.150, alt_m=150.0)
"""Fake WGS84 anchor of every site's south-west corner, near the Gault Nature Reserve."""


class Tree(NamedTuple):
    """A standing tree: an untraversable trunk and a canopy above the cameras."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float


class Log(NamedTuple):
    """A fallen tree lying on the ground between two points (the paper's main obstacle)."""

    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float
    radius_m: float


class Rock(NamedTuple):
    """A boulder, half buried; untraversable."""

    x_m: float
    y_m: float
    radius_m: float


class Brush(NamedTuple):
    """Low vegetation the robot can drive through."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float


class Water(NamedTuple):
    """A disc of open water (ponds, and streams as chains of discs); untraversable."""

    x_m: float
    y_m: float
    radius_m: float
    level_m: float
    """Height of the water surface in the site frame."""


@dataclass(frozen=True, slots=True)
class SiteConfig:
    """How a procedural site is generated; densities are per 100 m²."""

    size_x_m: float = 20.0
    """East-west extent (the paper's test zones are about 20 m x 20 m)."""
    size_y_m: float = 20.0
    """North-south extent."""
    cell_m: float = 0.1
    """Heightfield and ground-truth grid spacing."""
    trees_per_100m2: float = 2.5
    logs_per_100m2: float = 0.8
    rocks_per_100m2: float = 0.4
    brush_per_100m2: float = 2.0
    ponds_per_400m2: float = 0.7
    stream_probability: float = 0.4
    """Chance that a stream crosses the site."""
    hill_height_m: float = 1.2
    """Amplitude of the gentle rolling terrain."""
    steep_hills_per_400m2: float = 0.6
    """Mounds whose flanks are too steep to drive."""
    clear_radius_m: float = 1.5
    """Obstacle-free disc around the site centre, where recordings start."""
    obstacle_scale: float = 1.0
    """Multiplies the densities of trees, logs and rocks (2.0: twice as cluttered). Sites with
    another scale than 1 carry it in their name (``sim-48-30x30-o2``), so they can be rebuilt."""
    origin: GeoOrigin = GAULT_ORIGIN
    """WGS84 position of the site frame's origin (its south-west corner)."""

    def __post_init__(self) -> None:
        for name in ("size_x_m", "size_y_m", "cell_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"SiteConfig.{name}={value!r} must be a positive number")
        if min(self.size_x_m, self.size_y_m) < 4.0:
            raise ConfigError(
                f"site size {self.size_x_m} x {self.size_y_m} m is too small; at least 4 x 4 m"
            )
        if self.cell_m > 0.5:
            raise ConfigError(f"SiteConfig.cell_m={self.cell_m} must be at most 0.5 m")
        if not (math.isfinite(self.obstacle_scale) and self.obstacle_scale >= 0):
            raise ConfigError(f"SiteConfig.obstacle_scale={self.obstacle_scale!r} must be >= 0")


_SITE_NAME = re.compile(
    r"^sim-(?P<seed>-?\d+)-(?P<sx>[0-9.]+)x(?P<sy>[0-9.]+)(?:-o(?P<scale>[0-9.]+))?$"
)


def site_name(seed: int, size_x_m: float, size_y_m: float, obstacle_scale: float = 1.0) -> str:
    """Store site name of a procedural site, e.g. ``sim-7-20x20`` (see :func:`parse_site_name`).

    An ``obstacle_scale`` other than 1 is appended: ``sim-48-30x30-o2``.
    """
    name = f"sim-{seed}-{size_x_m:g}x{size_y_m:g}"
    return name if obstacle_scale == 1.0 else f"{name}-o{obstacle_scale:g}"


def parse_site_name(name: str) -> tuple[int, SiteConfig]:
    """Seed and config of a site named by :func:`site_name`, so the site can be rebuilt.

    Raises:
        ConfigError: ``name`` is not of the form ``sim-SEED-WxH`` or ``sim-SEED-WxH-oSCALE``.
    """
    found = _SITE_NAME.match(name)
    if found is None:
        raise ConfigError(
            f"site {name!r} is not a simulated site; names look like 'sim-7-20x20' or "
            f"'sim-48-30x30-o2' (sim-SEED-WIDTHxHEIGHT[-oOBSTACLE_SCALE], as printed by "
            f"'topomap sim record')"
        )
    config = SiteConfig(
        size_x_m=float(found["sx"]),
        size_y_m=float(found["sy"]),
        obstacle_scale=float(found["scale"]) if found["scale"] else 1.0,
    )
    return int(found["seed"]), config


def parse_size(text: str) -> tuple[float, float]:
    """``"20x30"`` -> (20.0, 30.0) metres east-west x north-south.

    Raises:
        ConfigError: the text is not two positive numbers joined by ``x``.
    """
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError(text)
        size = (float(parts[0]), float(parts[1]))
    except ValueError:
        raise ConfigError(f"--size {text!r} must look like '20x20' (metres east x north)") from None
    if not all(math.isfinite(s) and s > 0 for s in size):
        raise ConfigError(f"--size {text!r} must be positive")
    return size


@dataclass(frozen=True, slots=True, eq=False)
class Site:
    """A forest site in its own ENU frame: x east, y north, z up, origin at the SW corner.

    ``heights_m[i, j]`` is the ground height at ``(x, y) = (j * cell_m, i * cell_m)``.
    """

    heights_m: FloatArray
    """(ny, nx) ground heights at grid vertices."""
    cell_m: float
    trees: tuple[Tree, ...] = ()
    logs: tuple[Log, ...] = ()
    rocks: tuple[Rock, ...] = ()
    brush: tuple[Brush, ...] = ()
    water: tuple[Water, ...] = ()
    origin: GeoOrigin = GAULT_ORIGIN
    seed: int | None = None
    """The seed it was generated from; None for hand-built sites."""
    name: str = field(default="hand-built")

    def __post_init__(self) -> None:
        heights = np.array(self.heights_m, dtype=np.float64)
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise ValueError(
                f"Site.heights_m must be (ny, nx) with ny, nx >= 2, got {heights.shape}"
            )
        heights.flags.writeable = False
        object.__setattr__(self, "heights_m", heights)

    def digest(self) -> str:
        """SHA-256 over the heights and every obstacle: equal digests mean identical sites."""
        h = hashlib.sha256()
        h.update(repr(self.heights_m.shape).encode())
        h.update(self.heights_m.tobytes())
        h.update(repr((self.cell_m, self.trees, self.logs, self.rocks, self.brush)).encode())
        h.update(repr((self.water, self.origin, self.seed, self.name)).encode())
        return h.hexdigest()

    @classmethod
    def flat(cls, size_x_m: float, size_y_m: float, cell_m: float = 0.1) -> Site:
        """An empty flat site (for hand-built test sites; add obstacles with ``replace``)."""
        nx = round(size_x_m / cell_m) + 1
        ny = round(size_y_m / cell_m) + 1
        return cls(heights_m=np.zeros((ny, nx)), cell_m=cell_m)

    @property
    def size_x_m(self) -> float:
        """East-west extent."""
        return float((self.heights_m.shape[1] - 1) * self.cell_m)

    @property
    def size_y_m(self) -> float:
        """North-south extent."""
        return float((self.heights_m.shape[0] - 1) * self.cell_m)

    @property
    def centre_m(self) -> FloatArray:
        """(2,) the site's centre, where recordings start."""
        return np.array([self.size_x_m / 2.0, self.size_y_m / 2.0])

    def grid_xy(self) -> tuple[FloatArray, FloatArray]:
        """The x (ny, nx) and y (ny, nx) of every grid vertex."""
        ny, nx = self.heights_m.shape
        xs = np.arange(nx) * self.cell_m
        ys = np.arange(ny) * self.cell_m
        gx, gy = np.meshgrid(xs, ys)
        return gx, gy

    def height_at(self, xy: FloatArray) -> FloatArray:
        """Ground height, bilinear between vertices, at points (N, 2) -> (N,); clamped at edges."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        ny, nx = self.heights_m.shape
        fx = np.clip(p[:, 0] / self.cell_m, 0.0, nx - 1.000001)
        fy = np.clip(p[:, 1] / self.cell_m, 0.0, ny - 1.000001)
        j = np.floor(fx).astype(np.int64)
        i = np.floor(fy).astype(np.int64)
        tx = fx - j
        ty = fy - i
        h = self.heights_m
        out: FloatArray = (
            h[i, j] * (1 - tx) * (1 - ty)
            + h[i, j + 1] * tx * (1 - ty)
            + h[i + 1, j] * (1 - tx) * ty
            + h[i + 1, j + 1] * tx * ty
        )
        return out

    def normal_at(self, xy: FloatArray) -> FloatArray:
        """Unit ground normals (N, 3) at points (N, 2), from central differences over one cell."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        e = self.cell_m
        dx = np.array([e, 0.0])
        dy = np.array([0.0, e])
        gx = (self.height_at(p + dx) - self.height_at(p - dx)) / (2 * e)
        gy = (self.height_at(p + dy) - self.height_at(p - dy)) / (2 * e)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
        normals: FloatArray = n / np.linalg.norm(n, axis=1, keepdims=True)
        return normals


def _count(rng: np.random.Generator, rate: float, area_m2: float, per_m2: float) -> int:
    return int(rng.poisson(rate * area_m2 / per_m2))


def _far_from_centre(x: float, y: float, centre: FloatArray, radius_m: float) -> bool:
    return math.hypot(x - centre[0], y - centre[1]) > radius_m


def _terrain(rng: np.random.Generator, config: SiteConfig, nx: int, ny: int) -> FloatArray:
    """Rolling ground plus a few steep mounds, (ny, nx)."""
    sigma_cells = 4.0 / config.cell_m
    # Filtered white noise has std 1 / (2 sqrt(pi) sigma); scaling by its inverse keeps the
    # terrain's statistics (and slopes) the same whatever the site's size.
    noise = gaussian_filter(rng.standard_normal((ny, nx)), sigma_cells, mode="wrap")
    heights = 0.5 * config.hill_height_m * noise * (2.0 * math.sqrt(math.pi) * sigma_cells)
    gx = np.arange(nx) * config.cell_m
    gy = np.arange(ny) * config.cell_m
    X, Y = np.meshgrid(gx, gy)
    area = config.size_x_m * config.size_y_m
    centre = np.array([config.size_x_m / 2, config.size_y_m / 2])
    for _ in range(_count(rng, config.steep_hills_per_400m2, area, 400.0)):
        cx = rng.uniform(0, config.size_x_m)
        cy = rng.uniform(0, config.size_y_m)
        if not _far_from_centre(cx, cy, centre, config.clear_radius_m + 4.0):
            continue
        radius = rng.uniform(1.5, 3.0)
        peak = rng.uniform(1.2, 2.0) * radius
        r = np.hypot(X - cx, Y - cy)
        heights += peak * np.clip(1.0 - r / radius, 0.0, None) ** 1.2
    heights = heights - heights[ny // 2, nx // 2]
    # Level the start area so that every recording begins on safe ground.
    r = np.hypot(X - centre[0], Y - centre[1])
    t = np.clip((r - config.clear_radius_m) / 2.0, 0.0, 1.0)
    result: FloatArray = heights * t * t * (3.0 - 2.0 * t)
    return result


def _carve_water(
    rng: np.random.Generator, config: SiteConfig, heights: FloatArray
) -> tuple[FloatArray, list[Water]]:
    """Ponds and at most one stream: bowls carved below a water level; returns the new heights."""
    ny, nx = heights.shape
    gx = np.arange(nx) * config.cell_m
    gy = np.arange(ny) * config.cell_m
    X, Y = np.meshgrid(gx, gy)
    centre = np.array([config.size_x_m / 2, config.size_y_m / 2])
    discs: list[tuple[float, float, float]] = []
    area = config.size_x_m * config.size_y_m
    for _ in range(_count(rng, config.ponds_per_400m2, area, 400.0)):
        x = float(rng.uniform(0, config.size_x_m))
        y = float(rng.uniform(0, config.size_y_m))
        radius = float(rng.uniform(1.0, 2.5))
        if _far_from_centre(x, y, centre, config.clear_radius_m + radius + 1.0):
            discs.append((x, y, radius))
    if rng.uniform() < config.stream_probability:
        y0 = float(rng.uniform(0.2, 0.8) * config.size_y_m)
        phase = float(rng.uniform(0, 2 * math.pi))
        amplitude = float(rng.uniform(0.5, 2.0))
        radius = float(rng.uniform(0.5, 0.8))
        for x in np.arange(0.0, config.size_x_m + radius, radius):
            y = y0 + amplitude * math.sin(phase + x / 3.0)
            if _far_from_centre(float(x), y, centre, config.clear_radius_m + radius + 1.0):
                discs.append((float(x), y, radius))
    original = heights
    heights = heights.copy()
    water: list[Water] = []
    cell = config.cell_m
    for x, y, radius in discs:
        reach = radius + 0.5
        rows = slice(
            max(0, math.floor((y - reach) / cell)), min(ny, math.ceil((y + reach) / cell) + 1)
        )
        cols = slice(
            max(0, math.floor((x - reach) / cell)), min(nx, math.ceil((x + reach) / cell) + 1)
        )
        r = np.hypot(X[rows, cols] - x, Y[rows, cols] - y)
        inside = r < reach
        rim = float(original[rows, cols][inside].min()) if inside.any() else 0.0
        level = rim - 0.05
        bowl = level - 0.4 * np.clip(1.0 - (r / reach) ** 2, 0.0, None)
        block = heights[rows, cols]
        heights[rows, cols] = np.where(inside, np.minimum(block, bowl), block)
        water.append(Water(x, y, radius, level))
    return heights, water


def generate_site(seed: int, config: SiteConfig | None = None) -> Site:
    """A procedural forest site; the same seed and config give the same site, bit for bit.

    Args:
        seed: Seed of the site's random generator.
        config: Size, resolution and densities; the paper's 20 m x 20 m test zone by default.
    """
    config = config or SiteConfig()
    rng = np.random.default_rng(seed)
    nx = round(config.size_x_m / config.cell_m) + 1
    ny = round(config.size_y_m / config.cell_m) + 1
    size_x = (nx - 1) * config.cell_m
    size_y = (ny - 1) * config.cell_m
    heights = _terrain(rng, config, nx, ny)
    heights, water = _carve_water(rng, config, heights)
    area = size_x * size_y
    centre = np.array([size_x / 2, size_y / 2])

    def spot(margin_m: float) -> tuple[float, float] | None:
        x = float(rng.uniform(0, size_x))
        y = float(rng.uniform(0, size_y))
        if not _far_from_centre(x, y, centre, config.clear_radius_m + margin_m):
            return None
        if any(math.hypot(x - w.x_m, y - w.y_m) < w.radius_m + margin_m for w in water):
            return None
        return x, y

    trees: list[Tree] = []
    scale = config.obstacle_scale
    for _ in range(_count(rng, scale * config.trees_per_100m2, area, 100.0)):
        radius = float(rng.uniform(0.1, 0.35))
        height = float(rng.uniform(5.0, 12.0))
        where = spot(radius)
        if where is not None:
            trees.append(Tree(where[0], where[1], radius, height))
    logs: list[Log] = []
    for _ in range(_count(rng, scale * config.logs_per_100m2, area, 100.0)):
        length = float(rng.uniform(3.0, 8.0))
        radius = float(rng.uniform(0.12, 0.3))
        heading = float(rng.uniform(0, math.pi))
        where = spot(length / 2 + radius)
        if where is None:
            continue
        dx = 0.5 * length * math.cos(heading)
        dy = 0.5 * length * math.sin(heading)
        logs.append(Log(where[0] - dx, where[1] - dy, where[0] + dx, where[1] + dy, radius))
    rocks: list[Rock] = []
    for _ in range(_count(rng, scale * config.rocks_per_100m2, area, 100.0)):
        radius = float(rng.uniform(0.3, 0.8))
        where = spot(radius)
        if where is not None:
            rocks.append(Rock(where[0], where[1], radius))
    brush: list[Brush] = []
    for _ in range(_count(rng, config.brush_per_100m2, area, 100.0)):
        radius = float(rng.uniform(0.3, 0.9))
        height = float(rng.uniform(0.2, 0.5))
        where = spot(0.0)
        if where is not None:
            brush.append(Brush(where[0], where[1], radius, height))
    site = Site(
        heights_m=heights,
        cell_m=config.cell_m,
        trees=tuple(trees),
        logs=tuple(logs),
        rocks=tuple(rocks),
        brush=tuple(brush),
        water=tuple(water),
        origin=config.origin,
        seed=seed,
        name=site_name(seed, size_x, size_y, config.obstacle_scale),
    )
    logger.debug(
        "site %s: %d trees, %d logs, %d rocks, %d brush, %d water discs",
        site.name, len(trees), len(logs), len(rocks), len(brush), len(water),
    )  # fmt: skip
    return site
