"""SQLAlchemy 2 tables of the store; the Alembic migrations in ``migrations/`` create them.

Node and edge rows carry their per-map index (``idx``), which is the index into
:class:`topomap.model.TopoMap` arrays, so a map loads as arrays without a translation table.
Enums are stored as their string values for readability from SQL and GIS tools.
"""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

SCHEMA_REVISION = "0004"
"""The Alembic revision this code reads and writes."""


class Base(DeclarativeBase):
    """Declarative base of all store tables."""


class SiteRow(Base):
    """A place where maps are made (one forest, one test zone)."""

    __tablename__ = "sites"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_ns: Mapped[int] = mapped_column(BigInteger)


class MapRow(Base):
    """A topological map with its ENU origin and robot configuration."""

    __tablename__ = "maps"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"))
    name: Mapped[str] = mapped_column(String(200), unique=True)
    origin_lat_deg: Mapped[float] = mapped_column(Float)
    origin_lon_deg: Mapped[float] = mapped_column(Float)
    origin_alt_m: Mapped[float] = mapped_column(Float)
    robot_json: Mapped[str] = mapped_column(Text)
    cameras_json: Mapped[str] = mapped_column(Text, default="[]")
    created_ns: Mapped[int] = mapped_column(BigInteger)


class RecordingRow(Base):
    """A recording ingested into a map, identified by its content hash."""

    __tablename__ = "recordings"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"), index=True)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    path: Mapped[str] = mapped_column(Text)
    format: Mapped[str] = mapped_column(String(32))
    summary_json: Mapped[str] = mapped_column(Text)
    created_ns: Mapped[int] = mapped_column(BigInteger)


class NodeRow(Base):
    """A visited or frontier node."""

    __tablename__ = "nodes"
    __table_args__ = (UniqueConstraint("map_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"))
    idx: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(16))
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)
    qx: Mapped[float] = mapped_column(Float)
    qy: Mapped[float] = mapped_column(Float)
    qz: Mapped[float] = mapped_column(Float)
    qw: Mapped[float] = mapped_column(Float)
    stamp_ns: Mapped[int] = mapped_column(BigInteger)
    recording_id: Mapped[int | None] = mapped_column(ForeignKey("recordings.id"), nullable=True)


class ImageBlobRow(Base):
    """Compressed image bytes, stored once per content hash."""

    __tablename__ = "image_blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class ImageRow(Base):
    """One camera image of a visited node."""

    __tablename__ = "images"
    __table_args__ = (
        UniqueConstraint("map_id", "node_idx", "camera"),
        ForeignKeyConstraint(["map_id", "node_idx"], ["nodes.map_id", "nodes.idx"]),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"))
    node_idx: Mapped[int] = mapped_column(Integer)
    camera: Mapped[str] = mapped_column(String(64))
    stamp_ns: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64))
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    encoding: Mapped[str] = mapped_column(String(16))
    blob_sha256: Mapped[str | None] = mapped_column(ForeignKey("image_blobs.sha256"), nullable=True)
    path: Mapped[str | None] = mapped_column(Text, nullable=True)


class EdgeRow(Base):
    """An undirected edge a < b between two nodes of a map."""

    __tablename__ = "edges"
    __table_args__ = (
        UniqueConstraint("map_id", "idx"),
        UniqueConstraint("map_id", "a_idx", "b_idx"),
        ForeignKeyConstraint(["map_id", "a_idx"], ["nodes.map_id", "nodes.idx"]),
        ForeignKeyConstraint(["map_id", "b_idx"], ["nodes.map_id", "nodes.idx"]),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"))
    idx: Mapped[int] = mapped_column(Integer)
    a_idx: Mapped[int] = mapped_column(Integer)
    b_idx: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(16))
    """The state the edge was built or imported with (driven: traversable; else unknown)."""
    visibility: Mapped[str] = mapped_column(String(16))


class VisibilityRow(Base):
    """Where a target node appears in an image of a viewer node (only where visible)."""

    __tablename__ = "visibility"
    __table_args__ = (Index("ix_visibility_map_viewer", "map_id", "viewer_idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"))
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id"))
    viewer_idx: Mapped[int] = mapped_column(Integer)
    camera_idx: Mapped[int] = mapped_column(Integer)
    target_idx: Mapped[int] = mapped_column(Integer)
    u_px: Mapped[float] = mapped_column(Float)
    v_px: Mapped[float] = mapped_column(Float)


class SampleRow(Base):
    """One 5 Hz tick of a recording for behaviour cloning (pose, commands, image stamps)."""

    __tablename__ = "samples"
    __table_args__ = (UniqueConstraint("recording_id", "seq"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recordings.id"))
    seq: Mapped[int] = mapped_column(Integer)
    stamp_ns: Mapped[int] = mapped_column(BigInteger)
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)
    qx: Mapped[float] = mapped_column(Float)
    qy: Mapped[float] = mapped_column(Float)
    qz: Mapped[float] = mapped_column(Float)
    qw: Mapped[float] = mapped_column(Float)
    cmd_v_mps: Mapped[float] = mapped_column(Float)
    cmd_omega_radps: Mapped[float] = mapped_column(Float)
    meas_v_mps: Mapped[float] = mapped_column(Float)
    meas_omega_radps: Mapped[float] = mapped_column(Float)
    image_stamps_json: Mapped[str] = mapped_column(Text)
    episode: Mapped[int] = mapped_column(Integer, default=0)
    is_intervention: Mapped[bool] = mapped_column(Boolean, default=False)
    is_collision: Mapped[bool] = mapped_column(Boolean, default=False)


class LabelRow(Base):
    """A traversability label; every label is kept, the latest per annotator counts."""

    __tablename__ = "labels"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    edge_id: Mapped[int] = mapped_column(ForeignKey("edges.id"), index=True)
    state: Mapped[str] = mapped_column(String(16))
    annotator: Mapped[str] = mapped_column(String(100))
    comment: Mapped[str] = mapped_column(Text, default="")
    created_ns: Mapped[int] = mapped_column(BigInteger)
    retracted_ns: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    """Set by undo: the label stays on record but no longer counts after this time."""


class ImageLabelRow(Base):
    """An image-level label (Definition 1): can the robot reach the edge's other end in this view?

    Kept apart from edge labels (:class:`LabelRow`), which alone decide an edge's state; image
    labels refine training data, where each image otherwise inherits its edge's label.
    """

    __tablename__ = "image_labels"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    edge_id: Mapped[int] = mapped_column(ForeignKey("edges.id"), index=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id"))
    state: Mapped[str] = mapped_column(String(16))
    annotator: Mapped[str] = mapped_column(String(100))
    created_ns: Mapped[int] = mapped_column(BigInteger)


class LabelSnapshotRow(Base):
    """The set of labels a training run used: every label with id <= max_label_id."""

    __tablename__ = "label_snapshots"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    max_label_id: Mapped[int] = mapped_column(Integer)
    description: Mapped[str] = mapped_column(Text, default="")
    created_ns: Mapped[int] = mapped_column(BigInteger)


class ModelRow(Base):
    """A trained model whose predictions are in the store."""

    __tablename__ = "models"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    kind: Mapped[str] = mapped_column(String(16))
    path: Mapped[str] = mapped_column(Text)
    config_json: Mapped[str] = mapped_column(Text, default="{}")
    label_snapshot_id: Mapped[int | None] = mapped_column(
        ForeignKey("label_snapshots.id"), nullable=True
    )
    parent: Mapped[str | None] = mapped_column(Text, nullable=True)
    """The model it was fine-tuned from (schema 0003): its name in the store, or its path."""
    created_ns: Mapped[int] = mapped_column(BigInteger)


class PredictionRow(Base):
    """A model's traversability probability for an edge or for (image, target node)."""

    __tablename__ = "predictions"
    __table_args__ = (
        Index("ix_predictions_model_edge", "model_id", "edge_id"),
        Index("ix_predictions_model_image", "model_id", "image_id"),
    )
    """(model, image) since schema 0004: the explorer replaces a node's image predictions at
    every node, which without it scans every prediction of the model."""
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    model_id: Mapped[int] = mapped_column(ForeignKey("models.id"))
    edge_id: Mapped[int | None] = mapped_column(ForeignKey("edges.id"), nullable=True)
    image_id: Mapped[int | None] = mapped_column(ForeignKey("images.id"), nullable=True)
    target_idx: Mapped[int | None] = mapped_column(Integer, nullable=True)
    probability: Mapped[float] = mapped_column(Float)
    created_ns: Mapped[int] = mapped_column(BigInteger)


class RuntimeMarkRow(Base):
    """An edge state set by the robot at run time (goal timeout, intervention)."""

    __tablename__ = "runtime_marks"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    edge_id: Mapped[int] = mapped_column(ForeignKey("edges.id"), index=True)
    state: Mapped[str] = mapped_column(String(16))
    cause: Mapped[str] = mapped_column(String(64))
    created_ns: Mapped[int] = mapped_column(BigInteger)


class EdgeLeaseRow(Base):
    """An edge handed to one annotator until ``expires_ns``."""

    __tablename__ = "edge_leases"
    edge_id: Mapped[int] = mapped_column(ForeignKey("edges.id"), primary_key=True)
    annotator: Mapped[str] = mapped_column(String(100))
    expires_ns: Mapped[int] = mapped_column(BigInteger)
