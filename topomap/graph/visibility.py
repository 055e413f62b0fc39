"""Visibility: which end of an edge projects into which camera of the other end."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from topomap.geometry.camera import CameraModel, project_camera
from topomap.graph.values import (
    _CHUNK,
    BoolArray,
    FloatArray,
    IndexArray,
    VisibilityTable,
)


def _sightings(
    viewers: IndexArray,
    targets: IndexArray,
    positions: FloatArray,
    orientations: FloatArray,
    cameras: Sequence[CameraModel],
) -> tuple[VisibilityTable, BoolArray]:
    """Which targets (M,) each viewer (M,) sees: canonical rows, and (M,) seen by any camera.

    ``positions`` (N, 3) and ``orientations`` (N, 4) are indexed by the node indices. Work is
    done in chunks to bound memory.
    """
    seen = np.zeros(len(viewers), dtype=bool)
    parts: list[tuple[IndexArray, IndexArray, IndexArray, FloatArray]] = []
    for start in range(0, len(viewers) if cameras else 0, _CHUNK):
        v = viewers[start : start + _CHUNK]
        t = targets[start : start + _CHUNK]
        projected = _project_quaternion_pairs(positions[v], orientations[v], positions[t], cameras)
        for c, (pixels, visible) in enumerate(projected):
            seen[start : start + len(v)] |= visible
            count = int(visible.sum())
            parts.append((v[visible], np.full(count, c, np.int64), t[visible], pixels[visible]))
    if not parts:
        return VisibilityTable.empty(), seen
    table = VisibilityTable(
        viewer=np.concatenate([p[0] for p in parts]),
        camera=np.concatenate([p[1] for p in parts]),
        target=np.concatenate([p[2] for p in parts]),
        pixel=np.concatenate([p[3] for p in parts]).reshape(-1, 2),
    )
    return table.sorted(), seen


def project_pairs(
    viewer_positions_m: FloatArray,
    R_world_viewer: FloatArray,
    target_positions_m: FloatArray,
    cameras: Sequence[CameraModel],
) -> list[tuple[FloatArray, BoolArray]]:
    """Project each target into each camera of its viewer, vectorised over pairs.

    Equivalent to :func:`topomap.geometry.camera.project` of ``target_positions_m[k]`` with
    ``T_world_robot`` the viewer's pose, for every pair k at once.

    Args:
        viewer_positions_m: (M, 3) viewer positions, map frame.
        R_world_viewer: (M, 3, 3) viewer rotations (of ``T_world_robot``).
        target_positions_m: (M, 3) target positions, map frame.
        cameras: the viewers' cameras.

    Returns:
        One (pixels (M, 2), visible (M,)) per camera.
    """
    d = target_positions_m - viewer_positions_m  # (M, 3) in the world frame
    R = R_world_viewer
    # p_robot = R^T d, written out: element-wise arithmetic is the same for every batch size.
    p_robot = [R[:, 0, k] * d[:, 0] + R[:, 1, k] * d[:, 1] + R[:, 2, k] * d[:, 2] for k in range(3)]
    return _project_robot_points(p_robot, cameras)


def _project_quaternion_pairs(
    viewer_positions_m: FloatArray,
    viewer_orientations_xyzw: FloatArray,
    target_positions_m: FloatArray,
    cameras: Sequence[CameraModel],
) -> list[tuple[FloatArray, BoolArray]]:
    """:func:`project_pairs` with viewer orientations (M, 4) as quaternions x, y, z, w.

    The rotation's entries are formed column by column from the normalised quaternion, which
    is much faster than gathering (M, 3, 3) matrices.
    """
    q = viewer_orientations_xyzw / np.linalg.norm(viewer_orientations_xyzw, axis=1)[:, None]
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    d = target_positions_m - viewer_positions_m  # (M, 3) in the world frame
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
    # p_robot = R^T d, with R the rotation matrix of q: p_robot[k] = sum_j R[j, k] d[j].
    p_robot = [
        (1.0 - 2.0 * (yy + zz)) * dx + 2.0 * (xy + zw) * dy + 2.0 * (xz - yw) * dz,
        2.0 * (xy - zw) * dx + (1.0 - 2.0 * (xx + zz)) * dy + 2.0 * (yz + xw) * dz,
        2.0 * (xz + yw) * dx + 2.0 * (yz - xw) * dy + (1.0 - 2.0 * (xx + yy)) * dz,
    ]
    return _project_robot_points(p_robot, cameras)


def _project_robot_points(
    p_robot: list[FloatArray], cameras: Sequence[CameraModel]
) -> list[tuple[FloatArray, BoolArray]]:
    """Project points given as x, y, z columns (M,) in base_link into each camera."""
    out: list[tuple[FloatArray, BoolArray]] = []
    p_camera = np.empty((len(p_robot[0]), 3))
    for camera in cameras:
        # p_camera = R_base_camera^T (p_robot - t_base_camera), written out.
        R_bc, t_bc = camera.T_base_camera[:3, :3], camera.T_base_camera[:3, 3]
        q = [p_robot[j] - t_bc[j] for j in range(3)]
        for k in range(3):
            p_camera[:, k] = q[0] * R_bc[0, k] + q[1] * R_bc[1, k] + q[2] * R_bc[2, k]
        out.append(project_camera(camera, p_camera))
    return out
