from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path
from typing import cast

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError, MapInputError, TopomapError
from topomap.frontiers import GridExtent
from topomap.geometry.camera import CameraModel, project
from topomap.geometry.frames import quaternion_from_yaw, transform_from_pose
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import (
    BuiltMap,
    MapBuilder,
    VisibilityTable,
    build_map,
    select_nodes,
)
from topomap.model import EdgeKind, NodeKind, Traversability, Visibility
from topomap.robot_config import load_robot_config

ROOT = Path(__file__).resolve().parents[2]
STATIC_GPS_BAG = (
    ROOT.parent / "shared" / "data" / "real-bags" / "rviz-satellite-gps-static" / "sample.bag"
)
CONFIG = MapConfig()  # d = 1 m, r = 3 m


def husky_cameras() -> list[CameraModel]:
    robot = load_robot_config(ROOT / "data" / "robots" / "husky-oakd.yaml")
    return [spec.model().scaled(640, 480) for spec in robot.cameras]


def polyline(corners: list[tuple[float, float]], step_m: float = 0.25) -> np.ndarray:
    """Samples (T, 3) every step_m along straight segments between corners, z = 0."""
    samples = [np.asarray(corners[0], dtype=np.float64)]
    for start, stop in itertools.pairwise(corners):
        a, b = np.asarray(start, dtype=np.float64), np.asarray(stop, dtype=np.float64)
        steps = round(float(np.linalg.norm(b - a)) / step_m)
        for k in range(1, steps + 1):
            samples.append(a + (b - a) * (k / steps))
    xy = np.array(samples)
    return np.column_stack([xy, np.zeros(len(xy))])


def headings(positions: np.ndarray) -> np.ndarray:
    """Yaw (T,) along the direction of travel (the last sample keeps the previous heading)."""
    delta = np.diff(positions[:, :2], axis=0)
    yaw = np.arctan2(delta[:, 1], delta[:, 0])
    return np.append(yaw, yaw[-1]) if len(yaw) else np.zeros(len(positions))


def map_of_samples(
    samples: np.ndarray, cameras: list[CameraModel] | None = None, **kwargs: object
) -> BuiltMap:
    nodes = select_nodes(samples, CONFIG.node_spacing_m)
    yaw = headings(samples)[nodes]
    return build_map(
        samples[nodes],
        quaternion_from_yaw(yaw),
        nodes.astype(np.int64) * 200_000_000,
        CONFIG,
        cameras or [],
        **kwargs,  # type: ignore[arg-type]
    )


def kind_counts(built: BuiltMap) -> dict[EdgeKind, int]:
    return {kind: int(np.sum(built.topo.edge_kinds == kind.code)) for kind in EdgeKind}


def test_straight_line_nodes_and_edges() -> None:
    samples = polyline([(0.0, 0.0), (10.0, 0.0)])
    built = map_of_samples(samples)
    # 41 samples 0.25 m apart: a node every 4th sample, at x = 0, 1, ..., 10 -> 11 nodes.
    np.testing.assert_array_equal(select_nodes(samples, 1.0), np.arange(0, 41, 4))
    assert built.topo.num_nodes == 11
    # Pairs within r = 3 (inclusive) are those 1, 2 or 3 apart: 10 + 9 + 8 = 27 edges,
    # of which the 10 consecutive pairs are DRIVEN.
    assert built.topo.num_edges == 27
    assert kind_counts(built) == {EdgeKind.DRIVEN: 10, EdgeKind.NEIGHBOUR: 17, EdgeKind.FRONTIER: 0}
    assert built.topo.count_edges() == {
        (EdgeKind.DRIVEN, Traversability.TRAVERSABLE): 10,
        (EdgeKind.NEIGHBOUR, Traversability.UNKNOWN): 17,
    }


def test_square_loop_nodes_and_edges() -> None:
    samples = polyline([(0.0, 0.0), (8.0, 0.0), (8.0, 8.0), (0.0, 8.0), (0.0, 0.0)])
    built = map_of_samples(samples)
    # Perimeter 32 m with corners at whole metres: nodes at arc length 0, 1, ..., 32 -> 33 nodes;
    # the last closes the loop at the start.
    assert built.topo.num_nodes == 33
    np.testing.assert_array_equal(built.topo.positions[32], built.topo.positions[0])
    # The 32 distinct boundary points form a cycle. Pairs 1..3 apart along it are within 3 m
    # (around a corner the straight line is shorter still): 32 * 3 = 96. Around each corner,
    # the points 2 m before and 2 m after it are 2.83 m apart although 4 m apart along the
    # path: +4 -> 100. The closing node 32 at (0, 0) joins node 0 (0 m) and node 0's 6
    # neighbours (1, 2, 3 and 29, 30, 31): +7 -> 107. DRIVEN: the 32 consecutive pairs.
    assert built.topo.num_edges == 107
    assert kind_counts(built) == {EdgeKind.DRIVEN: 32, EdgeKind.NEIGHBOUR: 75, EdgeKind.FRONTIER: 0}


def test_figure_eight_nodes_and_edges() -> None:
    # Two 8 m squares, one in each quadrant, driven one after the other through the origin.
    samples = polyline([(0, 0), (8, 0), (8, 8), (0, 8), (0, 0), (-8, 0), (-8, -8), (0, -8), (0, 0)])
    built = map_of_samples(samples)
    # 64 m of path with corners at whole metres -> nodes at arc 0..64: 65 nodes, of which
    # 0, 32 and 64 lie at the origin (set O); 31 others on each square (sets A', B').
    assert built.topo.num_nodes == 65
    # Each square alone has 100 pairs (see the loop test); 6 of them involve the origin:
    # A'-A' = B'-B' = 94. Across the squares, near the origin: (a, 0)-(-b, 0) and
    # (0, a)-(0, -b) with a + b <= 3 -> 3 + 3; (a, 0)-(0, -b) and (0, a)-(-b, 0) with
    # a^2 + b^2 <= 9 -> 4 + 4: A'-B' = 14. Each origin node has 6 neighbours on each square:
    # O-(A' u B') = 3 * 12 = 36, and the 3 origin nodes join each other: 3.
    # Total 94 + 94 + 14 + 36 + 3 = 241, of which the 64 consecutive pairs are DRIVEN.
    assert built.topo.num_edges == 241
    assert kind_counts(built) == {
        EdgeKind.DRIVEN: 64,
        EdgeKind.NEIGHBOUR: 177,
        EdgeKind.FRONTIER: 0,
    }


def test_stop_and_go_makes_no_nodes_while_stopped() -> None:
    go = polyline([(0.0, 0.0), (3.0, 0.0)])
    stop = np.repeat(go[-1:], 20, axis=0)  # 5 s standing still at 5 Hz
    again = polyline([(3.0, 0.0), (6.0, 0.0)])[1:]
    samples = np.concatenate([go, stop, again])
    nodes = select_nodes(samples, 1.0)
    # Nodes at x = 0, 1, 2, 3 (sample 12, before the stop), then 4, 5, 6 after it.
    np.testing.assert_array_equal(nodes, [0, 4, 8, 12, 36, 40, 44])
    built = map_of_samples(samples)
    # 7 nodes on a line 1 m apart: 6 + 5 + 4 = 15 edges, 6 DRIVEN.
    assert kind_counts(built) == {EdgeKind.DRIVEN: 6, EdgeKind.NEIGHBOUR: 9, EdgeKind.FRONTIER: 0}
    np.testing.assert_array_equal(built.topo.stamps_ns, nodes * 200_000_000)


def test_stationary_jitter_gives_few_nodes() -> None:
    # A stationary receiver: 151 fixes drifting as a random walk, the farthest 1.9 m from the
    # first. Summing the path would give a node per metre of jitter; measuring the straight
    # line from the last node gives a handful.
    rng = np.random.default_rng(7)
    steps = rng.normal(0.0, 0.03, size=(150, 2))
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    xy *= 1.9 / np.linalg.norm(xy - xy[0], axis=1).max()  # farthest fix 1.9 m from the first
    samples = np.column_stack([xy, rng.normal(0.0, 1.0, 151)])  # altitude noise is ignored
    path_m = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    assert path_m > 10.0  # an odometer would make a node per metre of it
    nodes = select_nodes(samples, 1.0)
    assert 1 <= len(nodes) <= 10
    assert len(nodes) < path_m / 2


def test_stationary_receiver_in_real_recording_gives_few_nodes() -> None:
    if not STATIC_GPS_BAG.exists():
        pytest.skip(f"{STATIC_GPS_BAG} not present")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys.stores.ros1_noetic import sensor_msgs__msg__NavSatFix as NavSatFix

    fixes = []
    with AnyReader([STATIC_GPS_BAG]) as reader:
        connections = [c for c in reader.connections if c.topic == "/gps/fix"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = cast(NavSatFix, reader.deserialize(raw, connection.msgtype))
            fixes.append((msg.latitude, msg.longitude, msg.altitude))
    lat, lon, alt = np.array(fixes).T
    assert len(fixes) == 151
    frame = LocalFrame(GeoOrigin(float(lat[0]), float(lon[0]), float(alt[0])))
    nodes = select_nodes(frame.to_enu(lat, lon, alt), 1.0)
    assert 1 <= len(nodes) <= 10


def plain_select(positions: np.ndarray, spacing_m: float, eligible: np.ndarray) -> list[int]:
    chosen: list[int] = []
    for i in range(len(positions)):
        if not eligible[i]:
            continue
        if not chosen or np.hypot(*(positions[i, :2] - positions[chosen[-1], :2])) >= spacing_m:
            chosen.append(i)
    return chosen


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(min_value=0, max_value=2**16),
    n=st.integers(min_value=0, max_value=400),
    step_m=st.floats(min_value=0.001, max_value=2.0),
    missing=st.floats(min_value=0.0, max_value=1.0),
)
def test_select_nodes_matches_a_plain_loop(
    seed: int, n: int, step_m: float, missing: float
) -> None:
    rng = np.random.default_rng(seed)
    positions = np.cumsum(rng.normal(0.0, step_m, size=(n, 3)), axis=0)
    eligible = rng.random(n) >= missing
    expected = plain_select(positions, 1.0, eligible)
    np.testing.assert_array_equal(select_nodes(positions, 1.0, eligible), expected)


def test_ineligible_samples_are_never_nodes() -> None:
    samples = polyline([(0.0, 0.0), (5.0, 0.0)])
    eligible = np.ones(len(samples), dtype=bool)
    eligible[[0, 1, 8]] = False  # x = 0, 0.25 and 2 lack an image
    nodes = select_nodes(samples, 1.0, eligible)
    # First eligible: x = 0.5 (index 2); then x = 1.5 (6), 2.5 (10), 3.5 (14), 4.5 (18).
    np.testing.assert_array_equal(nodes, [2, 6, 10, 14, 18])
    assert select_nodes(samples, 1.0, np.zeros(len(samples), dtype=bool)).size == 0


def test_segments_are_not_driven_across() -> None:
    line = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    positions = np.concatenate([line, line + np.array([0.0, 10.0, 0.0])])
    built = build_map(
        positions,
        quaternion_from_yaw(np.zeros(10)),
        np.arange(10, dtype=np.int64),
        CONFIG,
        [],
        segments=np.array([0] * 5 + [1] * 5),
    )
    # Two 5-node lines 10 m apart: 2 * (4 + 3 + 2) = 18 edges, 2 * 4 = 8 DRIVEN (not 9).
    assert kind_counts(built) == {EdgeKind.DRIVEN: 8, EdgeKind.NEIGHBOUR: 10, EdgeKind.FRONTIER: 0}
    assert not np.any((built.topo.edges[:, 0] == 4) & (built.topo.edges[:, 1] == 5))


def _pair_map(yaw_a: float, b_xy: tuple[float, float], yaw_b: float) -> BuiltMap:
    positions = np.array([[0.0, 0.0, 0.0], [b_xy[0], b_xy[1], 0.0]])
    return build_map(
        positions,
        quaternion_from_yaw(np.array([yaw_a, yaw_b])),
        np.array([0, 1], dtype=np.int64),
        CONFIG,
        husky_cameras(),
    )


def test_node_straight_ahead_is_seen_by_front_camera_and_not_from_behind() -> None:
    built = _pair_map(0.0, (2.0, 0.0), 0.0)
    assert built.topo.edge_visibility.tolist() == [Visibility.A_TO_B.code]
    front = husky_cameras()[1]
    assert front.name == "front"
    table = built.visibility
    assert (table.viewer.tolist(), table.camera.tolist(), table.target.tolist()) == ([0], [1], [1])
    # Straight ahead at the camera's height: the principal point.
    np.testing.assert_allclose(table.pixel[0], [front.cx, front.cy], atol=1e-9)


def test_visibility_facing_each_other_away_and_sideways() -> None:
    assert _pair_map(0.0, (2.0, 0.0), np.pi).topo.edge_visibility.tolist() == [
        Visibility.BIDIRECTIONAL.code
    ]
    assert _pair_map(np.pi, (2.0, 0.0), 0.0).topo.edge_visibility.tolist() == [Visibility.NONE.code]
    # B 2 m to A's left: in A's left camera (index 0); A is to B's right: B's right camera.
    built = _pair_map(0.0, (0.0, 2.0), 0.0)
    assert built.topo.edge_visibility.tolist() == [Visibility.BIDIRECTIONAL.code]
    rows = set(zip(built.visibility.viewer.tolist(), built.visibility.camera.tolist(), strict=True))
    assert rows == {(0, 0), (1, 2)}


def random_walk(n: int, seed: int, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0.0, 0.4, n))
    xy = np.cumsum(step_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    return np.column_stack([xy, rng.normal(0.0, 0.2, n)]), quaternion_from_yaw(yaw)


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


def assert_same_map(one: BuiltMap, other: BuiltMap) -> None:
    for name in (
        "positions", "orientations", "node_kinds", "stamps_ns", "edges", "edge_kinds",
        "edge_states", "edge_visibility",
    ):  # fmt: skip
        np.testing.assert_array_equal(getattr(one.topo, name), getattr(other.topo, name), name)
    for name in ("viewer", "camera", "target"):
        np.testing.assert_array_equal(
            getattr(one.visibility, name), getattr(other.visibility, name)
        )
    np.testing.assert_allclose(one.visibility.pixel, other.visibility.pixel, rtol=0, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(
    n=st.integers(min_value=0, max_value=150),
    seed=st.integers(min_value=0, max_value=2**16),
    split=st.integers(min_value=0, max_value=150),
    buffer_size=st.integers(min_value=1, max_value=32),
    extent=st.sampled_from(list(GridExtent)),
)
@example(n=1, seed=0, split=0, buffer_size=1, extent=GridExtent.ZONE)
@example(n=2, seed=0, split=1, buffer_size=1, extent=GridExtent.VISITED)
def test_builder_matches_batch(
    n: int, seed: int, split: int, buffer_size: int, extent: GridExtent
) -> None:
    positions, orientations = random_walk(n, seed, step_m=0.9)
    stamps = np.arange(n, dtype=np.int64) * 1_000
    segments = (np.arange(n) >= split).astype(np.int64)
    cameras = husky_cameras()
    frontiers = FrontierConfig(zone_cells=8)
    batch = build_map(
        positions, orientations, stamps, CONFIG, cameras, segments=segments,
        frontiers=frontiers, extent=extent,
    )  # fmt: skip
    builder = MapBuilder(CONFIG, cameras, frontiers, extent, buffer_size=buffer_size)
    for i in range(n):
        update = builder.add_node(positions[i], orientations[i], int(stamps[i]),
                                  connect_previous=i != split)  # fmt: skip
        assert update.node == i
    builder.update_frontiers()
    assert_same_map(builder.snapshot(), batch)


def test_builder_continues_a_built_map() -> None:
    positions, orientations = random_walk(200, seed=5)
    stamps = np.arange(200, dtype=np.int64)
    cameras = husky_cameras()
    frontiers = FrontierConfig(zone_cells=12)
    first = build_map(positions[:120], orientations[:120], stamps[:120], CONFIG, cameras)
    builder = MapBuilder.from_built(first, CONFIG, cameras, frontiers)
    for i in range(120, 200):
        builder.add_node(positions[i], orientations[i], int(stamps[i]))
    builder.update_frontiers()
    everything = build_map(positions, orientations, stamps, CONFIG, cameras, frontiers=frontiers)
    assert_same_map(builder.snapshot(), everything)


def test_builder_matches_batch_with_many_new_frontiers_at_once() -> None:
    # A long walk on the unbounded grid: one update creates hundreds of frontier nodes, which
    # the builder computes with one temporary tree; the result must still match build_map.
    positions, orientations = random_walk(400, seed=11)
    stamps = np.arange(400, dtype=np.int64)
    cameras = husky_cameras()
    frontiers = FrontierConfig()
    batch = build_map(positions, orientations, stamps, CONFIG, cameras, frontiers=frontiers,
                      extent=GridExtent.VISITED)  # fmt: skip
    builder = MapBuilder(CONFIG, cameras, frontiers, GridExtent.VISITED)
    for i in range(400):
        builder.add_node(positions[i], orientations[i], int(stamps[i]))
    update = builder.update_frontiers()
    assert len(update.nodes) > 100
    assert_same_map(builder.snapshot(), batch)


def test_builder_keeps_edge_states_of_a_loaded_map() -> None:
    positions, orientations = random_walk(30, seed=2)
    first = build_map(positions, orientations, np.arange(30, dtype=np.int64), CONFIG, [])
    labelled = first.topo.with_edge_states(
        np.full(first.topo.num_edges, Traversability.UNTRAVERSABLE.code, np.int8)
    )
    builder = MapBuilder.from_built(BuiltMap(labelled, first.visibility), CONFIG, [])
    update = builder.add_node(positions[-1] + [0.5, 0.0, 0.0], orientations[-1], 99)
    states = builder.snapshot().topo.edge_states
    assert np.all(states[: first.topo.num_edges] == Traversability.UNTRAVERSABLE.code)
    assert update.edges[0] == first.topo.num_edges
    assert set(states[update.edges].tolist()) <= {
        Traversability.TRAVERSABLE.code,
        Traversability.UNKNOWN.code,
    }


def test_node_update_reports_new_edges() -> None:
    builder = MapBuilder(CONFIG, [])
    builder.add_node(np.zeros(3), quaternion_from_yaw(0.0), 0)
    builder.add_node(np.array([1.0, 0.0, 0.0]), quaternion_from_yaw(0.0), 1)
    update = builder.add_node(np.array([2.0, 0.0, 0.0]), quaternion_from_yaw(0.0), 2)
    assert update.node == 2
    topo = builder.snapshot().topo
    assert topo.edges[update.edges].tolist() == [[0, 2], [1, 2]]
    assert topo.edge_kinds[update.edges].tolist() == [EdgeKind.NEIGHBOUR.code, EdgeKind.DRIVEN.code]
    jump = builder.add_node(np.array([2.0, 1.0, 0.0]), quaternion_from_yaw(0.0), 3,
                            connect_previous=False)  # fmt: skip
    assert EdgeKind.DRIVEN.code not in builder.snapshot().topo.edge_kinds[jump.edges]


def test_empty_input_gives_empty_map() -> None:
    built = build_map(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, np.int64), CONFIG, [],
                      frontiers=FrontierConfig())  # fmt: skip
    assert built.topo.num_nodes == 0 and built.topo.num_edges == 0
    assert len(built.visibility) == 0
    assert_same_map(MapBuilder(CONFIG, []).snapshot(), built)


def test_single_node_map_has_no_edges() -> None:
    built = build_map(np.zeros((1, 3)), quaternion_from_yaw(np.zeros(1)), np.zeros(1, np.int64),
                      CONFIG, husky_cameras(), frontiers=FrontierConfig(inset_m=1.0))  # fmt: skip
    # Frontier nodes at cell centres (inset λ/2).
    # The node at (0, 0) lies at the lower-left corner of its cell (5, 5) = [0, 2) x [0, 2):
    # 8 frontier cells around it. Their centres (-1, -1), (-1, 1) and (1, -1) are 1.41 m away,
    # (-1, 3), (1, 3), (3, -1), (3, 1) 3.16 m and (3, 3) 4.24 m: 3 FRONTIER edges, no others.
    assert built.topo.num_nodes == 1 + 8
    assert built.topo.num_edges == 3
    assert np.all(built.topo.edge_kinds == EdgeKind.FRONTIER.code)
    np.testing.assert_allclose(
        built.topo.positions[built.topo.edges[:, 1], :2], [[-1, -1], [-1, 1], [1, -1]]
    )


def test_bad_poses_name_the_field_and_value() -> None:
    positions = np.zeros((4, 3))
    positions[3, 1] = np.nan
    good_q = quaternion_from_yaw(np.zeros(4))
    stamps = np.arange(4, dtype=np.int64)
    with pytest.raises(MapInputError, match=r"positions_m\[3\]=\[0.0, nan, 0.0\] is not finite"):
        build_map(positions, good_q, stamps, CONFIG, [])
    with pytest.raises(MapInputError, match=r"orientations_xyzw\[0\]=\[0.0, 0.0, 0.0, 2.0\]"):
        build_map(np.zeros((4, 3)), good_q * 2.0, stamps, CONFIG, [])
    with pytest.raises(MapInputError, match=r"stamps_ns has shape \(3,\), expected \(4,\)"):
        build_map(np.zeros((4, 3)), good_q, stamps[:3], CONFIG, [])
    with pytest.raises(MapInputError, match=r"eligible has shape \(2,\)"):
        select_nodes(np.zeros((4, 3)), 1.0, np.ones(2, dtype=bool))
    with pytest.raises(TopomapError, match=r"position_m=\[inf, 0.0, 0.0\] must be 3 finite"):
        MapBuilder(CONFIG, []).add_node(np.array([np.inf, 0.0, 0.0]), good_q[0], 0)
    with pytest.raises(MapInputError, match=r"orientation_xyzw=\[0.0, 0.0, 0.0, 0.0\]"):
        MapBuilder(CONFIG, []).add_node(np.zeros(3), np.zeros(4), 0)


def test_continuing_with_too_few_cameras_is_refused() -> None:
    built = _pair_map(0.0, (2.0, 0.0), np.pi)
    with pytest.raises(ConfigError, match=r"camera index 1, but only 1 cameras"):
        MapBuilder.from_built(built, CONFIG, husky_cameras()[:1])
    with pytest.raises(ConfigError, match="frontiers=FrontierConfig"):
        MapBuilder(CONFIG, []).update_frontiers()


def test_visibility_table_checks_shapes() -> None:
    with pytest.raises(ValueError, match=r"pixel has shape \(1,\), expected \(1, 2\)"):
        VisibilityTable(viewer=np.zeros(1, np.int64), camera=np.zeros(1, np.int64),
                        target=np.zeros(1, np.int64), pixel=np.zeros(1))  # fmt: skip
