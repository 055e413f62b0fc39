"""Ingest of one recording into a map: scan it, place the nodes, gather node images, store.

Usually one pass over the file: :mod:`topomap.ingest.scan` reads the pose, command and
calibration topics and the image header stamps while an
:class:`~topomap.ingest.prefetch.ImagePrefetch` predicts the node images and decodes them on a
thread pool (OpenCV releases the GIL, so both cores decode). :mod:`topomap.ingest.plan` then
places the nodes from all the data; node images the prediction missed are read in a second
pass over the image topics. Nothing is written until everything is read: the store gets the
recording in one transaction, so a failure or Ctrl-C leaves the store as it was.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from topomap.errors import ImageDecodeError, RecordingError, TopomapError
from topomap.geometry.camera import CameraModel
from topomap.geometry.geodesy import LocalFrame
from topomap.graph import BuiltMap, MapBuilder, build_map
from topomap.ingest.images import StoredImage
from topomap.ingest.plan import (
    NodePlan,
    camera_models,
    clock_disagreements,
    first_usable_fix,
    plan_nodes,
)
from topomap.ingest.prefetch import ImagePrefetch
from topomap.ingest.recording import Recording, content_sha256
from topomap.ingest.scan import (
    IngestOptions,
    ProgressCallback,
    Streams,
    Topics,
    image_error,
    resolve_cameras,
    resolve_topics,
    scan_recording,
)
from topomap.model import EdgeKind
from topomap.robot_config import RobotConfig
from topomap.store.records import ImageRecord, MapInfo, NewMap, RecordingWrite
from topomap.store.store import Store

__all__ = ["IngestOptions", "IngestResult", "ProgressCallback", "ingest_many", "ingest_recording"]

logger = logging.getLogger(__name__)

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class IngestResult:
    """What ingesting one recording did."""

    path: Path
    sha256: str
    is_duplicate: bool
    """True when the recording was already in the store (nothing was added)."""
    recording_id: int
    summary: dict[str, object]


def _fetch_images(
    recording: Recording, streams: Streams, plan: NodePlan, node_indices: IntArray,
    prefetch: ImagePrefetch, progress: ProgressCallback | None,
) -> tuple[list[ImageRecord], int]:  # fmt: skip
    """The node images: predicted ones from pass 1, the rest from a second pass if needed."""
    jobs: dict[tuple[str, int], tuple[Future[StoredImage], object]] = {}
    needed = {
        (name, int(ordinal))
        for name, match in plan.node_images.items()
        for ordinal in match.tolist()
    }
    missing = {key for key in needed if key not in prefetch.futures}
    for key in needed - missing:
        jobs[key] = prefetch.futures[key]
    unused = len(prefetch.futures) - len(needed - missing)
    if missing or unused:
        logger.debug("%d node images not predicted, %d predicted but unused", len(missing), unused)
    if missing:
        logger.info("%s: second pass for %d of %d node images", recording.path, len(missing),
                    len(needed))  # fmt: skip
        topics = {streams.cameras[name].topic: name for name, _ in missing}
        counters = dict.fromkeys(topics, -1)
        for raw in recording.iter_raw(list(topics)):
            counters[raw.topic] += 1
            key = (topics[raw.topic], counters[raw.topic])
            if key in missing:
                message = recording.deserialize(raw)
                jobs[key] = (
                    prefetch.submit(raw.msgtype, message),
                    message,
                )
    images = []
    for name, match in plan.node_images.items():
        camera = streams.cameras[name]
        for k, ordinal in enumerate(match.tolist()):
            future, message = jobs[(name, ordinal)]
            try:
                stored = future.result()
            except ImageDecodeError as err:
                raise image_error(recording, camera.topic, message, err) from err
            images.append(
                ImageRecord(
                    int(node_indices[k]), name, camera.stamps_ns[ordinal], stored.data,
                    stored.encoding, stored.width, stored.height,
                )
            )  # fmt: skip
            if progress is not None:
                progress(0, 1)
    images.sort(key=lambda r: (r.node_index, r.camera))
    return images, len(missing)


def _extend_map(
    existing: BuiltMap | None, plan: NodePlan, robot: RobotConfig, cameras: list[CameraModel]
) -> tuple[BuiltMap, int, IntArray, int]:
    """The whole map with the plan's nodes added; first new node, their indices, old edge count."""
    if existing is None:
        built = build_map(
            plan.node_positions, plan.node_orientations, plan.node_stamps_ns, robot.map, cameras,
            frontiers=robot.frontiers,
        )  # fmt: skip
        return built, 0, np.arange(len(plan.node_stamps_ns), dtype=np.int64), 0
    builder = MapBuilder.from_built(existing, robot.map, cameras, robot.frontiers)
    first = builder.num_nodes
    old_edges = builder.num_edges
    indices = []
    for k in range(len(plan.node_stamps_ns)):
        update = builder.add_node(
            plan.node_positions[k], plan.node_orientations[k], int(plan.node_stamps_ns[k]),
            connect_previous=k > 0,
        )  # fmt: skip
        indices.append(update.node)
    builder.update_frontiers()
    return builder.snapshot(), first, np.array(indices, dtype=np.int64), old_edges


def ingest_recording(
    store: Store,
    path: Path,
    robot: RobotConfig,
    *,
    site: str,
    map_name: str,
    options: IngestOptions | None = None,
    progress: ProgressCallback | None = None,
) -> IngestResult:
    """Add one recording to map ``map_name`` of ``site`` (created at its first GPS fix if new).

    Idempotent: a recording whose content hash is in the store is not read again.

    Args:
        store: The open store.
        path: A ``.bag`` file, a ROS 2 bag folder or a ``.mcap`` file.
        robot: The robot that recorded it.
        site: Site of the map.
        map_name: Name of the map.
        options: Topic overrides and switches.
        progress: Called with (messages, images) counts as they are read and decoded.

    Raises:
        RecordingError: The file is unreadable, lacks a needed topic, or holds bad data.
        StoreError: The map belongs to another site or robot, or its cameras differ.
    """
    options = options or IngestOptions()
    started = time.perf_counter()
    with (
        Recording.open(path) as recording,
        ThreadPoolExecutor(max_workers=1) as hashing,
        ThreadPoolExecutor(max_workers=max(1, options.workers)) as decoding,
    ):
        # The content hash (one more read of the file) runs on the other core during pass 1.
        hashed = hashing.submit(content_sha256, path)
        topics = resolve_topics(recording, robot, options)
        cameras = resolve_cameras(recording, robot, options)
        # A new map is created only once everything is read, right before the recording's
        # transaction, so a bad recording leaves no empty map behind.
        map_info = _find_map(store, site, map_name, robot)
        prefetch = ImagePrefetch(
            recording, list(cameras), spacing_m=robot.map.node_spacing_m,
            tolerance_s=robot.map.image_tolerance_s, max_gps_std_m=options.max_gps_std_m,
            origin=map_info.origin if map_info is not None else None, pool=decoding,
            is_full_decode=options.is_full_decode,
        )  # fmt: skip
        streams = scan_recording(
            recording, topics, cameras, prefetch if cameras else None, progress
        )
        marks = {"scan": time.perf_counter()}
        sha256 = hashed.result()
        marks["hash_wait"] = time.perf_counter()
        found = store.find_recording(sha256)
        if found is not None:
            logger.info("%s is already in the store (recording %d); skipped", path, found.id)
            return IngestResult(path, sha256, True, found.id, dict(found.summary))
        if not any(f.has_fix for f in streams.gps):
            raise RecordingError(
                path, f"GPS topic {topics.gps!r}: no message has a fix (of {len(streams.gps)})"
            )
        origin = map_info.origin if map_info is not None else first_usable_fix(streams, options)
        plan = plan_nodes(path, streams, topics, robot, LocalFrame(origin), options)
        map_cameras = map_info.cameras if map_info is not None else ()
        models, camera_notes = camera_models(path, robot, streams, map_name, map_cameras)
        existing = store.load_built(map_info.id) if map_info is not None else None
        built, first_new, node_indices, old_edges = _extend_map(existing, plan, robot, models)
        marks["plan_and_build"] = time.perf_counter()
        images, reread = _fetch_images(recording, streams, plan, node_indices, prefetch, progress)
        marks["images"] = time.perf_counter()
        summary = _summary(
            recording, topics, streams, plan, built, first_new, old_edges, images, camera_notes
        )
        summary["images_read_twice"] = reread
        summary["seconds"] = round(time.perf_counter() - started, 3)
        previous = started
        timings: dict[str, float] = {}
        for phase, mark in marks.items():
            timings[phase] = round(mark - previous, 3)
            previous = mark
        summary["timings_s"] = timings
        write = RecordingWrite(
            sha256=sha256,
            path=str(path),
            format=recording.format.value,
            summary=summary,
            built=built,
            first_new_node=first_new,
            images=images,
            samples=plan.samples,
            cameras=models,
        )
    target = map_info.id if map_info is not None else NewMap(site, map_name, origin, robot)
    before_store = time.perf_counter()
    info = store.add_recording(target, write)
    timings["store"] = round(time.perf_counter() - before_store, 3)
    logger.info(
        "ingested %s: %d nodes, %d images, %d samples into map %r in %.1f s",
        path, len(node_indices), len(images), len(plan.samples), map_name,
        time.perf_counter() - started,
    )  # fmt: skip
    return IngestResult(path, sha256, False, info.id, summary)


def _find_map(store: Store, site: str, map_name: str, robot: RobotConfig) -> MapInfo | None:
    """The existing map ``map_name`` (checked to be of ``site`` and ``robot``), or None."""
    for info in store.list_maps():
        if info.name == map_name:
            return store.get_or_create_map(site, map_name, info.origin, robot)
    return None


def _summary(
    recording: Recording, topics: Topics, streams: Streams, plan: NodePlan, built: BuiltMap,
    first_new: int, old_edges: int, images: list[ImageRecord],
    camera_notes: dict[str, dict[str, object]],
) -> dict[str, object]:  # fmt: skip
    topo = built.topo
    new_kinds = topo.edge_kinds[old_edges:]
    edges = {kind.value: int(np.sum(new_kinds == kind.code)) for kind in EdgeKind}
    steps = np.diff(plan.node_positions[:, :2], axis=0)
    distance = float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0
    duration = (
        (int(plan.node_stamps_ns[-1]) - int(plan.node_stamps_ns[0])) / 1e9
        if len(plan.node_stamps_ns)
        else 0.0
    )
    offsets = {t: round(s, 3) for t, s in plan.offsets_s.items()}
    large = {t: s for t, s in offsets.items() if abs(s) > 1.0}
    if large:
        logger.warning(
            "%s: header stamps differ from bag time by %s s; header stamps are used",
            recording.path,
            large,
        )
    # Stamps are matched across topics, so their clocks must agree with the GPS clock.
    clock_warnings = clock_disagreements(offsets, topics.gps)
    for text in clock_warnings:
        logger.warning("%s: %s; its messages will not match GPS times", recording.path, text)
    return {
        "recording": str(recording.path),
        "format": recording.format.value,
        "messages_read": streams.messages,
        "recording_duration_s": round((recording.end_ns - recording.start_ns) / 1e9, 3),
        "topics": {
            "gps": topics.gps,
            "imu": topics.imu,
            "odom": topics.odom,
            "cmd": topics.cmd,
            "cameras": {name: c.topic for name, c in streams.cameras.items()},
        },
        "heading_source": plan.heading.value,
        "nodes": len(plan.node_stamps_ns),
        "frontier_nodes": int(topo.frontier_mask.sum()),
        "map_nodes": topo.num_nodes,
        "first_new_node": first_new,
        "edges": edges,
        "map_edges": topo.num_edges,
        "images": len(images),
        "samples": len(plan.samples),
        "distance_m": round(distance, 3),
        "duration_s": round(duration, 3),
        "skipped": plan.skipped,
        "time_offsets_s": offsets,
        "clock_warnings": clock_warnings,
        "cameras": camera_notes,
    }


def ingest_many(
    store: Store,
    paths: list[Path],
    robot: RobotConfig,
    *,
    site: str,
    map_name: str,
    options: IngestOptions | None = None,
    progress: ProgressCallback | None = None,
) -> list[IngestResult]:
    """Ingest several recordings into one map, in order; each is its own transaction."""
    results = []
    for path in paths:
        try:
            results.append(
                ingest_recording(
                    store,
                    path,
                    robot,
                    site=site,
                    map_name=map_name,
                    options=options,
                    progress=progress,
                )
            )
        except TopomapError:
            logger.error("ingest of %s failed; recordings before it stay in the store", path)
            raise
    return results
