"""Trav_θ training sets: exported from the store to a self-contained folder, and read back.

For each labelled edge (A, B) and each image of either end in which the other end is visible,
one sample: (image, goal = the other end in that camera's optical frame, label). The label is
the image's own (image-level, Definition 1) label where the store has one, else the edge's. The
folder::

    info.json        format version, maps (site, split, cameras), label snapshot, class balance
    index.parquet    one row per sample (columns in ``INDEX_COLUMNS``)
    images/<sha256>.<jpg|png>   the compressed images as stored, named by content hash

Splits are by map (and the test split shares no site with training), never by random edge.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from models.datasets.folder import write_folder_atomically
from topomap.codec import decode_rgb
from topomap.consensus import latest_labels, majority
from topomap.errors import ConfigError, ImageDecodeError, StoreError, TopomapError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import transform_from_pose
from topomap.graph import VisibilityTable
from topomap.model import TopoMap, Traversability
from topomap.store import ORACLE_ANNOTATOR, ImageRecord, Store, StoredImageLabel, StoredLabel
from topomap.store.camera_json import camera_from_dict, camera_to_dict

logger = logging.getLogger(__name__)

FORMAT_VERSION = 2
"""Version of the export folder layout; readers refuse other versions (2 added the
``target_is_frontier`` column)."""
IMAGE_SIZE_PX = 224

INDEX_COLUMNS = (
    "map",
    "site",
    "split",
    "edge_index",
    "viewer",
    "camera",
    "target",
    "target_is_frontier",
    "image_sha256",
    "goal_x_m",
    "goal_y_m",
    "goal_z_m",
    "u_px",
    "v_px",
    "camera_width_px",
    "camera_height_px",
    "label",
)
"""``label`` is 1 for traversable, 0 for untraversable; goal_* in the camera optical frame;
``target_is_frontier`` whether the target node is a frontier (else the robot was there)."""


class DatasetError(TopomapError):
    """An exported Trav_θ dataset folder is missing, malformed or of another format version."""


class Split(Enum):
    """Which part of training a map serves."""

    TRAIN = "train"
    VAL = "val"
    TEST = "test"


def assign_splits(
    maps: Sequence[str], val_maps: Sequence[str] = (), test_maps: Sequence[str] = ()
) -> dict[str, Split]:
    """Map name -> split: ``val_maps`` and ``test_maps`` as given, every other map training.

    Raises:
        ConfigError: a map is in both ``val_maps`` and ``test_maps``.
    """
    both = sorted(set(val_maps) & set(test_maps))
    if both:
        raise ConfigError(f"maps {both} are in both val_maps and test_maps")
    out = {name: Split.TRAIN for name in maps}
    out.update({name: Split.VAL for name in val_maps})
    out.update({name: Split.TEST for name in test_maps})
    return out


def resolve_labels(
    labels: Sequence[StoredLabel], annotators: Sequence[str] | None
) -> dict[int, Traversability]:
    """Edge index -> the standing label, as the store resolves it.

    The latest label of each annotator counts; "unknown" abstains; the majority wins and a tie
    is untraversable. ``annotators=None`` means every human (all but ``oracle``).
    """
    return majority(
        latest_labels(
            (label.edge_index, label.annotator, label.state)
            for label in sorted(labels, key=lambda lab: lab.id)
            if _counts(label.annotator, annotators)
        )
    )


@dataclass(frozen=True, slots=True)
class ExportSummary:
    """What :func:`export_trav_dataset` wrote."""

    root: Path
    samples: int
    images: int
    balance: dict[str, dict[str, int]]
    """Split -> {'traversable': n, 'untraversable': n} (samples)."""
    label_snapshot_id: int | None


def _counts(annotator: str, annotators: Sequence[str] | None) -> bool:
    """Whether ``annotator``'s labels count (None: every human, all but the oracle)."""
    return annotator != ORACLE_ANNOTATOR if annotators is None else annotator in annotators


def resolve_image_labels(
    labels: Sequence[StoredImageLabel], annotators: Sequence[str] | None
) -> dict[tuple[int, int, str], Traversability]:
    """(edge index, viewer node, camera) -> the standing image-level label.

    The same rule as :func:`resolve_labels` (latest per annotator, majority, tie untraversable),
    applied to each image of each edge.
    """
    keys: dict[tuple[int, int, str], int] = {}
    votes = latest_labels(
        (keys.setdefault((lab.edge_index, lab.viewer_index, lab.camera), len(keys)),
         lab.annotator, lab.state)
        for lab in sorted(labels, key=lambda lab: lab.id)
        if _counts(lab.annotator, annotators)
    )  # fmt: skip
    decided = majority(votes)
    return {key: decided[i] for key, i in keys.items() if i in decided}


def goals_in_camera(
    topo: TopoMap, visibility: VisibilityTable, cameras: Sequence[CameraModel]
) -> npt.NDArray[np.float64]:
    """Each visibility row's target node in its viewer camera's optical frame.

    Returns:
        (K, 3) metres: p_camera = inverse(T_world_robot @ T_base_camera) @ p_world.
    """
    if len(visibility.viewer) == 0:
        return np.zeros((0, 3))
    T_world_robot = np.stack(
        [
            transform_from_pose(topo.positions[v], topo.orientations[v])
            for v in range(topo.num_nodes)
        ]
    )  # (N, 4, 4)
    T_base_camera = np.stack([c.T_base_camera for c in cameras])  # (n_cam, 4, 4)
    T_world_camera = T_world_robot[visibility.viewer] @ T_base_camera[visibility.camera]
    delta = topo.positions[visibility.target] - T_world_camera[:, :3, 3]  # (K, 3)
    goals: npt.NDArray[np.float64] = np.einsum("kji,kj->ki", T_world_camera[:, :3, :3], delta)
    return goals


def _map_rows(
    store: Store,
    map_name: str,
    split: Split,
    annotators: Sequence[str] | None,
    snapshot_id: int | None,
    images_dir: Path,
    use_image_labels: bool,
) -> tuple[list[dict[str, object]], dict[str, object]]:
    info = store.get_map(map_name)
    built = store.load_built(info.id)
    labels = resolve_labels(store.labels(info.id, snapshot_id=snapshot_id), annotators)
    image_labels = (
        resolve_image_labels(store.image_labels(info.id, snapshot_id=snapshot_id), annotators)
        if use_image_labels
        else {}
    )
    meta: dict[str, object] = {
        "site": info.site,
        "split": split.value,
        "cameras": [camera_to_dict(c) for c in info.cameras],
        "labelled_edges": len(labels),
    }
    own_labels = 0
    if built is None or not labels:
        return [], meta
    topo, vis = built.topo, built.visibility
    edge_of: dict[tuple[int, int], int] = {}
    for e in labels:
        a, b = (int(x) for x in topo.edges[e])
        edge_of[(a, b)] = edge_of[(b, a)] = e
    goals = goals_in_camera(topo, vis, info.cameras)
    frontier = topo.frontier_mask
    rows: list[dict[str, object]] = []
    node_images: dict[int, dict[str, ImageRecord]] = {}
    skipped = 0
    for k in range(len(vis.viewer)):
        viewer, target = int(vis.viewer[k]), int(vis.target[k])
        edge = edge_of.get((viewer, target))
        if edge is None:
            continue
        camera = info.cameras[int(vis.camera[k])]
        if viewer not in node_images:
            node_images[viewer] = {r.camera: r for r in store.node_images(info.id, viewer)}
        record = node_images[viewer].get(camera.name)
        if record is None:
            skipped += 1
            continue
        sha = _write_image(images_dir, record.data, record.encoding)
        state = image_labels.get((edge, viewer, camera.name))
        if state is None:
            state = labels[edge]
        else:
            own_labels += 1
        rows.append(
            {
                "map": map_name,
                "site": info.site,
                "split": split.value,
                "edge_index": edge,
                "viewer": viewer,
                "camera": camera.name,
                "target": target,
                "target_is_frontier": bool(frontier[target]),
                "image_sha256": sha,
                "goal_x_m": float(goals[k, 0]),
                "goal_y_m": float(goals[k, 1]),
                "goal_z_m": float(goals[k, 2]),
                "u_px": float(vis.pixel[k, 0]),
                "v_px": float(vis.pixel[k, 1]),
                "camera_width_px": camera.width,
                "camera_height_px": camera.height,
                "label": int(state is Traversability.TRAVERSABLE),
            }
        )
    meta["image_labelled_samples"] = own_labels
    if skipped:
        logger.warning(
            "%s: skipped %d sightings whose image is not in the store", map_name, skipped
        )
    return rows, meta


def _write_image(images_dir: Path, data: bytes, encoding: str) -> str:
    import hashlib

    sha = hashlib.sha256(data).hexdigest()
    path = images_dir / f"{sha}.{'png' if encoding == 'png' else 'jpg'}"
    if not path.exists():
        path.write_bytes(data)
    return sha


def export_trav_dataset(
    store: Store,
    splits: Mapping[str, Split],
    out: Path,
    *,
    annotators: Sequence[str] | None = None,
    label_snapshot_id: int | None = None,
    use_image_labels: bool = True,
) -> ExportSummary:
    """Write the Trav_θ samples of the named maps to ``out``.

    Args:
        store: The open store.
        splits: Map name -> split (see :func:`assign_splits`).
        out: Folder to create (must be empty or absent). It is written into a temporary sibling
            and renamed into place at the end, so a failed export leaves no folder behind.
        annotators: Whose labels count (None: every human; ``["oracle"]`` for simulator truth).
        label_snapshot_id: Use the labels of this snapshot; None takes a new snapshot now, so the
            export records exactly which labels it used.
        use_image_labels: A sample whose image has its own (image-level) label takes it;
            every other sample, or all with False, takes its edge's label.

    Raises:
        StoreError: a map is not in the store.
        ConfigError: ``out`` is not empty, or a site is in both the training and test splits.
    """
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out}: export folder is not empty")
    _check_sites(store, splits)
    if label_snapshot_id is None:
        label_snapshot_id = store.snapshot_labels(f"trav dataset export to {out}")
    with write_folder_atomically(out, ConfigError) as partial:
        rows, balance = _write_folder(
            store, splits, partial, annotators, label_snapshot_id, use_image_labels
        )
    n_images = len({r["image_sha256"] for r in rows})
    logger.info(
        "exported %d samples (%d images) to %s; balance %s", len(rows), n_images, out, balance
    )
    return ExportSummary(out, len(rows), n_images, balance, label_snapshot_id)


def _write_folder(
    store: Store,
    splits: Mapping[str, Split],
    out: Path,
    annotators: Sequence[str] | None,
    label_snapshot_id: int,
    use_image_labels: bool,
) -> tuple[list[dict[str, object]], dict[str, dict[str, int]]]:
    """Write images/, index.parquet and info.json into ``out``; the sample rows and balance."""
    import pyarrow as pa  # type: ignore[import-untyped]  # no stubs
    import pyarrow.parquet as pq  # type: ignore[import-untyped]  # no stubs

    images_dir = out / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, object]] = []
    maps_meta: dict[str, object] = {}
    for name, split in splits.items():
        map_rows, meta = _map_rows(
            store, name, split, annotators, label_snapshot_id, images_dir, use_image_labels
        )
        rows.extend(map_rows)
        maps_meta[name] = meta | {"samples": len(map_rows)}
        logger.info(
            "%s (%s): %d samples from %s labelled edges (%s with their image's own label)",
            name,
            split.value,
            len(map_rows),
            meta["labelled_edges"],
            meta.get("image_labelled_samples", 0),
        )
    balance = _balance(rows)
    table = pa.table({c: [r[c] for r in rows] for c in INDEX_COLUMNS})
    pq.write_table(table, out / "index.parquet")
    info = {
        "format_version": FORMAT_VERSION,
        "image_size_px": IMAGE_SIZE_PX,
        "label_snapshot_id": label_snapshot_id,
        "annotators": list(annotators) if annotators is not None else None,
        "maps": maps_meta,
        "balance": balance,
        "features": {
            "image": {
                "dtype": "uint8",
                "shape": [IMAGE_SIZE_PX, IMAGE_SIZE_PX, 3],
                "note": "RGB; resized from images/<image_sha256>.* on load",
            },
            "goal_camera": {
                "dtype": "float32",
                "shape": [3],
                "units": "m",
                "frame": "camera optical frame (x right, y down, z forward)",
            },
            "pixel": {
                "dtype": "float32",
                "shape": [2],
                "units": "px",
                "frame": "camera model of the map (camera_width_px x camera_height_px)",
            },
            "label": {
                "dtype": "int8",
                "shape": [],
                "values": {"0": "untraversable", "1": "traversable"},
            },
        },
    }
    (out / "info.json").write_text(json.dumps(info, indent=2))
    return rows, balance


def _check_sites(store: Store, splits: Mapping[str, Split]) -> None:
    sites: dict[Split, set[str]] = {s: set() for s in Split}
    for name, split in splits.items():
        try:
            sites[split].add(store.get_map(name).site)
        except StoreError as err:
            known = sorted(m.name for m in store.list_maps())
            raise StoreError(f"no map {name!r} in the store; maps: {known}") from err
    shared = sorted(sites[Split.TRAIN] & sites[Split.TEST])
    if shared:
        raise ConfigError(
            f"sites {shared} hold both training and test maps; a test site must be unseen"
        )


def _balance(rows: Sequence[Mapping[str, object]]) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for row in rows:
        per = out.setdefault(str(row["split"]), {"traversable": 0, "untraversable": 0})
        per["traversable" if row["label"] == 1 else "untraversable"] += 1
    return out


@dataclass(frozen=True, slots=True)
class TravIndex:
    """An exported dataset read back: columns as arrays, one entry per sample."""

    root: Path
    info: dict[str, object]
    columns: dict[str, npt.NDArray[np.generic]]
    """Column name (``INDEX_COLUMNS``) -> (S,) array."""

    @property
    def size(self) -> int:
        """Number of samples."""
        return len(self.columns["label"])

    def select(self, split: Split | None = None, maps: Sequence[str] | None = None) -> TravIndex:
        """The samples of one split and/or some maps."""
        keep = np.ones(self.size, dtype=bool)
        if split is not None:
            keep &= self.columns["split"] == split.value
        if maps is not None:
            keep &= np.isin(self.columns["map"], list(maps))
        return TravIndex(self.root, self.info, {k: v[keep] for k, v in self.columns.items()})

    def image_path(self, sha: str) -> Path:
        """File of an image by its content hash."""
        for suffix in ("jpg", "png"):
            path = self.root / "images" / f"{sha}.{suffix}"
            if path.is_file():
                return path
        raise DatasetError(f"{self.root}: image {sha} is listed in index.parquet but missing")

    def load_image(self, sha: str) -> npt.NDArray[np.uint8]:
        """(224, 224, 3) RGB uint8 of an image (resized with area averaging)."""
        return decode_image(self.image_path(sha).read_bytes(), self.root / "images" / sha)


def decode_image(data: bytes, source: Path | str) -> npt.NDArray[np.uint8]:
    """JPEG/PNG bytes -> (224, 224, 3) RGB uint8.

    Raises:
        DatasetError: the bytes are not an image.
    """
    try:
        image = decode_rgb(data)
    except ImageDecodeError as err:
        raise DatasetError(f"{source}: not a decodable JPEG/PNG image") from err
    h, w = image.shape[:2]
    interp = cv2.INTER_AREA if min(h, w) > IMAGE_SIZE_PX else cv2.INTER_LINEAR
    resized = cv2.resize(image, (IMAGE_SIZE_PX, IMAGE_SIZE_PX), interpolation=interp)
    return np.asarray(resized, np.uint8)


def load_trav_index(root: Path) -> TravIndex:
    """Read an exported folder (no store needed).

    Raises:
        DatasetError: missing files, another format version, or a map in two splits.
    """
    import pyarrow.parquet as pq

    info_path = root / "info.json"
    if not info_path.is_file() or not (root / "index.parquet").is_file():
        raise DatasetError(f"{root}: not a Trav_θ dataset (needs info.json and index.parquet)")
    info = json.loads(info_path.read_text())
    version = info.get("format_version")
    if version != FORMAT_VERSION:
        raise DatasetError(
            f"{info_path}: format_version={version!r}, this reader reads {FORMAT_VERSION} "
            "(export it again with `topomap export trav-dataset`)"
        )
    table = pq.read_table(root / "index.parquet")
    missing = sorted(set(INDEX_COLUMNS) - set(table.column_names))
    if missing:
        raise DatasetError(f"{root / 'index.parquet'}: missing columns {missing}")
    columns = {c: table.column(c).to_numpy(zero_copy_only=False) for c in INDEX_COLUMNS}
    index = TravIndex(root, info, columns)
    check_no_leakage(index)
    return index


def check_no_leakage(index: TravIndex) -> None:
    """Each map lies in one split, and test sites are not training sites.

    Raises:
        DatasetError: a map or site straddles splits.
    """
    split_of: dict[str, set[str]] = {}
    for m, s in zip(index.columns["map"], index.columns["split"], strict=True):
        split_of.setdefault(str(m), set()).add(str(s))
    straddling = {m: sorted(s) for m, s in split_of.items() if len(s) > 1}
    if straddling:
        raise DatasetError(f"{index.root}: maps in several splits: {straddling}")
    train_sites = set(index.columns["site"][index.columns["split"] == Split.TRAIN.value])
    test_sites = set(index.columns["site"][index.columns["split"] == Split.TEST.value])
    if train_sites & test_sites:
        raise DatasetError(
            f"{index.root}: sites {sorted(train_sites & test_sites)} are in train and test"
        )


def camera_models(index: TravIndex) -> dict[tuple[str, str], CameraModel]:
    """(map, camera name) -> camera model, from info.json."""
    maps = index.info["maps"]
    assert isinstance(maps, dict)  # written by export_trav_dataset
    return {
        (name, str(cam["name"])): camera_from_dict(cam)
        for name, meta in maps.items()
        for cam in meta["cameras"]
    }
