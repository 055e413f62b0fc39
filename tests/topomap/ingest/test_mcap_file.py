"""topomap.ingest.mcap_file: the streaming MCAP sink reads back as a ROS 2 bag folder does."""

from __future__ import annotations

from pathlib import Path

from every_message import write_everything, write_mcap_file

from topomap.ingest.recording import Recording, RecordingFormat, TopicInfo, detect_format


def test_mcap_file_sink_reads_back_as_the_ros2_bag_folder_does(tmp_path: Path) -> None:
    folder = write_everything(tmp_path / "folder", RecordingFormat.ROS2_MCAP)
    sink = write_mcap_file(tmp_path / "run.mcap", flush_every_s=0.25, chunk_size_bytes=512)
    assert detect_format(sink.path) is RecordingFormat.ROS2_MCAP
    read: list[tuple[dict[str, TopicInfo], list[tuple[str, str, int, bytes]], tuple[int, ...]]] = []
    for path in (folder, sink.path):
        with Recording.open(path) as recording:
            topics = dict(recording.topics)
            raw = [
                (r.topic, r.msgtype, r.log_time_ns, bytes(r.data))
                for r in recording.iter_raw(list(topics))
            ]
            span = (recording.start_ns, recording.end_ns, recording.message_count)
        read.append((topics, raw, span))
    (bag_topics, bag_raw, bag_span), (file_topics, file_raw, file_span) = read
    assert file_topics == bag_topics
    assert file_span == bag_span
    assert len(file_raw) == 142
    assert file_raw == bag_raw  # the same bytes, in the same order
    assert sink.topic_counts == {t.name: t.count for t in bag_topics.values()}
    assert sink.message_count == 142
