"""The Store: one database of maps, images, labels and predictions, one transaction per method.

``Store`` is a facade. Each method hands over to the repository its name belongs to, in the
module of that name; all of them share one :class:`~topomap.store.engine.Database` (one engine,
a session per transaction):

=========================  ========================================================
``maps.py``                get_or_create_map, get_map, list_maps, load_map, load_built
``recordings.py``          find_recording, recordings, add_recording, extend_recording, samples
``images.py``              node_images, image
``labels.py``              add_labels, retract_label, labels, label_counts, labelled_edges,
                           labelled_among, snapshot_labels
``image_labels.py``        add_image_labels, image_labels
``leases.py``              acquire_lease, release_lease
``predictions.py``         register_model, list_models, get_model, add_predictions,
                           edge_predictions, image_predictions
``marks.py``               add_runtime_mark
``live_map.py``            refresh_map
``stats.py``               stats
=========================  ========================================================
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Self

from topomap.geometry.geodesy import GeoOrigin
from topomap.model import TopoMap, Traversability
from topomap.robot_config import RobotConfig
from topomap.store.engine import Database
from topomap.store.image_labels import ImageLabelRepository
from topomap.store.images import ImageRepository
from topomap.store.labels import ORACLE_ANNOTATOR, LabelRepository
from topomap.store.leases import LeaseRepository
from topomap.store.live_map import LiveMap, LiveMapRepository
from topomap.store.maps import MapRepository
from topomap.store.marks import RuntimeMarkRepository
from topomap.store.predictions import PredictionRepository
from topomap.store.recordings import RecordingRepository
from topomap.store.records import (
    ImageLabelRecord,
    ImageRecord,
    LabelRecord,
    MapInfo,
    ModelInfo,
    NewMap,
    RecordingInfo,
    RecordingWrite,
    SampleRecord,
    StoredImageLabel,
    StoredLabel,
)
from topomap.store.stats import MapStats, StatsRepository
from topomap.store.target import StoreTarget

if TYPE_CHECKING:
    from topomap.graph import BuiltMap


class Store:
    """Sites, maps, recordings, images, labels and predictions in one database.

    Open with :meth:`Store.open`; each public method runs in its own transaction and takes and
    returns topomap values. SQLite runs in WAL mode with a busy timeout, and writes take the
    lock up front (``BEGIN IMMEDIATE``) so concurrent labelers queue instead of failing.
    """

    def __init__(self, db: Database) -> None:
        self._db = db
        self.target: StoreTarget = db.target
        """Where the store lives; prints with any password redacted."""
        self.url: str = db.url
        """The SQLAlchemy URL, password included: to open the store again, not to print."""
        self._maps = MapRepository(db)
        self._recordings = RecordingRepository(db)
        self._images = ImageRepository(db)
        self._labels = LabelRepository(db)
        self._image_labels = ImageLabelRepository(db)
        self._leases = LeaseRepository(db)
        self._predictions = PredictionRepository(db)
        self._marks = RuntimeMarkRepository(db)
        self._live = LiveMapRepository(db)
        self._stats = StatsRepository(db, self._maps)

    @classmethod
    def open(
        cls, db: str | Path | StoreTarget, *, create: bool = True, upgrade: bool = False
    ) -> Self:
        """Open (and by default create) the store at a SQLite path or a database URL.

        See :meth:`Database.open <topomap.store.engine.Database.open>` for the arguments and
        the errors.
        """
        return cls(Database.open(db, create=create, upgrade=upgrade))

    def close(self) -> None:
        """Release the database connections."""
        self._db.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- maps.py ------------------------------------------------------------------------------

    def get_or_create_map(
        self, site: str, name: str, origin: GeoOrigin, robot: RobotConfig
    ) -> MapInfo:
        """The map ``name`` of ``site``, created with ``origin`` and ``robot`` if absent."""
        return self._maps.get_or_create_map(site, name, origin, robot)

    def get_map(self, name: str) -> MapInfo:
        """The map called ``name``."""
        return self._maps.get_map(name)

    def list_maps(self) -> list[MapInfo]:
        """All maps, by name."""
        return self._maps.list_maps()

    def load_map(
        self,
        map_id: int,
        *,
        annotators: Sequence[str] | None = None,
        model: str | None = None,
        threshold: float = 0.5,
    ) -> TopoMap:
        """The map with each edge's resolved state."""
        return self._maps.load_map(map_id, annotators=annotators, model=model, threshold=threshold)

    def load_built(self, map_id: int) -> BuiltMap | None:
        """The map as built (edge states as built or imported) with its visibility table."""
        return self._maps.load_built(map_id)

    # -- recordings.py ------------------------------------------------------------------------

    def find_recording(self, sha256: str) -> RecordingInfo | None:
        """The recording with content hash ``sha256``, if it was ingested."""
        return self._recordings.find_recording(sha256)

    def recordings(self, map_id: int) -> list[RecordingInfo]:
        """Recordings of a map, in ingest order."""
        return self._recordings.recordings(map_id)

    def add_recording(self, target: int | NewMap, write: RecordingWrite) -> RecordingInfo:
        """Add a recording's nodes, images, edges, visibility and samples in one transaction."""
        return self._recordings.add_recording(target, write)

    def extend_recording(self, recording_id: int, write: RecordingWrite) -> RecordingInfo:
        """Append more of a recording that is still being made (the explorer's live run)."""
        return self._recordings.extend_recording(recording_id, write)

    def samples(self, recording_id: int) -> list[SampleRecord]:
        """The 5 Hz ticks of a recording, in time order."""
        return self._recordings.samples(recording_id)

    # -- images.py ----------------------------------------------------------------------------

    def node_images(self, map_id: int, node_index: int) -> list[ImageRecord]:
        """The images of a visited node, in the map's camera order."""
        return self._images.node_images(map_id, node_index)

    def image(self, map_id: int, node_index: int, camera: str) -> ImageRecord:
        """One image of a visited node."""
        return self._images.image(map_id, node_index, camera)

    # -- labels.py ----------------------------------------------------------------------------

    def add_labels(self, map_id: int, labels: Sequence[LabelRecord]) -> list[int]:
        """Store labels for edges of a map (by edge index); returns their ids."""
        return self._labels.add_labels(map_id, labels)

    def retract_label(self, label_id: int) -> None:
        """Undo a label: it stays on record, marked retracted, and no longer counts."""
        self._labels.retract_label(label_id)

    def labels(
        self, map_id: int, *, include_retracted: bool = False, snapshot_id: int | None = None
    ) -> list[StoredLabel]:
        """Every standing label on the map's edges, oldest first."""
        return self._labels.labels(
            map_id, include_retracted=include_retracted, snapshot_id=snapshot_id
        )

    def label_counts(
        self, map_id: int | None = None, *, annotators: Sequence[str] | None = None
    ) -> dict[Traversability, int]:
        """Standing labels (latest per annotator and edge) per state, over one map or all."""
        return self._labels.label_counts(map_id, annotators=annotators)

    def labelled_edges(self, map_id: int, annotators: Sequence[str] | None = None) -> set[int]:
        """Indices of edges with a standing label (default: by any human annotator)."""
        return self._labels.labelled_edges(map_id, annotators)

    def labelled_among(
        self, map_id: int, edge_indices: Sequence[int], annotators: Sequence[str] | None = None
    ) -> set[int]:
        """Those of ``edge_indices`` with a standing label (default: by any human)."""
        return self._labels.labelled_among(map_id, edge_indices, annotators)

    def snapshot_labels(self, description: str = "") -> int:
        """Freeze the current set of labels; returns a snapshot id for :meth:`labels`."""
        return self._labels.snapshot_labels(description)

    # -- image_labels.py ----------------------------------------------------------------------

    def add_image_labels(self, map_id: int, labels: Sequence[ImageLabelRecord]) -> list[int]:
        """Store image-level labels of a map's edges; returns their ids."""
        return self._image_labels.add_image_labels(map_id, labels)

    def image_labels(
        self, map_id: int, *, snapshot_id: int | None = None
    ) -> list[StoredImageLabel]:
        """The map's image-level labels, oldest first (those made by a snapshot's time)."""
        return self._image_labels.image_labels(map_id, snapshot_id=snapshot_id)

    # -- leases.py ----------------------------------------------------------------------------

    def acquire_lease(
        self,
        map_id: int,
        candidates: Sequence[int],
        annotator: str,
        duration_s: float,
        *,
        skip_labelled: bool = False,
    ) -> int | None:
        """Lease the first candidate edge not leased to another annotator, atomically."""
        return self._leases.acquire_lease(
            map_id, candidates, annotator, duration_s, skip_labelled=skip_labelled
        )

    def release_lease(self, map_id: int, edge_index: int, annotator: str) -> None:
        """Give back ``annotator``'s lease on an edge (no-op when not held)."""
        self._leases.release_lease(map_id, edge_index, annotator)

    # -- predictions.py -----------------------------------------------------------------------

    def register_model(
        self,
        name: str,
        kind: str,
        path: str,
        config: Mapping[str, object],
        label_snapshot_id: int | None = None,
        parent: str | None = None,
    ) -> int:
        """Record a trained model (idempotent by name); returns its id."""
        return self._predictions.register_model(name, kind, path, config, label_snapshot_id, parent)

    def list_models(self) -> list[ModelInfo]:
        """Every registered model, oldest first."""
        return self._predictions.list_models()

    def get_model(self, name: str) -> ModelInfo:
        """The registered model of that name (StoreError listing the names if none)."""
        return self._predictions.get_model(name)

    def add_predictions(
        self,
        map_id: int,
        model: str,
        edge_probabilities: Mapping[int, float],
        image_probabilities: Sequence[tuple[int, str, int, float]] = (),
        *,
        is_update: bool = False,
    ) -> None:
        """Replace ``model``'s predictions on a map, or with ``is_update`` only those given."""
        self._predictions.add_predictions(
            map_id, model, edge_probabilities, image_probabilities, is_update=is_update
        )

    def edge_predictions(self, map_id: int, model: str) -> dict[int, float]:
        """Edge index -> ``model``'s probability that the edge is traversable."""
        return self._predictions.edge_predictions(map_id, model)

    def image_predictions(
        self, map_id: int, model: str, viewers: Collection[int] | None = None
    ) -> list[tuple[int, str, int, float]]:
        """(viewer node, camera, target node, probability) rows of ``model`` on a map.

        With ``viewers``, only the rows of those nodes' images.
        """
        return self._predictions.image_predictions(map_id, model, viewers)

    # -- marks.py -----------------------------------------------------------------------------

    def add_runtime_mark(
        self, map_id: int, edge_index: int, state: Traversability, cause: str
    ) -> None:
        """Record that the robot found an edge ``state`` at run time (kept apart from labels)."""
        self._marks.add_runtime_mark(map_id, edge_index, state, cause)

    # -- live_map.py --------------------------------------------------------------------------

    def refresh_map(
        self,
        map_id: int,
        previous: LiveMap | None = None,
        *,
        annotators: Sequence[str] | None = None,
        model: str | None = None,
        threshold: float = 0.5,
    ) -> LiveMap:
        """:meth:`load_map`'s map (``.topo``), read from ``previous`` on: the rows added since.

        For a map that grows while it is read (the explorer's replan at each node): the cost is
        that of the new nodes, edges and predictions and of the map's labels and runtime marks,
        not of the whole map. Pass the result back as ``previous`` at the next call; None, or a
        previous read with other arguments, reads the whole map.
        """
        return self._live.refresh_map(
            map_id, previous, annotators=annotators, model=model, threshold=threshold
        )

    # -- stats.py -----------------------------------------------------------------------------

    def stats(self, map_id: int) -> MapStats:
        """Counts of nodes, edges by kind and state, labels and predictions for one map."""
        return self._stats.stats(map_id)


__all__ = ["ORACLE_ANNOTATOR", "MapStats", "Store"]
