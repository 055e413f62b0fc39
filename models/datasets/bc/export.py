"""Export of a BC dataset: the store's 5 Hz ticks and the recordings' frames, to one folder."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa  # type: ignore[import-untyped]  # pyarrow ships no stubs
import pyarrow.parquet as pq  # type: ignore[import-untyped]  # pyarrow ships no stubs

from models.datasets.bc.decode import read_frames
from models.datasets.bc.files import FrameArrays
from models.datasets.bc.records import (
    FORMAT_VERSION,
    BCDatasetError,
    EpisodeMark,
    ExportSummary,
    KeptTicks,
    RecordingSource,
)
from models.datasets.bc.stats import compute_stats
from models.datasets.bc.transforms import split_episodes
from models.datasets.folder import write_folder_atomically
from models.policy.config import BCConfig
from topomap.store import Store

logger = logging.getLogger(__name__)

FRAME_COLUMNS = (
    "index", "episode_index", "frame_index", "stamp_ns", "x_m", "y_m", "z_m",
    "qx", "qy", "qz", "qw", "cmd_v_mps", "cmd_omega_radps", "meas_v_mps", "meas_omega_radps",
)  # fmt: skip
"""Columns of frames.parquet before the per-camera ``CAMERA_stamp_ns`` ones."""


def export_bc_dataset(
    store: Store,
    map_names: Sequence[str],
    out_dir: Path,
    *,
    cameras: Sequence[str] = ("left", "front", "right"),
    image_size_px: int = 224,
    marks: Sequence[EpisodeMark] = (),
    camera_topics: Mapping[str, str] | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> ExportSummary:
    """Write the 5 Hz episodes of ``map_names`` as a self-contained BC dataset folder.

    The folder is written into a temporary sibling and renamed into place at the end, so a
    failed export leaves no folder behind (see
    :func:`~models.datasets.folder.write_folder_atomically`).

    Args:
        store: the open store.
        map_names: maps whose recordings are exported (all their recordings, in ingest order).
        out_dir: the folder to create (must not exist or be empty).
        cameras: cameras to export, in order.
        image_size_px: side of the square images written.
        marks: interventions and collisions; an episode holding one is flagged.
        camera_topics: camera name -> topic, overriding the robot config's.
        on_progress: called with the number of ticks done per recording.

    Raises:
        BCDatasetError: ``out_dir`` holds files, or no map has samples.
        StoreError: an unknown map name.
        RecordingError: a recording cannot be re-read or lacks the indexed frames.
    """
    if out_dir.exists() and any(out_dir.iterdir()):
        raise BCDatasetError(f"{out_dir}: exists and is not empty; choose a new folder")
    fps, sources = _plan(store, map_names, cameras, camera_topics)
    period_ns = round(1e9 / fps)
    # Keep ticks with every camera matched; gaps (dropped ticks included) split episodes.
    kept: list[KeptTicks] = []
    skipped = 0
    for source in sources:
        good = [s for s in source.samples if all(c in s.image_stamps_ns for c in cameras)]
        skipped += len(source.samples) - len(good)
        stamps = np.array([s.stamp_ns for s in good], dtype=np.int64)
        kept.append(KeptTicks(source, good, split_episodes(stamps, period_ns)))
    total = sum(len(k.samples) for k in kept)
    if skipped:
        logger.warning(
            "skipped %d of %d ticks: a camera of %s had no frame within tolerance",
            skipped, skipped + total, list(cameras),
        )  # fmt: skip
    with write_folder_atomically(out_dir, BCDatasetError) as partial:
        frame_rows, episode_rows = _write_images_and_rows(
            partial, kept, cameras, image_size_px, marks, on_progress
        )
        pq.write_table(_frame_table(frame_rows, cameras), partial / "frames.parquet")
        pq.write_table(pa.Table.from_pylist(episode_rows), partial / "episodes.parquet")
        frames = FrameArrays.from_rows(frame_rows, episode_rows)
        stats = compute_stats(frames, 1.0 / fps, BCConfig().goal_horizon_steps)
        (partial / "stats.json").write_text(json.dumps(stats, indent=2))
        info_json = _info(fps, cameras, image_size_px, map_names, total, len(episode_rows))
        (partial / "info.json").write_text(json.dumps(info_json, indent=2))
    flagged = sum(bool(e["has_intervention"] or e["has_collision"]) for e in episode_rows)
    logger.info(
        "exported %d frames in %d episodes (%d flagged) from %d recordings to %s",
        total, len(episode_rows), flagged, len(sources), out_dir,
    )  # fmt: skip
    return ExportSummary(out_dir, total, len(episode_rows), flagged, skipped)


def _plan(
    store: Store,
    map_names: Sequence[str],
    cameras: Sequence[str],
    camera_topics: Mapping[str, str] | None,
) -> tuple[float, list[RecordingSource]]:
    """The control rate the maps share and every recording to export, in ingest order.

    Raises:
        BCDatasetError: the maps run at different rates, or none has samples.
    """
    sources: list[RecordingSource] = []
    fps: float | None = None
    for name in map_names:
        info = store.get_map(name)
        robot = info.robot
        if fps is None:
            fps = robot.control_hz
        elif not math.isclose(fps, robot.control_hz):
            raise BCDatasetError(
                f"map {name!r} runs at {robot.control_hz} Hz but earlier maps at {fps} Hz"
            )
        topics = {}
        for camera in cameras:
            topics[camera] = (camera_topics or {}).get(camera) or robot.camera(camera).topic
        for recording in store.recordings(info.id):
            sources.append(
                RecordingSource(
                    map_name=name,
                    recording_id=recording.id,
                    path=recording.path,
                    topics=topics,
                    samples=store.samples(recording.id),
                )
            )
    if fps is None or not any(source.samples for source in sources):
        raise BCDatasetError(f"maps {list(map_names)} have no 5 Hz samples to export")
    return fps, sources


def _write_images_and_rows(
    folder: Path,
    kept: Sequence[KeptTicks],
    cameras: Sequence[str],
    image_size_px: int,
    marks: Sequence[EpisodeMark],
    on_progress: Callable[[int], None] | None,
) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
    """Decode every kept tick's frames into ``folder/images``; the frame and episode rows."""
    total = sum(len(k.samples) for k in kept)
    (folder / "images").mkdir()
    sinks = {
        c: np.lib.format.open_memmap(
            folder / "images" / f"{c}.npy",
            mode="w+",
            dtype=np.uint8,
            shape=(total, image_size_px, image_size_px, 3),
        )
        for c in cameras
    }
    frame_rows: list[dict[str, object]] = []
    episode_rows: list[dict[str, object]] = []
    marks_by_path: dict[str, list[EpisodeMark]] = {}
    for mark in marks:
        marks_by_path.setdefault(mark.recording_path, []).append(mark)
    row = 0
    for source, good, episode_of in kept:
        path = source.path
        wanted: dict[str, dict[int, list[int]]] = {c: {} for c in cameras}
        for i, sample in enumerate(good):
            for c in cameras:
                wanted[c].setdefault(sample.image_stamps_ns[c], []).append(row + i)
        if good:
            read_frames(Path(path), source.topics, wanted, image_size_px, sinks)
        for local in np.unique(episode_of).tolist():
            members = np.nonzero(episode_of == local)[0]
            episode = len(episode_rows)
            start_ns, end_ns = good[members[0]].stamp_ns, good[members[-1]].stamp_ns
            inside = [x for x in marks_by_path.get(path, []) if start_ns <= x.stamp_ns <= end_ns]
            episode_rows.append({
                "episode_index": episode, "map": source.map_name,
                "recording_id": source.recording_id,
                "recording_path": path, "from_index": row + int(members[0]),
                "to_index": row + int(members[-1]) + 1, "length": len(members),
                "has_intervention": any(x.kind == "intervention" for x in inside),
                "has_collision": any(x.kind == "collision" for x in inside),
            })  # fmt: skip
            for j, i in enumerate(members.tolist()):
                s = good[i]
                frame_rows.append({
                    "index": row + i, "episode_index": episode, "frame_index": j,
                    "stamp_ns": s.stamp_ns,
                    "x_m": float(s.position[0]), "y_m": float(s.position[1]),
                    "z_m": float(s.position[2]),
                    "qx": float(s.orientation[0]), "qy": float(s.orientation[1]),
                    "qz": float(s.orientation[2]), "qw": float(s.orientation[3]),
                    "cmd_v_mps": s.cmd_v_mps, "cmd_omega_radps": s.cmd_omega_radps,
                    "meas_v_mps": s.meas_v_mps, "meas_omega_radps": s.meas_omega_radps,
                    **{f"{c}_stamp_ns": s.image_stamps_ns[c] for c in cameras},
                })  # fmt: skip
        row += len(good)
        if on_progress is not None:
            on_progress(len(good))
    for sink in sinks.values():
        sink.flush()
    return frame_rows, episode_rows


def _frame_table(rows: list[dict[str, object]], cameras: Sequence[str]) -> pa.Table:
    if not rows:
        names = [*FRAME_COLUMNS, *[f"{c}_stamp_ns" for c in cameras]]
        return pa.table({name: [] for name in names})
    return pa.table({key: [r[key] for r in rows] for key in rows[0]})


def _info(
    fps: float,
    cameras: Sequence[str],
    image_size_px: int,
    map_names: Sequence[str],
    total_frames: int,
    total_episodes: int,
) -> dict[str, object]:
    """The folder's info.json: format version, rate, cameras, counts and features."""
    return {
        "format_version": FORMAT_VERSION,
        "fps": fps,
        "cameras": list(cameras),
        "image_size_px": image_size_px,
        "maps": list(map_names),
        "total_frames": total_frames,
        "total_episodes": total_episodes,
        "features": {
            **{
                f"images/{c}": {
                    "dtype": "uint8",
                    "shape": [image_size_px, image_size_px, 3],
                    "unit": "RGB",
                }
                for c in cameras
            },
            "position": {"dtype": "float64", "shape": [3], "unit": "m, ENU map frame"},
            "orientation": {"dtype": "float64", "shape": [4], "unit": "quaternion xyzw"},
            "action": {"dtype": "float64", "shape": [2], "unit": "cmd v m/s, omega rad/s"},
            "velocity": {"dtype": "float64", "shape": [2], "unit": "measured v m/s, omega rad/s"},
        },
    }
