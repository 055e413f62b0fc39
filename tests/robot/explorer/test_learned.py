"""The Trav_θ adapter against Trav_θ's own single-pair inference, on a map with real sightings."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
import torch

from models.backbones.small import SmallEncoder
from models.trav.config import BackboneKind, GoalEncoding, Precision, TravConfig
from models.trav.network import TravModel
from models.trav.predict import TravPredictor, encode_goals_array
from robot.backends.base import Observation
from robot.backends.learned import TravEdgeScorer
from topomap.config import FrontierConfig, MapConfig
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import invert_transform, quaternion_from_yaw, transform_from_pose
from topomap.graph import BuiltMap, MapBuilder
from topomap.robot_config import RobotConfig


def _tiny_predictor(config: TravConfig) -> TravPredictor:
    torch.manual_seed(0)
    return TravPredictor(
        TravModel(config, SmallEncoder(64, seed=3)).eval(), precision=Precision.FP32
    )


def _bent_line(
    robot: RobotConfig, seed: int
) -> tuple[tuple[CameraModel, ...], BuiltMap, dict[int, dict[str, npt.NDArray[np.uint8]]]]:
    """A bent line of nodes (later ones see earlier ones in their side and rear-side cameras),
    with random images."""
    cameras = tuple(c.model() for c in robot.cameras)
    builder = MapBuilder(MapConfig(), cameras, FrontierConfig())
    for k, yaw in enumerate([0.0, 0.0, 0.4, 0.8, 1.2, 1.6]):
        xy = np.array([np.cos(yaw), np.sin(yaw)]) * 1.2 * k
        builder.add_node(np.array([*xy, 0.0]), quaternion_from_yaw(yaw + 2.5), k)
    builder.update_frontiers()
    built = builder.snapshot()
    rng = np.random.default_rng(seed)
    images = {
        n: {c.name: rng.integers(0, 255, (224, 224, 3), dtype=np.uint8) for c in cameras}
        for n in range(built.topo.num_nodes)
    }
    return cameras, built, images


@pytest.mark.slow
@pytest.mark.parametrize(
    ("encoding", "has_target_kind"),
    [(GoalEncoding.CAMERA_XYZ, False), (GoalEncoding.PATCH_DEPTH, False),
     (GoalEncoding.PATCH_DEPTH, True)],
)  # fmt: skip
def test_edge_scores_match_single_pair_predictions(
    sim_robot: RobotConfig, encoding: GoalEncoding, has_target_kind: bool
) -> None:
    config = TravConfig(
        backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32, goal_encoding=encoding,
        freeze_backbone=False, has_goal_pooling=False, has_flat_features=True,
        has_target_kind=has_target_kind,
    )  # fmt: skip
    predictor = _tiny_predictor(config)
    cameras, built, images = _bent_line(sim_robot, seed=0)
    edges = np.arange(built.topo.num_edges, dtype=np.int64)
    scores = TravEdgeScorer(predictor, cameras, "tiny").score_edges(
        built, edges, images.__getitem__
    )
    vis, topo = built.visibility, built.topo
    assert len(vis) >= 4 and len(scores.images) == len(vis)
    assert 0 < topo.frontier_mask[vis.target].sum() < len(vis)  # both kinds of target
    expected_edges: dict[int, float] = {}
    for (viewer, camera, target, p), k in zip(scores.images, range(len(vis)), strict=True):
        assert (viewer, camera, target) == (
            int(vis.viewer[k]), cameras[int(vis.camera[k])].name, int(vis.target[k]),
        )  # fmt: skip
        cam = cameras[int(vis.camera[k])]
        T_camera_world = invert_transform(
            transform_from_pose(topo.positions[viewer], topo.orientations[viewer])
            @ cam.T_base_camera
        )
        goal_camera = T_camera_world[:3, :3] @ topo.positions[target] + T_camera_world[:3, 3]
        goal = encode_goals_array(
            goal_camera[None], vis.pixel[k : k + 1].astype(np.float64),
            np.array([[cam.width, cam.height]], dtype=np.float64),
            topo.frontier_mask[[target]], predictor,
        )  # fmt: skip
        pixels = torch.from_numpy(images[viewer][camera]).permute(2, 0, 1)[None].float() / 255.0
        single = float(predictor.predict(pixels, goal)[0])
        assert p == pytest.approx(single, abs=1e-5)
        a, b = sorted((viewer, target))
        edge = int(np.flatnonzero((topo.edges[:, 0] == a) & (topo.edges[:, 1] == b))[0])
        expected_edges[edge] = max(expected_edges.get(edge, 0.0), single)
    assert scores.edges.keys() == expected_edges.keys()
    for edge, p in expected_edges.items():
        assert scores.edges[edge] == pytest.approx(p, abs=1e-5)


@pytest.mark.slow
def test_a_view_from_a_nodes_pose_scores_as_that_nodes_sighting(
    sim_robot: RobotConfig,
) -> None:
    config = TravConfig(
        backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32,
        goal_encoding=GoalEncoding.PATCH_DEPTH, freeze_backbone=False, has_goal_pooling=True,
        has_flat_features=False, has_target_kind=True,
    )  # fmt: skip
    predictor = _tiny_predictor(config)
    cameras, built, images = _bent_line(sim_robot, seed=1)
    topo, vis = built.topo, built.visibility
    scorer = TravEdgeScorer(predictor, cameras, "tiny")
    scores = scorer.score_edges(built, np.arange(topo.num_edges), images.__getitem__)
    sightings: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for (viewer, _, target, p), k in zip(scores.images, range(len(vis)), strict=True):
        width = cameras[int(vis.camera[k])].width
        off_centre = abs(float(vis.pixel[k, 0]) - width / 2.0) / width
        sightings.setdefault((viewer, target), []).append((off_centre, p))
    assert len(sightings) >= 4
    for (viewer, target), seen in sightings.items():
        T = transform_from_pose(topo.positions[viewer], topo.orientations[viewer])
        observation = Observation(0, None, None, -1, 0.0, 0.0, {}, images[viewer])
        (viewed,) = scorer.score_view(
            observation, T, topo.positions[[target]], topo.frontier_mask[[target]]
        )
        assert viewed == pytest.approx(min(seen)[1], abs=1e-5)
    # No camera sees a goal straight above the robot; none without images either.
    T = transform_from_pose(topo.positions[0], topo.orientations[0])
    above = topo.positions[0] + np.array([0.0, 0.0, 5.0])
    observation = Observation(0, None, None, -1, 0.0, 0.0, {}, images[0])
    no = np.zeros(2, dtype=bool)
    both = np.stack([above, topo.positions[1]])
    assert scorer.score_view(observation, T, both, no)[0] is None
    blind = Observation(0, None, None, -1, 0.0, 0.0, {}, {})
    assert scorer.score_view(blind, T, both, no) == [None, None]
