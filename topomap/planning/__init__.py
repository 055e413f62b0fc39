"""Planning for the explorer: frontier costs, A* on traversable edges, explore decisions.

The explorer's state machine (:class:`ExplorerState`, :func:`step`) strings the decisions together.
"""

from topomap.planning.astar import (
    Adjacency,
    Path,
    build_adjacency,
    map_adjacency,
    plan_path,
    plan_path_reference,
    traversable_edges,
)
from topomap.planning.explore import (
    Decision,
    Event,
    ExploreConfig,
    PlanRequest,
    check_waypoint,
    frontiers_to_retry,
    mark_untraversable,
    nearest_visited_node,
    plan_next,
    reachable_frontiers,
    select_frontier,
    zone_nodes,
)
from topomap.planning.explorer_state import ExplorerRules, ExplorerState, step
from topomap.planning.heuristic import (
    Selection,
    bearing_errors_rad,
    euclidean_distances_m,
    kinematic_times_s,
    selection_costs,
    turn_angles_rad,
)
from topomap.planning.selection import SelectionGraph, path_times_s, tour_choice

__all__ = [
    "Adjacency",
    "Decision",
    "Event",
    "ExploreConfig",
    "ExplorerRules",
    "ExplorerState",
    "Path",
    "PlanRequest",
    "Selection",
    "SelectionGraph",
    "bearing_errors_rad",
    "build_adjacency",
    "check_waypoint",
    "euclidean_distances_m",
    "frontiers_to_retry",
    "kinematic_times_s",
    "map_adjacency",
    "mark_untraversable",
    "nearest_visited_node",
    "path_times_s",
    "plan_next",
    "plan_path",
    "plan_path_reference",
    "reachable_frontiers",
    "select_frontier",
    "selection_costs",
    "step",
    "tour_choice",
    "traversable_edges",
    "turn_angles_rad",
    "zone_nodes",
]
