"""The topological map: nodes, edges and their states, stored column-wise for speed.

A map holds N nodes and E undirected edges. Nodes are indexed 0..N-1 within their map and
edges join ``a < b``. Positions are in the map's local ENU frame (metres, see
:mod:`topomap.geometry.geodesy`); orientations are the rotation of ``T_world_robot`` as
quaternions ``(x, y, z, w)`` (ROS order). Per-node and per-edge categories are small integer
codes into the enums below (``Enum.code`` / ``Enum.from_code``), so million-node maps stay
arrays instead of millions of Python objects.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum
from typing import Self

import numpy as np
import numpy.typing as npt


class _CodedEnum(Enum):
    """An enum whose members also have a stable small-integer code (their definition order)."""

    @property
    def code(self) -> int:
        """The member's integer code, as stored in map arrays."""
        return list(type(self)).index(self)

    @classmethod
    def from_code(cls, code: int) -> Self:
        """The member with integer ``code``."""
        members = list(cls)
        if not 0 <= code < len(members):
            raise ValueError(f"{cls.__name__} has no code {code}; codes are 0..{len(members) - 1}")
        return members[code]

    @classmethod
    def parse(cls, text: str) -> Self:
        """The member named or valued ``text`` (case-insensitive), listing the valid choices."""
        wanted = text.strip().lower()
        for member in cls:
            if wanted in (member.name.lower(), str(member.value).lower()):
                return member
        choices = ", ".join(str(m.value) for m in cls)
        raise ValueError(f"{text!r} is not a {cls.__name__}; choose one of: {choices}")


class NodeKind(_CodedEnum):
    """Whether the robot has been at a node (with images) or it is a frontier (a point only)."""

    VISITED = "visited"
    FRONTIER = "frontier"


class EdgeKind(_CodedEnum):
    """How an edge came to be."""

    DRIVEN = "driven"
    """Joins consecutive visited nodes: the robot drove it, so it is traversable."""
    NEIGHBOUR = "neighbour"
    """Joins two visited nodes within r that were not consecutive."""
    FRONTIER = "frontier"
    """Has at least one frontier end."""


class Traversability(_CodedEnum):
    """The state of an edge, or of an image-level query (paper Definitions 1 and 2)."""

    TRAVERSABLE = "traversable"
    UNTRAVERSABLE = "untraversable"
    UNKNOWN = "unknown"


class Visibility(_CodedEnum):
    """Which end of an edge appears in an image of the other end."""

    BIDIRECTIONAL = "bidirectional"
    A_TO_B = "a_to_b"
    """A sees B: B projects into at least one image of A."""
    B_TO_A = "b_to_a"
    """B sees A."""
    NONE = "none"

    @classmethod
    def from_flags(cls, a_sees_b: bool, b_sees_a: bool) -> Visibility:
        """The visibility of an edge given which end sees the other."""
        if a_sees_b and b_sees_a:
            return cls.BIDIRECTIONAL
        if a_sees_b:
            return cls.A_TO_B
        if b_sees_a:
            return cls.B_TO_A
        return cls.NONE


def combine_image_level(results: Iterable[Traversability]) -> Traversability:
    """Edge-level traversability from image-level results (paper Definition 2).

    ``results`` holds one entry per image, of either end, in which the other end is visible.
    The edge is traversable if any of them is; untraversable if there is at least one and
    none is; unknown when no image sees the other end (or only unknowns were given).
    """
    seen_untraversable = False
    for result in results:
        if result is Traversability.TRAVERSABLE:
            return Traversability.TRAVERSABLE
        if result is Traversability.UNTRAVERSABLE:
            seen_untraversable = True
    return Traversability.UNTRAVERSABLE if seen_untraversable else Traversability.UNKNOWN


def combine_image_probabilities(
    edge_of_image: npt.NDArray[np.int64], probabilities: npt.NDArray[np.floating]
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Edge-level probabilities from image-level ones (Definition 2 on probabilities).

    An edge is traversable if any image of either end that sees the other end says so
    (:func:`combine_image_level`), so its probability is the maximum over those images.

    Args:
        edge_of_image: (S,) the edge of each image-level result.
        probabilities: (S,) each result's probability of traversable (or a 0/1 label).

    Returns:
        The edges (E,) ascending and the maximum probability of each (E,).
    """
    edges, inverse = np.unique(np.asarray(edge_of_image), return_inverse=True)
    best = np.full(len(edges), -np.inf)
    np.maximum.at(best, inverse.reshape(-1), np.asarray(probabilities, dtype=np.float64))
    return edges.astype(np.int64), best


def _frozen(array: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
    out = np.ascontiguousarray(array)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True)
class Node:
    """One node, as a value (for display and tests; bulk code uses :class:`TopoMap` arrays)."""

    index: int
    kind: NodeKind
    position: npt.NDArray[np.float64]
    """(3,) ENU metres in the map frame."""
    orientation: npt.NDArray[np.float64]
    """(4,) quaternion x, y, z, w of T_world_robot."""
    stamp_ns: int
    """Time the robot was there; -1 for frontier nodes."""


@dataclass(frozen=True, slots=True)
class Edge:
    """One edge, as a value."""

    index: int
    a: int
    b: int
    kind: EdgeKind
    state: Traversability
    visibility: Visibility


@dataclass(frozen=True, slots=True)
class TopoMap:
    """An immutable topological map M = (N, E), column-wise.

    Build one with :func:`topomap.graph.build_map` or :class:`topomap.graph.MapBuilder`, or load
    one from :class:`topomap.store.Store`. All arrays are read-only.
    """

    positions: npt.NDArray[np.float64]
    """(N, 3) node positions, ENU metres in the map frame."""
    orientations: npt.NDArray[np.float64]
    """(N, 4) quaternions x, y, z, w of T_world_robot; identity for frontier nodes."""
    node_kinds: npt.NDArray[np.int8]
    """(N,) NodeKind codes."""
    stamps_ns: npt.NDArray[np.int64]
    """(N,) node times in ns; -1 for frontier nodes."""
    edges: npt.NDArray[np.int64]
    """(E, 2) node indices with a < b, no duplicates."""
    edge_kinds: npt.NDArray[np.int8]
    """(E,) EdgeKind codes."""
    edge_states: npt.NDArray[np.int8]
    """(E,) Traversability codes."""
    edge_visibility: npt.NDArray[np.int8]
    """(E,) Visibility codes."""

    def __post_init__(self) -> None:
        n = len(self.positions)
        e = len(self.edges)
        shapes = {
            "positions": (self.positions.shape, (n, 3)),
            "orientations": (self.orientations.shape, (n, 4)),
            "node_kinds": (self.node_kinds.shape, (n,)),
            "stamps_ns": (self.stamps_ns.shape, (n,)),
            "edges": (self.edges.shape, (e, 2)),
            "edge_kinds": (self.edge_kinds.shape, (e,)),
            "edge_states": (self.edge_states.shape, (e,)),
            "edge_visibility": (self.edge_visibility.shape, (e,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"TopoMap.{name} has shape {got}, expected {want}")
        if e and (self.edges.min() < 0 or self.edges.max() >= n):
            raise ValueError(f"TopoMap.edges refer to nodes outside 0..{n - 1}")
        if e and np.any(self.edges[:, 0] >= self.edges[:, 1]):
            raise ValueError("TopoMap.edges must have a < b")
        for name in shapes:
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @classmethod
    def empty(cls) -> TopoMap:
        """A map without nodes."""
        return cls(
            positions=np.zeros((0, 3)),
            orientations=np.zeros((0, 4)),
            node_kinds=np.zeros(0, np.int8),
            stamps_ns=np.zeros(0, np.int64),
            edges=np.zeros((0, 2), np.int64),
            edge_kinds=np.zeros(0, np.int8),
            edge_states=np.zeros(0, np.int8),
            edge_visibility=np.zeros(0, np.int8),
        )

    @property
    def num_nodes(self) -> int:
        """N, visited and frontier nodes together."""
        return len(self.positions)

    @property
    def num_edges(self) -> int:
        """E."""
        return len(self.edges)

    @property
    def visited_mask(self) -> npt.NDArray[np.bool_]:
        """(N,) True where the node is visited."""
        mask: npt.NDArray[np.bool_] = self.node_kinds == NodeKind.VISITED.code
        return mask

    @property
    def frontier_mask(self) -> npt.NDArray[np.bool_]:
        """(N,) True where the node is a frontier."""
        mask: npt.NDArray[np.bool_] = self.node_kinds == NodeKind.FRONTIER.code
        return mask

    def node(self, index: int) -> Node:
        """Node ``index`` as a value."""
        return Node(
            index=index,
            kind=NodeKind.from_code(int(self.node_kinds[index])),
            position=self.positions[index],
            orientation=self.orientations[index],
            stamp_ns=int(self.stamps_ns[index]),
        )

    def edge(self, index: int) -> Edge:
        """Edge ``index`` as a value."""
        a, b = self.edges[index]
        return Edge(
            index=index,
            a=int(a),
            b=int(b),
            kind=EdgeKind.from_code(int(self.edge_kinds[index])),
            state=Traversability.from_code(int(self.edge_states[index])),
            visibility=Visibility.from_code(int(self.edge_visibility[index])),
        )

    def count_edges(self) -> dict[tuple[EdgeKind, Traversability], int]:
        """Number of edges per (kind, state), zero counts left out."""
        out: dict[tuple[EdgeKind, Traversability], int] = {}
        pairs = self.edge_kinds.astype(np.int64) * len(Traversability) + self.edge_states
        counts = np.bincount(pairs, minlength=len(EdgeKind) * len(Traversability))
        for code, count in enumerate(counts):
            if count:
                kind = EdgeKind.from_code(code // len(Traversability))
                state = Traversability.from_code(code % len(Traversability))
                out[(kind, state)] = int(count)
        return out

    def with_edge_states(self, states: npt.NDArray[np.int8]) -> TopoMap:
        """The same map with ``states`` (E,) as its edge states."""
        return TopoMap(
            positions=self.positions,
            orientations=self.orientations,
            node_kinds=self.node_kinds,
            stamps_ns=self.stamps_ns,
            edges=self.edges,
            edge_kinds=self.edge_kinds,
            edge_states=np.asarray(states, dtype=np.int8),
            edge_visibility=self.edge_visibility,
        )
