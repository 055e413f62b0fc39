"""The explorer's state machine on hand-made states and event sequences (no simulator)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from topomap.config import FrontierConfig, MapConfig
from topomap.graph import MapBuilder
from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.explore import ExploreConfig
from topomap.planning.explorer_events import (
    AddNode,
    Drive,
    Finish,
    FrontiersRetried,
    Halt,
    Intervened,
    MapLoaded,
    MarkEdge,
    NodeAdded,
    PublishPlan,
    Replan,
    ResetController,
    RetryFrontiers,
    Sensed,
    Turn,
)
from topomap.planning.explorer_state import (
    ExplorerRules,
    ExplorerState,
    Goal,
    recheck_goals,
    step,
)
from topomap.planning.incidents import edges_near

FRONTIERS = FrontierConfig(cell_size_m=2.0, zone_cells=10)
RULES = ExplorerRules(
    explore=ExploreConfig(goal_timeout_s=30.0),
    frontiers=FRONTIERS,
    node_spacing_m=1.0,
    max_turn_radps=2.0,
)
UNTRAVERSABLE = Traversability.UNTRAVERSABLE


def _map(xy: list[tuple[float, float]], frontier_state: Traversability) -> TopoMap:
    """Visited nodes driven in order, with frontiers whose edges are all ``frontier_state``."""
    builder = MapBuilder(MapConfig(), cameras=(), frontiers=FRONTIERS)
    for k, (x, y) in enumerate(xy):
        builder.add_node(np.array([x, y, 0.0]), np.array([0.0, 0, 0, 1]), k)
    builder.update_frontiers()
    topo = builder.snapshot().topo
    states = topo.edge_states.copy()
    states[topo.edge_kinds == EdgeKind.FRONTIER.code] = frontier_state.code
    return topo.with_edge_states(states)


def _edge(topo: TopoMap, kind: EdgeKind) -> int:
    return int(np.flatnonzero(topo.edge_kinds == kind.code)[0])


def _driving(topo: TopoMap, edge: int, *, to_frontier: bool = False) -> ExplorerState:
    """The robot at node 0 driving over ``edge`` toward its other end, given at t = 0."""
    waypoint = int(topo.edges[edge, 1] if topo.edges[edge, 0] == 0 else topo.edges[edge, 0])
    goal = Goal(topo.positions[waypoint].copy(), 0, waypoint, edge)
    return ExplorerState(
        RULES,
        goal=goal,
        frontier=waypoint if to_frontier else None,
        last_node_xy=topo.positions[0, :2].copy(),
    )


def _sensed(topo: TopoMap | None, xy: tuple[float, float], t_s: float, yaw: float = 0.0) -> Sensed:
    return Sensed(int(t_s * 1e9), np.array(xy), yaw, topo, None)


def test_an_intervention_marks_a_predicted_edge_at_once_and_puts_the_robot_back() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.FRONTIER)
    state, actions = step(_driving(topo, edge), Intervened(((5, "collision"),), topo))
    assert actions == [
        MarkEdge(edge, UNTRAVERSABLE, "intervention: collision"),
        ResetController(),
        Halt(),
    ]
    assert state.goal is None and state.is_put_back and not state.connect_previous
    assert state.marked == {edge} and state.edge_failures == {edge: 1}
    (record,) = state.interventions
    assert (record.stamp_ns, record.cause, record.edge, record.is_driven_edge) == (
        5,
        "collision",
        edge,
        False,
    )


def test_a_driven_edge_is_marked_only_at_its_third_strike() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.DRIVEN)
    state = _driving(topo, edge)
    for strike in (1, 2, 3):
        state, actions = step(state, Intervened(((strike, "stuck"),), topo))
        marks = [a for a in actions if isinstance(a, MarkEdge)]
        assert len(marks) == (1 if strike == 3 else 0)
        assert state.interventions[-1].is_driven_edge
        state = dataclasses.replace(state, goal=_driving(topo, edge).goal)
    assert state.edge_failures == {edge: 3} and state.marked == {edge}


def test_a_frontier_is_abandoned_after_its_strikes() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.FRONTIER)
    state = _driving(topo, edge, to_frontier=True)
    frontier = state.frontier
    assert frontier is not None
    state, _ = step(state, Intervened(((1, "collision"),), topo))
    assert state.frontier == frontier and state.abandoned == ()
    state = dataclasses.replace(state, goal=_driving(topo, edge).goal)
    state, _ = step(state, Intervened(((2, "collision"),), topo))
    assert state.frontier is None and state.abandoned == (frontier,)
    assert state.frontier_failures == {frontier: 2}


def test_after_a_put_back_spacing_counts_from_the_nearest_node_and_no_edge_to_the_last() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], Traversability.TRAVERSABLE)
    state = ExplorerState(RULES, is_put_back=True, connect_previous=False)
    state = dataclasses.replace(state, last_node_xy=np.array([2.0, 0.0]))
    # Put back 0.3 m from node 0, 1.7 m from the last node: no node on top of node 0.
    state, actions = step(state, _sensed(topo, (0.3, 0.0), 1.0))
    assert not state.is_put_back and state.last_node_xy is not None
    np.testing.assert_array_equal(state.last_node_xy, [0.0, 0.0])
    assert actions == [Replan()]
    # Further on a node is due, and it does not connect to the one before the put-back.
    state, actions = step(state, _sensed(topo, (0.0, 1.2), 2.0))
    assert actions == [AddNode(connect_previous=False), Replan()]
    state, actions = step(state, NodeAdded(np.array([0.0, 1.2])))
    assert actions == [] and state.connect_previous


def test_a_goal_timeout_marks_the_edge_and_asks_for_a_replan() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.FRONTIER)
    state = _driving(topo, edge)
    assert state.goal is not None
    state, actions = step(state, _sensed(topo, (0.0, 0.0), 10.0))
    (drive,) = actions
    assert isinstance(drive, Drive) and state.goal is not None
    np.testing.assert_array_equal(drive.goal_world, state.goal.target_world)
    state, actions = step(state, _sensed(topo, (0.0, 0.0), 31.0))
    assert actions == [MarkEdge(edge, UNTRAVERSABLE, "goal timeout"), Replan()]
    assert state.goal is None and state.timeouts == (edge,)


def test_a_recheck_below_its_probability_stops_the_robot_itself_before_the_edge() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    # A frontier edge from node 0 (at the origin) to a frontier node more than 1.5 m away.
    frontier_edges = np.flatnonzero(topo.edge_kinds == EdgeKind.FRONTIER.code)
    far = [
        int(e)
        for e in frontier_edges
        if topo.edges[e, 0] == 0 and np.hypot(*topo.positions[topo.edges[e, 1], :2]) > 1.5
    ]
    edge = far[0]
    rules = dataclasses.replace(
        RULES,
        explore=ExploreConfig(
            goal_timeout_s=30.0, recheck_p=0.4, recheck_min_m=1.0, heading_check_m=0.0
        ),
    )
    start = dataclasses.replace(_driving(topo, edge, to_frontier=True), rules=rules)
    assert start.goal is not None and start.frontier is not None
    here = np.zeros(3)
    off = dataclasses.replace(RULES, explore=ExploreConfig(recheck_p=0.0))
    goals, is_frontier = recheck_goals(
        dataclasses.replace(_driving(topo, edge), rules=off), topo, here, 0.0
    )
    assert goals.shape == (0, 3)  # off
    goals, is_frontier = recheck_goals(start, topo, here, 0.0)
    np.testing.assert_array_equal(goals, [start.goal.target_world])
    assert is_frontier.tolist() == [True]  # the waypoint is a frontier node
    # Not while turning toward the waypoint, not once it is near, not on a DRIVEN edge.
    aligning = dataclasses.replace(start, goal=dataclasses.replace(start.goal, is_aligning=True))
    assert len(recheck_goals(aligning, topo, here, 0.0)[0]) == 0
    near = np.array([*(start.goal.target_world[:2] * 0.9), 0.0])
    assert len(recheck_goals(start, topo, near, 0.0)[0]) == 0
    driven = dataclasses.replace(_driving(topo, _edge(topo, EdgeKind.DRIVEN)), rules=rules)
    assert len(recheck_goals(driven, topo, here, 0.0)[0]) == 0
    # On a second try (a reopened mark, or the last hop into a reopened frontier) only when
    # recheck_second_tries says so.
    again = dataclasses.replace(start, second_tries=frozenset({edge}))
    reopened = dataclasses.replace(start, final_abandoned=frozenset({start.frontier}))
    assert len(recheck_goals(again, topo, here, 0.0)[0]) == 1
    unchecked = dataclasses.replace(
        rules, explore=dataclasses.replace(rules.explore, recheck_second_tries=False)
    )
    for tried in (again, reopened):
        unchecked_try = dataclasses.replace(tried, rules=unchecked)
        assert len(recheck_goals(unchecked_try, topo, here, 0.0)[0]) == 0
    # With a heading check, also the point that far straight ahead, on driven edges too.
    heading = dataclasses.replace(
        rules, explore=dataclasses.replace(rules.explore, heading_check_m=0.5)
    )
    goals, is_frontier = recheck_goals(
        dataclasses.replace(start, rules=heading), topo, here, math.pi / 2
    )
    np.testing.assert_allclose(goals, [start.goal.target_world, [0.0, 0.5, 0.0]], atol=1e-12)
    assert is_frontier.tolist() == [True, False]
    driven = dataclasses.replace(driven, rules=heading)
    goals, _ = recheck_goals(driven, topo, np.array([0.2, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(goals, [[0.7, 0.0, 0.0]], atol=1e-12)
    # Looking again at or above the probability: drive on.
    state, actions = step(start, dataclasses.replace(_sensed(topo, (0.0, 0.0), 1.0), ahead_p=0.4))
    assert [type(a) for a in actions] == [Drive] and state.goal is not None
    # Below it: the robot stops itself; a failure as after a timeout, and no intervention.
    state, actions = step(state, dataclasses.replace(_sensed(topo, (0.1, 0.0), 1.2), ahead_p=0.15))
    assert actions == [MarkEdge(edge, UNTRAVERSABLE, "self-stop: p=0.15"), Replan()]
    assert state.goal is None and state.self_stops == (edge,) and state.marked == {edge}
    assert state.interventions == () and state.timeouts == ()
    assert state.frontier_failures == {start.frontier: 1}


def test_a_stall_fails_the_waypoint_early_but_slow_progress_keeps_it() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.FRONTIER)
    rules = dataclasses.replace(
        RULES, explore=ExploreConfig(goal_timeout_s=30.0, stall_s=8.0, stall_progress_m=0.25)
    )
    start = dataclasses.replace(_driving(topo, edge), rules=rules)
    assert start.goal is not None
    target = start.goal.target_world[:2]
    away = -(target - topo.positions[0, :2]) / np.linalg.norm(target - topo.positions[0, :2])

    def at(distance_m: float) -> tuple[float, float]:
        x, y = target + away * distance_m
        return float(x), float(y)

    # Creeping 0.3 m closer every 7 s: progress within every 8 s, no failure.
    state = start
    for k in range(4):
        state, actions = step(state, _sensed(topo, at(3.0 - 0.3 * k), 7.0 * k))
        assert state.goal is not None and not any(isinstance(a, MarkEdge) for a in actions)
    # Then 0.1 m closer (jitter, no progress) 8.5 s after the last gain: failed before 30 s.
    state, actions = step(state, _sensed(topo, at(2.1 - 0.1), 28.0))
    assert state.goal is not None
    state, actions = step(state, _sensed(topo, at(2.0), 29.5))
    assert state.goal is None and state.timeouts == (edge,)
    assert actions[0] == MarkEdge(edge, UNTRAVERSABLE, "goal timeout")
    assert actions[-1] == Replan()  # after the node that 2 m from the last one is due
    # Off by default: standing still waits out the whole goal timeout.
    state = _driving(topo, edge)
    for t_s in (0.0, 9.0, 20.0, 29.9):
        state, actions = step(state, _sensed(topo, at(2.0), t_s))
        assert state.goal is not None
    state, actions = step(state, _sensed(topo, at(2.0), 30.1))
    assert state.goal is None and state.timeouts == (edge,)


def test_reaching_the_frontier_takes_a_node_there_whatever_the_spacing() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    edge = _edge(topo, EdgeKind.FRONTIER)
    state = _driving(topo, edge, to_frontier=True)
    assert state.goal is not None
    target = state.goal.target_world[:2]
    state = dataclasses.replace(state, last_node_xy=target.copy())
    state, actions = step(state, _sensed(topo, (float(target[0]), float(target[1])), 3.0))
    assert actions == [AddNode(connect_previous=True), Replan()]
    assert state.goal is None and state.frontier is None and state.reached is not None


def test_a_replan_sends_the_first_waypoint_turning_first_when_it_is_far_off_the_heading() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    here = np.array([1.0, 0.0])
    state, actions = step(ExplorerState(RULES), MapLoaded(7, here, 0.0, topo, True))
    assert state.replans == 1 and state.goal is not None and state.frontier is not None
    publish, reset, move = actions
    assert isinstance(publish, PublishPlan) and publish.plan.frontier == state.frontier
    assert publish.plan.waypoint == state.goal.waypoint and publish.plan.stamp_ns == 7
    assert reset == ResetController()
    error = math.atan2(*(state.goal.target_world[:2] - here)[::-1])
    if abs(error) > RULES.explore.align_above_rad:
        assert move == Turn(math.copysign(0.8 * RULES.max_turn_radps, error))
        assert state.goal.is_aligning
    else:
        assert isinstance(move, Drive) and not state.goal.is_aligning
    # Facing the waypoint (the same frontier kept), the goal controller drives at once.
    kept = ExplorerState(RULES, frontier=state.frontier)
    facing, actions = step(kept, MapLoaded(8, here, float(error), topo, True))
    assert facing.goal is not None and facing.goal.waypoint == state.goal.waypoint
    assert isinstance(actions[-1], Drive) and not facing.goal.is_aligning


def test_no_reachable_frontier_at_the_start_turns_a_quarter_and_takes_a_node() -> None:
    topo = _map([(0.0, 0.0)], Traversability.UNKNOWN)
    state, actions = step(ExplorerState(RULES), MapLoaded(1, np.zeros(2), 0.0, topo, True))
    assert [type(a) for a in actions] == [PublishPlan]
    assert state.scan_turns == 1 and state.scan_target_yaw == math.pi / 2
    state, actions = step(state, _sensed(topo, (0.0, 0.0), 1.0, yaw=0.5))
    assert actions == [Turn(0.6 * RULES.max_turn_radps)]
    state, actions = step(state, _sensed(topo, (0.0, 0.0), 2.0, yaw=math.pi / 2 - 0.05))
    assert actions == [AddNode(connect_previous=True), Replan()]
    assert state.scan_target_yaw is None and not state.force_node


def test_unreachable_cells_get_new_nodes_then_second_tries_then_the_end() -> None:
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.UNTRAVERSABLE)
    start = ExplorerState(RULES, scan_turns=RULES.startup_turns)
    state, actions = step(start, MapLoaded(1, np.zeros(2), 0.0, topo, True))
    publish, retry = actions
    assert isinstance(publish, PublishPlan) and publish.plan.frontier is None
    assert isinstance(retry, RetryFrontiers) and len(retry.cells) > 0
    added, actions = step(state, FrontiersRetried(2))
    assert actions == [] and added.frontier_retries == 2 and added.pending is None
    # Nothing new and nothing of the run's own in the way: done.
    done, actions = step(state, FrontiersRetried(0))
    assert actions == [Finish()] and done.second_tries == frozenset()
    # The run's own mark on the way to a frontier gets one more try.
    edge = _edge(topo, EdgeKind.FRONTIER)
    marked = dataclasses.replace(state, marked=frozenset({edge}))
    tried, actions = step(marked, FrontiersRetried(0))
    assert actions == [MarkEdge(edge, Traversability.TRAVERSABLE, "second try after a failure")]
    assert tried.marked == frozenset() and tried.second_tries == {edge}
    # Once tried, it is not tried again.
    again, actions = step(dataclasses.replace(tried, pending=state.pending), FrontiersRetried(0))
    assert actions == [Finish()] and again.second_tries == {edge}


INCIDENT_RULES = dataclasses.replace(RULES, explore=ExploreConfig(incident_radius_m=0.5))


def _first_replan() -> tuple[TopoMap, np.ndarray, ExplorerState, np.ndarray]:
    """A map, the robot's place, its first replan with incident memory, and the spot halfway
    along the edge that replan drives."""
    topo = _map([(0.0, 0.0), (1.0, 0.0)], Traversability.TRAVERSABLE)
    here = np.array([1.0, 0.0])
    state, _ = step(ExplorerState(INCIDENT_RULES), MapLoaded(1, here, 0.0, topo, True))
    assert state.goal is not None and state.goal.edge is not None
    return topo, here, state, 0.5 * (here + state.goal.target_world[:2])


def test_an_intervention_remembers_where_it_happened_and_replans_avoid_the_spot() -> None:
    topo, here, state, spot = _first_replan()
    goal = state.goal
    assert goal is not None
    state, _ = step(state, Intervened(((2, "collision"),), topo, spot))
    assert state.incidents == ((float(spot[0]), float(spot[1])),)
    assert state.marked == {goal.edge}
    # An intervention the loop could not place (no pose before it) is not remembered.
    same, _ = step(dataclasses.replace(state, goal=goal), Intervened(((3, "x"),), topo))
    assert same.incidents == state.incidents
    # The replan keeps clear of every predicted edge near the spot, not only the marked one.
    near = edges_near(topo.positions, topo.edges, spot[None], 0.5)
    near &= topo.edge_kinds != EdgeKind.DRIVEN.code
    assert near.sum() > 1
    again, _ = step(state, MapLoaded(4, here, 0.0, topo, True))
    assert again.goal is not None and again.goal.edge is not None
    assert not near[again.goal.edge]
    # Without the radius (the paper) the same replan may take the edges near the spot.
    paper_rules = dataclasses.replace(RULES, explore=ExploreConfig(incident_radius_m=0.0))
    paper_state = dataclasses.replace(state, rules=paper_rules)
    paper, _ = step(paper_state, MapLoaded(4, here, 0.0, topo, True))
    assert paper.goal is not None and paper.goal.edge == goal.edge


def test_forgiven_edges_are_planned_on_again_despite_the_incident() -> None:
    topo, here, free, spot = _first_replan()
    assert free.goal is not None
    near = edges_near(topo.positions, topo.edges, spot[None], 0.5)
    blocked = ExplorerState(INCIDENT_RULES, incidents=((float(spot[0]), float(spot[1])),))
    avoided, _ = step(blocked, MapLoaded(2, here, 0.0, topo, True))
    assert avoided.goal is not None and avoided.goal.edge is not None
    assert not near[avoided.goal.edge]
    forgiven = dataclasses.replace(blocked, forgiven=frozenset(np.flatnonzero(near).tolist()))
    again, _ = step(forgiven, MapLoaded(3, here, 0.0, topo, True))
    assert again.goal is not None and again.goal.edge == free.goal.edge
