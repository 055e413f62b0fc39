"""A stored map's labeling queue: :func:`topomap.queue.rank_edges` over the store's labels.

The labeling app and the simulated annotator (``topomap sim label --queue``) both rank a map's
edges here, so they offer the same edges in the same order.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from topomap.model import TopoMap
from topomap.queue import QueueKind, probability_array, rank_edges, vote_counts
from topomap.store.store import ORACLE_ANNOTATOR, Store


def queue_edges(
    store: Store, map_id: int, topo: TopoMap, queue: QueueKind, model: str | None = None
) -> npt.NDArray[np.int64]:
    """(K,) edge indices of a map's queue, most useful first, as the labeling app offers them.

    Human labels (every annotator but the oracle) take edges out of the queues and make the
    votes of DISAGREEMENT and FRONTIER_PATHS; ``model``'s edge predictions drive UNCERTAIN,
    FRONTIER_PATHS and DISAGREEMENT.

    Args:
        store: The store.
        map_id: The map.
        topo: The map as built (``store.load_built(map_id).topo``).
        queue: Which queue.
        model: The model in the store whose predictions rank the edges; None for none.

    Raises:
        StoreError: no model of that name; the message lists the models present.
    """
    n = topo.num_edges
    labelled = np.zeros(n, bool)
    votes = None
    if queue in (QueueKind.DISAGREEMENT, QueueKind.FRONTIER_PATHS):
        triples = [
            (s.edge_index, s.annotator, s.state)
            for s in store.labels(map_id)
            if s.annotator != ORACLE_ANNOTATOR
        ]
        votes = vote_counts(triples, n)
    if queue is not QueueKind.DISAGREEMENT:
        labelled[list(store.labelled_edges(map_id))] = True
    probabilities = probability_array(store.edge_predictions(map_id, model), n) if model else None
    return rank_edges(topo, queue, labelled=labelled, probabilities=probabilities, votes=votes)


__all__ = ["queue_edges"]
