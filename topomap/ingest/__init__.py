"""Ingest of ROS 1 / ROS 2 robot recordings into topological maps, and writing of recordings."""

from __future__ import annotations

from topomap.errors import ImageDecodeError
from topomap.ingest.images import StoredImage
from topomap.ingest.messages import StaticTransform
from topomap.ingest.pipeline import IngestOptions, IngestResult, ingest_many, ingest_recording
from topomap.ingest.recording import Recording, RecordingFormat, TopicInfo, content_sha256
from topomap.ingest.writer import RecordingWriter

__all__ = [
    "ImageDecodeError",
    "IngestOptions",
    "IngestResult",
    "Recording",
    "RecordingFormat",
    "RecordingWriter",
    "StaticTransform",
    "StoredImage",
    "TopicInfo",
    "content_sha256",
    "ingest_many",
    "ingest_recording",
]
