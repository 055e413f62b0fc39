"""Adapters from the trained models to what the explorer needs: Trav_θ and π_θ.

:class:`TravEdgeScorer` turns a :class:`models.trav.predict.TravPredictor` into an
:class:`~robot.explorer.EdgeScorer`: for every visibility row of the new edges it puts the
target node into the viewing camera's optical frame, encodes each image once and scores every
(image, goal) pair; the edge takes the maximum (Definition 2). An image's features are kept for
the images used last (:data:`FEATURE_CACHE_IMAGES`): a node's images see the nodes added after
it, and each new node would otherwise re-encode its neighbours'. :class:`BCGoalController` turns a
:class:`models.policy.controller.BCController` into a :class:`~robot.explorer.GoalController`.
torch and the models are imported here, so only the explorer's model path pulls them in.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence

import cv2
import numpy as np
import numpy.typing as npt
import torch

from models.policy.controller import BCController, Frame
from models.trav.predict import TravPredictor, encode_goals_array
from robot.backends.base import ImageArray, Observation
from robot.explorer import EdgeScores
from topomap.geometry.camera import CameraModel, project
from topomap.geometry.frames import invert_transform, transform_from_pose
from topomap.graph import BuiltMap

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

TRAV_IMAGE_PX = 224
"""Side of the square images Trav_θ takes."""
FEATURE_CACHE_IMAGES = 1024
"""Images whose reduced Trav_θ features the scorer keeps (about 10 KiB each)."""


def _trav_input(image: ImageArray) -> npt.NDArray[np.uint8]:
    """``image`` as Trav_θ takes it: TRAV_IMAGE_PX square, contiguous uint8 RGB."""
    if image.shape[:2] != (TRAV_IMAGE_PX, TRAV_IMAGE_PX):
        size = (TRAV_IMAGE_PX, TRAV_IMAGE_PX)
        return np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), np.uint8)
    return np.ascontiguousarray(image, dtype=np.uint8)


class TravEdgeScorer:
    """Trav_θ as the explorer's :class:`~robot.explorer.EdgeScorer`."""

    def __init__(self, predictor: TravPredictor, cameras: Sequence[CameraModel], name: str) -> None:
        """Score with ``predictor``.

        Args:
            predictor: the trained Trav_θ.
            cameras: the map's cameras, in camera-index order.
            name: the model's name in the store.
        """
        self.predictor = predictor
        self.cameras = tuple(cameras)
        self.name = name
        self._features: OrderedDict[str, torch.Tensor] = OrderedDict()
        """``"viewer:camera"`` -> (2560,) reduced features, the last used at the end."""

    def score_edges(
        self,
        built: BuiltMap,
        edges: IndexArray,
        images_of: Callable[[int], Mapping[str, ImageArray]],
    ) -> EdgeScores:
        """Probabilities for ``edges`` (k,) from every image of either end seeing the other."""
        topo, vis = built.topo, built.visibility
        pairs = topo.edges[np.asarray(edges, dtype=np.int64)]
        edge_of = {(int(a), int(b)): int(e) for e, (a, b) in zip(edges, pairs, strict=True)}
        n = max(topo.num_nodes, 1)
        keys_of_rows = np.minimum(vis.viewer, vis.target) * n + np.maximum(vis.viewer, vis.target)
        rows = np.flatnonzero(np.isin(keys_of_rows, pairs[:, 0] * n + pairs[:, 1])).tolist()
        if not rows:
            return EdgeScores({}, ())
        keys = [f"{int(vis.viewer[k])}:{int(vis.camera[k])}" for k in rows]
        unique = list(dict.fromkeys(keys))
        decoded: dict[int, Mapping[str, ImageArray]] = {}

        def load(key: str) -> npt.NDArray[np.uint8]:
            viewer, camera = (int(part) for part in key.split(":"))
            if viewer not in decoded:
                decoded[viewer] = images_of(viewer)
            return _trav_input(decoded[viewer][self.cameras[camera].name])

        reduced = self._reduced(unique, load)
        position = {key: i for i, key in enumerate(unique)}
        goal_camera = np.empty((len(rows), 3))
        image_wh = np.empty((len(rows), 2))
        for i, k in enumerate(rows):
            viewer, target = int(vis.viewer[k]), int(vis.target[k])
            camera = self.cameras[int(vis.camera[k])]
            T_world_camera = (
                transform_from_pose(topo.positions[viewer], topo.orientations[viewer])
                @ camera.T_base_camera
            )
            T_camera_world = invert_transform(T_world_camera)
            goal_camera[i] = T_camera_world[:3, :3] @ topo.positions[target] + T_camera_world[:3, 3]
            image_wh[i] = (camera.width, camera.height)
        goal = encode_goals_array(
            goal_camera,
            np.asarray(vis.pixel[rows], dtype=np.float64),
            image_wh,
            topo.frontier_mask[vis.target[rows]],
            self.predictor,
        )
        index = torch.tensor([position[key] for key in keys], dtype=torch.int64)
        probabilities = self.predictor.score_pairs(reduced, index, goal).numpy().astype(np.float64)
        edge_p: dict[int, float] = {}
        image_p: list[tuple[int, str, int, float]] = []
        for k, p in zip(rows, probabilities.tolist(), strict=True):
            viewer, target = int(vis.viewer[k]), int(vis.target[k])
            edge = edge_of[(min(viewer, target), max(viewer, target))]
            edge_p[edge] = max(edge_p.get(edge, 0.0), p)
            image_p.append((viewer, self.cameras[int(vis.camera[k])].name, target, p))
        return EdgeScores(edge_p, tuple(image_p))

    view_needs_images = True

    def score_view(
        self,
        observation: Observation,
        T_world_robot: FloatArray,
        goals_world: FloatArray,
        is_frontier: npt.NDArray[np.bool_],
    ) -> list[float | None]:
        """Trav_θ from this tick's view, per goal: the camera that sees it nearest its centre.

        None for a goal that no camera with an image in ``observation`` sees. Each camera used
        is encoded once (about 33 ms on one core here), and not kept.
        """
        goals = np.asarray(goals_world, dtype=np.float64).reshape(-1, 3)
        best: list[tuple[float, int, FloatArray, FloatArray] | None] = [None] * len(goals)
        for index, camera in enumerate(self.cameras):
            if camera.name not in observation.images:
                continue
            pixels, visible = project(goals, T_world_robot, camera)
            T_camera_world = invert_transform(T_world_robot @ camera.T_base_camera)
            in_camera = goals @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
            for k in np.flatnonzero(visible).tolist():
                off_centre = abs(float(pixels[k, 0]) - camera.width / 2.0) / camera.width
                chosen = best[k]
                if chosen is None or off_centre < chosen[0]:
                    best[k] = (off_centre, index, in_camera[k], pixels[k])
        wanted = sorted({chosen[1] for chosen in best if chosen is not None})
        if not wanted:
            return [None] * len(goals)
        keys = [str(index) for index in wanted]

        def load(key: str) -> npt.NDArray[np.uint8]:
            return _trav_input(observation.images[self.cameras[int(key)].name])

        reduced = self.predictor.reduced_features(keys, load)
        seen = [(k, chosen) for k, chosen in enumerate(best) if chosen is not None]
        encoded = encode_goals_array(
            np.array([chosen[2] for _, chosen in seen]),
            np.array([chosen[3] for _, chosen in seen]),
            np.array(
                [
                    (self.cameras[chosen[1]].width, self.cameras[chosen[1]].height)
                    for _, chosen in seen
                ],
                dtype=np.float64,
            ),
            np.asarray(is_frontier, dtype=bool)[[k for k, _ in seen]],
            self.predictor,
        )
        image_rows = torch.tensor([wanted.index(chosen[1]) for _, chosen in seen])
        probabilities = self.predictor.score_pairs(reduced, image_rows, encoded).tolist()
        out: list[float | None] = [None] * len(goals)
        for (k, _), p in zip(seen, probabilities, strict=True):
            out[k] = float(p)
        return out

    def _reduced(
        self, keys: list[str], load: Callable[[str], npt.NDArray[np.uint8]]
    ) -> torch.Tensor:
        """(len(keys), 2560) reduced features, encoding only the images not kept."""
        missing = [key for key in keys if key not in self._features]
        if missing:
            computed = self.predictor.reduced_features(missing, load)
            for key, row in zip(missing, computed, strict=True):
                self._features[key] = row
        for key in keys:
            self._features.move_to_end(key)
        rows = torch.stack([self._features[key] for key in keys])
        while len(self._features) > FEATURE_CACHE_IMAGES:
            self._features.popitem(last=False)
        return rows


class BCGoalController:
    """π_θ as the explorer's :class:`~robot.explorer.GoalController` (needs images every tick)."""

    needs_images = True

    def __init__(self, controller: BCController, name: str) -> None:
        """Drive with ``controller``; ``name`` identifies the policy in logs and reports."""
        self.controller = controller
        self.name = name
        self._goal: FloatArray | None = None

    def reset(self) -> None:
        """Forget the goal; the next action sets the new one."""
        self._goal = None

    def select_action(
        self, observation: Observation, T_world_robot: FloatArray, goal_world: FloatArray
    ) -> tuple[float, float]:
        """a_t of π_θ toward ``goal_world`` (3,), map frame."""
        goal = np.asarray(goal_world, dtype=np.float64).reshape(3)
        if self._goal is None or not np.allclose(goal, self._goal):
            self._goal = goal
            self.controller.set_goal(goal)
        step = self.controller.step(
            Frame(
                images=observation.images,
                T_world_robot=T_world_robot,
                v_mps=observation.v_mps,
                omega_radps=observation.omega_radps,
            )
        )
        return step.v_mps, step.omega_radps
