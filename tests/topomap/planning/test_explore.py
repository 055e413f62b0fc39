from __future__ import annotations

import numpy as np
import pytest

from topomap.config import FrontierConfig, MapConfig
from topomap.errors import ConfigError
from topomap.frontiers import FrontierGrid
from topomap.graph import MapBuilder
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.planning.explore import (
    Event,
    ExploreConfig,
    PlanRequest,
    bearing_error,
    check_waypoint,
    frontiers_to_retry,
    is_marked_after_failure,
    is_node_due,
    mark_untraversable,
    needs_alignment,
    plan_next,
    second_try,
    select_frontier,
    start_node,
    zone_nodes,
)
from topomap.planning.heuristic import Selection

FRONTIERS = FrontierConfig(cell_size_m=2.0, zone_cells=10)
_T = Traversability.TRAVERSABLE.code


def _map(xy: list[tuple[float, float]]) -> TopoMap:
    """Visited nodes driven in order, frontiers added, every frontier edge predicted traversable."""
    builder = MapBuilder(MapConfig(), cameras=(), frontiers=FRONTIERS)
    for k, (x, y) in enumerate(xy):
        builder.add_node(np.array([x, y, 0.0]), np.array([0.0, 0, 0, 1]), k)
    builder.update_frontiers()
    topo = builder.snapshot().topo
    states = topo.edge_states.copy()
    states[topo.edge_kinds == EdgeKind.FRONTIER.code] = _T
    return topo.with_edge_states(states)


def _points(xy: list[tuple[float, float]]) -> TopoMap:
    n = len(xy)
    return TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.ones(n, np.int8),
        stamps_ns=np.full(n, -1, np.int64),
        edges=np.zeros((0, 2), np.int64),
        edge_kinds=np.zeros(0, np.int8),
        edge_states=np.zeros(0, np.int8),
        edge_visibility=np.zeros(0, np.int8),
    )


def test_selection_on_hand_cases() -> None:
    # Robot at the origin facing east. Ahead 3 m, behind 1.5 m, left 2 m.
    topo = _points([(3.0, 0.0), (-1.5, 0.0), (0.0, 2.0)])
    candidates = np.arange(3)
    here = np.zeros(2)
    # Turning at 1 rad/s: 3.0 s ahead, pi + 1.5 = 4.6 s behind, pi/2 + 2 = 3.6 s left.
    assert select_frontier(topo, candidates, here, 0.0, ExploreConfig(max_turn_radps=1.0)) == 0
    # Turning at 10 rad/s: 3.0, 1.8, 2.2 s: behind wins.
    assert select_frontier(topo, candidates, here, 0.0, ExploreConfig(max_turn_radps=10.0)) == 1
    # Straight-line distance ignores the heading: behind is nearest.
    euclidean = ExploreConfig(selection=Selection.EUCLIDEAN)
    assert select_frontier(topo, candidates, here, 0.0, euclidean) == 1
    # Facing north, the left one is now ahead: 2 s.
    assert select_frontier(topo, candidates, here, np.pi / 2, ExploreConfig()) == 2
    # Only candidates count.
    assert select_frontier(topo, np.array([0, 2]), here, np.pi, ExploreConfig()) == 2
    assert select_frontier(topo, np.zeros(0, np.int64), here, 0.0, ExploreConfig()) is None


def test_ties_go_to_the_lowest_index() -> None:
    topo = _map([(0.0, 0.0)])
    frontier = np.flatnonzero(topo.frontier_mask)
    chosen = select_frontier(
        topo,
        frontier[::-1],
        np.array([0.0, 0.0]),
        0.0,
        ExploreConfig(selection=Selection.EUCLIDEAN),
    )
    distances = np.linalg.norm(topo.positions[frontier, :2], axis=1)
    assert chosen == int(frontier[np.isclose(distances, distances.min())][0])


def test_plan_returns_only_the_first_waypoint_toward_the_frontier() -> None:
    topo = _map([(float(x), 0.0) for x in range(5)])
    decision = plan_next(
        PlanRequest(topo, FRONTIERS, 0, np.array([0.0, 0.0]), np.pi, ExploreConfig())
    )
    assert not decision.is_done
    assert decision.path is not None and decision.waypoint == int(decision.path.nodes[1])
    assert decision.edge == int(decision.path.edges[0])
    a, b = topo.edges[decision.edge]
    assert {int(a), int(b)} == {0, decision.waypoint}


def test_unknown_frontier_edges_make_frontiers_unreachable() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    states = topo.edge_states.copy()
    states[topo.edge_kinds == EdgeKind.FRONTIER.code] = Traversability.UNKNOWN.code
    decision = plan_next(
        PlanRequest(
            topo.with_edge_states(states), FRONTIERS, 1, np.array([1.0, 0]), 0.0, ExploreConfig()
        )
    )
    assert decision.is_done and len(decision.active) > 0 and len(decision.candidates) == 0


def test_timeout_marks_the_edge_and_the_replan_avoids_it() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    config = ExploreConfig(goal_timeout_s=10.0)
    first = plan_next(PlanRequest(topo, FRONTIERS, 1, np.array([1.0, 0.0]), 0.0, config))
    assert first.edge is not None and first.waypoint is not None
    waypoint_xy = topo.positions[first.waypoint, :2]
    assert check_waypoint(np.array([1.0, 0.0]), waypoint_xy, 5.0, config) is None
    event = check_waypoint(np.array([1.0, 0.0]), waypoint_xy, 10.5, config)
    assert event is Event.GOAL_TIMEOUT
    marked = topo.with_edge_states(mark_untraversable(topo.edge_states, first.edge))
    assert marked.edge_states[first.edge] == Traversability.UNTRAVERSABLE.code
    second = plan_next(PlanRequest(marked, FRONTIERS, 1, np.array([1.0, 0.0]), 0.0, config))
    assert second.edge is not None and second.edge != first.edge
    assert second.path is not None and first.edge not in second.path.edges.tolist()


def test_arrival_within_radius() -> None:
    config = ExploreConfig(arrival_radius_m=0.5)
    assert check_waypoint(np.zeros(2), np.array([0.3, 0.3]), 0.0, config) is Event.ARRIVED
    assert check_waypoint(np.zeros(2), np.array([0.4, 0.4]), 0.0, config) is None


def test_every_frontier_blocked_means_done() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    states = topo.edge_states.copy()
    for edge in np.flatnonzero(topo.edge_kinds == EdgeKind.FRONTIER.code):
        states = mark_untraversable(states, int(edge))
    decision = plan_next(
        PlanRequest(topo.with_edge_states(states), FRONTIERS, 0, np.zeros(2), 0.0, ExploreConfig())
    )
    assert decision.is_done and decision.path is None and decision.waypoint is None


def test_paths_never_leave_the_zone() -> None:
    # Zone of 4 x 4 cells of 2 m around (0, 0): x, y in [-4, 4). A detour leaves it.
    frontiers = FrontierConfig(cell_size_m=2.0, zone_cells=4)
    builder = MapBuilder(MapConfig(), cameras=(), frontiers=frontiers)
    route = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0), (3.5, 1.0), (4.5, 1.5), (3.5, 2.5)]
    for k, (x, y) in enumerate(route):
        builder.add_node(np.array([x, y, 0.0]), np.array([0.0, 0, 0, 1]), k)
    builder.update_frontiers()
    topo = builder.snapshot().topo
    states = topo.edge_states.copy()
    states[topo.edge_kinds == EdgeKind.FRONTIER.code] = _T
    topo = topo.with_edge_states(states)
    inside = zone_nodes(topo, frontiers)
    assert not inside[5]
    for start in (0, 3):
        decision = plan_next(
            PlanRequest(topo, frontiers, start, topo.positions[start, :2], 0.0, ExploreConfig())
        )
        assert decision.path is not None
        assert inside[decision.path.nodes].all()


def test_config_rejects_non_positive_values() -> None:
    with pytest.raises(ConfigError, match=r"goal_timeout_s=0"):
        ExploreConfig(goal_timeout_s=0)


def test_the_current_frontier_is_kept_while_it_is_reachable() -> None:
    topo = _map([(float(x), 0.0) for x in range(5)])
    config = ExploreConfig()
    # At node 2 facing west the west frontier is the cheapest...
    fresh = plan_next(PlanRequest(topo, FRONTIERS, 2, np.array([2.0, 0.0]), np.pi, config))
    assert fresh.frontier is not None and topo.positions[fresh.frontier, 0] < 2.0
    # ...but a robot already heading for an east frontier keeps it and only replans the path.
    east = int(max(fresh.candidates, key=lambda n: float(topo.positions[n, 0])))
    assert topo.positions[east, 0] > 2.0
    kept = plan_next(PlanRequest(topo, FRONTIERS, 2, np.array([2.0, 0.0]), np.pi, config), east)
    assert kept.frontier == east and kept.path is not None and kept.path.nodes[-1] == east
    # Once it is no longer reachable, a new one is selected.
    states = topo.edge_states.copy()
    for edge in np.flatnonzero((topo.edges == east).any(axis=1)):
        states = mark_untraversable(states, int(edge))
    blocked = topo.with_edge_states(states)
    moved_on = plan_next(
        PlanRequest(blocked, FRONTIERS, 2, np.array([2.0, 0.0]), np.pi, config), east
    )
    assert moved_on.frontier is not None and moved_on.frontier != east


def test_waypoint_skips_nodes_already_within_the_arrival_radius() -> None:
    # Nodes 0.3 m apart; nodes 0 and 1 have no usable frontier edge, so every path from node 0
    # starts with hops to nodes that are already "reached".
    topo = _map([(0.3 * k, 0.0) for k in range(8)])
    states = topo.edge_states.copy()
    frontier_edges = topo.edge_kinds == EdgeKind.FRONTIER.code
    states[frontier_edges & np.isin(topo.edges, [0, 1]).any(axis=1)] = (
        Traversability.UNTRAVERSABLE.code
    )
    topo = topo.with_edge_states(states)
    config = ExploreConfig(arrival_radius_m=0.5)
    decision = plan_next(PlanRequest(topo, FRONTIERS, 0, np.array([0.0, 0.0]), 0.0, config))
    assert decision.path is not None and decision.waypoint is not None
    assert np.hypot(*topo.positions[decision.waypoint, :2]) > 0.5
    k = decision.hop
    assert k >= 2
    assert decision.waypoint == int(decision.path.nodes[k])
    assert decision.edge == int(decision.path.edges[k - 1])
    for node in decision.path.nodes[1:k]:
        assert np.hypot(*topo.positions[node, :2]) <= 0.5


def _hand_map(
    xy: list[tuple[float, float]],
    frontier: list[bool],
    edges: list[tuple[int, int]],
    kinds: list[EdgeKind],
) -> TopoMap:
    """Nodes at ``xy`` (frontier or visited) and traversable edges of the given kinds."""
    n, e = len(xy), len(edges)
    node_kinds = [NodeKind.FRONTIER.code if f else NodeKind.VISITED.code for f in frontier]
    return TopoMap(
        positions=np.array([(x, y, 0.0) for x, y in xy]),
        orientations=np.tile([0.0, 0, 0, 1], (n, 1)),
        node_kinds=np.array(node_kinds, np.int8),
        stamps_ns=np.array([-1 if f else k for k, f in enumerate(frontier)], np.int64),
        edges=np.array(edges, np.int64).reshape(-1, 2),
        edge_kinds=np.array([k.code for k in kinds], np.int8),
        edge_states=np.full(e, _T, np.int8),
        edge_visibility=np.full(e, Visibility.NONE.code, np.int8),
    )


def test_waypoint_is_past_the_last_node_within_the_radius_where_the_path_doubles_back() -> None:
    # The robot at node 0 (0, 0); the only way to the frontier node 3 goes back west to node 1,
    # 0.56 m away, then east past the robot to node 2, 0.4 m away, then on. The first node
    # beyond the radius is node 1 (behind); at node 1 it would be node 2, at node 2 node 1 again:
    # back and forth for ever. The node after the last within the radius is the frontier.
    d, f = EdgeKind.DRIVEN, EdgeKind.FRONTIER
    xy = [(0.0, 0.0), (-0.56, 0.0), (0.4, 0.0), (2.6, 0.6)]
    topo = _hand_map(xy, [False, False, False, True], [(0, 1), (1, 2), (2, 3)], [d, d, f])
    config = ExploreConfig(arrival_radius_m=0.5)
    decision = plan_next(PlanRequest(topo, FRONTIERS, 0, np.zeros(2), 0.0, config))
    assert decision.path is not None
    assert decision.path.nodes.tolist() == [0, 1, 2, 3]
    assert decision.waypoint == 3 and decision.edge == 2
    # From node 1's place, node 2 is the next waypoint (node 0 and 1 are within the radius).
    at_one = plan_next(PlanRequest(topo, FRONTIERS, 0, np.array([-0.4, 0.0]), 0.0, config))
    assert at_one.waypoint == 2 and at_one.edge == 1


def test_abandoned_frontier_nodes_are_not_candidates() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    config = ExploreConfig()
    first = plan_next(PlanRequest(topo, FRONTIERS, 1, np.array([1.0, 0.0]), 0.0, config))
    assert first.frontier is not None
    dropped = np.array([first.frontier])
    second = plan_next(
        PlanRequest(topo, FRONTIERS, 1, np.array([1.0, 0.0]), 0.0, config), first.frontier, dropped
    )
    assert second.frontier is not None and second.frontier != first.frontier
    assert first.frontier not in second.candidates.tolist()
    assert first.frontier in second.active.tolist()
    everything = plan_next(
        PlanRequest(topo, FRONTIERS, 1, np.array([1.0, 0]), 0.0, config), None, first.active
    )
    assert everything.is_done and len(everything.candidates) == 0


def test_unreachable_cells_are_retried_until_their_candidates_run_out() -> None:
    # Visited node 0 at (0.5, 0.5): the lattice starts at -9.5, cell (5, 5) is [0.5, 2.5)^2.
    # Frontier nodes 1 and 2 in cell (6, 5) (2 is the newer), 3 in cell (4, 5) and 4 in cell
    # (5, 6). Only node 4 can be reached.
    xy = [(0.5, 0.5), (3.1, 1.1), (2.7, 1.5), (-0.1, 1.0), (1.0, 3.1)]
    f = EdgeKind.FRONTIER
    topo = _hand_map(xy, [False, True, True, True, True], [(0, 4)], [f])
    decision = plan_next(
        PlanRequest(topo, FRONTIERS, 0, np.array([0.5, 0.5]), 0.0, ExploreConfig())
    )
    assert decision.frontier == 4
    assert sorted(decision.active.tolist()) == [2, 3, 4]
    grid = FrontierGrid.around(np.array([0.5, 0.5]), FRONTIERS)
    assert grid.cells_of(topo.positions[[2, 3]]).tolist() == [[6, 5], [4, 5]]
    retry = frontiers_to_retry(topo, decision, FrontierConfig(max_candidates=3))
    assert retry.tolist() == [[4, 5], [6, 5]]
    # Cell (6, 5) has had 2 frontier nodes: with 2 allowed, only cell (4, 5) is left.
    only = frontiers_to_retry(topo, decision, FrontierConfig(max_candidates=2))
    assert only.tolist() == [[4, 5]]
    assert frontiers_to_retry(topo, decision, FrontierConfig(max_candidates=1)).size == 0


def test_arrival_at_a_frontier_needs_the_robot_inside_its_cell() -> None:
    config = ExploreConfig(arrival_radius_m=0.5)
    cell = np.array([[0.0, 0.0], [2.0, 2.0]])
    point = np.array([0.2, 1.0])  # 0.2 m inside the west border
    assert check_waypoint(np.array([-0.1, 1.0]), point, 1.0, config) is Event.ARRIVED
    assert check_waypoint(np.array([-0.1, 1.0]), point, 1.0, config, cell) is None
    assert check_waypoint(np.array([0.1, 1.1]), point, 1.0, config, cell) is Event.ARRIVED
    assert check_waypoint(np.array([-0.1, 1.0]), point, 31.0, config, cell) is Event.GOAL_TIMEOUT


def test_bearing_error_is_signed_and_wrapped() -> None:
    here = np.array([1.0, 1.0])
    assert bearing_error(here, 0.0, np.array([2.0, 1.0])) == pytest.approx(0.0)
    assert bearing_error(here, 0.0, np.array([1.0, 2.0])) == pytest.approx(np.pi / 2)
    assert bearing_error(here, 0.0, np.array([1.0, 0.0])) == pytest.approx(-np.pi / 2)
    # Heading 170 deg, goal at -170 deg: a 20 deg left turn, not 340 deg to the right.
    goal = here + np.array([np.cos(np.radians(-170.0)), np.sin(np.radians(-170.0))])
    error = bearing_error(here, np.radians(170.0), goal)
    assert error == pytest.approx(np.radians(20.0))
    assert bearing_error(here, 0.3, here) == 0.0


def test_alignment_starts_above_its_limit_and_goes_on_until_within_the_lower_one() -> None:
    config = ExploreConfig(align_above_rad=np.radians(60.0), align_within_rad=np.radians(15.0))
    assert not needs_alignment(np.radians(50.0), False, config)  # a new waypoint, ahead enough
    assert needs_alignment(np.radians(-70.0), False, config)  # a new waypoint, far off
    assert needs_alignment(np.radians(30.0), True, config)  # turning: not yet within 15 deg
    assert not needs_alignment(np.radians(-10.0), True, config)
    never = ExploreConfig(align_above_rad=np.inf)
    assert not needs_alignment(np.pi, False, never)
    with pytest.raises(ConfigError, match=r"align_within_rad=0.5 .* align_above_rad=0.2"):
        ExploreConfig(align_above_rad=0.2, align_within_rad=0.5)


def test_a_driven_edge_is_marked_only_after_its_strikes_any_other_at_once() -> None:
    config = ExploreConfig(driven_edge_strikes=3)
    assert is_marked_after_failure(False, 1, config)
    assert [is_marked_after_failure(True, n, config) for n in (1, 2, 3, 4)] == [
        False, False, True, True,
    ]  # fmt: skip
    with pytest.raises(ConfigError, match=r"driven_edge_strikes=0"):
        ExploreConfig(driven_edge_strikes=0)


def test_a_second_try_reopens_the_runs_own_marks_on_the_way_to_a_frontier() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    frontier_edges = np.flatnonzero(topo.edge_kinds == EdgeKind.FRONTIER.code)
    states = topo.edge_states.copy()
    for edge in frontier_edges:
        states = mark_untraversable(states, int(edge))
    blocked = topo.with_edge_states(states)
    here, none = np.array([1.0, 0.0]), np.zeros(0, np.int64)
    assert plan_next(PlanRequest(blocked, FRONTIERS, 1, here, 0.0, ExploreConfig())).is_done
    # The robot marked every frontier edge itself: the one into the frontier it would choose
    # gets another try, and only that one.
    chance = second_try(
        PlanRequest(blocked, FRONTIERS, 1, here, 0.0, ExploreConfig()), frontier_edges, none
    )
    assert chance is not None and not chance.is_reopened_frontier
    assert len(chance.edges) == 1 and int(chance.edges[0]) in frontier_edges.tolist()
    reopened = states.copy()
    reopened[chance.edges] = Traversability.TRAVERSABLE.code
    decision = plan_next(
        PlanRequest(topo.with_edge_states(reopened), FRONTIERS, 1, here, 0.0, ExploreConfig())
    )
    assert decision.frontier == chance.frontier
    assert decision.path is not None and int(chance.edges[0]) in decision.path.edges.tolist()
    # Marks the run did not make (predictions, labels) are not its to retry.
    assert (
        second_try(PlanRequest(blocked, FRONTIERS, 1, here, 0.0, ExploreConfig()), none, none)
        is None
    )


def test_a_second_try_reopens_an_abandoned_frontier_once() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)])
    here, none = np.array([1.0, 0.0]), np.zeros(0, np.int64)
    frontier_nodes = np.flatnonzero(topo.frontier_mask)
    abandoned = frontier_nodes.astype(np.int64)
    assert plan_next(
        PlanRequest(topo, FRONTIERS, 1, here, 0.0, ExploreConfig()), None, abandoned
    ).is_done
    chance = second_try(
        PlanRequest(topo, FRONTIERS, 1, here, 0.0, ExploreConfig()), none, abandoned
    )
    assert chance is not None and chance.is_reopened_frontier and len(chance.edges) == 0
    assert chance.frontier in frontier_nodes.tolist()
    # Abandoned again after its second try: for good.
    assert (
        second_try(
            PlanRequest(topo, FRONTIERS, 1, here, 0.0, ExploreConfig()), none, abandoned, abandoned
        )
        is None
    )


def test_a_node_is_due_every_d_metres_but_never_on_top_of_a_visited_node() -> None:
    # Visited nodes at x = 0 and 2; the last node the robot took is the one at 0.
    topo = _map([(0.0, 0.0), (2.0, 0.0)])
    last = np.array([0.0, 0.0])
    assert is_node_due(None, np.array([0.3, 0.0]), None, 1.0)  # the first node
    assert not is_node_due(topo, np.array([0.9, 0.0]), last, 1.0)  # under d from the last
    assert is_node_due(topo, np.array([1.0, 0.0]), last, 1.0)  # d on, 1 m from the other
    # Put back and driven again onto the node of a previous try: no node stacked on it ...
    assert not is_node_due(topo, np.array([1.7, 0.0]), last, 1.0)
    # ... until the robot is half of d away from every visited node.
    assert is_node_due(topo, np.array([2.0, 0.5]), last, 1.0)


def test_a_replan_starts_from_the_waypoint_just_reached() -> None:
    # Visited nodes 0 (0, 0), 1 (1, 0), and 2 (1.3, 0.3), taken after a put-back near 1.
    topo = _map([(0.0, 0.0), (1.0, 0.0), (1.3, 0.3)])
    frontier = int(np.flatnonzero(~topo.visited_mask)[0])
    here = np.array([1.35, 0.1])  # arrived at waypoint 1 (0.36 m off), node 2 nearer
    assert start_node(topo, here, None, 0.5) == 2  # no waypoint reached: the nearest node
    assert start_node(topo, here, 1, 0.5) == 1  # the waypoint, not the nearer node
    assert start_node(topo, here, 1, 0.3) == 2  # outside the radius it no longer counts
    assert start_node(topo, here, frontier, 5.0) == 2  # a frontier node is no start
    assert start_node(topo, here, 99, 5.0) == 2  # nor a node the map does not hold
