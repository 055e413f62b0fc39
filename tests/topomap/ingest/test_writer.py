"""topomap.ingest.writer: RecordingWriter's options and refusals."""

from __future__ import annotations

from pathlib import Path

import pytest
from every_message import T0, write_everything

from topomap.errors import RecordingError
from topomap.ingest.mcap_file import McapFileSink
from topomap.ingest.recording import Recording, RecordingFormat
from topomap.ingest.writer import RecordingWriter


def test_writer_over_a_sink_takes_no_format_of_its_own(tmp_path: Path) -> None:
    sink = McapFileSink(tmp_path / "run.mcap")
    with pytest.raises(TypeError, match=r"the sink brings its own format"):
        RecordingWriter(sink, RecordingFormat.ROS1)  # type: ignore[call-overload]
    with pytest.raises(TypeError, match=r"a path needs its format"):
        RecordingWriter(tmp_path / "run.bag")  # type: ignore[call-overload]
    assert not (tmp_path / "run.mcap").exists() and not (tmp_path / "run.bag").exists()


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_compressed_ros1_chunks_read_back(tmp_path: Path, compression: str) -> None:
    path = write_everything(
        tmp_path / "run.bag", RecordingFormat.ROS1, ros1_compression=compression
    )
    with Recording.open(path) as recording:
        assert sum(1 for _ in recording.iter_raw(["/imu/data"])) == 20


def test_writer_refuses_to_overwrite_or_mix_types(tmp_path: Path) -> None:
    path = write_everything(tmp_path / "run.bag", RecordingFormat.ROS1)
    with pytest.raises(RecordingError, match=r"run.bag: exists already"):
        RecordingWriter(path, RecordingFormat.ROS1)
    with (
        pytest.raises(
            RecordingError, match=r"topic '/x' already carries 'geometry_msgs/msg/Twist'"
        ),
        RecordingWriter(tmp_path / "b.bag", RecordingFormat.ROS1) as w,
    ):
        w.write_twist("/x", T0, 1.0, 0.0)
        w.write_imu("/x", T0, (0.0, 0.0, 0.0, 1.0))
    assert not (tmp_path / "b.bag").exists()  # the failed write was removed
