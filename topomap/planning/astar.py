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
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from topomap.model import EdgeKind, TopoMap, Traversability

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
    """(2M,) edge length (3-D distance between the ends, metres)."""
    edge_ids: IndexArray
    """(2M,) the map edge of each directed entry."""
    positions_m: FloatArray
    """(N, 3) node positions, for the A* heuristic."""

    @property
    def num_nodes(self) -> int:
        """N."""
        return len(self.indptr) - 1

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
) -> Adjacency:
    """The CSR adjacency of ``edges`` (E, 2) between nodes at ``positions_m`` (N, 3).

    Args:
        positions_m: node positions; edge length is the 3-D distance between the ends.
        edges: node index pairs.
        usable: (E,) which edges to keep; all when None.
        allowed_nodes: (N,) nodes the graph may pass through (e.g. inside the zone); edges
            touching any other node are dropped. All when None.
    """
    positions = np.asarray(positions_m, dtype=np.float64)
    n = len(positions)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    keep = np.ones(len(edges), dtype=bool) if usable is None else np.asarray(usable, dtype=bool)
    if allowed_nodes is not None:
        keep = keep & allowed_nodes[edges[:, 0]] & allowed_nodes[edges[:, 1]]
    ids = np.flatnonzero(keep).astype(np.int64)
    a, b = edges[ids, 0], edges[ids, 1]
    length = np.linalg.norm(positions[a] - positions[b], axis=1)
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    return Adjacency(
        indptr=indptr,
        indices=dst[order],
        weights_m=np.concatenate([length, length])[order],
        edge_ids=np.concatenate([ids, ids])[order],
        positions_m=positions,
    )


def map_adjacency(topo: TopoMap, allowed_nodes: BoolArray | None = None) -> Adjacency:
    """The planning graph of ``topo``: its :func:`traversable_edges` only."""
    return build_adjacency(topo.positions, topo.edges, traversable_edges(topo), allowed_nodes)


@dataclass(frozen=True, slots=True)
class Path:
    """A path through the map from ``nodes[0]`` to ``nodes[-1]``."""

    nodes: IndexArray
    """(k + 1,) node indices, start first."""
    edges: IndexArray
    """(k,) map edges between consecutive nodes."""
    length_m: float


def plan_path(adjacency: Adjacency, start: int, goal: int) -> Path | None:
    """The shortest path from ``start`` to ``goal`` by A*, or None when the goal is unreachable.

    Edge weights are Euclidean lengths, so the straight-line distance to the goal is an
    admissible and consistent heuristic: the path is optimal.
    """
    n = adjacency.num_nodes
    if not (0 <= start < n and 0 <= goal < n):
        raise ValueError(f"start {start} and goal {goal} must be nodes 0..{n - 1}")
    if start == goal:
        return Path(np.array([start], np.int64), np.zeros(0, np.int64), 0.0)
    diff = adjacency.positions_m - adjacency.positions_m[goal]
    h = np.sqrt(np.einsum("ij,ij->i", diff, diff)).tolist()
    indptr = adjacency.indptr.tolist()
    indices = adjacency.indices.tolist()
    weights = adjacency.weights_m.tolist()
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
            if v in closed:
                continue
            new_cost = cost + weights[k]
            if new_cost < g.get(v, math.inf):
                g[v] = new_cost
                parent[v] = k
                push(heap, (new_cost + h[v], new_cost, v))
    return None


def _trace(adjacency: Adjacency, parent: dict[int, int], goal: int, cost: float) -> Path:
    """Walk the parent entries (CSR positions) back from ``goal``."""
    indptr = adjacency.indptr.tolist()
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
    return Path(
        nodes=np.array(nodes, dtype=np.int64),
        edges=adjacency.edge_ids[np.array(entries, dtype=np.int64)].astype(np.int64),
        length_m=float(cost),
    )
