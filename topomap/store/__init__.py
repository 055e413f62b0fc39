"""The SQLAlchemy store of sites, maps, recordings, labels and predictions."""

from __future__ import annotations

from topomap.store.live_map import LiveMap
from topomap.store.records import (
    ImageLabelRecord,
    ImageRecord,
    LabelRecord,
    MapInfo,
    ModelInfo,
    NewMap,
    RecordingInfo,
    RecordingWrite,
    SampleRecord,
    StoredImageLabel,
    StoredLabel,
)
from topomap.store.store import ORACLE_ANNOTATOR, MapStats, Store
from topomap.store.target import StoreTarget, parse_db, redact_url

__all__ = [
    "ORACLE_ANNOTATOR",
    "ImageLabelRecord",
    "ImageRecord",
    "LabelRecord",
    "LiveMap",
    "MapInfo",
    "MapStats",
    "ModelInfo",
    "NewMap",
    "RecordingInfo",
    "RecordingWrite",
    "SampleRecord",
    "Store",
    "StoreTarget",
    "StoredImageLabel",
    "StoredLabel",
    "parse_db",
    "redact_url",
]
