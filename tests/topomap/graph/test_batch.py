"""topomap.graph.batch: node selection and the batch map build."""

from __future__ import annotations

from typing import cast

import numpy as np
import pytest
from graph_factories import (
    CONFIG,
    ROOT,
    assert_same_map,
    husky_cameras,
    kind_counts,
    map_of_samples,
    polyline,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.config import FrontierConfig
from topomap.errors import MapInputError
from topomap.geometry.frames import quaternion_from_yaw
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import MapBuilder, build_map, select_nodes
from topomap.model import EdgeKind, Traversability

STATIC_GPS_BAG = (
    ROOT.parent / "shared" / "data" / "real-bags" / "rviz-satellite-gps-static" / "sample.bag"
)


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
