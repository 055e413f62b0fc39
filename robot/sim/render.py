"""Offscreen rendering of the robot's cameras (run with ``MUJOCO_GL=egl`` on a headless machine)."""

from __future__ import annotations

import logging
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from robot.sim.world import ROBOT_GROUP, World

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
