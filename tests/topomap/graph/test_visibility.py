"""topomap.graph.visibility: which node sees which, and where, against project()."""

from __future__ import annotations

from collections import Counter

import numpy as np
from graph_factories import CONFIG, husky_cameras, pair_map, random_walk
from scipy.spatial.transform import Rotation

from topomap.config import FrontierConfig
from topomap.geometry.camera import project
from topomap.geometry.frames import transform_from_pose
from topomap.graph import build_map
from topomap.model import NodeKind, Visibility


def test_node_straight_ahead_is_seen_by_front_camera_and_not_from_behind() -> None:
    built = pair_map(0.0, (2.0, 0.0), 0.0)
    assert built.topo.edge_visibility.tolist() == [Visibility.A_TO_B.code]
    front = husky_cameras()[1]
    assert front.name == "front"
    table = built.visibility
    assert (table.viewer.tolist(), table.camera.tolist(), table.target.tolist()) == ([0], [1], [1])
    # Straight ahead at the camera's height: the principal point.
    np.testing.assert_allclose(table.pixel[0], [front.cx, front.cy], atol=1e-9)


def test_visibility_facing_each_other_away_and_sideways() -> None:
    assert pair_map(0.0, (2.0, 0.0), np.pi).topo.edge_visibility.tolist() == [
        Visibility.BIDIRECTIONAL.code
    ]
    assert pair_map(np.pi, (2.0, 0.0), 0.0).topo.edge_visibility.tolist() == [Visibility.NONE.code]
    # B 2 m to A's left: in A's left camera (index 0); A is to B's right: B's right camera.
    built = pair_map(0.0, (0.0, 2.0), 0.0)
    assert built.topo.edge_visibility.tolist() == [Visibility.BIDIRECTIONAL.code]
    rows = set(zip(built.visibility.viewer.tolist(), built.visibility.camera.tolist(), strict=True))
    assert rows == {(0, 0), (1, 2)}


def test_visibility_matches_project_for_every_edge() -> None:
    positions, yaw_only = random_walk(120, seed=1)
    # Tilt the robot too (roll and pitch up to 0.3 rad) so every quaternion term matters.
    rng = np.random.default_rng(4)
    tilt = Rotation.from_euler("xy", rng.uniform(-0.3, 0.3, size=(120, 2)))
    orientations = (Rotation.from_quat(yaw_only) * tilt).as_quat()
    cameras = husky_cameras()
    built = build_map(
        positions, orientations, np.arange(120, dtype=np.int64), CONFIG, cameras,
        frontiers=FrontierConfig(),
    )  # fmt: skip
    topo = built.topo
    expected_rows = []
    for e, (a, b) in enumerate(topo.edges.tolist()):
        flags = []
        for viewer, target in ((a, b), (b, a)):
            seen = False
            if topo.node_kinds[viewer] == NodeKind.VISITED.code:
                T_world_robot = transform_from_pose(
                    topo.positions[viewer], topo.orientations[viewer]
                )
                for c, camera in enumerate(cameras):
                    pixels, visible = project(
                        topo.positions[target : target + 1], T_world_robot, camera
                    )
                    if visible[0]:
                        seen = True
                        expected_rows.append((viewer, c, target, *pixels[0]))
            flags.append(seen)
        assert topo.edge_visibility[e] == Visibility.from_flags(*flags).code
    expected_rows.sort()
    table = built.visibility
    got = list(
        zip(table.viewer.tolist(), table.camera.tolist(), table.target.tolist(), strict=True)
    )
    assert got == [row[:3] for row in expected_rows]
    np.testing.assert_allclose(table.pixel, [row[3:] for row in expected_rows], atol=1e-6)
    assert np.all(topo.node_kinds[table.viewer] == NodeKind.VISITED.code)
    assert len(table) > topo.num_edges // 2  # most pairs are in view of three cameras


def test_visibility_of_a_map_larger_than_one_projection_chunk() -> None:
    # 3,000 nodes give about 20,000 directed pairs, more than one chunk of 16,384: check a
    # sample of edges from all over the map against project().
    positions, orientations = random_walk(3000, seed=8)
    cameras = husky_cameras()
    built = build_map(positions, orientations, np.arange(3000, dtype=np.int64), CONFIG, cameras)
    topo, table = built.topo, built.visibility
    assert 2 * topo.num_edges > 16_384
    rows = {
        (v, c, t): px
        for v, c, t, px in zip(table.viewer.tolist(), table.camera.tolist(),
                               table.target.tolist(), table.pixel.tolist(), strict=True)
    }  # fmt: skip
    pairs_seen = Counter((v, t) for v, _, t in rows)
    sample = np.random.default_rng(0).choice(topo.num_edges, size=200, replace=False)
    for e in [*sorted(sample.tolist()), topo.num_edges - 1]:
        a, b = topo.edges[e].tolist()
        flags = []
        for viewer, target in ((a, b), (b, a)):
            T_world_robot = transform_from_pose(topo.positions[viewer], topo.orientations[viewer])
            visible = 0
            for c, camera in enumerate(cameras):
                pixels, is_visible = project(
                    topo.positions[target : target + 1], T_world_robot, camera
                )
                if is_visible[0]:
                    visible += 1
                    np.testing.assert_allclose(rows[(viewer, c, target)], pixels[0], atol=1e-6)
            assert pairs_seen[(viewer, target)] == visible
            flags.append(visible > 0)
        assert topo.edge_visibility[e] == Visibility.from_flags(*flags).code
