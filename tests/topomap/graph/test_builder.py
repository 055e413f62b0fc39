"""topomap.graph.builder: the incremental MapBuilder, checked against the batch build."""

from __future__ import annotations

import numpy as np
import pytest
from graph_factories import CONFIG, assert_same_map, husky_cameras, pair_map, random_walk
from hypothesis import example, given, settings
from hypothesis import strategies as st

from topomap.config import FrontierConfig
from topomap.errors import ConfigError, MapInputError, TopomapError
from topomap.frontiers import GridExtent
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import BuiltMap, MapBuilder, build_map
from topomap.model import EdgeKind, Traversability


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


def test_bad_node_names_the_field_and_value() -> None:
    good_q = quaternion_from_yaw(np.zeros(4))
    with pytest.raises(TopomapError, match=r"position_m=\[inf, 0.0, 0.0\] must be 3 finite"):
        MapBuilder(CONFIG, []).add_node(np.array([np.inf, 0.0, 0.0]), good_q[0], 0)
    with pytest.raises(MapInputError, match=r"orientation_xyzw=\[0.0, 0.0, 0.0, 0.0\]"):
        MapBuilder(CONFIG, []).add_node(np.zeros(3), np.zeros(4), 0)


def test_continuing_with_too_few_cameras_is_refused() -> None:
    built = pair_map(0.0, (2.0, 0.0), np.pi)
    with pytest.raises(ConfigError, match=r"camera index 1, but only 1 cameras"):
        MapBuilder.from_built(built, CONFIG, husky_cameras()[:1])
    with pytest.raises(ConfigError, match="frontiers=FrontierConfig"):
        MapBuilder(CONFIG, []).update_frontiers()
