"""The explorer's MCAP run recording: what ingest reads back, what a SIGKILL leaves, its sink."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

from robot.backends.recording import default_recording_path
from robot.explore_cli import explore
from topomap.cli import main
from topomap.errors import ConfigError, RecordingError, StoreError
from topomap.ingest import Recording
from topomap.ingest import messages as m
from topomap.ingest.mcap_file import McapFileSink
from topomap.ingest.repair import is_complete_mcap, recover_recording
from topomap.ingest.writer import RecordingWriter
from topomap.model import NodeKind
from topomap.robot_config import RobotConfig
from topomap.store import Store

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
ROBOT_YAML = REPO / "data" / "robots" / "sim-husky.yaml"
MAP = "explore-sim-5-10x10-kinematic"


def _ingest(recording: Path, db: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, object]:
    capsys.readouterr()
    status = main(["ingest", str(recording), "--db", str(db), "--robot", str(ROBOT_YAML), "--json"])
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    summary: dict[str, object] = report["recordings"][0]
    return summary


def _stored_nodes(db: Path, map_name: str) -> tuple[int, set[int]]:
    """Visited nodes of the map and their stamps (a node's stamp is its images' stamp)."""
    with Store.open(db, create=False) as store:
        info = store.get_map(map_name)
        built = store.load_built(info.id)
        assert built is not None
        visited = np.flatnonzero(built.topo.node_kinds == NodeKind.VISITED.code)
        for node in visited:
            assert len(store.node_images(info.id, int(node))) == 3
        return len(visited), {int(s) for s in built.topo.stamps_ns[visited]}


@pytest.mark.slow
def test_explore_record_writes_an_mcap_that_topomap_ingest_reads(
    tmp_path: Path, sim_robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db, out, mcap = tmp_path / "explore.sqlite", tmp_path / "run", tmp_path / "runs" / "r.mcap"
    mcap.parent.mkdir()
    status = main(
        ["explore", "--sim", "5", "--oracle", "--size", "10x10", "--max-minutes", "0.4",
         "--db", str(db),
         "--out", str(out), "--record", str(mcap), "--json"]
    )  # fmt: skip
    assert status == 0
    assert is_complete_mcap(mcap)
    assert json.loads((out / "config.json").read_text())["record"] == str(mcap)
    nodes, stamps = _stored_nodes(db, MAP)
    assert nodes >= 5
    with Recording.open(mcap) as recording:
        topics = recording.topics
        # The oracle controller needs no images, so the explorer is handed one frame per camera
        # for each node it takes: exactly what the store holds.
        for spec in sim_robot.cameras:
            assert topics[spec.topic].count == nodes, spec.name
            assert topics[spec.topic].msgtype == "sensor_msgs/msg/CompressedImage"
        front = sim_robot.cameras[1].topic
        frame_stamps = {recording.header_stamp_ns(m) for m in recording.iter_raw([front])}
        assert frame_stamps == stamps
        duration_ticks = 0.4 * 60 * sim_robot.control_hz
        assert sim_robot.topics.cmd is not None and sim_robot.topics.gps is not None
        assert topics[sim_robot.topics.cmd].count >= duration_ticks
        assert topics[sim_robot.topics.gps].count >= duration_ticks
        assert topics["/tf_static"].count == 1
        # The odometry pose is dead-reckoned from the measured velocities: its path is about
        # as long as the distance the GPS track gives.
        assert sim_robot.topics.odom is not None
        odom = [recording.deserialize(m) for m in recording.iter_raw([sim_robot.topics.odom])]
        xy = np.array([(o.pose.pose.position.x, o.pose.pose.position.y) for o in odom])  # type: ignore[attr-defined]
    report = json.loads((out / "report.json").read_text())
    odom_m = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    assert odom_m == pytest.approx(report["distance_m"], rel=0.15)
    summary = _ingest(mcap, tmp_path / "ingested.sqlite", capsys)
    assert summary["format"] == "ros2-mcap"
    assert summary["heading_source"] == "imu"
    assert int(summary["nodes"]) >= 3  # type: ignore[call-overload]
    assert int(summary["images"]) == 3 * int(summary["nodes"])  # type: ignore[call-overload]
    assert int(summary["samples"]) >= duration_ticks  # type: ignore[call-overload]
    assert float(summary["distance_m"]) > 5.0  # type: ignore[arg-type]


def test_recording_path_defaults_next_to_the_store_named_after_the_run(tmp_path: Path) -> None:
    assert default_recording_path(tmp_path / "a.sqlite", MAP) == tmp_path / f"{MAP}.mcap"
    assert default_recording_path(f"sqlite:///{tmp_path}/b.sqlite", "x/y") == tmp_path / "x_y.mcap"
    assert default_recording_path("postgresql://h/db", "m") == Path("m.mcap")


def test_bad_record_options_name_the_value(tmp_path: Path) -> None:
    db, out = str(tmp_path / "x.sqlite"), tmp_path / "x"
    with pytest.raises(ConfigError, match=r"--record .*run\.bag: the recording must be a file"):
        explore(db=db, out=out, sim=5, record=tmp_path / "run.bag")
    with pytest.raises(ConfigError, match=r"--no-mcap contradict"):
        explore(db=db, out=out, sim=5, record=tmp_path / "run.mcap", mcap=False)


_CHILD = """
import sys
from robot.explore_cli import explore
explore(db=sys.argv[1], out=__import__("pathlib").Path(sys.argv[2]), sim=5, size="10x10",
        record=__import__("pathlib").Path(sys.argv[3]), oracle=True)
"""


def _streamed_messages(path: Path) -> tuple[int, str]:
    """Messages a streaming reader gets from ``path`` before it ends or breaks off, and why."""
    count = 0
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream).records:
                count += isinstance(record, Message)
        except (McapError, EOFError, ValueError, struct.error) as err:
            return count, type(err).__name__
    return count, "complete"


@pytest.mark.slow
def test_sigkill_mid_run_leaves_an_mcap_readable_up_to_its_last_chunk(
    tmp_path: Path, sim_robot: RobotConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    db, mcap = tmp_path / "crash.sqlite", tmp_path / "crash.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.setdefault("MUJOCO_GL", "egl")
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(db), str(tmp_path / "out"), str(mcap)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 300.0
        while not db.exists() or _visited(db) < 8:
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
            assert time.monotonic() < deadline, "the explorer stored no 8 nodes in 300 s"
            time.sleep(0.2)
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    assert not is_complete_mcap(mcap)  # no summary: the writer never finished
    streamed, ending = _streamed_messages(mcap)
    assert streamed > 0 and ending != "complete"

    with pytest.raises(RecordingError, match="repair-mcap"):  # ingest names the way out
        Recording.open(mcap)
    fixed = tmp_path / "recovered.mcap"
    assert main(["repair-mcap", str(mcap), str(fixed)]) == 0
    assert is_complete_mcap(fixed)
    assert recover_recording(mcap, tmp_path / "again.mcap") == streamed
    nodes, stamps = _stored_nodes(db, MAP)
    with Recording.open(fixed) as recording:
        front = sim_robot.cameras[1].topic
        frame_stamps = {recording.header_stamp_ns(m) for m in recording.iter_raw([front])}
        assert recording.topics["/tf_static"].count == 1
    # Every frame that survived is a stored node's, and at most the last second is lost
    # (flushes every second of simulated time: at 1 m/s and d = 1 m, two or three nodes).
    assert frame_stamps <= stamps
    assert len(frame_stamps) >= nodes - 3
    summary = _ingest(fixed, tmp_path / "ingested.sqlite", capsys)
    assert int(summary["nodes"]) >= 2  # type: ignore[call-overload]


def _visited(db: Path) -> int:
    try:
        with Store.open(db, create=False) as store:
            maps = store.list_maps()
            built = store.load_built(maps[0].id) if maps else None
    except StoreError:  # the child is still creating the schema
        return 0
    return 0 if built is None else int(built.topo.visited_mask.sum())


def test_recover_refuses_an_existing_target_and_a_file_without_channels(tmp_path: Path) -> None:
    target = tmp_path / "out.mcap"
    target.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"out\.mcap: exists already"):
        recover_recording(tmp_path / "in.mcap", target)
    with pytest.raises(RecordingError, match=r"in\.mcap: does not exist"):
        recover_recording(tmp_path / "in.mcap", tmp_path / "new.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 5)
    with pytest.raises(RecordingError, match=r"junk\.mcap: holds no readable MCAP channel"):
        recover_recording(junk, tmp_path / "fixed.mcap")
    assert not (tmp_path / "fixed.mcap").exists()


def _fix(writer: RecordingWriter, stamp_ns: int) -> None:
    writer.write_gps_fix("/gps/fix", stamp_ns, lat_deg=45.5, lon_deg=-73.6, alt_m=30.0)


def test_the_mcap_sink_flushes_whole_chunks_every_second_of_log_time(tmp_path: Path) -> None:
    path = tmp_path / "flush.mcap"
    sink = McapFileSink(path, flush_every_s=1.0)
    with RecordingWriter(sink) as writer:
        for k in range(12):  # 5 Hz from 1.0 s to 3.2 s: flushed after the ones at 2.0 s, 3.0 s
            _fix(writer, 1_000_000_000 + k * 200_000_000)
        on_disk, ending = _streamed_messages(path)
        assert (on_disk, ending) == (11, "EndOfFile")
        writer.write_twist("/cmd_vel", 3_900_000_000, 0.5, 0.0)  # 0.9 s after: not yet
        assert _streamed_messages(path) == (11, "EndOfFile")
        writer.write_twist("/cmd_vel", 4_000_000_000, 0.5, 0.0)  # 1.0 s after: flushed
        assert _streamed_messages(path) == (14, "EndOfFile")
    assert _streamed_messages(path) == (14, "complete")
    assert sink.topic_counts == {"/gps/fix": 12, "/cmd_vel": 2}
    assert sink.message_count == 14
    with path.open("rb") as stream:
        records = list(StreamReader(stream).records)
    with path.open("rb") as stream:
        chunks = [r for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)]
    schemas = {r.name: r.encoding for r in records if isinstance(r, Schema)}
    assert schemas == {m.NAVSATFIX: "ros2msg", m.TWIST: "ros2msg"}
    assert {r.message_encoding for r in records if isinstance(r, Channel)} == {"cdr"}
    assert len(chunks) == 3 and {c.compression for c in chunks} == {"zstd"}
    topics = {r.id: r.topic for r in records if isinstance(r, Channel)}
    sequences = [(topics[r.channel_id], r.sequence) for r in records if isinstance(r, Message)]
    assert sequences == [("/gps/fix", k) for k in range(12)] + [("/cmd_vel", 0), ("/cmd_vel", 1)]


def test_an_exception_inside_the_mcap_sink_still_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "failed.mcap"
    with (
        pytest.raises(RuntimeError, match="the run failed"),
        RecordingWriter(McapFileSink(path)) as writer,
    ):
        _fix(writer, 1_000_000_000)
        raise RuntimeError("the run failed")
    assert is_complete_mcap(path)
    with Recording.open(path) as recording:
        assert recording.topics["/gps/fix"].count == 1
    with pytest.raises(RecordingError, match=r"failed\.mcap: is not open for writing"):
        _fix(writer, 2_000_000_000)


def test_the_mcap_sink_refuses_an_existing_target_and_names_bad_options(tmp_path: Path) -> None:
    taken = tmp_path / "taken.mcap"
    taken.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"taken\.mcap: exists already"):
        McapFileSink(taken)
    assert taken.read_bytes() == b""
    with pytest.raises(RecordingError, match=r"not-mcap\.bag: a bare MCAP recording must be"):
        McapFileSink(tmp_path / "not-mcap.bag")
    with pytest.raises(ConfigError, match=r"flush_every_s=0 must be a positive number"):
        McapFileSink(tmp_path / "ok.mcap", flush_every_s=0)
    with pytest.raises(ConfigError, match=r"flush_every_s=nan must be"):
        McapFileSink(tmp_path / "ok.mcap", flush_every_s=float("nan"))
    with pytest.raises(ConfigError, match=r"chunk_size_bytes=-1 must be > 0"):
        McapFileSink(tmp_path / "ok.mcap", chunk_size_bytes=-1)
    late = McapFileSink(tmp_path / "late.mcap")
    (tmp_path / "late.mcap").write_bytes(b"x")  # appears between construction and open
    with pytest.raises(RecordingError, match=r"late\.mcap: cannot be created"):
        RecordingWriter(late).open()
    assert (tmp_path / "late.mcap").read_bytes() == b"x"
    assert not (tmp_path / "ok.mcap").exists()
