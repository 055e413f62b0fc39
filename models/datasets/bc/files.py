"""An exported BC dataset folder read back: frame arrays, episode spans, memory-mapped images."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
import pyarrow.parquet as pq  # type: ignore[import-untyped]  # pyarrow ships no stubs

from models.datasets.bc.records import FORMAT_VERSION, BCDatasetError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FrameArrays:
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
    ) -> FrameArrays:
        """The arrays of frames.parquet and episodes.parquet rows (as read or as written)."""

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


@dataclass(frozen=True, slots=True)
class BCDatasetFiles:
    """An exported folder, opened (images memory-mapped)."""

    root: Path
    info: dict[str, object]
    stats: dict[str, dict[str, list[float]]]
    frames: FrameArrays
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
    frames = FrameArrays.from_rows(frame_rows, episode_rows)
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
