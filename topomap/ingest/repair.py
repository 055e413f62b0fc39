"""Repair of a cut-off ``.mcap`` (a killed recorder): copy its complete chunks into a whole file.

A writer that flushes chunk by chunk (the explorer's run recording) leaves, when killed, a file
without index or summary. :func:`recover_recording` reads it record by record up to the last
complete chunk and writes what it finds into a new file that ``topomap ingest`` reads.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import tyro
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from topomap.errors import RecordingError
from topomap.ingest.mcap_file import PROFILE

logger = logging.getLogger(__name__)


def recover_recording(source: Path, target: Path) -> int:
    """Copy the readable part of a truncated ``.mcap`` (a killed run) into a complete file.

    Reads ``source`` record by record up to its last complete chunk and writes the schemas,
    channels and messages found into ``target`` with an index and summary, which
    ``topomap ingest`` reads. A complete source is copied whole.

    Returns:
        The number of messages recovered.

    Raises:
        RecordingError: ``target`` exists, or ``source`` is not an MCAP file.
    """
    if target.exists():
        raise RecordingError(target, "exists already; recover into a new file")
    if not source.is_file():
        raise RecordingError(source, "does not exist or is not a file")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    count = 0
    problem = ""
    with source.open("rb") as stream, target.open("xb") as out:
        writer = McapWriter(out, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILE, library="topomap recover")
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
                elif isinstance(record, Channel) and record.id not in channels:
                    channels[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                        dict(record.metadata),
                    )  # fmt: skip
                elif isinstance(record, Message) and record.channel_id in channels:
                    writer.add_message(
                        channels[record.channel_id], record.log_time, record.data,
                        record.publish_time, record.sequence,
                    )  # fmt: skip
                    count += 1
        except (McapError, EOFError, ValueError, struct.error) as err:
            # The expected end of a killed run: the chunk being written is cut off.
            problem = f" ({type(err).__name__}: {err})"
        finally:
            writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
    if not channels:
        target.unlink()
        raise RecordingError(source, f"holds no readable MCAP channel{problem}")
    logger.info("recovered %d messages from %s into %s%s", count, source, target, problem)
    return count


def is_complete_mcap(path: Path) -> bool:
    """Whether ``path`` is an MCAP file with its summary (closed properly, not cut off)."""
    try:
        with path.open("rb") as stream:
            return make_reader(stream).get_summary() is not None
    except (McapError, EOFError, ValueError, OSError):
        return False


def repair_mcap(source: tyro.conf.Positional[Path], target: tyro.conf.Positional[Path]) -> None:
    """Repair a cut-off .mcap (e.g. a killed run's recording) into a new file ingest reads.

    Examples:
        topomap repair-mcap runs/explore.mcap runs/explore.fixed.mcap

    Args:
        source: The truncated file (left as it is).
        target: The new file to write (must not exist).
    """
    if is_complete_mcap(source):
        logger.info("%s is complete already; copying it whole", source)
    count = recover_recording(source, target)
    logger.info("wrote %d messages to %s", count, target)
