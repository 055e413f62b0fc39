"""A bare ``.mcap`` file sink for :class:`~topomap.ingest.writer.RecordingWriter`, durable by chunk.

:class:`McapFileSink` writes ROS 2 CDR messages with ``ros2msg`` schemas into zstd-compressed
chunks of one ``.mcap`` file (no bag folder). The chunk in progress is written out and the file
flushed whenever ``flush_every_s`` of log time have passed since the last flush, so a killed
process leaves a file whose complete chunks a streaming reader reads (``topomap repair-mcap``
makes it whole). Aborting finishes the file as it is: a run's recording is kept up to its
failure. The explorer's run recording (:mod:`robot.backends.recording`) writes through it::

    with RecordingWriter(McapFileSink(path, flush_every_s=1.0)) as writer:
        writer.write_twist("/cmd_vel", stamp_ns, 0.5, 0.0)
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.typesys.store import Typestore

from topomap.errors import ConfigError, RecordingError
from topomap.ingest.writer import MessageEncoding, refuse_existing

logger = logging.getLogger(__name__)

PROFILE = "ros2"
"""MCAP profile of the files written: ROS 2 messages, CDR encoded, ``ros2msg`` schemas."""


class McapFileSink:
    """A new bare ``.mcap`` file of ROS 2 messages, made durable chunk by chunk."""

    def __init__(
        self, path: Path, *, flush_every_s: float = 1.0, chunk_size_bytes: int = 1 << 20
    ) -> None:
        """Check the options; the file is created by :meth:`open`.

        Args:
            path: The ``.mcap`` file to create.
            flush_every_s: Log time between flushes to disk (what a kill may lose).
            chunk_size_bytes: A chunk larger than this is written out at once.

        Raises:
            RecordingError: ``path`` exists already or does not end in ``.mcap``.
            ConfigError: ``flush_every_s`` or ``chunk_size_bytes`` is not positive.
        """
        refuse_existing(path)
        if path.suffix != ".mcap":
            raise RecordingError(path, "a bare MCAP recording must be a file ending in '.mcap'")
        if not (math.isfinite(flush_every_s) and flush_every_s > 0):
            raise ConfigError(f"flush_every_s={flush_every_s!r} must be a positive number")
        if chunk_size_bytes <= 0:
            raise ConfigError(f"chunk_size_bytes={chunk_size_bytes!r} must be > 0")
        self.path = path
        self.flush_every_ns = round(flush_every_s * 1e9)
        self.chunk_size_bytes = chunk_size_bytes
        self.message_count = 0
        """Messages written."""
        self.topic_counts: dict[str, int] = {}
        """Topic -> messages written."""
        self._stream: BinaryIO | None = None
        self._mcap: McapWriter | None = None
        self._schemas: dict[str, int] = {}
        self._topics: dict[int, str] = {}
        self._flushed_ns: int | None = None

    @property
    def encoding(self) -> MessageEncoding:
        """Always CDR (ROS 2)."""
        return MessageEncoding.CDR

    def open(self) -> None:
        """Create the file and write the MCAP header.

        Raises:
            RecordingError: The file cannot be created (it appeared meanwhile, no permission).
        """
        try:
            self._stream = self.path.open("xb")
        except OSError as err:
            raise RecordingError(self.path, f"cannot be created: {err.strerror}") from err
        self._mcap = McapWriter(
            self._stream, chunk_size=self.chunk_size_bytes, compression=CompressionType.ZSTD
        )
        self._mcap.start(profile=PROFILE, library="topomap")

    def add_topic(self, topic: str, msgtype: str, typestore: Typestore) -> int:
        """Register ``topic``'s channel (and ``msgtype``'s ``ros2msg`` schema, once)."""
        mcap = self._open_writer()
        schema = self._schemas.get(msgtype)
        if schema is None:
            text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            schema = mcap.register_schema(msgtype, "ros2msg", text.encode())
            self._schemas[msgtype] = schema
        channel = mcap.register_channel(topic, "cdr", schema)
        self._topics[channel] = topic
        self.topic_counts[topic] = 0
        return channel

    def write(self, channel: int, log_time_ns: int, data: bytes | memoryview) -> None:
        """Add one message; flush if ``flush_every_s`` of log time passed since the last flush."""
        mcap = self._open_writer()
        topic = self._topics[channel]
        count = self.topic_counts[topic]
        mcap.add_message(
            channel,
            log_time=log_time_ns,
            data=bytes(data),
            publish_time=log_time_ns,
            sequence=count,
        )
        self.topic_counts[topic] = count + 1
        self.message_count += 1
        if self._flushed_ns is None:
            self._flushed_ns = log_time_ns
        elif log_time_ns - self._flushed_ns >= self.flush_every_ns:
            self.flush()
            self._flushed_ns = log_time_ns

    def flush(self) -> None:
        """Write out the chunk in progress and flush the file to the operating system."""
        if self._mcap is not None:
            self._mcap.flush()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated

    def close(self) -> None:
        """Write the index and summary; the file is complete. Safe to call twice."""
        if self._mcap is None or self._stream is None:
            return
        mcap, stream = self._mcap, self._stream
        self._mcap = self._stream = None
        try:
            mcap.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
        finally:
            stream.close()
        logger.info("recorded %d messages into %s", self.message_count, self.path)

    def abort(self) -> None:
        """Finish the file as it is (a run's recording is never thrown away)."""
        self.close()

    def _open_writer(self) -> McapWriter:
        if self._mcap is None:
            raise RecordingError(self.path, "is not open for writing")
        return self._mcap
