"""Whether the chosen annotators labelled the chosen maps, and what an empty choice left out.

Labels count by annotator: by default every human's, never the simulator's ``oracle`` unless
asked for by name. A training or evaluation run on maps labelled only by others would export
no samples; :func:`require_labels` stops it first and says what was excluded.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Sequence

from topomap.errors import ConfigError
from topomap.store import Store


def _plural(count: int, word: str) -> str:
    return f"{count:,} {word}" + ("" if count == 1 else "s")


def require_labels(store: Store, maps: Sequence[str], annotators: Sequence[str] | None) -> None:
    """Pass when a map of ``maps`` has labels by ``annotators``; else say what was excluded.

    Args:
        store: The open store.
        maps: Map names.
        annotators: Whose labels count (None: every human).

    Raises:
        StoreError: a map is not in the store.
        ConfigError: none of the maps has a label by ``annotators``; the message counts the
            labels by others (latest per annotator and edge) and names the ``--annotators``
            that would include them.
    """
    infos = [store.get_map(name) for name in maps]
    if any(store.labelled_edges(info.id, annotators) for info in infos):
        return
    whose = "humans" if annotators is None else ",".join(annotators)
    listed = ", ".join(maps) if maps else "(none)"
    labels: Counter[str] = Counter()
    maps_of: defaultdict[str, set[str]] = defaultdict(set)
    for info in infos:
        for _, annotator in {(lab.edge_index, lab.annotator) for lab in store.labels(info.id)}:
            labels[annotator] += 1
            maps_of[annotator].add(info.name)
    if not labels:
        raise ConfigError(
            f"{store.target}: no labels on maps {listed}; label edges with `topomap label` "
            f"(or `topomap sim label` on a simulated site)"
        )
    excluded = "; ".join(
        f"{_plural(labels[a], f'{a} label')} on {_plural(len(maps_of[a]), 'map')}"
        for a in sorted(labels)
    )
    raise ConfigError(
        f"{store.target}: no labels by {whose} on maps {listed}: {excluded} "
        f"{'was' if sum(labels.values()) == 1 else 'were'} excluded; pass --annotators "
        f"{','.join(sorted(labels))} to use them"
    )


__all__ = ["require_labels"]
