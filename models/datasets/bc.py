"""The behaviour-cloning dataset: 5 Hz episodes exported from the store, hindsight windows.

Export (:func:`export_bc_dataset`) reads the store's 5 Hz frame index of every recording of the
chosen maps, reads the recordings again for the indexed camera frames, and writes a
self-contained folder in the spirit of LeRobot's local layout::

    DIR/
      info.json              format version, fps, features (shape, dtype, unit), cameras, counts
      stats.json             mean / std of delta poses, actions and hindsight goals
      frames.parquet         one row per 5 Hz tick: episode, pose, cmd and measured velocities
      episodes.parquet       one row per episode: source map and recording, span, flags
      images/CAMERA.npy      (N, S, S, 3) uint8 RGB, resized to the model input, row = frame

Loading (:class:`BCWindows`) makes, for each time t of an episode, the history o_{t-h+1:t}, the
past actions a_{t-h+1:t-1}, a goal by hindsight relabelling (τ(t+k) in the robot frame at t,
k drawn in 1..l) and the targets a_{t:t+ℓ}. Windows never leave their episode: history before
the start and targets after the end are padding, flagged in ``obs_is_pad`` /
``action_is_pad``.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, cast

import cv2
import numpy as np
import numpy.typing as npt
import pyarrow as pa  # type: ignore[import-untyped]  # pyarrow ships no stubs
import pyarrow.parquet as pq  # type: ignore[import-untyped]
import torch

from models.policy.config import ACTION_DIM, DELTA_POSE_DIM, GOAL_DIM, BCConfig
from topomap.errors import RecordingError, TopomapError
from topomap.geometry.frames import invert_transform, transform_from_pose
from topomap.ingest import messages as m
from topomap.ingest.images import (
    ImageDecodeError,
    decode_compressed_image,
    decode_raw_image,
    parse_compressed_format,
)
from topomap.ingest.recording import Recording
from topomap.store import Store
from topomap.store.records import SampleRecord

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
FORMAT_VERSION = 1
"""Version of the folder layout; loading another raises :class:`BCDatasetError`."""
MAX_GAP_PERIODS = 1.5
"""Consecutive ticks further apart than this many periods start a new episode."""
DETOUR_RATIO = 1.1
"""A hindsight goal is a detour when the path driven to it is over this times the straight line."""
DETOUR_MIN_M = 1.5
"""... and it is at least this far (nearer goals are too short to tell a detour)."""


class BCDatasetError(TopomapError):
    """A BC dataset folder is missing, of another version, or inconsistent."""


@dataclass(frozen=True, slots=True)
class EpisodeMark:
    """An intervention or collision at ``stamp_ns`` of a recording (by its path in the store)."""

    recording_path: str
    stamp_ns: int
    kind: str
    """'intervention' or 'collision'."""


@dataclass(frozen=True, slots=True)
class ExportSummary:
    """What :func:`export_bc_dataset` wrote."""

    out_dir: Path
    frames: int
    episodes: int
    flagged_episodes: int
    skipped_ticks: int
    """Ticks left out because a camera had no matched frame."""


# -- pure transforms ------------------------------------------------------------------------


def delta_pose_from_velocity(v_mps: FloatArray, omega_radps: FloatArray, dt_s: float) -> FloatArray:
    """The planar motion over ``dt_s`` at constant (v, omega), as 3 x 4 transforms.

    Args:
        v_mps: (N,) forward speeds.
        omega_radps: (N,) yaw rates.
        dt_s: one control period.

    Returns:
        (N, 3, 4) rows of ``T_robot0_robot1``: the pose after the period in the frame before it.
    """
    v = np.asarray(v_mps, dtype=np.float64)
    w = np.asarray(omega_radps, dtype=np.float64)
    yaw = w * dt_s
    small = np.abs(w) < 1e-9
    safe_w = np.where(small, 1.0, w)
    x = np.where(small, v * dt_s, v / safe_w * np.sin(yaw))
    y = np.where(small, 0.5 * v * w * dt_s**2, v / safe_w * (1.0 - np.cos(yaw)))
    out = np.zeros((len(v), 3, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, 2, 2] = 1.0
    out[:, 0, 3], out[:, 1, 3] = x, y
    return out


def hindsight_goal(
    position_t: FloatArray, orientation_t: FloatArray, position_goal: FloatArray
) -> FloatArray:
    """τ(t+k) in the robot frame at t: ``T_robot_world @ p_world``.

    Args:
        position_t: (3,) base_link position at t, world (ENU) metres.
        orientation_t: (4,) quaternion x, y, z, w of ``T_world_robot`` at t.
        position_goal: (3,) or (N, 3) future positions, world metres.

    Returns:
        The same shape as ``position_goal``, in base_link at t (x forward, y left).
    """
    T_robot_world = invert_transform(transform_from_pose(position_t, orientation_t))
    p = np.atleast_2d(position_goal)
    out = p @ T_robot_world[:3, :3].T + T_robot_world[:3, 3]
    return out if np.ndim(position_goal) == 2 else out[0]


def split_episodes(stamps_ns: npt.NDArray[np.int64], period_ns: int) -> npt.NDArray[np.int64]:
    """Episode number of each tick: a new episode starts at every gap over 1.5 periods.

    Args:
        stamps_ns: (N,) increasing tick stamps of one recording.
        period_ns: one control period.

    Returns:
        (N,) episode numbers counting from 0.
    """
    if len(stamps_ns) == 0:
        return np.zeros(0, dtype=np.int64)
    gaps = np.diff(stamps_ns) > MAX_GAP_PERIODS * period_ns
    return np.concatenate([[0], np.cumsum(gaps)]).astype(np.int64)


# -- export ---------------------------------------------------------------------------------


class _Image(Protocol):
    encoding: str
    width: int
    height: int
    step: int
    is_bigendian: int
    data: npt.NDArray[np.uint8]


class _Compressed(Protocol):
    format: str
    data: npt.NDArray[np.uint8]


def _decode(msgtype: str, message: object) -> npt.NDArray[np.uint8]:
    if msgtype == m.IMAGE:
        image = cast(_Image, message)
        pixels = decode_raw_image(
            image.encoding, image.width, image.height, image.step, image.data.tobytes(),
            is_bigendian=image.is_bigendian,
        )  # fmt: skip
    else:
        compressed = cast(_Compressed, message)
        pixels = decode_compressed_image(
            parse_compressed_format(compressed.format), compressed.data.tobytes()
        )
    rgb: npt.NDArray[np.uint8] = (
        pixels.astype(np.uint8) if pixels.dtype == np.uint8 else (pixels // 257).astype(np.uint8)
    )
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    return rgb


def resize_image(pixels: npt.NDArray[np.uint8], size_px: int) -> npt.NDArray[np.uint8]:
    """(H, W, 3) RGB -> (size, size, 3) with area averaging (aspect ratio not kept)."""
    if pixels.shape[:2] == (size_px, size_px):
        return pixels
    return cast(
        npt.NDArray[np.uint8],
        cv2.resize(pixels, (size_px, size_px), interpolation=cv2.INTER_AREA),
    )


def _read_frames(
    path: Path, topics: Mapping[str, str], wanted: Mapping[str, Mapping[int, list[int]]],
    size_px: int, sinks: Mapping[str, npt.NDArray[np.uint8]],
) -> None:  # fmt: skip
    """Decode the camera frames whose header stamps are in ``wanted`` into ``sinks`` rows.

    Args:
        path: the recording.
        topics: camera name -> image topic.
        wanted: camera name -> header stamp -> output rows.
        size_px: output side.
        sinks: camera name -> (N, S, S, 3) output array.
    """
    by_topic = {topic: name for name, topic in topics.items()}
    found = {name: 0 for name in topics}
    with Recording.open(path) as recording:
        for name, topic in topics.items():
            recording.require_topic(topic, (m.IMAGE, m.COMPRESSED_IMAGE), f"camera {name}")
        for raw in recording.iter_raw(list(by_topic)):
            name = by_topic[raw.topic]
            stamp = recording.header_stamp_ns(raw) or raw.log_time_ns
            rows = wanted[name].get(stamp)
            if not rows:
                continue
            message = recording.deserialize(raw)
            try:
                pixels = resize_image(_decode(raw.msgtype, message), size_px)
            except ImageDecodeError as err:
                raise RecordingError(path, f"topic {raw.topic!r}: {err}") from err
            for row in rows:
                sinks[name][row] = pixels
            found[name] += len(rows)
    for name, per_stamp in wanted.items():
        expected = sum(len(r) for r in per_stamp.values())
        if found[name] != expected:
            raise RecordingError(
                path,
                f"camera {name!r} (topic {topics[name]!r}): found {found[name]} of the "
                f"{expected} indexed frames; was the recording changed since ingest?",
            )


def _frame_table(rows: list[dict[str, object]], cameras: Sequence[str]) -> pa.Table:
    columns: dict[str, list[object]] = (
        {key: [r[key] for r in rows] for key in rows[0]} if rows else {}
    )
    if not rows:
        names = ["index", "episode_index", "frame_index", "stamp_ns", "x_m", "y_m", "z_m",
                 "qx", "qy", "qz", "qw", "cmd_v_mps", "cmd_omega_radps", "meas_v_mps",
                 "meas_omega_radps", *[f"{c}_stamp_ns" for c in cameras]]  # fmt: skip
        columns = {name: [] for name in names}
    return pa.table(columns)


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
    plan: list[tuple[str, int, str, dict[str, str], list[SampleRecord]]] = []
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
            plan.append((name, recording.id, recording.path, topics, store.samples(recording.id)))
    if fps is None or not any(p[4] for p in plan):
        raise BCDatasetError(f"maps {list(map_names)} have no 5 Hz samples to export")
    period_ns = round(1e9 / fps)
    # Keep ticks with every camera matched; gaps (dropped ticks included) split episodes.
    kept: list[tuple[int, list[SampleRecord], npt.NDArray[np.int64]]] = []
    skipped = 0
    total = 0
    for k, (_, _, _, _, samples) in enumerate(plan):
        good = [s for s in samples if all(c in s.image_stamps_ns for c in cameras)]
        skipped += len(samples) - len(good)
        stamps = np.array([s.stamp_ns for s in good], dtype=np.int64)
        kept.append((k, good, split_episodes(stamps, period_ns)))
        total += len(good)
    if skipped:
        logger.warning(
            "skipped %d of %d ticks: a camera of %s had no frame within tolerance",
            skipped, skipped + total, list(cameras),
        )  # fmt: skip
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "images").mkdir()
    sinks = {
        c: np.lib.format.open_memmap(
            out_dir / "images" / f"{c}.npy",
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
    for k, good, episode_of in kept:
        map_name, recording_id, path, topics, _ = plan[k]
        wanted: dict[str, dict[int, list[int]]] = {c: {} for c in cameras}
        for i, sample in enumerate(good):
            for c in cameras:
                wanted[c].setdefault(sample.image_stamps_ns[c], []).append(row + i)
        if good:
            _read_frames(Path(path), topics, wanted, image_size_px, sinks)
        for local in np.unique(episode_of).tolist():
            members = np.nonzero(episode_of == local)[0]
            episode = len(episode_rows)
            start_ns, end_ns = good[members[0]].stamp_ns, good[members[-1]].stamp_ns
            inside = [x for x in marks_by_path.get(path, []) if start_ns <= x.stamp_ns <= end_ns]
            episode_rows.append({
                "episode_index": episode, "map": map_name, "recording_id": recording_id,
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
    pq.write_table(_frame_table(frame_rows, cameras), out_dir / "frames.parquet")
    pq.write_table(pa.Table.from_pylist(episode_rows), out_dir / "episodes.parquet")
    frames = _Frames.from_rows(frame_rows, episode_rows)
    stats = compute_stats(frames, 1.0 / fps, BCConfig().goal_horizon_steps)
    (out_dir / "stats.json").write_text(json.dumps(stats, indent=2))
    info_json = {
        "format_version": FORMAT_VERSION,
        "fps": fps,
        "cameras": list(cameras),
        "image_size_px": image_size_px,
        "maps": list(map_names),
        "total_frames": total,
        "total_episodes": len(episode_rows),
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
    (out_dir / "info.json").write_text(json.dumps(info_json, indent=2))
    flagged = sum(bool(e["has_intervention"] or e["has_collision"]) for e in episode_rows)
    logger.info(
        "exported %d frames in %d episodes (%d flagged) from %d recordings to %s",
        total, len(episode_rows), flagged, len(plan), out_dir,
    )  # fmt: skip
    return ExportSummary(out_dir, total, len(episode_rows), flagged, skipped)


# -- loading --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Frames:
    """The frame table as arrays (N rows) and the episode spans."""

    positions: FloatArray  # (N, 3)
    orientations: FloatArray  # (N, 4)
    actions: FloatArray  # (N, 2) commanded v, omega
    velocities: FloatArray  # (N, 2) measured v, omega
    episode_of: npt.NDArray[np.int64]  # (N,)
    spans: npt.NDArray[np.int64]  # (E, 2) from, to (exclusive)
    is_flagged: npt.NDArray[np.bool_]  # (E,)

    @classmethod
    def from_rows(
        cls, frames: Sequence[Mapping[str, object]], episodes: Sequence[Mapping[str, object]]
    ) -> _Frames:
        def col(*keys: str) -> FloatArray:
            return np.array([[float(cast(float, r[k])) for k in keys] for r in frames]).reshape(
                len(frames), len(keys)
            )

        return cls(
            positions=col("x_m", "y_m", "z_m"),
            orientations=col("qx", "qy", "qz", "qw"),
            actions=col("cmd_v_mps", "cmd_omega_radps"),
            velocities=col("meas_v_mps", "meas_omega_radps"),
            episode_of=np.array([int(cast(int, r["episode_index"])) for r in frames], np.int64),
            spans=np.array(
                [
                    [int(cast(int, e["from_index"])), int(cast(int, e["to_index"]))]
                    for e in episodes
                ],
                dtype=np.int64,
            ).reshape(-1, 2),
            is_flagged=np.array(
                [bool(e["has_intervention"] or e["has_collision"]) for e in episodes], dtype=bool
            ),
        )


def compute_stats(frames: _Frames, dt_s: float, goal_horizon_steps: int) -> dict[str, object]:
    """Mean and std of the policy inputs: delta poses, actions and every hindsight goal."""
    deltas = delta_pose_from_velocity(frames.velocities[:, 0], frames.velocities[:, 1], dt_s)
    goals = []
    for start, stop in frames.spans.tolist():
        for t in range(start, stop - 1):
            ahead = frames.positions[t + 1 : min(stop, t + 1 + goal_horizon_steps)]
            goals.append(hindsight_goal(frames.positions[t], frames.orientations[t], ahead))
    goal_array = np.concatenate(goals) if goals else np.zeros((1, GOAL_DIM))

    def stat(values: FloatArray) -> dict[str, list[float]]:
        flat = values.reshape(len(values), -1) if len(values) else np.zeros((1, values.shape[-1]))
        return {"mean": flat.mean(0).tolist(), "std": np.maximum(flat.std(0), 1e-2).tolist()}

    return {
        "delta_pose": stat(deltas.reshape(-1, DELTA_POSE_DIM)),
        "action": stat(frames.actions),
        "goal": stat(goal_array),
    }


@dataclass(frozen=True, slots=True)
class BCDatasetFiles:
    """An exported folder, opened (images memory-mapped)."""

    root: Path
    info: dict[str, object]
    stats: dict[str, dict[str, list[float]]]
    frames: _Frames
    images: dict[str, npt.NDArray[np.uint8]]
    """Camera name -> (N, S, S, 3)."""

    @property
    def fps(self) -> float:
        """Control rate of the recording ticks."""
        return float(cast(float, self.info["fps"]))

    @property
    def num_episodes(self) -> int:
        """Episodes in the folder, flagged ones included."""
        return len(self.frames.spans)


def load_bc_dataset(root: Path) -> BCDatasetFiles:
    """Open an exported folder from a local path.

    Raises:
        BCDatasetError: files are missing, the format version differs, or the tables disagree.
    """
    info_path = root / "info.json"
    if not info_path.is_file():
        raise BCDatasetError(f"{root}: no info.json; not a BC dataset folder")
    info = json.loads(info_path.read_text())
    if info.get("format_version") != FORMAT_VERSION:
        raise BCDatasetError(
            f"{info_path}: format_version={info.get('format_version')!r}, expected {FORMAT_VERSION}"
        )
    for name in ("stats.json", "frames.parquet", "episodes.parquet"):
        if not (root / name).is_file():
            raise BCDatasetError(f"{root}: missing {name}")
    frame_rows = pq.read_table(root / "frames.parquet").to_pylist()
    episode_rows = pq.read_table(root / "episodes.parquet").to_pylist()
    frames = _Frames.from_rows(frame_rows, episode_rows)
    images = {}
    for camera in info["cameras"]:
        path = root / "images" / f"{camera}.npy"
        if not path.is_file():
            raise BCDatasetError(f"{root}: missing images/{camera}.npy")
        images[camera] = np.load(path, mmap_mode="r")
        if len(images[camera]) != len(frame_rows):
            raise BCDatasetError(
                f"{path}: {len(images[camera])} images but frames.parquet has "
                f"{len(frame_rows)} rows"
            )
    stats = json.loads((root / "stats.json").read_text())
    return BCDatasetFiles(root, info, stats, frames, images)


class BCWindows(torch.utils.data.Dataset[dict[str, torch.Tensor]]):
    """Hindsight training windows over some episodes of an exported folder.

    Item ``i`` is the window ending at the i-th usable time t (every tick with at least one
    tick after it in its episode). Its goal offset k is drawn from a generator seeded by
    (seed, epoch, i), so an epoch is reproducible and workers need no shared state; call
    :meth:`set_epoch` for fresh goals.

    With ``tokens`` (camera -> (N, P, C) patch tokens of a frozen backbone, one row per frame),
    items carry ``tokens`` (h, M, P, C) float32 instead of ``images``. With
    ``past_action_dropout`` p, a share p of the items (drawn with the goal offset) hide their past
    actions: zeroed and marked as padding, an augmentation against copying the last command.

    With ``min_goal_m`` > 0, k is drawn among the offsets whose future position lies at least
    that far (horizontally) from the robot at t, the way a deployed controller never sees a
    goal inside its arrival radius. Without it, a robot waiting or turning on the spot gives
    goals on top of itself labelled with whatever it did then, which teaches stopping near a
    goal; windows with no such offset in 1..l keep the uniform draw. With ``detour_weight`` w
    > 0, an offset whose driven path from t to t + k is over ``detour_ratio`` (default
    :data:`DETOUR_RATIO`) times the straight line to its goal, at least :data:`DETOUR_MIN_M`
    away, is drawn 1 + w times as often as the others: goals behind an obstacle, which the robot
    must drive around rather than toward. With ``goal_noise_m``
    > 0, Gaussian noise of that standard deviation moves the goal horizontally (x, y).

    Items (h = history_len, ℓ = action_horizon, S = image side, M = cameras):
        images (h, M, 3, S, S) uint8; obs_is_pad (h,) bool; delta_poses (h, 12) float32;
        past_actions (h - 1, 2); past_action_is_pad (h - 1,); goal_robot (3,) metres;
        goal_k () int64; actions (ℓ, 2); action_is_pad (ℓ,).
    """

    def __init__(
        self,
        files: BCDatasetFiles,
        config: BCConfig,
        episodes: Sequence[int] | None = None,
        *,
        include_flagged: bool = False,
        seed: int = 0,
        tokens: Mapping[str, npt.NDArray[np.float16]] | None = None,
        past_action_dropout: float = 0.0,
        min_goal_m: float = 0.0,
        goal_noise_m: float = 0.0,
        detour_weight: float = 0.0,
        detour_ratio: float = DETOUR_RATIO,
    ) -> None:
        missing = [c for c in config.cameras if c not in files.images]
        if missing:
            raise BCDatasetError(
                f"{files.root}: no images of camera(s) {missing}; has {sorted(files.images)}"
            )
        self.files = files
        self.config = config
        self.tokens = tokens
        self.past_action_dropout = past_action_dropout
        self.min_goal_m = min_goal_m
        self.goal_noise_m = goal_noise_m
        self.detour_weight = detour_weight
        self.detour_ratio = detour_ratio
        self.seed = seed
        self.epoch = 0
        chosen = range(files.num_episodes) if episodes is None else episodes
        self.episodes = [
            e for e in chosen if include_flagged or not bool(files.frames.is_flagged[e])
        ]
        times = [
            np.arange(files.frames.spans[e, 0], files.frames.spans[e, 1] - 1) for e in self.episodes
        ]
        self._times = np.concatenate(times) if times else np.zeros(0, np.int64)
        frames = files.frames
        steps_m = np.linalg.norm(np.diff(frames.positions[:, :2], axis=0), axis=1)
        self._travel_m = np.concatenate([[0.0], np.cumsum(steps_m)])  # (N,) path length so far
        self._deltas = delta_pose_from_velocity(
            frames.velocities[:, 0], frames.velocities[:, 1], 1.0 / files.fps
        ).reshape(-1, DELTA_POSE_DIM)

    def set_epoch(self, epoch: int) -> None:
        """Draw other hindsight goals from now on."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self._times)

    def goal_offsets(self, index: int) -> npt.NDArray[np.int64]:
        """The offsets k in 1..l (within the episode) whose goal is at least ``min_goal_m`` away.

        Returns:
            (K,) increasing offsets; empty when the robot stays that close for the whole horizon.
        """
        return self._goal_candidates(index)[0]

    def detour_offsets(self, index: int) -> npt.NDArray[np.int64]:
        """Those of :meth:`goal_offsets` whose driven path is a detour (see the class)."""
        offsets, is_detour = self._goal_candidates(index)
        return offsets[is_detour]

    def _goal_candidates(self, index: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
        frames = self.files.frames
        t = int(self._times[index])
        stop = int(frames.spans[frames.episode_of[t], 1])
        end = min(stop, t + 1 + self.config.goal_horizon_steps)
        ahead = frames.positions[t + 1 : end, :2]
        straight_m = np.linalg.norm(ahead - frames.positions[t, :2], axis=1)  # (K,)
        driven_m = self._travel_m[t + 1 : end] - self._travel_m[t]  # (K,)
        keep = straight_m >= self.min_goal_m
        is_detour = (driven_m > self.detour_ratio * straight_m) & (straight_m >= DETOUR_MIN_M)
        return (np.nonzero(keep)[0] + 1).astype(np.int64), is_detour[keep]

    def window(
        self,
        index: int,
        k: int,
        *,
        hide_past_actions: bool = False,
        goal_offset_m: FloatArray | None = None,
    ) -> dict[str, torch.Tensor]:
        """The item of time ``index`` with goal offset ``k`` (clipped to the episode's end).

        With ``hide_past_actions`` every past action is zeroed and marked as padding;
        ``goal_offset_m`` (3,) is added to the goal (robot frame at t).
        """
        cfg = self.config
        frames = self.files.frames
        t = int(self._times[index])
        start, stop = frames.spans[frames.episode_of[t]].tolist()
        h, horizon = cfg.history_len, cfg.action_horizon
        history = np.arange(t - h + 1, t + 1)
        obs_is_pad = history < start
        history = np.maximum(history, start)
        past = np.arange(t - h + 1, t)
        past_is_pad = (past < start) | hide_past_actions
        past = np.maximum(past, start)
        future = np.arange(t, t + horizon)
        action_is_pad = future >= stop
        future = np.minimum(future, stop - 1)
        k = max(1, min(k, stop - 1 - t))
        goal = hindsight_goal(frames.positions[t], frames.orientations[t], frames.positions[t + k])
        if goal_offset_m is not None:
            goal = goal + goal_offset_m
        if self.tokens is not None:
            visual = {
                "tokens": torch.from_numpy(
                    np.stack(
                        [
                            np.stack([self.tokens[c][i] for c in cfg.cameras])
                            for i in history.tolist()
                        ]
                    ).astype(np.float32)
                )  # (h, M, P, C)
            }
        else:
            images = np.stack(
                [np.stack([self.files.images[c][i] for c in cfg.cameras]) for i in history.tolist()]
            )  # (h, M, S, S, 3)
            visual = {
                "images": torch.from_numpy(np.ascontiguousarray(images.transpose(0, 1, 4, 2, 3)))
            }
        deltas = self._deltas[history].copy()
        deltas[obs_is_pad] = 0.0
        past_actions = frames.actions[past].copy()
        past_actions[past_is_pad] = 0.0
        return {
            **visual,
            "obs_is_pad": torch.from_numpy(obs_is_pad),
            "delta_poses": torch.from_numpy(deltas.astype(np.float32)),
            "past_actions": torch.from_numpy(past_actions.astype(np.float32)).reshape(
                h - 1, ACTION_DIM
            ),
            "past_action_is_pad": torch.from_numpy(past_is_pad),
            "goal_robot": torch.from_numpy(goal.astype(np.float32)),
            "goal_k": torch.tensor(k, dtype=torch.int64),
            "actions": torch.from_numpy(frames.actions[future].astype(np.float32)),
            "action_is_pad": torch.from_numpy(action_is_pad),
        }

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, index])
        k = int(rng.integers(1, self.config.goal_horizon_steps + 1))
        if self.min_goal_m > 0 or self.detour_weight > 0:
            offsets, is_detour = self._goal_candidates(index)
            if len(offsets):
                weights = 1.0 + self.detour_weight * is_detour
                k = int(rng.choice(offsets, p=weights / weights.sum()))
        hide = self.past_action_dropout > 0 and bool(rng.random() < self.past_action_dropout)
        noise = None
        if self.goal_noise_m > 0:
            noise = np.zeros(GOAL_DIM)
            noise[:2] = rng.normal(0.0, self.goal_noise_m, 2)
        return self.window(index, k, hide_past_actions=hide, goal_offset_m=noise)


def split_episodes_for_validation(
    files: BCDatasetFiles, val_fraction: float, seed: int
) -> tuple[list[int], list[int]]:
    """Whole episodes for training and validation (at least one each when there are two)."""
    episodes = np.arange(files.num_episodes)
    rng = np.random.default_rng(seed)
    rng.shuffle(episodes)
    n_val = round(val_fraction * len(episodes))
    if val_fraction > 0 and len(episodes) >= 2:
        n_val = max(1, n_val)
    return sorted(episodes[n_val:].tolist()), sorted(episodes[:n_val].tolist())
