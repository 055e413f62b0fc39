"""Named values of the BC dataset: its error, the export's inputs and summary, its version."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from topomap.errors import TopomapError
from topomap.store.records import SampleRecord

FORMAT_VERSION = 1
"""Version of the folder layout; loading another raises :class:`BCDatasetError`."""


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
    """What :func:`~models.datasets.bc.export.export_bc_dataset` wrote."""

    out_dir: Path
    frames: int
    episodes: int
    flagged_episodes: int
    skipped_ticks: int
    """Ticks left out because a camera had no matched frame."""


class RecordingSource(NamedTuple):
    """One recording of an exported map, with its 5 Hz ticks as the store indexed them."""

    map_name: str
    recording_id: int
    path: str
    """The recording's file or folder, as stored at ingest."""
    topics: Mapping[str, str]
    """Camera name -> image topic."""
    samples: Sequence[SampleRecord]


class KeptTicks(NamedTuple):
    """The ticks of one recording that every exported camera matched, and their episodes."""

    source: RecordingSource
    samples: Sequence[SampleRecord]
    episode_of: npt.NDArray[np.int64]
    """(len(samples),) episode number within the recording, from 0."""
