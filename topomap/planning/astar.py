"""A* over the traversable edges of a topological map, on a CSR adjacency.

Traversable for planning means: DRIVEN edges (the robot drove them) and edges whose resolved
state is TRAVERSABLE (labels, predictions, runtime marks resolved by the store). UNKNOWN edges
are never walked: the reference release plans through them, which sends the robot into
obstacles nobody has looked at. An edge marked UNTRAVERSABLE (for instance by a runtime goal
timeout) is excluded even when it was driven.
"""

from __future__ import annotations

import heapq
import math
from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from topomap.model import EdgeKind, TopoMap, Traversability
from topomap.planning.astar_kernel import csr_rows, reached_from, search

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

_DRIVEN = EdgeKind.DRIVEN.code
_TRAVERSABLE = Traversability.TRAVERSABLE.code
_UNTRAVERSABLE = Traversability.UNTRAVERSABLE.code


def traversable_edges(topo: TopoMap) -> BoolArray:
    """(E,) True for edges the planner may use: DRIVEN or TRAVERSABLE, never UNTRAVERSABLE."""
    states = topo.edge_states
    usable: BoolArray = (states == _TRAVERSABLE) | (
        (topo.edge_kinds == _DRIVEN) & (states != _UNTRAVERSABLE)
    )
    return usable


@dataclass(frozen=True, slots=True)
class Adjacency:
    """An undirected weighted graph in compressed sparse row form (both directions stored).

    The neighbours of node ``u`` are ``indices[indptr[u]:indptr[u + 1]]``, reached over map
    edge ``edge_ids[k]`` of length ``weights_m[k]``.
    """

    indptr: IndexArray
    """(N + 1,) row pointers."""
    indices: IndexArray
    """(2M,) neighbour node of each directed entry."""
    weights_m: FloatArray
    """(2M,) edge cost: its length (3-D distance between the ends, metres), plus any extra cost
    given to :func:`build_adjacency`."""
    edge_ids: IndexArray
    """(2M,) the map edge of each directed entry."""
    positions_m: FloatArray
    """(N, 3) node positions, for the A* heuristic."""
    has_extra_cost: bool = False
    """Some ``weights_m`` are more than the edge's length."""

    _lists: list[tuple[list[int], list[int], list[float]]] = field(
        default_factory=list, init=False, repr=False, compare=False
    )
    """:attr:`rows` once made (empty before)."""

    @property
    def rows(self) -> tuple[list[int], list[int], list[float]]:
        """``indptr``, ``indices`` and ``weights_m`` as Python lists, for the pure-Python loop.

        Made at the first call (O(N + M)), not with the graph: only :func:`plan_path_reference`
        walks them; the compiled search, which the explorer uses, needs none.
        """
        if not self._lists:
            self._lists.append(
                (self.indptr.tolist(), self.indices.tolist(), self.weights_m.tolist())
            )
        return self._lists[0]

    @property
    def num_nodes(self) -> int:
        """N."""
        return len(self.indptr) - 1

    def reached_from(self, start: int) -> BoolArray:
        """(N,) True for the nodes in ``start``'s connected component (``start`` included).

        The same nodes as ``components() == components()[start]``, in one compiled walk of
        that component only.
        """
        reached: BoolArray = reached_from(self.indptr, self.indices, int(start))
        return reached

    def components(self) -> IndexArray:
        """(N,) connected-component label of every node."""
        n = self.num_nodes
        graph = csr_matrix((np.ones(len(self.indices)), self.indices, self.indptr), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        out: IndexArray = np.asarray(labels, dtype=np.int64)
        return out


def build_adjacency(
    positions_m: FloatArray,
    edges: IndexArray,
    usable: BoolArray | None = None,
    allowed_nodes: BoolArray | None = None,
    extra_cost_m: FloatArray | None = None,
) -> Adjacency:
    """The CSR adjacency of ``edges`` (E, 2) between nodes at ``positions_m`` (N, 3).

    Args:
        positions_m: node positions; edge length is the 3-D distance between the ends.
        edges: node index pairs.
        usable: (E,) which edges to keep; all when None.
        allowed_nodes: (N,) nodes the graph may pass through (e.g. inside the zone); edges
            touching any other node are dropped. All when None.
        extra_cost_m: (E,) metres (>= 0) added to each edge's length in ``weights_m``, so
            the A* heuristic (straight-line distance) stays a lower bound. None adds nothing.
    """
    positions = np.asarray(positions_m, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    keep = np.ones(len(edges), dtype=bool) if usable is None else np.asarray(usable, dtype=bool)
    if allowed_nodes is not None:
        keep = keep & allowed_nodes[edges[:, 0]] & allowed_nodes[edges[:, 1]]
    ids = np.flatnonzero(keep).astype(np.int64)
    # Lengths and rows (those of a stable sort of the sources) in one compiled pass.
    indptr, indices, weights, edge_ids = csr_rows(positions, edges, ids)
    if extra_cost_m is not None:
        extra = np.asarray(extra_cost_m, dtype=np.float64).reshape(-1)
        if extra.shape != (len(edges),) or not bool(np.all(extra >= 0.0)):
            raise ValueError(f"extra_cost_m must be ({len(edges)},) and >= 0, got {extra.shape}")
        weights = weights + extra[edge_ids]
    return Adjacency(
        indptr=indptr,
        indices=indices,
        weights_m=weights,
        edge_ids=edge_ids,
        positions_m=positions,
        has_extra_cost=extra_cost_m is not None,
    )


def map_adjacency(
    topo: TopoMap,
    allowed_nodes: BoolArray | None = None,
    extra_cost_m: FloatArray | None = None,
    excluded: BoolArray | None = None,
) -> Adjacency:
    """The planning graph of ``topo``: its :func:`traversable_edges` only.

    ``extra_cost_m`` (E,) >= 0 is added to each edge's length (for instance a cost for doubt in
    a predicted edge); None plans on lengths alone. ``excluded`` (E,) drops more edges.
    """
    usable = traversable_edges(topo)
    if excluded is not None:
        usable &= ~np.asarray(excluded, dtype=bool)
    return build_adjacency(topo.positions, topo.edges, usable, allowed_nodes, extra_cost_m)


@dataclass(frozen=True, slots=True)
class Path:
    """A path through the map from ``nodes[0]`` to ``nodes[-1]``."""

    nodes: IndexArray
    """(k + 1,) node indices, start first."""
    edges: IndexArray
    """(k,) map edges between consecutive nodes."""
    length_m: float


@dataclass(frozen=True, slots=True)
class Landmarks:
    """Graph distances from a few landmark nodes, for the ALT lower bound of A*.

    ALT: A*, landmarks, triangle inequality: ``|d(L, goal) - d(L, v)| <= d(v, goal)`` for
    every landmark L.

    Computed once per planning graph with :func:`choose_landmarks`; worth it for many queries
    on a large, unchanging graph.
    """

    nodes: IndexArray
    """(L,) landmark nodes."""
    distances_m: FloatArray
    """(L, N) shortest-path distances from each landmark; inf where unreachable."""


def choose_landmarks(adjacency: Adjacency, count: int = 8, seed_node: int = 0) -> Landmarks:
    """``count`` landmarks by farthest-point selection over graph distance from ``seed_node``."""
    n = adjacency.num_nodes
    graph = csr_matrix((adjacency.weights_m, adjacency.indices, adjacency.indptr), shape=(n, n))
    nodes: list[int] = []
    rows: list[FloatArray] = []
    closest = np.asarray(dijkstra(graph, directed=True, indices=seed_node), dtype=np.float64)
    for _ in range(count):
        reachable = np.isfinite(closest)
        node = int(np.argmax(np.where(reachable, closest, -1.0)))
        row = np.asarray(dijkstra(graph, directed=True, indices=node), dtype=np.float64)
        nodes.append(node)
        rows.append(row)
        closest = np.minimum(closest, row) if nodes[1:] else row
    return Landmarks(nodes=np.array(nodes, dtype=np.int64), distances_m=np.stack(rows))


def _heuristic(adjacency: Adjacency, goal: int, landmarks: Landmarks | None) -> FloatArray:
    """(N,) lower bounds on the distance to ``goal``: straight line, or ALT if larger."""
    diff = adjacency.positions_m - adjacency.positions_m[goal]
    h: FloatArray = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    if landmarks is None:
        return h
    d = landmarks.distances_m
    to_goal = d[:, goal : goal + 1]
    with np.errstate(invalid="ignore"):
        bound = np.abs(to_goal - d)
    # inf - inf: neither reaches that landmark, no information; inf - finite: unreachable.
    bound = np.where(np.isnan(bound), 0.0, bound)
    np.maximum(h, bound.max(axis=0), out=h)
    return h


def _check_ends(adjacency: Adjacency, start: int, goal: int) -> None:
    n = adjacency.num_nodes
    if not (0 <= start < n and 0 <= goal < n):
        raise ValueError(f"start {start} and goal {goal} must be nodes 0..{n - 1}")


def plan_path(
    adjacency: Adjacency, start: int, goal: int, landmarks: Landmarks | None = None
) -> Path | None:
    """The shortest path from ``start`` to ``goal`` by A*, or None when the goal is unreachable.

    Edge weights are Euclidean lengths (plus any extra cost, which is >= 0), so the
    straight-line distance to the goal is an admissible and consistent heuristic and the path
    is the cheapest; ``length_m`` is its length in metres. With ``landmarks`` the
    heuristic is the larger of that and the ALT bound, still consistent, and much tighter on
    large graphs with detours.

    The search runs in the compiled loop of :mod:`topomap.planning.astar_kernel`; it gives the
    same path length as :func:`plan_path_reference` (the tests check it).
    """
    _check_ends(adjacency, start, goal)
    n = adjacency.num_nodes
    distances = np.zeros((0, n)) if landmarks is None else landmarks.distances_m
    cost, entries = search(
        adjacency.indptr,
        adjacency.indices,
        adjacency.weights_m,
        adjacency.positions_m,
        distances,
        start,
        goal,
    )
    if cost < 0.0:
        return None
    nodes = np.empty(len(entries) + 1, dtype=np.int64)
    nodes[0] = start
    nodes[1:] = adjacency.indices[entries]
    edges = adjacency.edge_ids[entries].astype(np.int64)
    return Path(nodes=nodes, edges=edges, length_m=_length_m(adjacency, nodes, cost))


def _length_m(adjacency: Adjacency, nodes: IndexArray, cost: float) -> float:
    """The length in metres of the path through ``nodes`` whose summed weights are ``cost``."""
    if not adjacency.has_extra_cost:
        return float(cost)
    steps = np.diff(adjacency.positions_m[nodes], axis=0)
    return float(np.sqrt((steps * steps).sum(axis=1)).sum())


def plan_path_reference(
    adjacency: Adjacency, start: int, goal: int, landmarks: Landmarks | None = None
) -> Path | None:
    """:func:`plan_path` in pure Python with ``heapq``: the reference the compiled loop matches."""
    _check_ends(adjacency, start, goal)
    if start == goal:
        return Path(np.array([start], np.int64), np.zeros(0, np.int64), 0.0)
    h = _heuristic(adjacency, goal, landmarks).tolist()
    if math.isinf(h[start]):
        return None
    indptr, indices, weights = adjacency.rows
    g: dict[int, float] = {start: 0.0}
    parent: dict[int, int] = {start: -1}
    closed: set[int] = set()
    heap: list[tuple[float, float, int]] = [(h[start], 0.0, start)]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, cost, u = pop(heap)
        if u in closed:
            continue
        if u == goal:
            return _trace(adjacency, parent, goal, cost)
        closed.add(u)
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            new_cost = cost + weights[k]
            if new_cost < g.get(v, math.inf) and v not in closed:
                g[v] = new_cost
                parent[v] = k
                push(heap, (new_cost + h[v], new_cost, v))
    return None


def _trace(adjacency: Adjacency, parent: dict[int, int], goal: int, cost: float) -> Path:
    """Walk the parent entries (CSR positions) back from ``goal``."""
    indptr = adjacency.rows[0]
    entries: list[int] = []
    nodes = [goal]
    node = goal
    while parent[node] >= 0:
        k = parent[node]
        entries.append(k)
        node = bisect_right(indptr, k) - 1
        nodes.append(node)
    nodes.reverse()
    entries.reverse()
    path_nodes = np.array(nodes, dtype=np.int64)
    return Path(
        nodes=path_nodes,
        edges=adjacency.edge_ids[np.array(entries, dtype=np.int64)].astype(np.int64),
        length_m=_length_m(adjacency, path_nodes, cost),
    )
