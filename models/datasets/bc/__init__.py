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

Modules: ``records`` (named values, the error), ``transforms`` (pure pose and episode maths),
``decode`` (camera frames of a recording), ``export``, ``stats``, ``files`` (loading) and
``windows`` (the torch Dataset).
"""

from __future__ import annotations

from models.datasets.bc.decode import resize_image
from models.datasets.bc.export import export_bc_dataset
from models.datasets.bc.files import BCDatasetFiles, FrameArrays, load_bc_dataset
from models.datasets.bc.records import (
    FORMAT_VERSION,
    BCDatasetError,
    EpisodeMark,
    ExportSummary,
    KeptTicks,
    RecordingSource,
)
from models.datasets.bc.stats import compute_stats
from models.datasets.bc.transforms import (
    MAX_GAP_PERIODS,
    delta_pose_from_velocity,
    hindsight_goal,
    split_episodes,
)
from models.datasets.bc.windows import (
    DETOUR_MIN_M,
    DETOUR_RATIO,
    BCWindows,
    split_episodes_for_validation,
)

__all__ = [
    "DETOUR_MIN_M",
    "DETOUR_RATIO",
    "FORMAT_VERSION",
    "MAX_GAP_PERIODS",
    "BCDatasetError",
    "BCDatasetFiles",
    "BCWindows",
    "EpisodeMark",
    "ExportSummary",
    "FrameArrays",
    "KeptTicks",
    "RecordingSource",
    "compute_stats",
    "delta_pose_from_velocity",
    "export_bc_dataset",
    "hindsight_goal",
    "load_bc_dataset",
    "resize_image",
    "split_episodes",
    "split_episodes_for_validation",
]
