from __future__ import annotations

from pathlib import Path

from labeltool.session import ClientSession, Labeler, MapContext, StoreLeases
from topomap.model import Traversability
from topomap.queue import QueueKind
from topomap.store.store import Store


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
