"""The oracle labeler: ground-truth image- and edge-level traversability (Definitions 1 and 2).

Image level: from the node's pose, is there a path to the target on safe ground whose every
point is visible in that one image? The robot's own footprint, under the cameras, counts as
seen. Edge level combines the image-level results of both ends with
:func:`topomap.model.combine_image_level`. A ground point is in view when it projects inside
the image and, given a depth rendering, nothing solid (trunk, log, rock, hill) hides it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter

from robot.sim.site import Site
from robot.sim.truth import TruthGrid, has_safe_path
from topomap.geometry.camera import CameraModel, project
from topomap.geometry.frames import invert_transform, transform_from_pose, transform_points
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import BuiltMap
from topomap.model import EdgeKind, Traversability, combine_image_level

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class OracleConfig:
    """How far the oracle looks and what it counts as the robot's own spot."""

    view_range_m: float = 8.0
    """Only ground this close to the camera counts as in view."""
    start_radius_m: float = 0.8
    """Ground this close to the viewing node counts as seen (it is under the robot)."""
    snap_m: float = 0.3
    """Start and goal are reached from safe ground this close (absorbs GPS noise)."""
    depth_tolerance_m: float = 0.1
    """A ground point is hidden when the image shows something this much (plus 5 %) closer."""


@dataclass(frozen=True, slots=True)
class OracleLabel:
    """The oracle's verdict on one edge."""

    edge_index: int
    state: Traversability
    images: int
    """Images (of either end) in which the other end is visible."""
    views: tuple[tuple[int, str, Traversability], ...] = ()
    """(viewer node, camera name, Definition 1 verdict) for each of those images."""


def view_mask(
    site: Site,
    T_world_robot: FloatArray,
    camera: CameraModel,
    config: OracleConfig | None = None,
    depth_m: npt.NDArray[np.float32] | None = None,
) -> BoolArray:
    """(ny, nx) grid vertices whose ground point is visible in ``camera`` at ``T_world_robot``.

    Args:
        site: The site.
        T_world_robot: (4, 4) pose of the robot, site frame.
        camera: The camera.
        config: View range.
        depth_m: (H, W) rendered depth of the solid scene from this camera
            (:meth:`robot.sim.render.CameraRig.render_depth`); a ground point farther than what
            the image shows at its pixel is hidden. None ignores occlusion.
    """
    mask = np.zeros(site.heights_m.shape, dtype=bool)
    seen, rows, cols = _view_window(site, T_world_robot, camera, config or OracleConfig(), depth_m)
    mask[rows, cols] = seen
    return mask


def _view_window(
    site: Site,
    T_world_robot: FloatArray,
    camera: CameraModel,
    config: OracleConfig,
    depth_m: npt.NDArray[np.float32] | None,
) -> tuple[BoolArray, slice, slice]:
    """:func:`view_mask` in the box of ``config.view_range_m`` around the robot: nothing outside.

    Returns (mask, rows, cols): the mask (rows, cols) of the box and the box's grid slices.
    """
    ny, nx = site.heights_m.shape
    cell = site.cell_m
    reach = config.view_range_m
    x0, y0 = T_world_robot[0, 3], T_world_robot[1, 3]
    c0 = max(0, int((x0 - reach) / cell))
    c1 = min(nx, int((x0 + reach) / cell) + 2)
    r0 = max(0, int((y0 - reach) / cell))
    r1 = min(ny, int((y0 + reach) / cell) + 2)
    rows, cols = slice(r0, max(r0, r1)), slice(c0, max(c0, c1))
    if c0 >= c1 or r0 >= r1:
        return np.zeros((rows.stop - r0, cols.stop - c0), dtype=bool), rows, cols
    col_ids, row_ids = np.meshgrid(np.arange(c0, c1), np.arange(r0, r1))
    points = np.stack(
        [col_ids.ravel() * cell, row_ids.ravel() * cell, site.heights_m[rows, cols].ravel()],
        axis=1,
    )
    pixels, visible = project(points, T_world_robot, camera)
    near = np.hypot(points[:, 0] - x0, points[:, 1] - y0) <= reach
    seen = visible & near
    if depth_m is not None and seen.any():
        if depth_m.shape != (camera.height, camera.width):
            raise ValueError(f"depth image {depth_m.shape} does not fit camera {camera.name!r}")
        # The farthest depth around the pixel: at grazing angles the ground's depth changes
        # fast from row to row, while an occluder covers several pixels.
        farthest = maximum_filter(depth_m, size=3)
        T_camera_world = invert_transform(T_world_robot @ camera.T_base_camera)
        z = transform_points(T_camera_world, points[seen])[:, 2]
        u = np.clip(np.rint(pixels[seen, 0]).astype(np.int64), 0, camera.width - 1)
        v = np.clip(np.rint(pixels[seen, 1]).astype(np.int64), 0, camera.height - 1)
        shown = farthest[v, u]
        seen[np.nonzero(seen)[0]] = z <= shown + config.depth_tolerance_m + 0.05 * z
    return seen.reshape(row_ids.shape), rows, cols


def image_traversable(
    site: Site,
    truth: TruthGrid,
    T_world_robot: FloatArray,
    camera: CameraModel,
    goal: FloatArray,
    config: OracleConfig | None = None,
    depth_m: npt.NDArray[np.float32] | None = None,
) -> bool:
    """Definition 1: a safe path from the robot to ``goal`` (3,) that stays in the image.

    The path may only use the camera's view (within ``config.view_range_m``) and the start disc
    around the robot, both inside the view box around it, so the search looks only there: its
    cost does not grow with the site.

    Args:
        site: The site.
        truth: Its ground truth.
        T_world_robot: (4, 4) pose of the viewing node, site frame.
        camera: The camera that took the image.
        goal: (3,) target position, site frame.
        config: View range and tolerances.
        depth_m: (H, W) rendered depth for occlusion (see :func:`view_mask`); None ignores it.
    """
    config = config or OracleConfig()
    _, goal_visible = project(goal[None, :], T_world_robot, camera)
    if not goal_visible[0]:
        return False
    allowed, rows, cols = _view_window(site, T_world_robot, camera, config, depth_m)
    cell = site.cell_m
    start = T_world_robot[:2, 3]
    xs = np.arange(cols.start, cols.stop) * cell
    ys = np.arange(rows.start, rows.stop) * cell
    allowed |= np.hypot(xs[None, :] - start[0], ys[:, None] - start[1]) <= config.start_radius_m
    return has_safe_path(truth, start, goal[:2], allowed, snap_m=config.snap_m, window=(rows, cols))


def map_to_site(positions_map: FloatArray, map_origin: GeoOrigin, site: Site) -> FloatArray:
    """Positions (N, 3) in a map's ENU frame expressed in the site frame, through WGS84."""
    lat, lon, alt = LocalFrame(map_origin).to_wgs84(positions_map)
    out: FloatArray = LocalFrame(site.origin).to_enu(lat, lon, alt)
    return out.reshape(-1, 3)


def label_edges(
    site: Site,
    truth: TruthGrid,
    built: BuiltMap,
    cameras: tuple[CameraModel, ...],
    map_origin: GeoOrigin,
    config: OracleConfig | None = None,
    depth_at: Callable[[FloatArray], Mapping[str, npt.NDArray[np.float32]]] | None = None,
    edges: Collection[int] | None = None,
) -> list[OracleLabel]:
    """Oracle labels for every non-driven edge whose ends see each other in some image.

    Args:
        site: The site the map's recordings were made in.
        truth: Its ground truth.
        built: The map with its visibility rows.
        cameras: Camera models in the map's camera-index order.
        map_origin: WGS84 origin of the map's ENU frame.
        config: View range and tolerances.
        depth_at: Camera name -> (H, W) depth of the solid scene for a robot at
            ``T_world_robot`` (4, 4, site frame), e.g. :meth:`CameraRig.depth_at
            <robot.sim.render.CameraRig.depth_at>`; None ignores occlusion.
        edges: Only these edge indices (the others are not looked at); None for every edge.
    """
    topo = built.topo
    wanted = None if edges is None else {int(e) for e in edges}
    positions = map_to_site(topo.positions, map_origin, site)
    vis = built.visibility
    index_of = {
        (int(a), int(b)): k for k, (a, b) in enumerate(topo.edges) if
        EdgeKind.from_code(int(topo.edge_kinds[k])) is not EdgeKind.DRIVEN
        and (wanted is None or k in wanted)
    }  # fmt: skip
    results: dict[int, list[tuple[int, str, Traversability]]] = {}
    poses: dict[int, FloatArray] = {}
    depths: dict[int, Mapping[str, npt.NDArray[np.float32]]] = {}
    for viewer, cam, target in zip(vis.viewer, vis.camera, vis.target, strict=True):
        a, b = sorted((int(viewer), int(target)))
        edge = index_of.get((a, b))
        if edge is None:
            continue
        v = int(viewer)
        if v not in poses:
            poses[v] = transform_from_pose(positions[v], topo.orientations[v])
            if depth_at is not None:
                depths[v] = depth_at(poses[v])
        camera = cameras[int(cam)]
        depth = depths[v].get(camera.name) if depth_at is not None else None
        ok = image_traversable(site, truth, poses[v], camera, positions[int(target)], config, depth)
        results.setdefault(edge, []).append(
            (v, camera.name, Traversability.TRAVERSABLE if ok else Traversability.UNTRAVERSABLE)
        )
    labels = [
        OracleLabel(
            edge, combine_image_level(state for _, _, state in found), len(found), tuple(found)
        )
        for edge, found in sorted(results.items())
    ]
    logger.info(
        "oracle labelled %d edges: %d traversable",
        len(labels), sum(lab.state is Traversability.TRAVERSABLE for lab in labels),
    )  # fmt: skip
    return labels
