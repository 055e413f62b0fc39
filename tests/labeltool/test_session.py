from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from labeltool.session import ClientSession, Labeler, LeaseBook, MapContext, StoreLeases
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.store.store import Store

U = Traversability.UNTRAVERSABLE


def test_two_servers_on_one_store_never_offer_the_same_edge(site_db: tuple[Path, int]) -> None:
    db, map_id = site_db
    with Store.open(db) as first_store, Store.open(db) as second_store:
        built = first_store.load_built(map_id)
        assert built is not None
        context = MapContext(first_store.get_map("forest-a"), built.topo)
        servers = [Labeler(s, StoreLeases(s)) for s in (first_store, second_store)]
        sessions = [ClientSession(1, name, context, QueueKind.ALL) for name in ("ann", "bob")]
        offered = [
            server.next_edge(session) for server, session in zip(servers, sessions, strict=True)
        ]
        assert None not in offered and offered[0] != offered[1]
        for _ in range(5):
            for server, session in zip(servers, sessions, strict=True):
                server.submit(session, Traversability.TRAVERSABLE)
            assert sessions[0].current_edge != sessions[1].current_edge
        labels = first_store.labels(map_id)
        by_ann = {s.edge_index for s in labels if s.annotator == "ann"}
        by_bob = {s.edge_index for s in labels if s.annotator == "bob"}
        assert len(by_ann) == len(by_bob) == 5 and not by_ann & by_bob


def test_released_lease_goes_to_the_next_annotator(site_db: tuple[Path, int]) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        built = store.load_built(map_id)
        assert built is not None
        context = MapContext(store.get_map("forest-a"), built.topo)
        labeler = Labeler(store, StoreLeases(store))
        ann = ClientSession(1, "ann", context, QueueKind.ALL)
        bob = ClientSession(2, "bob", context, QueueKind.ALL)
        first = labeler.next_edge(ann)
        assert labeler.next_edge(bob) != first
        labeler.release(ann)
        assert labeler.open_edge(bob, first) is True


class HookedLeases(StoreLeases):
    """Store leases that let something happen just before this labeler's next lease call
    (where a real server's thread could be interrupted by another server's)."""

    def __init__(self, store: Store) -> None:
        super().__init__(store)
        self.before_next: Callable[[], object] | None = None

    def _run_hook(self) -> None:
        hook, self.before_next = self.before_next, None
        if hook is not None:
            hook()

    def acquire(
        self,
        map_id: int,
        candidates: Sequence[int],
        holder: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        self._run_hook()
        return super().acquire(map_id, candidates, holder, duration_s, skip_labelled=skip_labelled)

    def release(self, map_id: int, edge: int, holder: str) -> None:
        self._run_hook()
        super().release(map_id, edge, holder)


def _context(store: Store, map_id: int) -> MapContext:
    built = store.load_built(map_id)
    assert built is not None
    return MapContext(store.get_map("forest-a"), built.topo)


def test_an_edge_labelled_after_the_queue_was_ranked_is_not_handed_out(
    site_db: tuple[Path, int],
) -> None:
    db, map_id = site_db
    with Store.open(db) as ann_store, Store.open(db) as bob_store:
        context = _context(ann_store, map_id)
        ann_labeler = Labeler(ann_store, StoreLeases(ann_store))
        bob_leases = HookedLeases(bob_store)
        bob_labeler = Labeler(bob_store, bob_leases)
        ann = ClientSession(1, "ann", context, QueueKind.ALL)
        bob = ClientSession(2, "bob", context, QueueKind.ALL)
        first = ann_labeler.next_edge(ann)
        # Bob's queue is ranked with `first` open; ann labels it and moves on before bob leases.
        bob_leases.before_next = lambda: ann_labeler.submit(ann, Traversability.TRAVERSABLE)
        offered = bob_labeler.next_edge(bob)
        assert ann_store.labelled_edges(map_id) == {first}
        assert offered is not None and offered not in (first, ann.current_edge)


def test_undo_keeps_the_reopened_edge_from_an_annotator_choosing_at_that_moment(
    site_db: tuple[Path, int],
) -> None:
    db, map_id = site_db
    with Store.open(db) as ann_store, Store.open(db) as bob_store:
        context = _context(ann_store, map_id)
        ann_leases = HookedLeases(ann_store)
        ann_labeler = Labeler(ann_store, ann_leases)
        bob_labeler = Labeler(bob_store, StoreLeases(bob_store))
        ann = ClientSession(1, "ann", context, QueueKind.ALL)
        bob = ClientSession(2, "bob", context, QueueKind.ALL)
        first = ann_labeler.next_edge(ann)
        assert first is not None
        ann_labeler.submit(ann, Traversability.TRAVERSABLE)
        ann_leases.before_next = lambda: bob_labeler.next_edge(bob)  # inside ann's undo
        assert ann_labeler.undo(ann) == first
        assert ann.current_edge == first and bob.current_edge not in (None, first)
        assert bob_store.acquire_lease(map_id, [first], "probe", 60.0) is None  # ann holds it
        assert ann_store.labels(map_id) == []


def test_undo_of_an_edge_someone_else_took_retracts_and_stays_put(
    site_db: tuple[Path, int],
) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        context = _context(store, map_id)
        labeler = Labeler(store, StoreLeases(store))
        ann = ClientSession(1, "ann", context, QueueKind.ALL)
        bob = ClientSession(2, "bob", context, QueueKind.ALL)
        first = labeler.next_edge(ann)
        result = labeler.submit(ann, Traversability.TRAVERSABLE)
        assert first is not None and result is not None and result[1] is not None
        assert labeler.open_edge(bob, first)  # bob clicked it on the map
        assert labeler.undo(ann) == first
        assert store.labels(map_id) == []
        assert ann.current_edge == result[1] and bob.current_edge == first


def test_lease_goes_to_one_holder_until_expiry() -> None:
    now = [0.0]
    book = LeaseBook(clock=lambda: now[0])
    assert book.acquire(1, [4, 5], "a", 10.0) == 4
    assert book.acquire(1, [4, 5], "b", 10.0) == 5
    assert book.acquire(1, [4, 5], "c", 10.0) is None
    now[0] = 11.0
    assert book.acquire(1, [4, 5], "c", 10.0) == 4


def test_labeler_submit_commits_and_undo_reopens(site_db: tuple[Path, int]) -> None:
    db, map_id = site_db
    with Store.open(db) as store:
        built = store.load_built(map_id)
        assert built is not None
        session = ClientSession(1, "ann", MapContext(store.get_map("forest-a"), built.topo))
        labeler = Labeler(store, LeaseBook(labelled=store.labelled_among))
        first = labeler.next_edge(session)
        result = labeler.submit(session, U, "rock")
        assert result is not None and result[1] != first
        assert [(s.edge_index, s.state, s.comment) for s in store.labels(map_id)] == [
            (first, U, "rock")
        ]
        assert labeler.undo(session) == first
        assert store.labels(map_id) == []
        assert labeler.status(session).by_annotator == 0
