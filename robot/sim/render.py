"""Offscreen rendering of the robot's cameras (run with ``MUJOCO_GL=egl`` on a headless machine)."""

from __future__ import annotations

import logging
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from robot.sim.world import ROBOT_GROUP, SEE_THROUGH_GROUP, World

if TYPE_CHECKING:
    import mujoco

logger = logging.getLogger(__name__)

ImageArray = npt.NDArray[np.uint8]


class CameraRig:
    """Renders every camera of a :class:`World` to RGB arrays, one offscreen context for all.

    Use as a context manager, or call :meth:`close`, to free the GL context.
    """

    def __init__(
        self, world: World, width: int = 224, height: int = 224, show_robot: bool = False
    ) -> None:
        import mujoco

        self._world = world
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_GROUP] = 1 if show_robot else 0
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(world.model, height, width)
        self.width = width
        self.height = height
        self._camera_ids = {name: int(world.model.camera(name).id) for name in world.camera_names}

    def render(self) -> dict[str, ImageArray]:
        """Camera name -> (H, W, 3) RGB image at the world's current state, top row first."""
        if self._renderer is None:
            raise RuntimeError("CameraRig is closed")
        images: dict[str, ImageArray] = {}
        for name, cam_id in self._camera_ids.items():
            self._renderer.update_scene(self._world.data, camera=cam_id, scene_option=self._option)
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
        depths: dict[str, npt.NDArray[np.float32]] = {}
        self._renderer.enable_depth_rendering()
        try:
            for name, cam_id in self._camera_ids.items():
                self._renderer.update_scene(self._world.data, camera=cam_id, scene_option=option)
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
