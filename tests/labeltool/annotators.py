"""Annotators labelling one map at once, each in its own thread and its own store connection.

Each annotator drives the same :class:`~labeltool.session.Labeler` calls the app's callbacks
make (next edge, label, undo) and logs what it was told: the label ids acknowledged, the labels
it undid and, for every edge it was shown, when it got the edge and when it let it go. The
checks then compare the logs with the store. Used by ``test_concurrent_annotators.py`` and by
``benchmarks/bench_label.py``.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

from labeltool.session import ClientSession, Labeler, MapContext, StoreLeases
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.store.store import Store

STATES = (Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE, Traversability.UNKNOWN)


@dataclass
class AnnotatorLog:
    """What one annotator's session was told."""

    name: str
    acked: list[int] = field(default_factory=list)
    """Label ids that submit returned (committed, as the app tells the user)."""
    undone: list[int] = field(default_factory=list)
    """Label ids that undo retracted."""
    held: list[tuple[int, float, float]] = field(default_factory=list)
    """(edge, got it, let it go) in time.monotonic seconds, as the session saw it."""
    latencies_s: list[float] = field(default_factory=list)
    """Label -> next edge leased, one per label (submit plus the status line)."""
    error: BaseException | None = None


@dataclass(frozen=True, slots=True)
class Findings:
    """What the store and the logs say together; every list empty when all is well."""

    lost: list[int]
    """Acknowledged label ids missing from the store."""
    not_retracted: list[int]
    """Undone label ids that still stand."""
    unexpected: list[int]
    """Labels in the store that no annotator was acknowledged."""
    double_leases: list[tuple[int, str, str]]
    """(edge, annotator, annotator) that held the same edge at the same time."""
    relabelled: int
    """Edges with standing labels from two annotators (one was handed a labelled edge)."""
    errors: list[str]


def annotate(
    db: str,
    context: MapContext,
    client_id: int,
    labels: int,
    undo_every: int,
    start: threading.Barrier,
    log: AnnotatorLog,
) -> None:
    """Label ``labels`` edges (undoing every ``undo_every``-th label) as ``log.name``.

    Stops early when the queue runs dry. Errors are kept in ``log.error`` for the checks.
    """
    try:
        with Store.open(db, create=False) as store:
            labeler = Labeler(store, StoreLeases(store))
            session = ClientSession(client_id, log.name, context, QueueKind.ALL)
            start.wait()
            edge = labeler.next_edge(session)
            got_s = time.monotonic()
            try:
                while edge is not None and len(log.acked) < labels:
                    t0 = time.monotonic()
                    log.held.append((edge, got_s, t0))
                    result = labeler.submit(session, STATES[len(log.acked) % 3])
                    labeler.status(session)
                    got_s = time.monotonic()
                    log.latencies_s.append(got_s - t0)
                    assert result is not None
                    log.acked.append(result[0])
                    edge = result[1]
                    if len(log.acked) % undo_every == 0:
                        t0 = time.monotonic()
                        if edge is not None:
                            log.held.append((edge, got_s, t0))
                        if labeler.undo(session) is not None:
                            log.undone.append(result[0])
                        got_s = time.monotonic()
                        edge = session.current_edge
            finally:
                if edge is not None:
                    log.held.append((edge, got_s, time.monotonic()))
                labeler.release(session)
    except BaseException as err:  # noqa: BLE001  # a thread's error goes into the findings
        log.error = err


def run_annotators(
    db: str, context: MapContext, names: Sequence[str], labels: int, undo_every: int
) -> tuple[list[AnnotatorLog], float]:
    """Run one thread per name at once; returns their logs and the wall time in seconds."""
    logs = [AnnotatorLog(name) for name in names]
    start = threading.Barrier(len(names) + 1)
    threads = [
        threading.Thread(
            target=annotate,
            args=(db, context, i, labels, undo_every, start, log),
            name=f"annotator-{log.name}",
        )
        for i, log in enumerate(logs)
    ]
    for thread in threads:
        thread.start()
    start.wait()
    t0 = time.perf_counter()
    for thread in threads:
        thread.join()
    return logs, time.perf_counter() - t0


def double_leases(logs: Sequence[AnnotatorLog]) -> list[tuple[int, str, str]]:
    """(edge, a, b) wherever two annotators held one edge at overlapping times."""
    by_edge: dict[int, list[tuple[float, float, str]]] = defaultdict(list)
    for log in logs:
        for edge, got_s, gave_s in log.held:
            by_edge[edge].append((got_s, gave_s, log.name))
    found = []
    for edge, spans in by_edge.items():
        spans.sort()
        latest_end, latest_owner = spans[0][1], spans[0][2]
        for got_s, gave_s, owner in spans[1:]:
            if got_s < latest_end and owner != latest_owner:
                found.append((edge, latest_owner, owner))
            if gave_s > latest_end:
                latest_end, latest_owner = gave_s, owner
    return found


def check(store: Store, map_id: int, logs: Sequence[AnnotatorLog]) -> Findings:
    """Compare the annotators' logs with the labels in the store."""
    everything = {s.id: s for s in store.labels(map_id, include_retracted=True)}
    standing = {s.id for s in store.labels(map_id)}
    acked = {i for log in logs for i in log.acked}
    undone = {i for log in logs for i in log.undone}
    annotators_of: dict[int, set[str]] = defaultdict(set)
    for i in standing:
        annotators_of[everything[i].edge_index].add(everything[i].annotator)
    return Findings(
        lost=sorted(acked - everything.keys()),
        not_retracted=sorted(undone & standing),
        unexpected=sorted(everything.keys() - acked),
        double_leases=double_leases(logs),
        relabelled=sum(1 for names in annotators_of.values() if len(names) > 1),
        errors=[f"{log.name}: {log.error!r}" for log in logs if log.error is not None],
    )
