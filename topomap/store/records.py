"""Values that go into and come out of the store (ORM rows never leave ``topomap.store``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from topomap.geometry.camera import CameraModel
from topomap.geometry.geodesy import GeoOrigin
from topomap.model import Traversability
from topomap.robot_config import RobotConfig

if TYPE_CHECKING:
    from topomap.graph import BuiltMap

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class MapInfo:
    """A map in the store."""

    id: int
    site: str
    name: str
    origin: GeoOrigin
    robot: RobotConfig
    cameras: tuple[CameraModel, ...]
    """Camera models of the map's nodes, in camera-index order (empty before the first ingest)."""


@dataclass(frozen=True, slots=True)
class ModelInfo:
    """A trained model registered in the store."""

    name: str
    kind: str
    """``trav`` or ``bc``."""
    path: str
    """Where its checkpoint folder was when it was registered."""
    parent: str | None
    """The model it was fine-tuned from (a name in the store, or a path); None if trained anew."""
    label_snapshot_id: int | None
    """The label snapshot it was trained on, when trained from this store."""
    config: dict[str, object]
    """The checkpoint's config as registered."""
    created_ns: int


@dataclass(frozen=True, slots=True)
class NewMap:
    """A map to create together with the first recording written into it."""

    site: str
    name: str
    origin: GeoOrigin
    robot: RobotConfig


@dataclass(frozen=True, slots=True)
class RecordingInfo:
    """A recording that was ingested into a map."""

    id: int
    map_id: int
    sha256: str
    path: str
    format: str
    summary: dict[str, object]


@dataclass(frozen=True, slots=True)
class ImageRecord:
    """One camera image of a visited node, as compressed bytes."""

    node_index: int
    camera: str
    stamp_ns: int
    data: bytes
    encoding: str
    """'jpeg' or 'png'."""
    width: int
    height: int


@dataclass(frozen=True, slots=True)
class SampleRecord:
    """One 5 Hz tick of a recording, for behaviour cloning (images referenced, not decoded)."""

    stamp_ns: int
    position: FloatArray
    """(3,) ENU metres of base_link in the map frame."""
    orientation: FloatArray
    """(4,) quaternion x, y, z, w of T_world_robot."""
    cmd_v_mps: float
    cmd_omega_radps: float
    meas_v_mps: float
    meas_omega_radps: float
    image_stamps_ns: dict[str, int] = field(default_factory=dict)
    """Camera name -> stamp of the frame matched to this tick, in the recording."""


@dataclass(frozen=True, slots=True)
class RecordingWrite:
    """Everything one recording adds to a map, written in one transaction."""

    sha256: str
    path: str
    format: str
    """'ros1', 'ros2-sqlite3' or 'ros2-mcap'."""
    summary: dict[str, object]
    built: BuiltMap
    """The whole map after this recording; nodes at and after ``first_new_node`` are new."""
    first_new_node: int
    images: Sequence[ImageRecord]
    samples: Sequence[SampleRecord]
    cameras: Sequence[CameraModel]
    """Camera models in camera-index order (``built.visibility.camera`` indexes these)."""


@dataclass(frozen=True, slots=True)
class LabelRecord:
    """A traversability label for an edge, by one annotator."""

    edge_index: int
    state: Traversability
    annotator: str
    comment: str = ""


@dataclass(frozen=True, slots=True)
class ImageLabelRecord:
    """An image-level label (paper Definition 1) of one image of an edge's end.

    From camera ``camera`` of node ``viewer_index``, is the other end of edge ``edge_index``
    reachable along a path that stays inside that image?
    """

    edge_index: int
    viewer_index: int
    camera: str
    state: Traversability
    annotator: str


@dataclass(frozen=True, slots=True)
class StoredImageLabel:
    """An image-level label as stored, with its id and time."""

    id: int
    edge_index: int
    viewer_index: int
    camera: str
    state: Traversability
    annotator: str
    created_ns: int


@dataclass(frozen=True, slots=True)
class StoredLabel:
    """A label as stored, with its id and time."""

    id: int
    edge_index: int
    state: Traversability
    annotator: str
    comment: str
    created_ns: int
