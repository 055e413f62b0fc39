"""One small reader over ROS 1 bags, ROS 2 bag folders (sqlite3 or mcap) and bare .mcap files.

Bags and bag folders are read with rosbags' ``AnyReader``; a bare ``.mcap`` file (no
``metadata.yaml``) with the ``mcap`` library, its embedded schemas registered in a rosbags
typestore. Every reader failure becomes a :class:`~topomap.errors.RecordingError` naming the
file.
"""

from __future__ import annotations

import hashlib
import logging
import sqlite3
import struct
import zlib
from collections.abc import Collection, Iterator, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, NamedTuple, Self

from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore
from rosbags.typesys.store import Typestore

from topomap.errors import RecordingError

logger = logging.getLogger(__name__)

READ_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    SerdeError,
    TypesysError,
    McapError,
    sqlite3.DatabaseError,
    OSError,
    EOFError,
    struct.error,
    zlib.error,
    ValueError,
    KeyError,
    IndexError,
)
"""What the readers raise on truncated, corrupt or unindexed files."""

_HASH_CHUNK = 1 << 22


class RecordingFormat(Enum):
    """Container formats of robot recordings."""

    ROS1 = "ros1"
    ROS2_SQLITE3 = "ros2-sqlite3"
    ROS2_MCAP = "ros2-mcap"


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic of a recording."""

    name: str
    msgtype: str
    """ROS 2 style type name, e.g. 'sensor_msgs/msg/Image' (also for ROS 1 bags)."""
    count: int


class RawMessage(NamedTuple):
    """A message as stored: serialised bytes and the recording's log (bag) time."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes | memoryview


_EXTRA_TYPES = {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms"}
"""Message types the rosbags stores lack that recordings commonly hold."""


def typestore_for(store: Stores) -> Typestore:
    """A rosbags typestore of ``store`` with the extra types (tf2_msgs/TFMessage) registered."""
    typestore = _get_typestore(store)
    types = {}
    for name, definition in _EXTRA_TYPES.items():
        if name not in typestore.types:
            types.update(get_types_from_msg(definition, name))
    typestore.register(types)
    return typestore


def detect_format(path: Path) -> RecordingFormat:
    """The format of ``path`` (a ``.bag`` file, a ROS 2 bag folder or a ``.mcap`` file).

    Raises:
        RecordingError: The path is missing or not a recording.
    """
    if not path.exists():
        raise RecordingError(path, "does not exist")
    if path.is_file():
        if path.suffix == ".bag":
            return RecordingFormat.ROS1
        if path.suffix == ".mcap":
            return RecordingFormat.ROS2_MCAP
        if path.suffix == ".db3" and (path.parent / "metadata.yaml").exists():
            return RecordingFormat.ROS2_SQLITE3
        raise RecordingError(
            path, "is not a recording; expected a .bag file, a .mcap file or a ROS 2 bag folder"
        )
    storage = {p.suffix for p in path.iterdir()}
    if not (path / "metadata.yaml").exists():
        raise RecordingError(path, "is a folder without metadata.yaml, so not a ROS 2 bag")
    if ".mcap" in storage:
        return RecordingFormat.ROS2_MCAP
    if ".db3" in storage:
        return RecordingFormat.ROS2_SQLITE3
    raise RecordingError(path, "ROS 2 bag folder holds neither .db3 nor .mcap files")


def _data_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(p for p in path.iterdir() if p.is_file() and p.suffix in (".db3", ".mcap"))


def content_sha256(path: Path) -> str:
    """Hex SHA-256 of a recording's data (the file, or a bag folder's storage files by name).

    ``metadata.yaml`` is left out, so a reindexed folder keeps its identity.
    """
    digest = hashlib.sha256()
    try:
        for file in _data_files(path):
            if path.is_dir():
                digest.update(file.name.encode() + b"\0")
            with file.open("rb") as stream:
                while block := stream.read(_HASH_CHUNK):
                    digest.update(block)
    except OSError as err:
        raise RecordingError(path, f"cannot be read: {err.strerror}") from err
    return digest.hexdigest()


def header_stamp_ns(data: bytes | memoryview, is_ros2: bool) -> int:
    """Header stamp (ns) of a serialised message whose first field is a std_msgs/Header.

    Reads 8 bytes instead of deserialising, so image stamps cost nothing: ROS 1 puts the
    stamp after the uint32 ``seq``; CDR after its 4-byte encapsulation header.
    """
    if is_ros2:
        order = "<" if bytes(data[1:2]) == b"\x01" else ">"
        sec, nanosec = struct.unpack_from(f"{order}iI", data, 4)
    else:
        sec, nanosec = struct.unpack_from("<II", data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


class Recording:
    """An open recording: its topics and its messages, raw or deserialised.

    Use :meth:`open` as a context manager::

        with Recording.open(Path("run.bag")) as recording:
            for message in recording.iter_raw(["/gps/fix"]):
                fix = recording.deserialize(message)
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.format = detect_format(path)
        self.is_ros2 = self.format is not RecordingFormat.ROS1
        self._stack = ExitStack()
        self._any: AnyReader | None = None
        self._mcaps: list[McapReader] = []
        self._typestore: Typestore = typestore_for(Stores.ROS2_HUMBLE)
        self._connections: dict[str, list[Connection]] = {}
        self.topics: Mapping[str, TopicInfo] = {}
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0

    @classmethod
    def open(cls, path: Path) -> Self:
        """Open ``path`` for reading.

        Raises:
            RecordingError: The file is missing, truncated, corrupt or an unindexed ROS 1 bag.
        """
        recording = cls(path)
        try:
            if recording.format is RecordingFormat.ROS2_MCAP:
                recording._open_mcap()
            else:
                recording._open_rosbags()
        except READ_ERRORS as err:
            recording.close()
            raise RecordingError(path, f"cannot be read ({_describe(err)})") from err
        except BaseException:
            recording.close()
            raise
        return recording

    def _open_rosbags(self) -> None:
        is_db3_file = self.path.is_file() and self.path.suffix == ".db3"
        source = self.path.parent if is_db3_file else self.path
        reader = AnyReader([source], default_typestore=self._typestore)
        self._stack.enter_context(reader)
        self._any = reader
        topics: dict[str, TopicInfo] = {}
        for name, info in reader.topics.items():
            msgtype = info.msgtype or "<mixed>"
            topics[name] = TopicInfo(name, msgtype, info.msgcount)
            self._connections[name] = list(info.connections)
        self.topics = dict(sorted(topics.items()))
        self.start_ns = reader.start_time if reader.message_count else 0
        self.end_ns = reader.end_time if reader.message_count else 0
        self.message_count = reader.message_count

    def _open_mcap(self) -> None:
        """Read mcap storage with the mcap library (rosbags finds no messages in some files)."""
        files = [self.path] if self.path.is_file() else _data_files(self.path)
        types: dict[str, object] = {}
        counts: dict[str, int] = {}
        msgtypes: dict[str, str] = {}
        starts, ends = [], []
        for file in files:
            stream: BinaryIO = self._stack.enter_context(file.open("rb"))
            reader = make_reader(stream)
            try:
                summary = reader.get_summary()
            except (McapError, EOFError, struct.error):  # a cut-off file has no valid footer
                summary = None
            if summary is None:
                raise McapError(
                    f"{file.name} has no summary section (truncated or not closed); "
                    "`topomap repair-mcap` copies its complete chunks into a file ingest reads"
                )
            for schema in summary.schemas.values():
                text = schema.data.decode("utf-8")
                if schema.encoding == "ros2msg" and text:
                    types.update(get_types_from_msg(text, schema.name))
                elif schema.encoding == "ros2idl" and text:
                    types.update(_idl_types(text))
            channel_counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for channel in summary.channels.values():
                channel_schema = summary.schemas.get(channel.schema_id)
                msgtypes[channel.topic] = channel_schema.name if channel_schema else "<no schema>"
                counts[channel.topic] = counts.get(channel.topic, 0) + channel_counts.get(
                    channel.id, 0
                )
            if summary.statistics and summary.statistics.message_count:
                starts.append(summary.statistics.message_start_time)
                ends.append(summary.statistics.message_end_time)
            self._mcaps.append(reader)
        if types:
            store = _get_typestore(Stores.EMPTY)
            defaults = self._typestore.fielddefs
            store.register({k: v for k, v in defaults.items() if k not in types})
            store.register(types)  # type: ignore[arg-type]  # Typesdict values from the parser
            self._typestore = store
        self.topics = {t: TopicInfo(t, msgtypes[t], counts[t]) for t in sorted(msgtypes)}
        self.start_ns = min(starts, default=0)
        self.end_ns = max(ends, default=0)
        self.message_count = sum(counts.values())

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying files."""
        self._stack.close()
        self._any = None
        self._mcaps = []

    def describe_topics(self) -> str:
        """``'/a (type), /b (type)'`` for error messages."""
        if not self.topics:
            return "none (the recording is empty)"
        return ", ".join(f"{t.name} ({t.msgtype})" for t in self.topics.values())

    def require_topic(self, topic: str, msgtypes: Collection[str], role: str) -> TopicInfo:
        """The topic named ``topic``, checked to carry one of ``msgtypes``.

        Args:
            topic: Topic name.
            msgtypes: Accepted ROS 2 style type names.
            role: What the topic is for, for the message (e.g. 'GPS', 'camera front').

        Raises:
            RecordingError: The topic is missing (listing the topics present with their types)
                or has another type.
        """
        info = self.topics.get(topic)
        if info is None:
            raise RecordingError(
                self.path,
                f"no {role} topic {topic!r}; topics present: {self.describe_topics()}",
            )
        if info.msgtype not in msgtypes:
            raise RecordingError(
                self.path,
                f"{role} topic {topic!r} has type {info.msgtype!r}; expected one of "
                f"{sorted(msgtypes)}",
            )
        return info

    def iter_raw(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """Messages of ``topics`` in log-time order, serialised.

        Raises:
            RecordingError: The file turns out to be truncated or corrupt while reading.
        """
        wanted = [t for t in topics if t in self.topics]
        if not wanted:
            return
        try:
            if self._mcaps:
                for reader in self._mcaps:
                    for schema, channel, message in reader.iter_messages(
                        topics=wanted, log_time_order=True
                    ):
                        yield RawMessage(
                            channel.topic,
                            schema.name if schema else "",
                            message.log_time,
                            message.data,
                        )
            elif self._any is not None:
                connections = [c for t in wanted for c in self._connections[t]]
                for connection, log_time_ns, data in self._any.messages(connections=connections):
                    yield RawMessage(connection.topic, connection.msgtype, log_time_ns, data)
            else:
                raise RecordingError(self.path, "is closed")
        except READ_ERRORS as err:
            raise RecordingError(self.path, f"is truncated or corrupt ({_describe(err)})") from err

    def deserialize(self, message: RawMessage) -> object:
        """The message as a rosbags message object.

        Raises:
            RecordingError: The bytes do not deserialise as the topic's type.
        """
        try:
            if self._any is not None:
                return self._any.deserialize(bytes(message.data), message.msgtype)
            return self._typestore.deserialize_cdr(bytes(message.data), message.msgtype)
        except READ_ERRORS as err:
            raise RecordingError(
                self.path,
                f"topic {message.topic!r}: message at {message.log_time_ns} ns does not "
                f"deserialise as {message.msgtype!r} ({_describe(err)})",
            ) from err

    def header_stamp_ns(self, message: RawMessage) -> int:
        """Header stamp (ns) of a message whose first field is a std_msgs/Header."""
        try:
            return header_stamp_ns(message.data, self.is_ros2)
        except struct.error as err:
            raise RecordingError(
                self.path,
                f"topic {message.topic!r}: message of {len(message.data)} bytes has no header",
            ) from err


def _idl_types(text: str) -> dict[str, object]:
    """Types of an IDL schema, which may hold several '=== IDL: name' sections."""
    separator = "=" * 80 + "\n"
    if not text.startswith(separator + "IDL: "):
        return dict(get_types_from_idl(text))
    types: dict[str, object] = {}
    for section in text.split(separator)[1:]:
        _, idl = section.split("\n", 1)
        types.update(get_types_from_idl(idl))
    return types


def _describe(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    return f"{type(err).__name__}: {text}"
