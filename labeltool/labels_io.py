"""Export and import a map's labels as CSV or Parquet (format chosen by the file suffix)."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

from topomap.errors import TopomapError
from topomap.model import TopoMap, Traversability
from topomap.store.records import LabelRecord, StoredLabel

logger = logging.getLogger(__name__)

COLUMNS = ("edge_index", "a", "b", "state", "annotator", "comment", "created_ns")
"""Columns of an export, in order; an import needs the first five and ``comment`` is optional."""
SUFFIXES = (".csv", ".parquet")


class LabelFileError(TopomapError):
    """A label file cannot be read or does not fit the map; the message names file, row, field."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path


def _check_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise LabelFileError(path, f"unknown format {suffix!r}; use one of {list(SUFFIXES)}")
    return suffix


def label_rows(topo: TopoMap, labels: list[StoredLabel]) -> list[dict[str, object]]:
    """One export row per label, with the edge's end nodes so imports can be checked."""
    return [
        {
            "edge_index": s.edge_index,
            "a": int(topo.edges[s.edge_index, 0]),
            "b": int(topo.edges[s.edge_index, 1]),
            "state": s.state.value,
            "annotator": s.annotator,
            "comment": s.comment,
            "created_ns": s.created_ns,
        }
        for s in labels
    ]


def save_labels(path: Path, topo: TopoMap, labels: list[StoredLabel]) -> int:
    """Write labels to ``path`` (.csv or .parquet); returns the number of rows."""
    suffix = _check_suffix(path)
    rows = label_rows(topo, labels)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".csv":
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    else:
        import pyarrow as pa  # type: ignore[import-untyped]  # pyarrow ships no stubs
        import pyarrow.parquet as pq  # type: ignore[import-untyped]

        columns = {name: [r[name] for r in rows] for name in COLUMNS}
        schema = pa.schema(
            [
                ("edge_index", pa.int64()),
                ("a", pa.int64()),
                ("b", pa.int64()),
                ("state", pa.string()),
                ("annotator", pa.string()),
                ("comment", pa.string()),
                ("created_ns", pa.int64()),
            ]
        )
        pq.write_table(pa.table(columns, schema=schema), path)
    logger.info("wrote %d labels to %s", len(rows), path)
    return len(rows)


def _read_rows(path: Path, suffix: str) -> list[dict[str, object]]:
    if suffix == ".csv":
        with path.open(newline="") as f:
            return [dict(r) for r in csv.DictReader(f)]
    import pyarrow.lib  # type: ignore[import-untyped]  # pyarrow ships no stubs
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except pyarrow.lib.ArrowInvalid as err:
        raise LabelFileError(path, f"not a Parquet file: {err}") from err
    return [dict(r) for r in table.to_pylist()]


def _int_field(path: Path, line: int, row: dict[str, object], name: str) -> int:
    value = row.get(name)
    try:
        return int(str(value))
    except ValueError:
        raise LabelFileError(path, f"row {line}: {name}={value!r} is not an integer") from None


def load_labels(path: Path, topo: TopoMap) -> list[LabelRecord]:
    """Read labels for ``topo`` from a file written by :func:`save_labels` (or by hand).

    Each row's ``a`` and ``b`` must be the ends of edge ``edge_index`` in this map, so labels
    never land on the wrong edge of a rebuilt map.

    Raises:
        LabelFileError: the file is missing, of another format, lacks a column, or a row names
            an edge, end node or state that does not fit; the message gives the row and value.
    """
    suffix = _check_suffix(path)
    if not path.is_file():
        raise LabelFileError(path, "no such file")
    rows = _read_rows(path, suffix)
    required = COLUMNS[:5]
    if rows:
        missing = [c for c in required if c not in rows[0]]
        if missing:
            raise LabelFileError(
                path, f"missing columns {missing}; columns present: {sorted(rows[0])}"
            )
    out = []
    for line, row in enumerate(rows, start=2 if suffix == ".csv" else 1):
        edge = _int_field(path, line, row, "edge_index")
        if not 0 <= edge < topo.num_edges:
            raise LabelFileError(
                path, f"row {line}: edge_index={edge} not in the map (0..{topo.num_edges - 1})"
            )
        a, b = _int_field(path, line, row, "a"), _int_field(path, line, row, "b")
        want = (int(topo.edges[edge, 0]), int(topo.edges[edge, 1]))
        if (a, b) != want:
            raise LabelFileError(
                path,
                f"row {line}: edge {edge} joins nodes {want} in the map, the file says {(a, b)}",
            )
        try:
            state = Traversability.parse(str(row["state"]))
        except ValueError as err:
            raise LabelFileError(path, f"row {line}: state: {err}") from None
        annotator = str(row["annotator"] or "").strip()
        if not annotator:
            raise LabelFileError(path, f"row {line}: annotator is empty")
        comment = row.get("comment")
        out.append(LabelRecord(edge, state, annotator, "" if comment is None else str(comment)))
    return out


__all__ = ["COLUMNS", "LabelFileError", "label_rows", "load_labels", "save_labels"]
