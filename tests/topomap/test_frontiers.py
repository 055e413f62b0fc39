from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError
from topomap.frontiers import (
    HEIGHT_NEIGHBOURS,
    FrontierGrid,
    GridExtent,
    OccupancyGrid,
    active_frontier_nodes,
    find_frontiers,
    frontier_heights,
    frontier_points,
    inset_bounds,
    interpolate_height,
    nearest_visited_xy,
    newest_per_cell,
    next_frontier_point,
)
from topomap.geometry.frames import quaternion_from_yaw
from topomap.graph import BuiltMap, MapBuilder, build_map
from topomap.model import EdgeKind, NodeKind, TopoMap, Visibility
from topomap.spatial import IncrementalKDTree

ZONE = FrontierConfig()  # λ = 2 m, R = 10 cells: the 20 m zone
CENTRED = FrontierConfig(inset_m=1.0)  # the same, frontier nodes at cell centres (the paper's)


def cells(*pairs: tuple[int, int]) -> list[list[int]]:
    return sorted([list(p) for p in pairs])


def line_xy(x_stop_m: float, y_m: float = 0.0) -> np.ndarray:
    x = np.arange(0.0, x_stop_m + 1e-9, 1.0)
    return np.column_stack([x, np.full(len(x), y_m)])


def test_grid_is_centred_on_the_start() -> None:
    grid = FrontierGrid.around(np.array([100.0, 50.0]), ZONE)
    # x0 = 100 - 10 * 2 / 2 = 90, y0 = 40; (100, 50) is the corner of cells (4, 4) .. (5, 5).
    np.testing.assert_array_equal(grid.origin_xy_m, [90.0, 40.0])
    np.testing.assert_array_equal(grid.cells_of(np.array([[100.0, 50.0], [91.9, 40.0]])),
                                  [[5, 5], [0, 0]])  # fmt: skip
    np.testing.assert_array_equal(grid.centres_of(np.array([[5, 5]])), [[101.0, 51.0]])
    assert grid.contains(np.array([[0, 0], [9, 9], [10, 3], [-1, 0]])).tolist() == [
        True, True, False, False,
    ]  # fmt: skip


def test_fig2_short_straight_path_gives_the_ring_around_it() -> None:
    # Nodes at x = 0..3 on y = 0, start at the origin: x0 = y0 = -10, so x = 0, 1 fall in
    # cell i = 5 and x = 2, 3 in i = 6, all in row j = 5. Occupied: (5, 5), (6, 5).
    grid = FrontierGrid.around(np.zeros(2), ZONE)
    frontier = find_frontiers(line_xy(3.0), grid)
    # The ring: columns 4..7 x rows 4..6 = 12 cells, less the 2 occupied ones = 10.
    ring = [(i, j) for i in range(4, 8) for j in range(4, 7) if (i, j) not in {(5, 5), (6, 5)}]
    assert frontier.tolist() == cells(*ring)
    four = FrontierGrid.around(np.zeros(2), FrontierConfig(diagonal_neighbours=False))
    # 4-neighbourhood: left of (5, 5), right of (6, 5), and above and below each: 6 cells.
    assert find_frontiers(line_xy(3.0), four).tolist() == cells(
        (4, 5), (7, 5), (5, 4), (5, 6), (6, 4), (6, 6)
    )


def test_no_frontier_outside_the_zone_but_beyond_it_with_visited_extent() -> None:
    # Nodes x = 0..9 fill cells i = 5..9 of row 5; i = 10 is outside the 10-cell zone.
    xy = line_xy(9.0)
    zone = FrontierGrid.around(np.zeros(2), ZONE)
    # Ring columns 4..10 clipped to 4..9: 6 columns x 3 rows = 18, less 5 occupied = 13.
    frontier = find_frontiers(xy, zone)
    assert len(frontier) == 13
    assert frontier[:, 0].max() == 9
    # The visited-extent grid is not clipped: 7 x 3 - 5 = 16, including column 10.
    visited = FrontierGrid.around(np.zeros(2), ZONE, GridExtent.VISITED)
    assert len(find_frontiers(xy, visited)) == 16
    # Nodes outside the zone occupy nothing there.
    far = np.array([[50.0, 50.0]])
    assert find_frontiers(far, zone).size == 0
    assert len(find_frontiers(far, visited)) == 8


def brute_force_frontiers(xy: np.ndarray, grid: FrontierGrid) -> list[list[int]]:
    occupied = {tuple(c) for c in grid.cells_of(xy).tolist() if grid.contains(np.array([c]))[0]}
    candidates = {(i + di, j + dj) for i, j in occupied for di, dj in grid.offsets.tolist()}
    return sorted(
        [list(c) for c in candidates if c not in occupied and grid.contains(np.array([c]))[0]]
    )


coordinate = st.floats(min_value=-16.0, max_value=16.0, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(
    points=st.lists(st.tuples(coordinate, coordinate), min_size=1, max_size=60),
    zone_cells=st.integers(min_value=1, max_value=12),
    diagonal=st.booleans(),
    extent=st.sampled_from(list(GridExtent)),
)
def test_frontier_never_on_occupied_cell_and_incremental_equals_scratch(
    points: list[tuple[float, float]], zone_cells: int, diagonal: bool, extent: GridExtent
) -> None:
    xy = np.asarray(points)
    config = FrontierConfig(zone_cells=zone_cells, diagonal_neighbours=diagonal)
    grid = FrontierGrid.around(xy[0], config, extent)
    occupancy = OccupancyGrid(grid)
    for k in range(len(xy)):
        occupancy.add(xy[k])
        scratch = find_frontiers(xy[: k + 1], grid)
        np.testing.assert_array_equal(occupancy.frontier_cells().reshape(-1, 2), scratch)
    frontier = find_frontiers(xy, grid)
    occupied = {tuple(c) for c in grid.cells_of(xy).tolist()}
    assert not any(tuple(c) in occupied for c in frontier.tolist())
    assert grid.contains(frontier).all()
    assert frontier.tolist() == brute_force_frontiers(xy, grid)
    for cell in frontier.tolist():
        assert occupancy.count((cell[0], cell[1])) == 0


def test_occupancy_counts_nodes_per_cell() -> None:
    occupancy = OccupancyGrid(FrontierGrid.around(np.zeros(2), ZONE))
    occupancy.add(np.array([[0.0, 0.0], [0.5, 1.5], [2.5, 0.0]]))
    assert occupancy.count((5, 5)) == 2
    assert occupancy.count((6, 5)) == 1
    assert occupancy.count((4, 4)) == 0
    assert occupancy.is_frontier((4, 4)) and not occupancy.is_frontier((5, 5))
    assert occupancy.occupied_cells().tolist() == [[5, 5], [6, 5]]


def test_height_is_inverse_distance_weighted() -> None:
    assert interpolate_height(np.array([1.0, 1.0]), np.array([2.0, 4.0])) == 3.0
    # Weights 1/1 and 1/4: (1 * 0 + 0.25 * 5) / 1.25 = 1.
    assert interpolate_height(np.array([1.0, 2.0]), np.array([0.0, 5.0])) == 1.0
    assert interpolate_height(np.array([0.0, 2.0]), np.array([7.0, 5.0])) == 7.0
    visited = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 3.0], [0.0, 2.0, 1.0], [2.0, 2.0, 3.0],
                        [10.0, 10.0, 100.0]])  # fmt: skip
    tree = cKDTree(visited[:, :2])
    # The centre of the square is 1.41 m from its 4 corners: the mean 2; the far node is 5th.
    np.testing.assert_allclose(frontier_heights(np.array([[1.0, 1.0]]), visited, tree), [2.0])


def frontier_map(xy: np.ndarray, frontiers: FrontierConfig = ZONE) -> BuiltMap:
    positions = np.column_stack([xy, 0.1 * xy[:, 0]])
    yaw = np.zeros(len(xy))
    return build_map(positions, quaternion_from_yaw(yaw), np.arange(len(xy), dtype=np.int64),
                     MapConfig(), [], frontiers=frontiers)  # fmt: skip


def test_frontier_nodes_sit_at_cell_centres_and_link_to_visited_nodes_within_r() -> None:
    built = frontier_map(line_xy(3.0), CENTRED)
    topo = built.topo
    frontier = np.flatnonzero(topo.frontier_mask)
    # 4 visited nodes, then the 10 frontier cells of the Fig. 2 case, in (i, j) order.
    np.testing.assert_array_equal(frontier, np.arange(4, 14))
    grid = FrontierGrid.around(np.zeros(2), ZONE)
    np.testing.assert_allclose(
        topo.positions[frontier, :2], grid.centres_of(find_frontiers(line_xy(3.0), grid))
    )
    assert np.all(topo.stamps_ns[frontier] == -1)
    is_frontier_edge = topo.edge_kinds == EdgeKind.FRONTIER.code
    ends = topo.edges[is_frontier_edge]
    # Every FRONTIER edge joins a visited node (a) to a frontier node (b), within 3 m.
    assert np.all(topo.node_kinds[ends[:, 0]] == NodeKind.VISITED.code)
    assert np.all(topo.node_kinds[ends[:, 1]] == NodeKind.FRONTIER.code)
    gaps = np.linalg.norm(topo.positions[ends[:, 0], :2] - topo.positions[ends[:, 1], :2], axis=1)
    assert gaps.max() <= 3.0
    # ... and every visited-frontier pair within 3 m has one.
    visited = np.flatnonzero(topo.visited_mask)
    close = [
        (int(v), int(f)) for v in visited for f in frontier
        if np.linalg.norm(topo.positions[v, :2] - topo.positions[f, :2]) <= 3.0
    ]  # fmt: skip
    assert sorted(map(tuple, ends.tolist())) == sorted(close)
    # Cell (4, 4) has centre (-1, -1): the nearest visited nodes are x = 0, 1, 2, 3 at
    # 1.41, 2.24, 3.16, 4.12 m with heights 0, 0.1, 0.2, 0.3; it joins x = 0 and x = 1 only.
    node = 4
    np.testing.assert_allclose(topo.positions[node, :2], [-1.0, -1.0])
    d = np.hypot(np.array([1.0, 2.0, 3.0, 4.0]), 1.0)
    w = 1.0 / d**2
    np.testing.assert_allclose(topo.positions[node, 2], np.dot(w, [0.0, 0.1, 0.2, 0.3]) / w.sum())
    assert sorted(ends[ends[:, 1] == node, 0].tolist()) == [0, 1]
    # Frontier nodes have no images: a FRONTIER edge is seen from its visited end or not at all.
    assert set(topo.edge_visibility[is_frontier_edge].tolist()) <= {
        Visibility.A_TO_B.code,
        Visibility.NONE.code,
    }


def test_frontier_node_outlives_its_cell_but_stops_being_active() -> None:
    builder = MapBuilder(MapConfig(), [], CENTRED)
    for x in range(4):  # Fig. 2: x = 0..3
        builder.add_node(np.array([float(x), 0.0, 0.0]), quaternion_from_yaw(0.0), x)
    first = builder.update_frontiers()
    assert len(first.nodes) == 10
    np.testing.assert_array_equal(first.active, first.nodes)
    # Drive on to x = 5 (cell 7, 5): that frontier cell becomes occupied.
    for x in (4, 5):
        builder.add_node(np.array([float(x), 0.0, 0.0]), quaternion_from_yaw(0.0), x)
    before = builder.snapshot().topo
    # The frontier node of cell (7, 5) sits at its centre (-10 + 7.5 * 2, -10 + 5.5 * 2).
    cell_7_5 = next(n for n in first.nodes.tolist() if np.allclose(before.positions[n, :2], [5, 1]))
    second = builder.update_frontiers()
    topo = builder.snapshot().topo
    # The ring around (5..7, 5) is 5 x 3 - 3 = 12 cells; 10 - 1 of the old ones remain
    # frontiers, 3 are new: (8, 4), (8, 5), (8, 6).
    assert len(second.nodes) == 3
    assert len(second.active) == 12
    assert cell_7_5 not in second.active
    assert topo.node_kinds[cell_7_5] == NodeKind.FRONTIER.code  # kept in the map
    # The new visited node at x = 5 (index 15) is joined to that frontier node, 1 m away.
    assert [cell_7_5, 15] in topo.edges[topo.edge_kinds == EdgeKind.FRONTIER.code].tolist()
    np.testing.assert_array_equal(active_frontier_nodes(topo, CENTRED), second.active)
    # Calling again adds nothing.
    third = builder.update_frontiers()
    assert third.nodes.size == 0 and third.edges.size == 0
    np.testing.assert_array_equal(third.active, second.active)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(min_value=0, max_value=2**16), n=st.integers(min_value=1, max_value=80))
def test_incremental_frontier_nodes_match_scratch_cells(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0.0, 0.5, n))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    config = FrontierConfig(zone_cells=6)
    builder = MapBuilder(MapConfig(), [], config)
    for k in range(n):
        builder.add_node(np.append(xy[k], 0.0), quaternion_from_yaw(yaw[k]), k)
        update = builder.update_frontiers()
        topo = builder.snapshot().topo
        grid = FrontierGrid.around(xy[0], config)
        scratch = find_frontiers(xy[: k + 1], grid)
        active_cells = grid.cells_of(topo.positions[update.active])
        np.testing.assert_array_equal(active_cells[np.lexsort(active_cells.T[::-1])], scratch)
        np.testing.assert_array_equal(active_frontier_nodes(topo, config), update.active)
        # One frontier node per cell, ever (without retries).
        all_cells = grid.cells_of(topo.positions[topo.frontier_mask])
        assert len(np.unique(all_cells, axis=0)) == len(all_cells)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(min_value=0, max_value=2**16),
    n=st.integers(min_value=1, max_value=300),
    diagonal=st.booleans(),
)
def test_dense_lattice_finds_the_frontiers_the_keyed_sets_find(
    seed: int, n: int, diagonal: bool
) -> None:
    # Points inside a 12-cell zone: the bounded grid takes the dense lattice, the unbounded
    # (visited-extent) grid on the same lattice the sorted keys; inside the zone they agree.
    config = FrontierConfig(zone_cells=12, diagonal_neighbours=diagonal)
    xy = np.random.default_rng(seed).uniform(-11.9, 11.9, (n, 2))
    xy[0] = 0.0
    zone = FrontierGrid.around(xy[0], config, GridExtent.ZONE)
    unbounded = FrontierGrid.around(xy[0], config, GridExtent.VISITED)
    keyed = find_frontiers(xy, unbounded)
    np.testing.assert_array_equal(find_frontiers(xy, zone), keyed[zone.contains(keyed)])


def test_active_frontier_nodes_of_a_map_without_visited_nodes_is_empty() -> None:
    built = build_map(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, np.int64), MapConfig(), [])
    assert active_frontier_nodes(built.topo, ZONE).size == 0


def test_height_ties_are_broken_by_lower_index_in_batch_and_incremental() -> None:
    # 12 nodes exactly 5 m from the frontier centre (3-4-5 triangles), more than the batch
    # path's 8 tree candidates: nodes 0..3 win on index, heights 0..3 -> mean 1.5.
    ring = [(5, 0), (0, 5), (-5, 0), (0, -5), (3, 4), (4, 3), (-3, 4), (-4, 3), (3, -4),
            (4, -3), (-3, -4), (-4, -3)]  # fmt: skip
    visited = np.column_stack([np.array(ring, dtype=np.float64), np.arange(12.0)])
    heights = frontier_heights(np.zeros((1, 2)), visited, cKDTree(visited[:, :2]))
    np.testing.assert_allclose(heights, [1.5])
    tree = IncrementalKDTree(buffer_size=3)
    tree.insert_many(visited[:, :2])
    nearest, distances = tree.query_nearest(np.zeros(2), HEIGHT_NEIGHBOURS)
    np.testing.assert_array_equal(nearest, [0, 1, 2, 3])
    assert interpolate_height(distances, visited[nearest, 2]) == heights[0]


def test_frontier_point_is_the_inset_point_nearest_the_visited_nodes() -> None:
    grid = FrontierGrid.around(np.zeros(2), ZONE)  # cell (5, 5) is [0, 2) x [0, 2)
    visited = np.array([[-0.5, 0.3], [-3.0, 5.0]])
    # Cell (5, 5), inset 0.6 m: the square [0.6, 1.4]^2; the node at (-0.5, 0.3) is nearest
    # and clamps to (0.6, 0.6). Cell (6, 5) = [2, 4) x [0, 2): (2.6, 0.6).
    cell_list = np.array([[5, 5], [6, 5]])
    near = nearest_visited_xy(visited, cell_list, grid)
    assert near.shape == (2, 2, 2)
    points = frontier_points(grid, cell_list, near, 0.6)
    np.testing.assert_allclose(points, [[0.6, 0.6], [2.6, 0.6]])
    # Inside the inset square: a node within it is its own point.
    inside = frontier_points(grid, np.array([[5, 5]]), np.array([[[1.2, 0.9]]]), 0.6)
    np.testing.assert_allclose(inside, [[1.2, 0.9]])
    # An inset of half a cell (or more) is the paper's placement: the centre.
    for inset in (1.0, 5.0):
        np.testing.assert_allclose(
            frontier_points(grid, cell_list, near, inset), grid.centres_of(cell_list)
        )
    np.testing.assert_allclose(inset_bounds(grid, np.array([5, 5]), 0.6), [[0.6, 0.6], [1.4, 1.4]])
    assert grid.cells_of(inset_bounds(grid, np.array([5, 5]), 0.0)).tolist() == [[5, 5], [5, 5]]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(1, 30),
    inset=st.floats(0.0, 1.5),
)
def test_frontier_points_stay_inset_inside_their_cells(seed: int, n: int, inset: float) -> None:
    rng = np.random.default_rng(seed)
    visited = rng.uniform(-6, 6, (n, 2))
    grid = FrontierGrid.around(visited[0], ZONE)
    found = find_frontiers(visited, grid)
    if len(found) == 0:
        return
    points = frontier_points(grid, found, nearest_visited_xy(visited, found, grid), inset)
    np.testing.assert_array_equal(grid.cells_of(points), found)
    low = grid.origin_xy_m + found * 2.0
    margin = min(inset, 1.0)
    assert np.all(points - low >= margin - 1e-9)
    assert np.all(low + 2.0 - points >= margin - 1e-9)


def test_next_frontier_point_tries_the_border_then_the_square_then_gives_up() -> None:
    grid = FrontierGrid.around(np.zeros(2), ZONE)
    cell = np.array([5, 5])  # [0, 2) x [0, 2)
    visited = np.array([[-0.5, 1.0]])  # west of the cell
    tried: list[np.ndarray] = []
    while (
        point := next_frontier_point(grid, cell, visited, np.array(tried), 0.6, 0.2)
    ) is not None:
        tried.append(point)
        assert len(tried) <= 7
    np.testing.assert_allclose(
        tried,
        [
            [0.6, 1.0],  # the nearest point, inset 0.6 m
            [0.2, 1.0],  # the same side, 0.2 m from the border
            [0.6, 0.6],  # the inset square's corners and centre, nearest first
            [0.6, 1.4],
            [1.0, 1.0],
            [1.4, 0.6],
            [1.4, 1.4],
        ],
    )
    # A tried point that a candidate is close to rules that candidate out.
    later = next_frontier_point(grid, cell, visited, np.array([[0.62, 1.0]]), 0.6, 0.2)
    assert later is not None
    np.testing.assert_allclose(later, [0.2, 1.0])
    # Centred placement with no border strip: one candidate only.
    centre = next_frontier_point(grid, cell, visited, np.zeros((0, 2)), 1.0, 1.0)
    assert centre is not None
    np.testing.assert_allclose(centre, [1.0, 1.0])
    assert next_frontier_point(grid, cell, visited, np.array([centre]), 1.0, 1.0) is None


def test_the_newest_frontier_node_of_a_cell_is_its_active_one() -> None:
    # One visited node at (0.5, 0.5) in cell (5, 5); three frontier nodes in cell (6, 5), the
    # newest last, and one in cell (4, 5).
    xy = [(0.5, 0.5), (2.6, 0.6), (-0.6, 0.5), (2.2, 1.0), (3.4, 1.4)]
    kinds = [NodeKind.VISITED.code] + [NodeKind.FRONTIER.code] * 4
    n = len(xy)
    topo = TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.array(kinds, np.int8),
        stamps_ns=np.array([0, -1, -1, -1, -1], np.int64),
        edges=np.zeros((0, 2), np.int64),
        edge_kinds=np.zeros(0, np.int8),
        edge_states=np.zeros(0, np.int8),
        edge_visibility=np.zeros(0, np.int8),
    )
    np.testing.assert_array_equal(active_frontier_nodes(topo, ZONE), [2, 4])
    np.testing.assert_array_equal(newest_per_cell(np.array([[6, 5], [4, 5], [6, 5]])), [1, 2])
    assert newest_per_cell(np.zeros((0, 2), np.int64)).size == 0


def test_frontier_config_rejects_bad_insets_and_candidates() -> None:
    with pytest.raises(ConfigError, match=r"inset_m=-0.1 must be a number >= 0"):
        FrontierConfig(inset_m=-0.1)
    with pytest.raises(ConfigError, match=r"border_inset_m=nan"):
        FrontierConfig(border_inset_m=float("nan"))
    with pytest.raises(ConfigError, match=r"max_candidates=0 must be >= 1"):
        FrontierConfig(max_candidates=0)
    assert FrontierConfig(cell_size_m=1.0, inset_m=0.6).effective_inset_m == 0.5


def test_a_retried_cell_gets_a_new_frontier_node_and_retires_the_old_one() -> None:
    config = FrontierConfig(max_candidates=3)
    builder = MapBuilder(MapConfig(), [], config)
    for x in range(4):  # Fig. 2: x = 0..3, cells (5, 5) and (6, 5)
        builder.add_node(np.array([float(x), 0.0, 0.0]), quaternion_from_yaw(0.0), x)
    first = builder.update_frontiers()
    topo = builder.snapshot().topo
    grid = FrontierGrid.around(np.zeros(2), config)
    # Cell (7, 5) = [4, 6) x [0, 2): its node sits 0.6 m in, nearest the node at (3, 0).
    old = next(
        n for n in first.nodes.tolist() if grid.cells_of(topo.positions[n])[0].tolist() == [7, 5]
    )
    np.testing.assert_allclose(topo.positions[old, :2], [4.6, 0.6])
    retried = builder.retry_frontiers(np.array([[7, 5]]))
    assert len(retried.nodes) == 1 and len(retried.active) == 0
    new = int(retried.nodes[0])
    topo = builder.snapshot().topo
    # The second candidate: the same side, 0.2 m from the border; joined to visited within r.
    np.testing.assert_allclose(topo.positions[new, :2], [4.2, 0.2])
    assert topo.node_kinds[new] == NodeKind.FRONTIER.code
    partners = topo.edges[topo.edges[:, 1] == new, 0].tolist()
    assert partners == [2, 3]  # (2, 0) and (3, 0) are within 3 m of (4.2, 0.2)
    # The old node stays (its edges may carry labels) but the cell's active node is the new one.
    assert topo.node_kinds[old] == NodeKind.FRONTIER.code
    active = active_frontier_nodes(topo, config)
    assert new in active.tolist() and old not in active.tolist()
    np.testing.assert_array_equal(builder.update_frontiers().active, active)
    # A third candidate, then the cell is out of them only when the points are: the builder
    # keeps offering points; the explorer's frontiers_to_retry enforces max_candidates.
    third = builder.retry_frontiers(np.array([[7, 5]]))
    assert len(third.nodes) == 1
    # A map continued from the store knows the newest node of each cell.
    again = MapBuilder.from_built(builder.snapshot(), MapConfig(), [], config)
    np.testing.assert_array_equal(
        again.update_frontiers().active, builder.update_frontiers().active
    )
    # A cell without a frontier node gets nothing.
    assert builder.retry_frontiers(np.array([[0, 0]])).nodes.size == 0
