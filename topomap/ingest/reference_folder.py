"""Import of map folders written by the reference release (jefft255/trav_aware_topological_mapping).

Layout: ``map.json`` (``resolution``, ``grid_resolution``, ``current_node``), one folder per node
``nodes/<id>/node.json`` (``type`` ``RealMapNode`` with ``translation``, ``rotation`` (3x3 or 4x4)
and ``t`` in seconds, or ``MapNode``, a frontier with ``translation`` only) with
``left.png``/``front.png``/``right.png``, and ``edges/<id>.json`` (``nodeA``, ``nodeB``,
``traversability`` like ``"Traversability.DRIVEN"``, ``visibility`` like
``"Visiblity.ATOB"``, the release's spelling). Enum strings are parsed against fixed tables,
never evaluated.
"""

from __future__ import annotations

import hashlib
import json
import logging
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from topomap.errors import ImportFolderError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_rotation, rotation_from_quaternion
from topomap.graph import BuiltMap, VisibilityTable, project_pairs
from topomap.model import EdgeKind, NodeKind, TopoMap, Traversability, Visibility
from topomap.robot_config import RobotConfig
from topomap.store.records import ImageRecord

logger = logging.getLogger(__name__)

_TRAVERSABILITY = {
    "Traversability.TRAVERSABLE": (None, Traversability.TRAVERSABLE),
    "Traversability.UNTRAVERSABLE": (None, Traversability.UNTRAVERSABLE),
    "Traversability.UNKNOWN": (None, Traversability.UNKNOWN),
    "Traversability.DRIVEN": (EdgeKind.DRIVEN, Traversability.TRAVERSABLE),
}
_VISIBILITY = {
    "Visiblity.BIDIRECTIONAL": Visibility.BIDIRECTIONAL,
    "Visiblity.ATOB": Visibility.A_TO_B,
    "Visiblity.BTOA": Visibility.B_TO_A,
    "Visiblity.NONE": Visibility.NONE,
}
_SWAPPED = {Visibility.A_TO_B: Visibility.B_TO_A, Visibility.B_TO_A: Visibility.A_TO_B}
_CAMERA_FILES = {"left": "left.png", "front": "front.png", "right": "right.png"}


@dataclass(frozen=True, slots=True)
class ReferenceMap:
    """A reference-layout folder read into topomap values."""

    built: BuiltMap
    images: tuple[ImageRecord, ...]
    cameras: tuple[CameraModel, ...]
    sha256: str
    node_spacing_m: float | None
    frontier_cell_m: float | None
    duplicate_edges: int


def _read_json(path: Path) -> dict[str, object]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ImportFolderError(path, f"cannot be read: {err.strerror}") from err
    except json.JSONDecodeError as err:
        raise ImportFolderError(path, f"is not valid JSON: {err}") from err
    if not isinstance(data, dict):
        raise ImportFolderError(path, f"must hold a JSON object, got {type(data).__name__}")
    return data


def _vector(path: Path, data: dict[str, object], key: str) -> npt.NDArray[np.float64]:
    if key not in data:
        raise ImportFolderError(path, f"missing field {key!r}; fields present: {sorted(data)}")
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ImportFolderError(path, f"field {key!r} is not numeric: {data[key]!r}") from err
    return value


def _png_size(path: Path, data: bytes) -> tuple[int, int]:
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ImportFolderError(path, "is not a PNG file")
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def _sorted_ids(folder: Path, pattern: str, path_of: str) -> list[tuple[int, Path]]:
    out = []
    for item in folder.glob(pattern):
        try:
            out.append((int(item.stem if path_of == "stem" else item.name), item))
        except ValueError:
            raise ImportFolderError(item, "name must be an integer id") from None
    return sorted(out)


def read_reference_folder(folder: Path, robot: RobotConfig) -> ReferenceMap:
    """Read a reference-layout map folder; cameras come from ``robot``, scaled to the images.

    Raises:
        ImportFolderError: a file is missing or malformed; the message names it and the field.
    """
    if not (folder / "map.json").is_file():
        raise ImportFolderError(folder, "has no map.json; is this a reference-release map folder?")
    digest = hashlib.sha256()
    meta = _read_json(folder / "map.json")
    digest.update((folder / "map.json").read_bytes())
    node_dirs = _sorted_ids(folder / "nodes", "*", "name")
    if not node_dirs:
        raise ImportFolderError(folder / "nodes", "holds no node folders")
    index_of = {node_id: i for i, (node_id, _) in enumerate(node_dirs)}
    n = len(node_dirs)
    positions = np.zeros((n, 3))
    orientations = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    kinds = np.zeros(n, np.int8)
    stamps = np.full(n, -1, np.int64)
    raw_images: list[tuple[int, str, Path, bytes]] = []
    for i, (_, node_dir) in enumerate(node_dirs):
        node_json = node_dir / "node.json"
        data = _read_json(node_json)
        digest.update(node_json.read_bytes())
        translation = _vector(node_json, data, "translation")
        if translation.shape != (3,):
            raise ImportFolderError(
                node_json, f"translation must have 3 numbers, got {data['translation']!r}"
            )
        positions[i] = translation
        node_type = data.get("type")
        if node_type == "RealMapNode":
            kinds[i] = NodeKind.VISITED.code
            rotation = _vector(node_json, data, "rotation")
            if rotation.shape not in ((3, 3), (4, 4)):
                raise ImportFolderError(
                    node_json, f"rotation must be 3x3 or 4x4, got shape {rotation.shape}"
                )
            orientations[i] = quaternion_from_rotation(rotation[:3, :3])
            t = data.get("t")
            if not isinstance(t, int | float):
                raise ImportFolderError(node_json, f"field 't' must be seconds, got {t!r}")
            stamps[i] = round(float(t) * 1e9)
            for camera, filename in _CAMERA_FILES.items():
                image_path = node_dir / filename
                if not image_path.is_file():
                    raise ImportFolderError(node_dir, f"visited node lacks {filename}")
                payload = image_path.read_bytes()
                digest.update(payload)
                raw_images.append((i, camera, image_path, payload))
        elif node_type == "MapNode":
            kinds[i] = NodeKind.FRONTIER.code
        else:
            raise ImportFolderError(
                node_json, f"type {node_type!r} is not 'RealMapNode' or 'MapNode'"
            )
    edges: dict[tuple[int, int], tuple[EdgeKind, Traversability, Visibility]] = {}
    duplicates = 0
    for _, edge_path in _sorted_ids(folder / "edges", "*.json", "stem"):
        data = _read_json(edge_path)
        digest.update(edge_path.read_bytes())
        try:
            a, b = index_of[int(str(data["nodeA"]))], index_of[int(str(data["nodeB"]))]
        except KeyError as err:
            raise ImportFolderError(
                edge_path, f"refers to node {err} that is not in nodes/"
            ) from None
        except ValueError as err:
            raise ImportFolderError(edge_path, f"node ids must be integers: {err}") from None
        trav_text = str(data.get("traversability"))
        vis_text = str(data.get("visibility"))
        if trav_text not in _TRAVERSABILITY:
            raise ImportFolderError(
                edge_path, f"traversability {trav_text!r} is not one of {sorted(_TRAVERSABILITY)}"
            )
        if vis_text not in _VISIBILITY:
            raise ImportFolderError(
                edge_path, f"visibility {vis_text!r} is not one of {sorted(_VISIBILITY)}"
            )
        kind, state = _TRAVERSABILITY[trav_text]
        visibility = _VISIBILITY[vis_text]
        if a == b:
            raise ImportFolderError(edge_path, f"joins node {data['nodeA']} to itself")
        if a > b:
            a, b = b, a
            visibility = _SWAPPED.get(visibility, visibility)
        if kind is None:
            is_frontier = NodeKind.FRONTIER.code in (kinds[a], kinds[b])
            kind = EdgeKind.FRONTIER if is_frontier else EdgeKind.NEIGHBOUR
        if (a, b) in edges:
            duplicates += 1
            continue
        edges[(a, b)] = (kind, state, visibility)
    if duplicates:
        logger.warning(
            "%s: skipped %d duplicate edges (kept the first of each pair)", folder, duplicates
        )
    pairs = sorted(edges)
    topo = TopoMap(
        positions=positions,
        orientations=orientations,
        node_kinds=kinds,
        stamps_ns=stamps,
        edges=np.array(pairs, dtype=np.int64).reshape(-1, 2),
        edge_kinds=np.array([edges[p][0].code for p in pairs], np.int8),
        edge_states=np.array([edges[p][1].code for p in pairs], np.int8),
        edge_visibility=np.array([edges[p][2].code for p in pairs], np.int8),
    )
    cameras = _scaled_cameras(robot, raw_images)
    images = tuple(
        ImageRecord(
            node_index=i,
            camera=camera,
            stamp_ns=int(stamps[i]),
            data=payload,
            encoding="png",
            width=_png_size(path, payload)[0],
            height=_png_size(path, payload)[1],
        )
        for i, camera, path, payload in raw_images
    )
    return ReferenceMap(
        built=BuiltMap(topo=topo, visibility=edge_pixels(topo, cameras)),
        images=images,
        cameras=cameras,
        sha256=digest.hexdigest(),
        node_spacing_m=_optional_float(meta.get("resolution")),
        frontier_cell_m=_optional_float(meta.get("grid_resolution")),
        duplicate_edges=duplicates,
    )


def _optional_float(value: object) -> float | None:
    return float(value) if isinstance(value, int | float) else None


def _scaled_cameras(
    robot: RobotConfig, images: Sequence[tuple[int, str, Path, bytes]]
) -> tuple[CameraModel, ...]:
    sizes: dict[str, tuple[int, int]] = {}
    for _, camera, path, payload in images:
        sizes.setdefault(camera, _png_size(path, payload))
    cameras = []
    for name in _CAMERA_FILES:
        spec = robot.camera(name)
        model = spec.model()
        if name in sizes:
            model = model.scaled(*sizes[name])
        cameras.append(model)
    return tuple(cameras)


def edge_pixels(topo: TopoMap, cameras: Sequence[CameraModel]) -> VisibilityTable:
    """Visibility rows for the map's edges: where each end appears in the other's images."""
    directed = np.concatenate([topo.edges, topo.edges[:, ::-1]])
    directed = directed[topo.node_kinds[directed[:, 0]] == NodeKind.VISITED.code]
    viewers, targets = directed[:, 0], directed[:, 1]
    rotations = rotation_from_quaternion(topo.orientations[viewers]).reshape(-1, 3, 3)
    projected = project_pairs(topo.positions[viewers], rotations, topo.positions[targets], cameras)
    parts = [
        (viewers[visible], np.full(int(visible.sum()), c), targets[visible], pixels[visible])
        for c, (pixels, visible) in enumerate(projected)
    ]
    if not parts:
        return VisibilityTable.empty()
    return VisibilityTable(
        viewer=np.concatenate([p[0] for p in parts]),
        camera=np.concatenate([p[1] for p in parts]),
        target=np.concatenate([p[2] for p in parts]),
        pixel=np.concatenate([p[3] for p in parts]).reshape(-1, 2),
    ).sorted()
