"""Pure placement of a recording's nodes and 5 Hz samples from its scanned streams.

GPS fixes become base_link positions in the map's ENU frame (antenna lever arm removed), with
orientations from the IMU, the odometry (its yaw aligned to the GPS track) or the GPS track;
nodes are selected every d metres among fixes that have an image of every camera within the
tolerance; each 5 Hz tick gets a pose, the command and measured velocities, and the stamps of
the frames nearest to it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from topomap.errors import RecordingError
from topomap.geometry.camera import CameraModel
from topomap.geometry.frames import quaternion_from_yaw, yaw_from_quaternion
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import select_nodes
from topomap.ingest import messages as m
from topomap.ingest import sync
from topomap.ingest.scan import IngestOptions, Streams, Topics
from topomap.robot_config import Intrinsics, RobotConfig
from topomap.store.records import SampleRecord

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MIN_ALIGN_SPEED_MPS = 0.2
"""Only fixes moving faster than this align the odometry's yaw to the GPS track."""


@dataclass(frozen=True, slots=True)
class NodePlan:
    """Where the nodes go and what each 5 Hz tick holds (pass 1's result, made pure)."""

    node_positions: FloatArray  # (K, 3)
    node_orientations: FloatArray  # (K, 4)
    node_stamps_ns: IntArray  # (K,)
    node_images: dict[str, IntArray]
    """Camera -> (K,) index into that camera's stamps."""
    samples: list[SampleRecord]
    heading: sync.HeadingSource
    skipped: dict[str, int]
    offsets_s: dict[str, float]


def plan_nodes(
    path: Path, streams: Streams, topics: Topics, robot: RobotConfig, frame: LocalFrame,
    options: IngestOptions,
) -> NodePlan:  # fmt: skip
    """Node poses and images, and the 5 Hz samples, from a recording's streams.

    Raises:
        RecordingError: The GPS topic is empty or none of its fixes is usable.
    """
    if not streams.gps:
        raise RecordingError(path, f"GPS topic {topics.gps!r} has no messages")
    fixes = streams.gps
    stamps = np.array([f.stamp_ns for f in fixes], dtype=np.int64)
    log_ns = np.array(streams.gps_log_ns, dtype=np.int64)
    stamps = np.where(stamps == 0, log_ns, stamps)
    check = sync.filter_fixes(
        np.array([f.status for f in fixes], dtype=np.int64),
        np.array([f.lat_deg for f in fixes]),
        np.array([f.lon_deg for f in fixes]),
        np.array([f.alt_m for f in fixes]),
        np.stack([f.variance_m2 for f in fixes]),
        options.max_gps_std_m,
    )
    skipped = {f"GPS fixes: {reason}": n for reason, n in check.skipped.items()}
    valid = np.flatnonzero(check.is_valid)
    if len(valid) == 0:
        raise RecordingError(
            path,
            f"GPS topic {topics.gps!r}: none of {len(fixes)} fixes is usable ({check.skipped})",
        )
    if skipped:
        logger.warning("%s: skipped %s", path, skipped)
    order = valid[np.argsort(stamps[valid], kind="stable")]
    t_ns = stamps[order]
    antenna = frame.to_enu(
        np.array([fixes[i].lat_deg for i in order]),
        np.array([fixes[i].lon_deg for i in order]),
        np.array([fixes[i].alt_m for i in order]),
    ).reshape(-1, 3)
    track, moving = sync.track_yaw(antenna)
    imu = [s for s in streams.imu if s.has_orientation]
    if imu:
        heading = sync.HeadingSource.IMU
        orientations = sync.interpolate_orientations(
            np.array([s.stamp_ns for s in imu], dtype=np.int64),
            np.stack([s.orientation_xyzw for s in imu]),
            t_ns,
        )
    elif streams.odom:
        heading = sync.HeadingSource.ODOM
        odom_q = sync.interpolate_orientations(
            np.array([o.stamp_ns for o in streams.odom], dtype=np.int64),
            np.stack([o.orientation_xyzw for o in streams.odom]),
            t_ns,
        )
        is_moving = moving & (sync.track_speed(t_ns, antenna) > MIN_ALIGN_SPEED_MPS)
        offset = sync.align_yaw_offset(yaw_from_quaternion(odom_q), track, is_moving)
        orientations = sync.rotate_yaw(odom_q, offset)
    else:
        heading = sync.HeadingSource.GPS_TRACK
        orientations = quaternion_from_yaw(track)
    positions = sync.base_positions(antenna, orientations, robot.gps_antenna_m)

    tolerance_ns = round(robot.map.image_tolerance_s * 1e9)
    matches = {
        name: sync.match_nearest(t_ns, np.array(c.stamps_ns, dtype=np.int64), tolerance_ns)
        for name, c in streams.cameras.items()
    }
    eligible = np.ones(len(t_ns), dtype=bool)
    for match in matches.values():
        eligible &= match >= 0
    if matches:
        unconstrained = select_nodes(positions, robot.map.node_spacing_m)
        for name, match in matches.items():
            missing = int(np.sum(match[unconstrained] < 0))
            if missing:
                skipped[
                    f"nodes without a '{name}' image within {robot.map.image_tolerance_s:g} s"
                ] = missing
    nodes = select_nodes(positions, robot.map.node_spacing_m, eligible)

    offsets_s = {
        topic: sync.clock_offset_ns(np.array([h for h, _ in p]), np.array([g for _, g in p])) / 1e9
        for topic, p in streams.offsets_ns.items()
    }
    if len(nodes) == 0:
        hints = clock_disagreements(offsets_s, topics.gps)
        raise RecordingError(
            path,
            f"no node has an image of every camera within {robot.map.image_tolerance_s:g} s "
            f"({skipped})" + (f"; {'; '.join(hints)}" if hints else ""),
        )
    samples = _samples(
        streams,
        t_ns,
        positions,
        orientations,
        track,
        robot,
        options,
        offsets_s.get(topics.gps, 0.0),
    )
    return NodePlan(
        node_positions=positions[nodes],
        node_orientations=orientations[nodes],
        node_stamps_ns=t_ns[nodes],
        node_images={name: match[nodes] for name, match in matches.items()},
        samples=samples,
        heading=heading,
        skipped=skipped,
        offsets_s=offsets_s,
    )


def _samples(
    streams: Streams, t_ns: IntArray, positions: FloatArray, orientations: FloatArray,
    track: FloatArray, robot: RobotConfig, options: IngestOptions, gps_offset_s: float,
) -> list[SampleRecord]:  # fmt: skip
    ticks = sync.control_ticks(int(t_ns[0]), int(t_ns[-1]), robot.control_hz)
    tick_positions = sync.interpolate_positions(t_ns, positions, ticks)
    tick_orientations = sync.interpolate_orientations(t_ns, orientations, ticks)
    max_age_ns = round(options.cmd_max_age_s * 1e9)
    if streams.cmd:
        # A bare Twist has no header; its log time is moved onto the GPS header clock.
        shift_ns = 0 if streams.cmd_is_stamped else round(gps_offset_s * 1e9)
        cmd_ns = np.array([c.stamp_ns for c in streams.cmd], dtype=np.int64) + shift_ns
        cmd = sync.hold_last(
            cmd_ns, np.array([[c.v_mps, c.omega_radps] for c in streams.cmd]), ticks, max_age_ns
        )
    else:
        cmd = np.zeros((len(ticks), 2))
    if streams.odom:
        odom_ns = np.array([o.stamp_ns for o in streams.odom], dtype=np.int64)
        meas = sync.hold_last(
            odom_ns, np.array([[o.v_mps, o.omega_radps] for o in streams.odom]), ticks, max_age_ns
        )
    else:
        v, omega = sync.speeds_from_track(t_ns, positions, yaw_from_quaternion(orientations))
        meas = np.stack([np.interp(ticks, t_ns, v), np.interp(ticks, t_ns, omega)], axis=-1)
    tolerance_ns = round(robot.map.image_tolerance_s * 1e9)
    tick_images: dict[str, tuple[IntArray, IntArray]] = {}
    for name, camera in streams.cameras.items():
        cam_ns = np.array(camera.stamps_ns, dtype=np.int64)
        tick_images[name] = (cam_ns, sync.match_nearest(ticks, cam_ns, tolerance_ns))
    out = []
    for i, tick in enumerate(ticks.tolist()):
        image_stamps = {
            name: int(cam_ns[match[i]])
            for name, (cam_ns, match) in tick_images.items()
            if match[i] >= 0
        }
        out.append(
            SampleRecord(
                stamp_ns=tick,
                position=tick_positions[i],
                orientation=tick_orientations[i],
                cmd_v_mps=float(cmd[i, 0]),
                cmd_omega_radps=float(cmd[i, 1]),
                meas_v_mps=float(meas[i, 0]),
                meas_omega_radps=float(meas[i, 1]),
                image_stamps_ns=image_stamps,
            )
        )
    return out


def camera_models(
    path: Path, robot: RobotConfig, streams: Streams, map_name: str,
    map_cameras: tuple[CameraModel, ...],
) -> tuple[list[CameraModel], dict[str, dict[str, object]]]:  # fmt: skip
    """Camera models and where their parameters came from.

    Intrinsics come from the robot config (scaled to the recorded image size) or else from
    CameraInfo; extrinsics from /tf_static when it links the camera's frame to the base frame.
    """
    if not streams.cameras:
        if map_cameras:
            raise RecordingError(
                path,
                f"map {map_name!r} has cameras {[c.name for c in map_cameras]}, so its "
                "nodes need images; ingest this recording without --no-images or into another map",
            )
        return [], {}
    models: list[CameraModel] = []
    notes: dict[str, dict[str, object]] = {}
    for spec in robot.cameras:
        camera = streams.cameras.get(spec.name)
        intrinsics: Intrinsics | None = spec.intrinsics
        source = "robot config"
        if intrinsics is None and camera is not None and camera.info is not None:
            intrinsics, source = camera.info.intrinsics, "camera_info"
        if intrinsics is None:
            raise RecordingError(
                path,
                f"camera {spec.name!r}: no intrinsics in the robot config and no CameraInfo "
                f"on {spec.info_topic!r}",
            )
        T_base_camera = spec.T_base_camera
        extrinsics = "robot config"
        frame_id = camera.frame_id if camera is not None else ""
        if camera is not None and camera.info is not None and camera.info.frame_id:
            frame_id = camera.info.frame_id
        if frame_id and streams.tf_static:
            chained = m.chain_transform(streams.tf_static, robot.base_frame, frame_id)
            if chained is not None:
                T_base_camera, extrinsics = chained, "/tf_static"
        model = spec.model(intrinsics)
        model = replace(model, T_base_camera=T_base_camera)
        if camera is not None and (camera.width, camera.height) != (model.width, model.height):
            if abs(camera.width * model.height - camera.height * model.width) > max(
                model.width, model.height
            ):
                raise RecordingError(
                    path,
                    f"camera {spec.name!r} on {camera.topic!r}: images are "
                    f"{camera.width}x{camera.height} but the intrinsics ({source}) are for "
                    f"{model.width}x{model.height}, another aspect ratio",
                )
            model = model.scaled(camera.width, camera.height)
        models.append(model)
        notes[spec.name] = {
            "intrinsics": source, "extrinsics": extrinsics, "width": model.width,
            "height": model.height,
        }  # fmt: skip
    return models, notes


def clock_disagreements(offsets_s: dict[str, float], gps_topic: str) -> list[str]:
    """Topics whose header clock is more than 1 s off the GPS topic's (both against bag time)."""
    gps_offset = offsets_s.get(gps_topic, 0.0)
    return [
        f"{topic} header stamps are {offset - gps_offset:+.3f} s off the GPS clock ({gps_topic})"
        for topic, offset in offsets_s.items()
        if abs(offset - gps_offset) > 1.0
    ]


def first_usable_fix(streams: Streams, options: IngestOptions) -> GeoOrigin:
    """Where a new map's ENU frame starts: the first fix (in log order) the plan can use."""
    fixes = streams.gps
    check = sync.filter_fixes(
        np.array([f.status for f in fixes], dtype=np.int64),
        np.array([f.lat_deg for f in fixes]),
        np.array([f.lon_deg for f in fixes]),
        np.array([f.alt_m for f in fixes]),
        np.stack([f.variance_m2 for f in fixes]),
        options.max_gps_std_m,
    )
    usable = np.flatnonzero(check.is_valid)
    fix = fixes[int(usable[0])] if len(usable) else next(f for f in fixes if f.has_fix)
    return GeoOrigin(fix.lat_deg, fix.lon_deg, fix.alt_m)
