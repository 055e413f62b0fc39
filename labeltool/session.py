"""Per-client labeling state (current edge, annotator, undo history) and edge leases."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from topomap.errors import StoreError
from topomap.label_queue import queue_edges
from topomap.model import TopoMap, Traversability
from topomap.queue import QueueKind
from topomap.store.records import LabelRecord, MapInfo
from topomap.store.store import ORACLE_ANNOTATOR, Store

logger = logging.getLogger(__name__)

DEFAULT_LEASE_S = 300.0
"""How long an edge stays reserved for the annotator it was offered to."""


LEASE_BATCH = 64
"""Candidates offered to one lease attempt (keeps the store's IN clause small)."""


class Leases(Protocol):
    """Who may label which edge right now: one holder per edge until its lease expires."""

    def acquire(
        self,
        map_id: int,
        candidates: Sequence[int],
        holder: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        """Lease the first candidate no one else holds (renewing one's own); None if none.

        With ``skip_labelled``, candidates that have a standing human label by the time the
        lease is taken are passed over too.
        """
        ...

    def release(self, map_id: int, edge: int, holder: str) -> None:
        """Give back ``holder``'s lease of an edge (no-op if someone else holds it)."""
        ...


class StoreLeases:
    """Leases kept in the store, so several labeling servers on one database share them."""

    def __init__(self, store: Store) -> None:
        self.store = store

    def acquire(
        self,
        map_id: int,
        candidates: Sequence[int],
        holder: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        """Lease the first free candidate, asking the store in batches of LEASE_BATCH."""
        for start in range(0, len(candidates), LEASE_BATCH):
            batch = candidates[start : start + LEASE_BATCH]
            edge = self.store.acquire_lease(
                map_id, batch, holder, duration_s, skip_labelled=skip_labelled
            )
            if edge is not None:
                return edge
        return None

    def release(self, map_id: int, edge: int, holder: str) -> None:
        """Give back ``holder``'s lease of an edge."""
        self.store.release_lease(map_id, edge, holder)


class LeaseBook:
    """Edge leases held in this process (one server; tests and stores without leases).

    Thread-safe (viser callbacks run on a thread pool). Two labeling servers on one database do
    not see each other's leases here; use :class:`StoreLeases` for that.

    Args:
        clock: Seconds, for expiry.
        labelled: (map id, edge indices) -> those with a standing human label, e.g.
            ``store.labelled_among``; needed for ``acquire(skip_labelled=True)``.
    """

    def __init__(
        self,
        clock: Callable[[], float] = time.monotonic,
        labelled: Callable[[int, Sequence[int]], set[int]] | None = None,
    ) -> None:
        self._clock = clock
        self._labelled = labelled
        self._lock = threading.Lock()
        self._held: dict[tuple[int, int], tuple[str, float]] = {}
        """(map id, edge index) -> (holder, expiry in clock seconds)."""

    def acquire(
        self,
        map_id: int,
        candidates: Sequence[int],
        holder: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        """Lease the first candidate no one else holds (renewing one's own); None if none.

        Raises:
            ValueError: ``skip_labelled`` on a book made without ``labelled``.
        """
        if skip_labelled and self._labelled is None:
            raise ValueError("this LeaseBook cannot tell labelled edges: give it labelled=")
        now = self._clock()
        with self._lock:
            labelled = (
                self._labelled(map_id, candidates)
                if skip_labelled and self._labelled is not None
                else set()
            )
            for edge in candidates:
                if int(edge) in labelled:
                    continue
                key = (map_id, int(edge))
                held = self._held.get(key)
                if held is None or held[0] == holder or held[1] <= now:
                    self._held[key] = (holder, now + duration_s)
                    return int(edge)
        return None

    def release(self, map_id: int, edge: int, holder: str) -> None:
        """Give back ``holder``'s lease of an edge (no-op if someone else holds it)."""
        with self._lock:
            key = (map_id, int(edge))
            held = self._held.get(key)
            if held is not None and held[0] == holder:
                del self._held[key]

    def holder(self, map_id: int, edge: int) -> str | None:
        """Who holds a live lease of the edge."""
        with self._lock:
            held = self._held.get((map_id, int(edge)))
        return held[0] if held is not None and held[1] > self._clock() else None


@dataclass(frozen=True, slots=True)
class MapContext:
    """A map loaded for labeling, shared read-only by all clients."""

    info: MapInfo
    topo: TopoMap
    """As built; label states are read from the store when needed."""


@dataclass(frozen=True, slots=True)
class Status:
    """What the status line shows."""

    remaining: int
    """Edges left in the annotator's queue (including the current one)."""
    labelled_today: int
    """Labels by people on this map since local midnight (the simulator's oracle is no one)."""
    rate_per_h: float
    """This client's labels per hour since it connected."""
    by_annotator: int
    """Standing labels by this annotator on this map."""

    def describe(self) -> str:
        """One line, as shown in the app."""
        return (
            f"{self.remaining} left in queue · {self.labelled_today} labelled today · "
            f"{self.rate_per_h:.0f}/h · {self.by_annotator} by you"
        )


STATUS_REFRESH_S = 10.0
"""How often the status line recounts the store's labels (others' labels show up then)."""


@dataclass(frozen=True, slots=True)
class _Counts:
    at_s: float
    annotator: str
    today: int
    by_annotator: int
    history: int
    """Length of the session's history when counted."""


@dataclass(slots=True)
class ClientSession:
    """One browser tab's labeling state. Mutable; touched only under its own lock."""

    client_id: int
    annotator: str
    context: MapContext
    queue: QueueKind = QueueKind.FRONTIER
    model: str | None = None
    """Model whose predictions drive the uncertain and disagreement queues."""
    current_edge: int | None = None
    history: list[tuple[int, int]] = field(default_factory=list)
    """(label id, edge index) of this session's labels, newest last, for undo."""
    skipped: set[int] = field(default_factory=set)
    remaining: int = 0
    upcoming: tuple[int, ...] = ()
    """The edges likely to follow the current one (their images are prefetched)."""
    """Length of the queue when the current edge was chosen."""
    is_authorized: bool = False
    counts: _Counts | None = None
    """The last store count behind the status line."""
    started_s: float = field(default_factory=time.monotonic)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def lease_holder(self) -> str:
        """Who holds this session's leases: per tab, so two tabs never share an edge."""
        return f"{self.annotator}/client-{self.client_id}"


def read_predictions(store: Store, map_id: int, model: str) -> dict[int, float]:
    """Edge index -> probability traversable of ``model`` on the map.

    Raises:
        StoreError: no such model; the message lists the models present.
    """
    return store.edge_predictions(map_id, model)


class Labeler:
    """The labeling workflow over a store: offer an edge, store a label, undo, skip.

    Every method is one short sequence of store transactions, safe to call from viser's
    callback threads; each client's state is guarded by its session's lock.
    """

    def __init__(self, store: Store, leases: Leases, lease_s: float = DEFAULT_LEASE_S) -> None:
        self.store = store
        self.leases = leases
        self.lease_s = lease_s

    def candidates(self, session: ClientSession) -> npt.NDArray[np.int64]:
        """(K,) edge indices of the session's queue, best first (the queue's own order)."""
        context = session.context
        ranked = queue_edges(
            self.store, context.info.id, context.topo, session.queue, session.model
        )
        if session.skipped:
            ranked = ranked[~np.isin(ranked, list(session.skipped))]
        return ranked

    def next_edge(self, session: ClientSession) -> int | None:
        """Lease and return the session's next edge (None when its queue is empty)."""
        with session.lock:
            return self._next_locked(session)

    def _next_locked(self, session: ClientSession) -> int | None:
        map_id = session.context.info.id
        if session.current_edge is not None:
            self.leases.release(map_id, session.current_edge, session.lease_holder)
        ranked = self._not_reviewed(session, self.candidates(session))
        session.remaining = len(ranked)
        ordered = [int(e) for e in ranked]
        # The queue was ranked from labels read before this lease: skip what others labelled
        # since (all queues but DISAGREEMENT leave labelled edges out).
        edge = self.leases.acquire(
            map_id,
            ordered,
            session.lease_holder,
            self.lease_s,
            skip_labelled=session.queue is not QueueKind.DISAGREEMENT,
        )
        session.current_edge = edge
        later = ordered[ordered.index(edge) + 1 :] if edge is not None else []
        session.upcoming = tuple(later[:2])
        logger.debug("client %d (%s): edge %s", session.client_id, session.annotator, edge)
        return edge

    def _not_reviewed(
        self, session: ClientSession, ranked: npt.NDArray[np.int64]
    ) -> npt.NDArray[np.int64]:
        """In the disagreement queue, the edges the session's annotator has not labelled.

        A reviewer who has given an edge their label is done with it, even if it stays
        disputed; otherwise the queue would offer it to them again at once.
        """
        if session.queue is not QueueKind.DISAGREEMENT:
            return ranked
        mine = self.store.labelled_edges(session.context.info.id, [session.annotator])
        return ranked[~np.isin(ranked, list(mine))] if mine else ranked

    def open_edge(self, session: ClientSession, edge: int) -> bool:
        """Make ``edge`` current (from a map click) if no one else holds it."""
        with session.lock:
            map_id = session.context.info.id
            got = self.leases.acquire(map_id, [edge], session.lease_holder, self.lease_s)
            if got is None:
                return False
            if session.current_edge is not None and session.current_edge != edge:
                self.leases.release(map_id, session.current_edge, session.lease_holder)
            session.current_edge = edge
            return True

    def submit(
        self, session: ClientSession, state: Traversability, comment: str = ""
    ) -> tuple[int, int | None] | None:
        """Store a label for the current edge, then lease the next one.

        The label is committed before this returns, so anything acknowledged to the user is
        in the store.

        Returns:
            (label id, next edge or None), or None when there was no current edge.
        """
        with session.lock:
            edge = session.current_edge
            if edge is None:
                return None
            map_id = session.context.info.id
            (label_id,) = self.store.add_labels(
                map_id, [LabelRecord(edge, state, session.annotator, comment)]
            )
            session.history.append((label_id, edge))
            logger.info(
                "label %d: edge %d %s by %s", label_id, edge, state.value, session.annotator
            )
            return label_id, self._next_locked(session)

    def skip(self, session: ClientSession) -> int | None:
        """Put the current edge aside for this session and move on."""
        with session.lock:
            if session.current_edge is not None:
                session.skipped.add(session.current_edge)
            return self._next_locked(session)

    def undo(self, session: ClientSession) -> int | None:
        """Retract this session's latest label and reopen its edge; None if nothing to undo.

        The edge is leased before the label is retracted, so no other annotator can take the
        reopened edge in between. If someone else holds it already (they were handed it just
        before this label was committed), the label is still retracted but the session stays
        on its current edge.

        Returns:
            The edge whose label was retracted.
        """
        with session.lock:
            if not session.history:
                return None
            label_id, edge = session.history[-1]
            map_id = session.context.info.id
            holder = session.lease_holder
            is_reopened = self.leases.acquire(map_id, [edge], holder, self.lease_s) is not None
            try:
                self.store.retract_label(label_id)
            except StoreError:
                if is_reopened and edge != session.current_edge:
                    self.leases.release(map_id, edge, holder)
                raise
            session.history.pop()
            if is_reopened:
                if session.current_edge is not None and session.current_edge != edge:
                    self.leases.release(map_id, session.current_edge, holder)
                session.current_edge = edge
            logger.info(
                "retracted label %d on edge %d%s",
                label_id,
                edge,
                "" if is_reopened else " (someone else is labelling it now)",
            )
            return edge

    def release(self, session: ClientSession) -> None:
        """Give back the session's lease (client disconnected)."""
        with session.lock:
            if session.current_edge is not None:
                self.leases.release(
                    session.context.info.id, session.current_edge, session.lease_holder
                )
                session.current_edge = None

    def status(self, session: ClientSession) -> Status:
        """Counts for the status line (queue length as of the last edge chosen).

        The store is counted at most every :data:`STATUS_REFRESH_S` seconds; in between, this
        session's own labels and undos are added to the last count.
        """
        now_s = time.monotonic()
        base = session.counts
        if (
            base is None
            or base.annotator != session.annotator
            or (now_s - base.at_s > STATUS_REFRESH_S)
        ):
            labels = self.store.labels(session.context.info.id)
            midnight = time.mktime((*time.localtime()[:3], 0, 0, 0, 0, 0, -1))
            midnight_ns = int(midnight * 1_000_000_000)
            base = _Counts(
                at_s=now_s,
                annotator=session.annotator,
                today=sum(
                    1
                    for s in labels
                    if s.created_ns >= midnight_ns and s.annotator != ORACLE_ANNOTATOR
                ),
                by_annotator=len(
                    {s.edge_index for s in labels if s.annotator == session.annotator}
                ),
                history=len(session.history),
            )
            session.counts = base
        delta = len(session.history) - base.history
        hours = max((now_s - session.started_s) / 3600.0, 1e-9)
        return Status(
            remaining=session.remaining,
            labelled_today=base.today + delta,
            rate_per_h=len(session.history) / hours if session.history else 0.0,
            by_annotator=base.by_annotator + delta,
        )


class SessionBook:
    """Client id -> :class:`ClientSession`, for one server."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sessions: dict[int, ClientSession] = {}

    def add(self, session: ClientSession) -> None:
        """Register a newly connected client's session."""
        with self._lock:
            self._sessions[session.client_id] = session

    def get(self, client_id: int) -> ClientSession | None:
        """The client's session, if it is connected."""
        with self._lock:
            return self._sessions.get(client_id)

    def pop(self, client_id: int) -> ClientSession | None:
        """Forget a disconnected client."""
        with self._lock:
            return self._sessions.pop(client_id, None)

    def __len__(self) -> int:
        with self._lock:
            return len(self._sessions)


__all__ = [
    "DEFAULT_LEASE_S",
    "LEASE_BATCH",
    "ClientSession",
    "Labeler",
    "LeaseBook",
    "Leases",
    "MapContext",
    "SessionBook",
    "Status",
    "StoreLeases",
    "read_predictions",
]
