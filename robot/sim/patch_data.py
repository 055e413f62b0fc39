"""Per-patch targets the simulator knows exactly, for pre-training the small backbone.

For random robot poses on safe ground of procedural sites, the three cameras are rendered
(RGB, solid-scene depth, geom ids) and every 14 px patch of the 16 x 16 grid gets:

* ``class_fraction`` (16, 16, K): share of its pixels showing each of :data:`CLASSES`;
* ``log_depth`` (16, 16): mean log of the solid-scene depth (m) over its pixels that hit
  something within ``max_range_m``, with ``depth_valid`` (16, 16) the share of such pixels;
* ``safe`` (16, 16): share of those pixels whose back-projected point lies where the robot's
  centre may be (:meth:`TruthGrid.is_traversable`), with ``safe_valid`` (16, 16) the share of
  pixels whose point lies on the site.

Brush, tree crowns and water surfaces are see-through for the depth (see
:meth:`CameraRig.render_depth`), so ``safe`` is about the ground under them: brush is driven
through, water is unsafe. Shards are compressed ``.npz`` files, one per site, next to an
``info.json``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from models.datasets.patches import FORMAT_VERSION, PatchDataError, read_patch_info
from robot.sim.husky import pose_on_terrain
from robot.sim.render import CameraRig
from robot.sim.site import Site, SiteConfig, generate_site
from robot.sim.truth import TruthGrid, compute_truth
from robot.sim.world import ROBOT_GROUP, World, build_world
from topomap.errors import ConfigError
from topomap.robot_config import Intrinsics, RobotConfig

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

FIRST_SEED = 5000
"""Lowest site seed allowed: smaller seeds are the training and evaluation sites of other
experiments (1-13, 31-47, 201-204, 500, 1000-1002) and must stay unseen by the backbone."""
PATCH_PX = 14
"""Side of one patch in pixels."""
GRID = 16
"""Patches per image side (224 px images)."""
IMAGE_PX = PATCH_PX * GRID

CLASSES = ("ground", "trunk", "log", "rock", "brush", "water", "canopy", "sky")
"""Scene classes of the per-patch fractions, in channel order."""
_MATERIAL_CLASS = {
    "bark": "trunk",
    "log": "log",
    "rock": "rock",
    "brush": "brush",
    "water": "water",
    "leaves": "canopy",
    "ground": "ground",
}
SKY = CLASSES.index("sky")


@dataclass(frozen=True, slots=True)
class PatchDataConfig:
    """How poses are drawn and targets computed."""

    poses_per_site: int = 40
    """Robot poses per site (three images each)."""
    max_range_m: float = 30.0
    """Pixels farther than this have no depth or safety target."""
    edge_margin_m: float = 1.5
    """Poses keep this far from the site's edges."""
    aim_fraction: float = 0.5
    """Share of poses that face a random obstacle or pond 2-8 m away (the rest face anywhere):
    obstacles are rare in uniform views, and they are what the backbone must see."""
    seed: int = 0
    """Seed of the pose draws (mixed with the site seed)."""

    def __post_init__(self) -> None:
        if self.poses_per_site < 1:
            raise ConfigError(f"poses_per_site={self.poses_per_site} must be >= 1")
        if not (math.isfinite(self.max_range_m) and self.max_range_m > 0):
            raise ConfigError(f"max_range_m={self.max_range_m!r} must be positive")
        if not (math.isfinite(self.edge_margin_m) and self.edge_margin_m >= 0):
            raise ConfigError(f"edge_margin_m={self.edge_margin_m!r} must be >= 0")
        if not 0.0 <= self.aim_fraction <= 1.0:
            raise ConfigError(f"aim_fraction={self.aim_fraction!r} must be in [0, 1]")


@dataclass(frozen=True, slots=True)
class PatchTargets:
    """Per-patch targets of one image (row 0 is the top of the image)."""

    class_fraction: npt.NDArray[np.float32]
    """(16, 16, K) share of each class in :data:`CLASSES`; rows sum to 1."""
    log_depth: npt.NDArray[np.float32]
    """(16, 16) mean log depth (m) over pixels with depth; 0 where none."""
    depth_valid: npt.NDArray[np.float32]
    """(16, 16) share of pixels with a depth within range."""
    safe: npt.NDArray[np.float32]
    """(16, 16) share of on-site pixels whose ground point is safe; 0 where none."""
    safe_valid: npt.NDArray[np.float32]
    """(16, 16) share of pixels whose point is on the site within range."""


def check_seeds(seeds: Sequence[int]) -> None:
    """Raise ConfigError unless every site seed is at least :data:`FIRST_SEED`."""
    low = sorted(s for s in seeds if s < FIRST_SEED)
    if low:
        raise ConfigError(
            f"site seeds {low[:5]} are below {FIRST_SEED}: those sites belong to other "
            f"experiments and must stay unseen; use --sites {FIRST_SEED}-{FIRST_SEED + 49}"
        )


def parse_site_range(text: str) -> list[int]:
    """``"5000-5049"`` -> seeds 5000..5049; ``"5003"`` -> [5003].

    Raises:
        ConfigError: not ``A`` or ``A-B`` with A <= B, or a seed below :data:`FIRST_SEED`.
    """
    parts = text.split("-")
    try:
        if len(parts) == 1:
            first = last = int(parts[0])
        elif len(parts) == 2:
            first, last = int(parts[0]), int(parts[1])
        else:
            raise ValueError(text)
    except ValueError:
        raise ConfigError(f"--sites {text!r} must look like '5000-5049' or '5003'") from None
    if last < first:
        raise ConfigError(f"--sites {text!r}: the last seed is below the first")
    seeds = list(range(first, last + 1))
    check_seeds(seeds)
    return seeds


def geom_classes(world: World) -> npt.NDArray[np.int8]:
    """(ngeom,) index into :data:`CLASSES` of every geom; -1 for the robot's own (never seen).

    Raises:
        ValueError: a visible geom whose material has no class (a bug in the world's MJCF).
    """
    model = world.model
    # Terrain tiles of large sites have materials ``ground_COLSxROWS`` (robot.sim.world).
    names = {
        m: base
        for m in range(model.nmat)
        if (base := model.material(m).name.split("_")[0]) in _MATERIAL_CLASS
    }
    out = np.full(model.ngeom, -1, dtype=np.int8)
    for g in range(model.ngeom):
        if int(model.geom_group[g]) == ROBOT_GROUP:
            continue
        material = names.get(int(model.geom_matid[g]))
        if material is None:
            raise ValueError(f"geom {g} ({model.geom(g).name!r}) has no scene class")
        out[g] = CLASSES.index(_MATERIAL_CLASS[material])
    return out


def _patch_mean(values: FloatArray) -> FloatArray:
    """(224, 224, ...) -> (16, 16, ...) mean over each 14 x 14 patch."""
    shape = (GRID, PATCH_PX, GRID, PATCH_PX, *values.shape[2:])
    mean: FloatArray = values.reshape(shape).mean(axis=(1, 3))
    return mean


def patch_targets(
    depth_m: npt.NDArray[np.float32],
    geom_ids: npt.NDArray[np.int32],
    classes: npt.NDArray[np.int8],
    T_world_camera: FloatArray,
    intrinsics: Intrinsics,
    truth: TruthGrid,
    max_range_m: float,
) -> PatchTargets:
    """Targets of one 224 x 224 image.

    Args:
        depth_m: (224, 224) solid-scene depth along the optical axis.
        geom_ids: (224, 224) geom seen in each pixel, -1 for the sky.
        classes: (ngeom,) class of each geom (:func:`geom_classes`).
        T_world_camera: (4, 4) optical frame (z forward, y down) in the site frame.
        intrinsics: the camera's pinhole intrinsics (no distortion).
        truth: the site's ground truth.
        max_range_m: farther pixels get no depth or safety target.
    """
    if depth_m.shape != (IMAGE_PX, IMAGE_PX) or geom_ids.shape != (IMAGE_PX, IMAGE_PX):
        raise ValueError(f"images must be {IMAGE_PX} x {IMAGE_PX}, got {depth_m.shape}")
    cls = np.where(geom_ids >= 0, classes[np.clip(geom_ids, 0, None)], SKY)
    cls = np.where(cls < 0, SKY, cls)
    one_hot = (cls[..., None] == np.arange(len(CLASSES))).astype(np.float64)  # (H, W, K)
    depth = depth_m.astype(np.float64)
    has_depth = np.isfinite(depth) & (depth > 0) & (depth <= max_range_m)
    v, u = np.mgrid[0:IMAGE_PX, 0:IMAGE_PX].astype(np.float64)
    z = np.where(has_depth, depth, 1.0)
    p_camera = np.stack(
        [(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z],
        axis=-1,
    ).reshape(-1, 3)  # (H W, 3)
    p_world = p_camera @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
    xy = p_world[:, :2]
    ny, nx = truth.traversable.shape
    on_site = (
        (xy[:, 0] >= 0)
        & (xy[:, 1] >= 0)
        & (xy[:, 0] <= (nx - 1) * truth.cell_m)
        & (xy[:, 1] <= (ny - 1) * truth.cell_m)
    ).reshape(IMAGE_PX, IMAGE_PX) & has_depth
    is_safe = truth.is_traversable(xy).reshape(IMAGE_PX, IMAGE_PX) & on_site
    depth_valid = _patch_mean(has_depth.astype(np.float64))
    log_sum = _patch_mean(np.where(has_depth, np.log(z), 0.0))
    safe_valid = _patch_mean(on_site.astype(np.float64))
    safe_sum = _patch_mean(is_safe.astype(np.float64))
    return PatchTargets(
        class_fraction=_patch_mean(one_hot).astype(np.float32),
        log_depth=np.where(depth_valid > 0, log_sum / np.maximum(depth_valid, 1e-9), 0.0).astype(
            np.float32
        ),
        depth_valid=depth_valid.astype(np.float32),
        safe=np.where(safe_valid > 0, safe_sum / np.maximum(safe_valid, 1e-9), 0.0).astype(
            np.float32
        ),
        safe_valid=safe_valid.astype(np.float32),
    )


def _hazard_points(site: Site) -> FloatArray:
    """(N, 2) centres of the site's trunks, rocks, ponds and points along its logs."""
    points = [(t.x_m, t.y_m) for t in site.trees] + [(r.x_m, r.y_m) for r in site.rocks]
    points += [(w.x_m, w.y_m) for w in site.water]
    for g in site.logs:
        points += [(g.x0_m + f * (g.x1_m - g.x0_m), g.y0_m + f * (g.y1_m - g.y0_m)) for f in
                   (0.25, 0.5, 0.75)]  # fmt: skip
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def sample_poses(
    site: Site,
    truth: TruthGrid,
    count: int,
    margin_m: float,
    rng: np.random.Generator,
    aim_fraction: float = 0.0,
) -> list[FloatArray]:
    """``count`` poses ``T_world_robot`` (4, 4) on safe ground, uniform in place.

    A share ``aim_fraction`` of them faces (within 20 degrees) a hazard 2-8 m away, where one
    is; the others have a uniform heading.

    Raises:
        ConfigError: the site has (almost) no safe ground inside the margin.
    """
    hazards = _hazard_points(site)
    poses: list[FloatArray] = []
    tries = 0
    while len(poses) < count:
        tries += 1
        if tries > 200 * count:
            raise ConfigError(f"site {site.name}: found only {len(poses)} safe poses of {count}")
        x = float(rng.uniform(margin_m, site.size_x_m - margin_m))
        y = float(rng.uniform(margin_m, site.size_y_m - margin_m))
        if not truth.is_traversable(np.array([[x, y]]))[0]:
            continue
        yaw = float(rng.uniform(-math.pi, math.pi))
        if rng.uniform() < aim_fraction and len(hazards):
            dist = np.hypot(hazards[:, 0] - x, hazards[:, 1] - y)
            near = np.flatnonzero((dist > 2.0) & (dist < 8.0))
            if near.size:
                hx, hy = hazards[int(rng.choice(near))]
                yaw = math.atan2(hy - y, hx - x) + float(rng.normal(0.0, math.radians(20.0)))
        poses.append(pose_on_terrain(site, x, y, yaw))
    return poses


def render_samples(
    site: Site,
    robot: RobotConfig,
    poses: Sequence[FloatArray],
    max_range_m: float,
    on_pose: Callable[[], None] | None = None,
) -> dict[str, npt.NDArray[np.generic]]:
    """Render every camera at every pose and compute its targets.

    Returns:
        Arrays over the M = len(poses) x cameras images: ``images`` (M, 224, 224, 3) uint8,
        ``class_fraction`` (M, 16, 16, K), ``log_depth``, ``depth_valid``, ``safe``,
        ``safe_valid`` (M, 16, 16) float16, ``camera`` (M,) index into ``robot.camera_names``
        and ``T_world_robot`` (M, 4, 4).
    """
    truth = compute_truth(site)
    world = build_world(site, robot)
    classes = geom_classes(world)
    columns: dict[str, list[npt.NDArray[np.generic]]] = {
        k: []
        for k in ("images", "class_fraction", "log_depth", "depth_valid", "safe", "safe_valid")
    }
    cameras: list[int] = []
    T_list: list[FloatArray] = []
    with CameraRig(world) as rig:
        for T_world_robot in poses:
            world.set_pose(T_world_robot)
            rgb = rig.render()
            depth = rig.render_depth()
            ids = rig.render_geom_ids()
            for index, name in enumerate(robot.camera_names):
                spec = robot.camera(name)
                if spec.intrinsics is None:
                    raise ConfigError(f"camera {name!r}: the simulator needs intrinsics")
                targets = patch_targets(
                    depth[name],
                    ids[name],
                    classes,
                    T_world_robot @ spec.T_base_camera,
                    spec.intrinsics,
                    truth,
                    max_range_m,
                )
                columns["images"].append(rgb[name])
                for key in ("class_fraction", "log_depth", "depth_valid", "safe", "safe_valid"):
                    columns[key].append(getattr(targets, key).astype(np.float16))
                cameras.append(index)
                T_list.append(T_world_robot)
            if on_pose is not None:
                on_pose()
    out: dict[str, npt.NDArray[np.generic]] = {k: np.stack(v) for k, v in columns.items()}
    out["camera"] = np.asarray(cameras, dtype=np.int8)
    out["T_world_robot"] = np.stack(T_list)
    return out


class PatchDataSummary(NamedTuple):
    """What :func:`save_patch_data` wrote."""

    images: int
    sites: int
    digest: str
    """16 hex digits over the shards' bytes (the pre-training metadata records it)."""


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_patch_data(
    out: Path,
    seeds: Sequence[int],
    robot: RobotConfig,
    config: PatchDataConfig | None = None,
    site_config: SiteConfig | None = None,
    on_pose: Callable[[], None] | None = None,
) -> PatchDataSummary:
    """Render ``seeds`` into ``out``: ``site-SEED.npz`` shards and ``info.json``.

    Raises:
        ConfigError: a seed below :data:`FIRST_SEED`, or a site without safe ground.
    """
    config = config or PatchDataConfig()
    site_config = site_config or SiteConfig()
    check_seeds(seeds)
    out.mkdir(parents=True, exist_ok=True)
    shards: list[dict[str, object]] = []
    for seed in seeds:
        site = generate_site(seed, site_config)
        rng = np.random.default_rng([config.seed, seed])
        poses = sample_poses(
            site,
            compute_truth(site),
            config.poses_per_site,
            config.edge_margin_m,
            rng,
            config.aim_fraction,
        )
        arrays = render_samples(site, robot, poses, config.max_range_m, on_pose)
        path = out / f"site-{seed}.npz"
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]  # numpy's stubs: **kwds
        shards.append(
            {"file": path.name, "seed": seed, "site": site.name, "images": len(arrays["camera"])}
        )
        logger.info("site %s: %d images -> %s", site.name, len(arrays["camera"]), path)
    info: dict[str, object] = {
        "format_version": FORMAT_VERSION,
        "classes": list(CLASSES),
        "patch_px": PATCH_PX,
        "grid": GRID,
        "cameras": list(robot.camera_names),
        "robot": robot.name,
        "config": asdict(config),
        "site_config": {"size_x_m": site_config.size_x_m, "size_y_m": site_config.size_y_m},
        "shards": shards,
        "digest": hashlib.sha256(
            "".join(_file_digest(out / str(s["file"])) for s in shards).encode()
        ).hexdigest()[:16],
    }
    (out / "info.json").write_text(json.dumps(info, indent=2))
    images = sum(int(str(s["images"])) for s in shards)
    return PatchDataSummary(images, len(shards), str(info["digest"]))


def load_patch_info(root: Path) -> dict[str, object]:
    """The ``info.json`` of a patch-data folder, checked.

    Raises:
        PatchDataError: missing, unreadable or of another format version; a shard is missing.
    """
    info = read_patch_info(root)
    path = root / "info.json"
    if list(info.get("classes", [])) != list(CLASSES):
        raise PatchDataError(path, f"classes {info.get('classes')!r}; expected {list(CLASSES)}")
    return info
