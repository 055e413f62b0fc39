"""The MuJoCo model of a site with the simulated Husky in it, written as MJCF.

MuJoCo is imported inside the functions that need it: its renderer reads ``MUJOCO_GL`` at
import time, and the caller (the CLI, a test fixture) decides that before the first import.

The base is kinematic: :mod:`robot.sim.husky` integrates the skid-steer motion and places the
robot through its free joint; MuJoCo provides the geometry, the contacts between the chassis
and obstacles, and the camera images.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from robot.sim.site import Site
from topomap.errors import ConfigError
from topomap.geometry.camera import Distortion
from topomap.geometry.frames import quaternion_from_rotation
from topomap.robot_config import CameraSpec, RobotConfig

if TYPE_CHECKING:
    import mujoco

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

R_OPTICAL_MUJOCO: FloatArray = np.diag([1.0, -1.0, -1.0])
"""(3, 3) a MuJoCo camera frame (looks down -z, y up) in the optical frame (z forward, y down)."""

CHASSIS_HALF_M = (0.495, 0.335, 0.16)
"""Half length, width and height of the chassis collision box (a Husky is 0.99 x 0.67 m)."""
CHASSIS_LIFT_M = 0.22
"""Height of the chassis box centre above base_link (base_link sits on the ground)."""

SEE_THROUGH_GROUP = 1
"""Geom group of brush, tree crowns and water surfaces: seen by the cameras, but they do not
hide the ground from the oracle (brush is driven through; crowns are overhead)."""
ROBOT_GROUP = 2
"""Geom group of the robot's own body, hidden from its cameras."""
OBSTACLE_BIT = 2
"""contype/conaffinity bit shared by the chassis and obstacles only (not the terrain)."""


class Landmark(NamedTuple):
    """A small glowing sphere, for checking camera geometry against :func:`project`."""

    x_m: float
    y_m: float
    z_m: float
    radius_m: float = 0.05
    rgba: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class World:
    """A compiled MuJoCo model and its state, with the indices the simulator needs."""

    model: mujoco.MjModel
    data: mujoco.MjData
    site: Site
    camera_names: tuple[str, ...]
    chassis_geom: int
    obstacle_geoms: frozenset[int]
    terrain_lod: tuple[tuple[int, int], ...] = ()
    """(fine, coarse) geom ids of each terrain tile of a large site (:func:`terrain_tiles`):
    the coarse one, in :data:`COARSE_GROUP`, is drawn in place of the fine one far from a camera
    (:class:`robot.sim.render.CameraRig`)."""

    def set_pose(self, T_world_robot: FloatArray) -> None:
        """Place base_link at ``T_world_robot`` (4, 4, site frame); update geometry and contacts."""
        import mujoco

        q_xyzw = quaternion_from_rotation(T_world_robot[:3, :3])
        qpos = self.data.qpos
        qpos[0:3] = T_world_robot[:3, 3]
        qpos[3:7] = (q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2])
        mujoco.mj_fwdPosition(self.model, self.data)

    def chassis_contacts(self) -> list[int]:
        """Obstacle geoms the chassis penetrates at the current pose."""
        hits: list[int] = []
        data = self.data
        for k in range(data.ncon):
            contact = data.contact[k]
            pair = {int(contact.geom1), int(contact.geom2)}
            if self.chassis_geom in pair and contact.dist < 0.0:
                other = (pair - {self.chassis_geom}).pop()
                if other in self.obstacle_geoms:
                    hits.append(other)
        return hits


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _camera_xml(spec: CameraSpec) -> str:
    intr = spec.intrinsics
    if intr is None:
        raise ConfigError(f"camera {spec.name!r}: the simulator needs intrinsics in the config")
    if intr.distortion is not Distortion.NONE:
        raise ConfigError(
            f"camera {spec.name!r}: distortion {intr.distortion.value!r} cannot be simulated; "
            f"only 'none'"
        )
    if not (
        math.isclose(intr.fx, intr.fy, rel_tol=1e-6)
        and math.isclose(intr.cx, (intr.width - 1) / 2, abs_tol=1e-6)
        and math.isclose(intr.cy, (intr.height - 1) / 2, abs_tol=1e-6)
    ):
        raise ConfigError(
            f"camera {spec.name!r}: the simulator needs fx == fy and the principal point at the "
            f"image centre ({(intr.width - 1) / 2}, {(intr.height - 1) / 2}), got fx={intr.fx}, "
            f"fy={intr.fy}, cx={intr.cx}, cy={intr.cy}"
        )
    fovy_deg = math.degrees(2.0 * math.atan(intr.height / (2.0 * intr.fy)))
    R_base_mujoco = spec.T_base_camera[:3, :3] @ R_OPTICAL_MUJOCO
    xyaxes = _f(*R_base_mujoco[:, 0], *R_base_mujoco[:, 1])
    pos = _f(*spec.T_base_camera[:3, 3])
    return f'<camera name="{spec.name}" pos="{pos}" xyaxes="{xyaxes}" fovy="{fovy_deg:.8g}"/>'


def _robot_xml(robot: RobotConfig, start: FloatArray) -> str:
    hx, hy, hz = CHASSIS_HALF_M
    wheels = "\n".join(
        f'<geom type="cylinder" size="0.165 0.06" pos="{_f(sx * 0.256, sy * 0.285, 0.165)}" '
        f'euler="90 0 0" rgba="0.08 0.08 0.08 1" contype="0" conaffinity="0" '
        f'group="{ROBOT_GROUP}"/>'
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    cameras = "\n".join(_camera_xml(spec) for spec in robot.cameras)
    return f"""
    <body name="base_link" pos="{_f(*start)}">
      <freejoint name="base"/>
      <geom name="chassis" type="box" size="{_f(hx, hy, hz)}" pos="{_f(0, 0, CHASSIS_LIFT_M)}"
            rgba="0.95 0.75 0.05 1" contype="{OBSTACLE_BIT}" conaffinity="{OBSTACLE_BIT}"
            mass="50" group="{ROBOT_GROUP}"/>
      <geom type="box" size="0.04 0.04 0.06" pos="0 0 0.44" rgba="0.2 0.2 0.2 1"
            contype="0" conaffinity="0" group="{ROBOT_GROUP}" mass="0.1"/>
      {wheels}
      {cameras}
    </body>"""


def _site_xml(site: Site, landmarks: Sequence[Landmark]) -> list[str]:
    parts: list[str] = []
    o = OBSTACLE_BIT
    for k, t in enumerate(site.trees):
        z0 = float(site.height_at(np.array([t.x_m, t.y_m]))[0]) - 0.3
        parts.append(
            f'<geom name="tree{k}" type="cylinder" size="{_f(t.radius_m, t.height_m / 2)}" '
            f'pos="{_f(t.x_m, t.y_m, z0 + t.height_m / 2)}" material="bark" '
            f'contype="{o}" conaffinity="{o}"/>'
        )
        crown = max(1.2, 6.0 * t.radius_m)
        parts.append(
            f'<geom type="ellipsoid" size="{_f(crown, crown, 0.8 * crown)}" '
            f'pos="{_f(t.x_m, t.y_m, z0 + t.height_m)}" material="leaves" '
            f'contype="0" conaffinity="0" group="{SEE_THROUGH_GROUP}"/>'
        )
    for k, g in enumerate(site.logs):
        ends = site.height_at(np.array([[g.x0_m, g.y0_m], [g.x1_m, g.y1_m]])) + g.radius_m * 0.8
        parts.append(
            f'<geom name="log{k}" type="capsule" size="{g.radius_m:.6g}" '
            f'fromto="{_f(g.x0_m, g.y0_m, ends[0], g.x1_m, g.y1_m, ends[1])}" material="log" '
            f'contype="{o}" conaffinity="{o}"/>'
        )
    for k, r in enumerate(site.rocks):
        z = float(site.height_at(np.array([r.x_m, r.y_m]))[0])
        parts.append(
            f'<geom name="rock{k}" type="ellipsoid" '
            f'size="{_f(r.radius_m, r.radius_m * 0.9, r.radius_m * 0.6)}" '
            f'pos="{_f(r.x_m, r.y_m, z + 0.1 * r.radius_m)}" material="rock" '
            f'contype="{o}" conaffinity="{o}"/>'
        )
    for b in site.brush:
        z = float(site.height_at(np.array([b.x_m, b.y_m]))[0])
        parts.append(
            f'<geom type="ellipsoid" size="{_f(b.radius_m, b.radius_m, b.height_m)}" '
            f'pos="{_f(b.x_m, b.y_m, z)}" material="brush" contype="0" conaffinity="0" '
            f'group="{SEE_THROUGH_GROUP}"/>'
        )
    for w in site.water:
        parts.append(
            f'<geom type="cylinder" size="{_f(w.radius_m, 0.005)}" '
            f'pos="{_f(w.x_m, w.y_m, w.level_m)}" material="water" contype="0" conaffinity="0" '
            f'group="{SEE_THROUGH_GROUP}"/>'
        )
    for k, mark in enumerate(landmarks):
        parts.append(
            f'<geom name="landmark{k}" type="sphere" size="{mark.radius_m:.6g}" '
            f'pos="{_f(mark.x_m, mark.y_m, mark.z_m)}" rgba="{_f(*mark.rgba)}" '
            f'material="glow" contype="0" conaffinity="0"/>'
        )
    return parts


def terrain_heights(site: Site, terrain_cell_m: float) -> FloatArray:
    """(rows, cols) site heights resampled at about ``terrain_cell_m`` for the MuJoCo hfield.

    A coarser mesh renders much faster in software GL; the robot still rides on the site's own
    heights, so this only changes what the cameras see, by millimetres on smooth ground.
    """
    if terrain_cell_m <= site.cell_m:
        return site.heights_m
    cols = math.ceil(site.size_x_m / terrain_cell_m) + 1
    rows = math.ceil(site.size_y_m / terrain_cell_m) + 1
    gx, gy = np.meshgrid(
        np.linspace(0.0, site.size_x_m, cols), np.linspace(0.0, site.size_y_m, rows)
    )
    return site.height_at(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(rows, cols)


TILE_ABOVE_M = 40.0
"""Sites larger than this (either side) get their terrain as square tiles of :data:`TILE_M`, so
that the cameras render only the tiles near them (:class:`robot.sim.render.CameraRig` culls the
rest); smaller sites keep one heightfield named ``terrain``, as before."""
TILE_M = 5.0
"""Side of a terrain tile on large sites."""
COARSE_STEP = 5
"""A tile's coarse heightfield keeps every this-many-th vertex of the fine one (1 m at 0.2 m)."""
COARSE_GROUP = 5
"""Geom group of the coarse terrain tiles: hidden unless a camera draws them for a far tile
(MuJoCo shows groups 0-2 by default)."""


class TerrainTile(NamedTuple):
    """One heightfield of the terrain: its name and its vertices' rows and columns."""

    name: str
    rows: slice
    cols: slice


def terrain_tiles(site: Site, heights: FloatArray) -> list[TerrainTile]:
    """The heightfields ``heights`` (rows, cols) is drawn as; neighbours share their edge vertices.

    One tile ``terrain`` on sites of at most :data:`TILE_ABOVE_M` a side; square tiles
    ``terrain_I_J`` of about :data:`TILE_M` on larger ones.
    """
    ny, nx = heights.shape
    if max(site.size_x_m, site.size_y_m) <= TILE_ABOVE_M:
        return [TerrainTile("terrain", slice(0, ny), slice(0, nx))]
    step_x = max(1, round(TILE_M / (site.size_x_m / (nx - 1))))
    step_y = max(1, round(TILE_M / (site.size_y_m / (ny - 1))))
    starts_y = list(range(0, ny - 1, step_y))
    starts_x = list(range(0, nx - 1, step_x))
    return [
        TerrainTile(f"terrain_{i}_{j}", slice(r, min(r + step_y, ny - 1) + 1),
                    slice(c, min(c + step_x, nx - 1) + 1))
        for i, r in enumerate(starts_y)
        for j, c in enumerate(starts_x)
    ]  # fmt: skip


def _coarse(tile: TerrainTile) -> TerrainTile:
    """The coarse heightfield of ``tile``: every :data:`COARSE_STEP`-th vertex, ends included."""

    def thin(part: slice) -> slice:
        n = part.stop - part.start
        step = COARSE_STEP if (n - 1) % COARSE_STEP == 0 else max(1, n - 1)
        return slice(part.start, part.stop, step)

    return TerrainTile(f"{tile.name}_coarse", thin(tile.rows), thin(tile.cols))


def _terrain_xml(site: Site, heights: FloatArray) -> tuple[str, str]:
    """(assets, geoms) MJCF of the terrain's heightfields, heights set after compiling."""
    zmin, zmax = float(heights.min()), float(heights.max())
    zrange = max(zmax - zmin, 1e-3)
    ny, nx = heights.shape
    dx, dy = site.size_x_m / (nx - 1), site.size_y_m / (ny - 1)
    assets, geoms, materials = [], [], set()
    for tile in terrain_tiles(site, heights):
        rows, cols = tile.rows.stop - tile.rows.start, tile.cols.stop - tile.cols.start
        hx, hy = (cols - 1) * dx / 2, (rows - 1) * dy / 2
        cx, cy = tile.cols.start * dx + hx, tile.rows.start * dy + hy
        assets.append(
            f'<hfield name="{tile.name}" nrow="{rows}" ncol="{cols}" '
            f'size="{_f(hx, hy, zrange, 1.0)}"/>'
        )
        # The soil texture repeats every 2 m whatever the tile's size.
        material = "ground" if tile.name == "terrain" else f"ground_{cols - 1}x{rows - 1}"
        if material not in materials:
            materials.add(material)
            assets.append(f'<material name="{material}" texture="soil" texrepeat="{_f(hx, hy)}"/>')
        geoms.append(
            f'<geom name="{tile.name}" type="hfield" hfield="{tile.name}" '
            f'pos="{_f(cx, cy, zmin)}" material="{material}" contype="1" conaffinity="1"/>'
        )
        if tile.name != "terrain":
            coarse = _coarse(tile)
            rows, cols = len(range(*coarse.rows.indices(ny))), len(range(*coarse.cols.indices(nx)))
            assets.append(
                f'<hfield name="{coarse.name}" nrow="{rows}" ncol="{cols}" '
                f'size="{_f(hx, hy, zrange, 1.0)}"/>'
            )
            geoms.append(
                f'<geom name="{coarse.name}" type="hfield" hfield="{coarse.name}" '
                f'pos="{_f(cx, cy, zmin)}" material="{material}" contype="0" conaffinity="0" '
                f'group="{COARSE_GROUP}"/>'
            )
    return "\n    ".join(assets), "\n    ".join(geoms)


def world_xml(
    site: Site,
    robot: RobotConfig,
    start_xy: FloatArray,
    landmarks: Sequence[Landmark] = (),
    terrain_cell_m: float = 0.2,
    offsamples: int = 0,
) -> str:
    """MJCF of ``site`` with the robot at ``start_xy`` (2,); heights are set after compiling.

    ``offsamples`` is the offscreen multisampling (0: none, the fastest in software GL).
    """
    heights = terrain_heights(site, terrain_cell_m)
    sx, sy = site.size_x_m, site.size_y_m
    hfields, terrain = _terrain_xml(site, heights)
    extent = math.hypot(sx, sy) + 20.0
    width = max((c.intrinsics.width for c in robot.cameras if c.intrinsics), default=224)
    height = max((c.intrinsics.height for c in robot.cameras if c.intrinsics), default=224)
    start = np.array([start_xy[0], start_xy[1], float(site.height_at(start_xy)[0]) + 0.01])
    body = "\n    ".join(_site_xml(site, landmarks))
    return f"""<mujoco model="{site.name}">
  <compiler angle="degree"/>
  <option gravity="0 0 0" timestep="0.02"/>
  <statistic extent="{extent:.6g}" center="{_f(sx / 2, sy / 2, 0)}"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="0" offsamples="{offsamples}"/>
    <map znear="{0.03 / extent:.6g}" zfar="{300.0 / extent:.6g}" haze="0.2"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
    <rgba haze="0.75 0.82 0.88 1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.62 0.76 0.92"
             rgb2="0.92 0.94 0.96" width="64" height="64"/>
    <texture name="soil" type="2d" builtin="checker" rgb1="0.36 0.30 0.20"
             rgb2="0.30 0.26 0.17" mark="random"
             markrgb="0.22 0.32 0.14" random="0.25" width="512" height="512"/>
    <material name="bark" rgba="0.33 0.24 0.16 1"/>
    <material name="leaves" rgba="0.18 0.42 0.16 1"/>
    <material name="log" rgba="0.45 0.34 0.22 1"/>
    <material name="rock" rgba="0.5 0.5 0.48 1"/>
    <material name="brush" rgba="0.32 0.55 0.2 1"/>
    <material name="water" rgba="0.15 0.35 0.6 0.9" specular="0.6"/>
    <material name="glow" emission="1" specular="0"/>
    {hfields}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 30" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.55"
           castshadow="false"/>
    {terrain}
    {body}
    {_robot_xml(robot, start)}
  </worldbody>
</mujoco>
"""


def build_world(
    site: Site,
    robot: RobotConfig,
    start_xy: FloatArray | None = None,
    landmarks: Sequence[Landmark] = (),
    terrain_cell_m: float = 0.2,
) -> World:
    """Compile the MuJoCo world of ``site`` with the robot at ``start_xy`` (default: the centre).

    ``terrain_cell_m`` is the spacing of the rendered terrain mesh (see :func:`terrain_heights`).

    Raises:
        ConfigError: a camera of ``robot`` cannot be simulated (distortion, off-centre
            principal point, fx != fy).
    """
    import mujoco

    start = site.centre_m if start_xy is None else np.asarray(start_xy, dtype=np.float64)
    model = mujoco.MjModel.from_xml_string(world_xml(site, robot, start, landmarks, terrain_cell_m))
    heights = terrain_heights(site, terrain_cell_m)
    zmin = float(heights.min())
    zrange = max(float(heights.max()) - zmin, 1e-3)
    normalised = (heights - zmin) / zrange
    tiles = terrain_tiles(site, heights)
    lod: list[tuple[int, int]] = []
    for tile in tiles:
        parts = [tile] if tile.name == "terrain" else [tile, _coarse(tile)]
        for part in parts:
            k = int(model.hfield(part.name).id)
            adr = int(model.hfield_adr[k])
            block = normalised[part.rows, part.cols]
            model.hfield_data[adr : adr + block.size] = block.ravel()
        if len(parts) == 2:
            lod.append((int(model.geom(tile.name).id), int(model.geom(parts[1].name).id)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    obstacles = frozenset(
        g
        for g in range(model.ngeom)
        if int(model.geom_contype[g]) & OBSTACLE_BIT and g != model.geom("chassis").id
    )
    logger.debug("built world %s: %d geoms", site.name, model.ngeom)
    return World(
        model=model,
        data=data,
        site=site,
        camera_names=robot.camera_names,
        chassis_geom=int(model.geom("chassis").id),
        obstacle_geoms=obstacles,
        terrain_lod=tuple(lod),
    )
