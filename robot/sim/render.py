"""Offscreen rendering of the robot's cameras (run with ``MUJOCO_GL=egl`` on a headless machine)."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from robot.sim.world import COARSE_GROUP, ROBOT_GROUP, SEE_THROUGH_GROUP, World

if TYPE_CHECKING:
    import mujoco

logger = logging.getLogger(__name__)

ImageArray = npt.NDArray[np.uint8]

CULLED_GROUP = COARSE_GROUP
"""Geom group that no camera renders: :class:`CameraRig` moves culled geoms there while it draws
(the coarse terrain tiles live there when not drawn)."""
CULL_MARGIN_RAD = math.radians(3.0)
"""Extra angle kept around a camera's view cone when culling."""


class CameraRig:
    """Renders every camera of a :class:`World` to RGB arrays, one offscreen context for all.

    Use as a context manager, or call :meth:`close`, to free the GL context.

    Each camera draws only the static geoms (terrain tiles, trees, logs, rocks, brush, water) that
    can appear in it: those whose bounding sphere meets the camera's view cone within
    ``cull_m``. Culling outside the view cone changes no pixel; the distance limit hides what is
    farther than ``cull_m``, which only matters on sites larger than that (on a 20 m x 20 m
    site nothing is that far), and keeps the cost of a render near that of a small site
    however large the site is (MuJoCo draws every geom it is given, seen or not).
    """

    def __init__(
        self,
        world: World,
        width: int = 224,
        height: int = 224,
        show_robot: bool = False,
        cull_m: float = 30.0,
        fine_m: float = 10.0,
    ) -> None:
        import mujoco

        self._world = world
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_GROUP] = 1 if show_robot else 0
        self._option.geomgroup[CULLED_GROUP] = 0
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(world.model, height, width)
        self.width = width
        self.height = height
        self.cull_m = cull_m
        self.fine_m = fine_m
        lod = np.array(world.terrain_lod, dtype=np.int64).reshape(-1, 2)
        self._fine, self._coarse = lod[:, 0], lod[:, 1]
        model = world.model
        self._camera_ids = {name: int(model.camera(name).id) for name in world.camera_names}
        self._static = np.flatnonzero(model.geom_bodyid == 0)
        self._groups = model.geom_group.copy()
        aspect = width / height
        half_fovy = np.radians(model.cam_fovy) / 2.0
        self._half_cone = np.arctan(np.tan(half_fovy) * math.hypot(1.0, aspect))

    @contextmanager
    def _culled(self, cam_id: int) -> Iterator[None]:
        """Move the static geoms camera ``cam_id`` cannot show to :data:`CULLED_GROUP` meanwhile."""
        model, data = self._world.model, self._world.data
        static = self._static
        centres = data.geom_xpos[static]
        radii = model.geom_rbound[static]
        offsets = centres - data.cam_xpos[cam_id]
        distances = np.linalg.norm(offsets, axis=1)
        forward = -data.cam_xmat[cam_id].reshape(3, 3)[:, 2]
        cosines = offsets @ forward / np.maximum(distances, 1e-9)
        angles = np.arccos(np.clip(cosines, -1.0, 1.0))
        spread = np.arcsin(np.clip(radii / np.maximum(distances, 1e-9), 0.0, 1.0))
        is_inside = distances <= radii
        is_seen = is_inside | (
            (distances - radii <= self.cull_m)
            & (angles <= self._half_cone[cam_id] + spread + CULL_MARGIN_RAD)
        )
        hidden = static[~is_seen]
        shown = np.zeros(0, dtype=np.int64)
        if len(self._fine):  # a far tile is drawn coarse: its fine mesh hidden, the coarse shown
            near = np.linalg.norm(data.geom_xpos[self._fine] - data.cam_xpos[cam_id], axis=1)
            is_far = near - model.geom_rbound[self._fine] > self.fine_m
            seen = np.isin(self._fine, hidden, invert=True)
            hidden = np.concatenate([hidden, self._fine[is_far & seen]])
            shown = self._coarse[is_far & seen]
        model.geom_group[hidden] = CULLED_GROUP
        model.geom_group[shown] = 0
        try:
            yield
        finally:
            model.geom_group[hidden] = self._groups[hidden]
            model.geom_group[shown] = self._groups[shown]

    def render(self) -> dict[str, ImageArray]:
        """Camera name -> (H, W, 3) RGB image at the world's current state, top row first."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        images: dict[str, ImageArray] = {}
        for name, cam_id in self._camera_ids.items():
            with self._culled(cam_id):
                self._renderer.update_scene(
                    self._world.data, camera=cam_id, scene_option=self._option
                )
            images[name] = np.array(self._renderer.render(), dtype=np.uint8, copy=True)
        return images

    def render_depth(self) -> dict[str, npt.NDArray[np.float32]]:
        """Camera name -> (H, W) depth along the optical axis (m) of the solid scene.

        Brush, tree crowns and water surfaces are left out, so the depth is that of the ground,
        trunks, logs and rocks: what hides the ground from a camera.
        """
        import mujoco

        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        option = mujoco.MjvOption()
        option.geomgroup[ROBOT_GROUP] = 0
        option.geomgroup[SEE_THROUGH_GROUP] = 0
        option.geomgroup[CULLED_GROUP] = 0
        depths: dict[str, npt.NDArray[np.float32]] = {}
        self._renderer.enable_depth_rendering()
        try:
            for name, cam_id in self._camera_ids.items():
                with self._culled(cam_id):
                    self._renderer.update_scene(
                        self._world.data, camera=cam_id, scene_option=option
                    )
                depths[name] = np.array(self._renderer.render(), dtype=np.float32, copy=True)
        finally:
            self._renderer.disable_depth_rendering()
        return depths

    def depth_at(
        self, T_world_robot: npt.NDArray[np.float64]
    ) -> dict[str, npt.NDArray[np.float32]]:
        """Place the robot at ``T_world_robot`` (4, 4, site frame) and :meth:`render_depth`."""
        self._world.set_pose(T_world_robot)
        return self.render_depth()

    def render_geom_ids(self) -> dict[str, npt.NDArray[np.int32]]:
        """Camera name -> (H, W) id of the geom seen in each pixel, -1 where none (the sky)."""
        import mujoco

        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        ids: dict[str, npt.NDArray[np.int32]] = {}
        self._renderer.enable_segmentation_rendering()
        try:
            for name, cam_id in self._camera_ids.items():
                with self._culled(cam_id):
                    self._renderer.update_scene(
                        self._world.data, camera=cam_id, scene_option=self._option
                    )
                seg = self._renderer.render()
                geom = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
                ids[name] = geom.astype(np.int32)
        finally:
            self._renderer.disable_segmentation_rendering()
        return ids

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> CameraRig:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
