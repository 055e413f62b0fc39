"""Pure alignment of decoded sensor streams: GPS to ENU poses, headings, images, 5 Hz ticks.

Everything here takes numpy arrays of values already decoded from a recording and returns
arrays; nothing reads files. Stamps are int64 nanoseconds on the header clock.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation, Slerp

from topomap.geometry.frames import quaternion_from_yaw, rotation_from_quaternion, wrap_angle

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

TRACK_BASELINE_M = 0.5
"""Travel over which the GPS track's heading is measured (shorter steps are mostly jitter)."""


class HeadingSource(Enum):
    """Where node orientations came from."""

    IMU = "imu"
    """sensor_msgs/Imu orientation, taken as the base's rotation in ENU (REP 145)."""
    ODOM = "odom"
    """nav_msgs/Odometry orientation, its yaw aligned to the GPS track."""
    GPS_TRACK = "gps-track"
    """Direction of travel of the GPS track (no IMU or odometry in the recording)."""


@dataclass(frozen=True, slots=True)
class FixFilter:
    """Which GPS fixes are usable, and why the others were skipped."""

    is_valid: BoolArray
    """(T,) True for fixes to use."""
    skipped: dict[str, int]
    """Reason -> number of fixes skipped for it (zero counts left out)."""


def filter_fixes(
    status: IntArray,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    alt_m: FloatArray,
    variance_m2: FloatArray,
    max_horizontal_std_m: float,
) -> FixFilter:
    """Drop fixes without a fix (status < 0), with NaN coordinates, or too uncertain.

    Args:
        status: (T,) NavSatStatus codes.
        lat_deg: (T,) latitudes.
        lon_deg: (T,) longitudes.
        alt_m: (T,) altitudes.
        variance_m2: (T, 3) east/north/up variances, NaN when the receiver gave none (kept).
        max_horizontal_std_m: Largest accepted sqrt(max(var_e, var_n)).
    """
    no_fix = status < 0
    not_finite = ~no_fix & ~(np.isfinite(lat_deg) & np.isfinite(lon_deg) & np.isfinite(alt_m))
    horizontal = np.sqrt(
        np.nanmax(np.where(np.isnan(variance_m2[:, :2]), 0.0, variance_m2[:, :2]), axis=1)
    )
    too_uncertain = ~no_fix & ~not_finite & (horizontal > max_horizontal_std_m)
    skipped = {
        "no fix (status < 0)": int(no_fix.sum()),
        "NaN or infinite coordinates": int(not_finite.sum()),
        f"horizontal std above {max_horizontal_std_m:g} m": int(too_uncertain.sum()),
    }
    return FixFilter(
        is_valid=~(no_fix | not_finite | too_uncertain),
        skipped={reason: n for reason, n in skipped.items() if n},
    )


def is_fix_usable(
    fix_status: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    variance_m2: FloatArray,
    max_horizontal_std_m: float,
) -> bool:
    """:func:`filter_fixes` for one fix (variance (3,)), without array overhead."""
    if fix_status < 0 or not (
        math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)
    ):
        return False
    var_e, var_n = float(variance_m2[0]), float(variance_m2[1])
    var_e = 0.0 if math.isnan(var_e) else var_e
    var_n = 0.0 if math.isnan(var_n) else var_n
    return math.sqrt(max(var_e, var_n, 0.0)) <= max_horizontal_std_m


class TangentPlane:
    """Fast approximate east/north (m) near an origin, from WGS84 radii of curvature there.

    For prediction only (:class:`OnlineNodeSelector`): within a few km its distances between
    nearby points agree with the exact ENU of :class:`~topomap.geometry.geodesy.LocalFrame` to
    about 1e-4 relative.
    """

    _A_M = 6378137.0
    _E2 = 6.69437999014e-3

    def __init__(self, lat_deg: float, lon_deg: float) -> None:
        phi = math.radians(lat_deg)
        w = math.sqrt(1.0 - self._E2 * math.sin(phi) ** 2)
        self.lat0, self.lon0 = lat_deg, lon_deg
        self.m_per_deg_north = math.radians(1.0) * self._A_M * (1.0 - self._E2) / w**3
        self.m_per_deg_east = math.radians(1.0) * self._A_M / w * math.cos(phi)

    def to_east_north(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(east_m, north_m) of a WGS84 point."""
        return (
            (lon_deg - self.lon0) * self.m_per_deg_east,
            (lat_deg - self.lat0) * self.m_per_deg_north,
        )


def interpolate_positions(
    stamps_ns: IntArray, positions: FloatArray, query_ns: IntArray
) -> FloatArray:
    """Positions (Q, 3) at ``query_ns`` (Q,), linear between samples (T,), (T, 3), held at ends."""
    t = (stamps_ns - stamps_ns[0]).astype(np.float64)
    q = (query_ns - stamps_ns[0]).astype(np.float64)
    return np.stack([np.interp(q, t, positions[:, axis]) for axis in range(3)], axis=-1)


def interpolate_orientations(
    stamps_ns: IntArray, orientations_xyzw: FloatArray, query_ns: IntArray
) -> FloatArray:
    """Quaternions (Q, 4) at ``query_ns`` (Q,): slerp between samples (T,), (T, 4), ends held."""
    if len(stamps_ns) == 1:
        return np.repeat(orientations_xyzw[:1], len(query_ns), axis=0)
    order = np.argsort(stamps_ns, kind="stable")
    stamps, unique_at = np.unique(stamps_ns[order], return_index=True)
    rotations = Rotation.from_quat(orientations_xyzw[order][unique_at])
    if len(stamps) == 1:
        return np.repeat(rotations.as_quat(canonical=True)[None], len(query_ns), axis=0)
    t = (stamps - stamps[0]).astype(np.float64)
    q = np.clip((query_ns - stamps[0]).astype(np.float64), t[0], t[-1])
    out: FloatArray = Slerp(t, rotations)(q).as_quat(canonical=True)
    return out


def track_yaw(
    positions: FloatArray, baseline_m: float = TRACK_BASELINE_M
) -> tuple[FloatArray, BoolArray]:
    """Heading of travel along a track of positions (T, 3), ENU.

    Each sample's heading is that of a centred chord: from the last earlier sample at least
    ``baseline_m / 2`` away (horizontally) to the first later one as far, which on a circle is
    the tangent, unbiased by the turn. At the ends of the track a one-sided chord is used.
    Samples with neither keep the last heading found (the robot stands still).

    Returns:
        yaw (T,) rad counter-clockwise from east, and (T,) True where it was measured
        (False where it was carried over, or 0 if the track never moves).
    """
    n = len(positions)
    yaw = np.zeros(n)
    measured = np.zeros(n, dtype=bool)
    if n < 2:
        return yaw, measured
    xy = positions[:, :2]
    half = baseline_m / 2.0
    # travelled[i] is the path length up to i; chords are never longer than the path.
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    ahead_from = np.searchsorted(travelled, travelled + half, side="left")
    behind_from = np.searchsorted(travelled, travelled - half, side="right") - 1

    def chord(i: int, a: int, b: int) -> bool:
        delta = xy[b] - xy[a]
        yaw[i] = np.arctan2(delta[1], delta[0])
        return True

    for i in range(n):
        j = int(ahead_from[i])
        while j < n and np.hypot(*(xy[j] - xy[i])) < half:
            j += 1
        k = int(behind_from[i])
        while k >= 0 and np.hypot(*(xy[k] - xy[i])) < half:
            k -= 1
        if j < n and k >= 0:
            measured[i] = chord(i, k, j)
        elif j < n:
            measured[i] = chord(i, i, j)
        elif k >= 0:
            measured[i] = chord(i, k, i)
    if measured.any():
        index = np.where(measured, np.arange(n), -1)
        last = np.maximum.accumulate(index)
        first = int(np.argmax(measured))
        last[last < 0] = first
        yaw = yaw[last]
    return yaw, measured


def track_speed(stamps_ns: IntArray, positions: FloatArray) -> FloatArray:
    """Horizontal speed (T,) m/s at each sample of a track, by centred differences."""
    if len(stamps_ns) < 2:
        return np.zeros(len(stamps_ns))
    t_s = (stamps_ns - stamps_ns[0]).astype(np.float64) / 1e9
    if np.any(np.diff(t_s) <= 0):
        t_s = t_s + np.arange(len(t_s)) * 1e-9  # repeated stamps: keep the gradient finite
    velocity = np.gradient(positions[:, :2], t_s, axis=0)
    speed: FloatArray = np.hypot(velocity[:, 0], velocity[:, 1])
    return speed


def align_yaw_offset(
    source_yaw: FloatArray, reference_yaw: FloatArray, is_used: BoolArray
) -> float:
    """Rotation (rad) best turning ``source_yaw`` (T,) into ``reference_yaw`` (T,) at ``is_used``.

    A circular mean of the differences; 0 when no sample is used.
    """
    if not is_used.any():
        return 0.0
    diff = wrap_angle(reference_yaw[is_used] - source_yaw[is_used])
    return float(np.arctan2(np.sin(diff).mean(), np.cos(diff).mean()))


def rotate_yaw(orientations_xyzw: FloatArray, yaw_rad: float) -> FloatArray:
    """Quaternions (T, 4) turned by ``yaw_rad`` about the world's z axis."""
    turned: FloatArray = (
        Rotation.from_quat(quaternion_from_yaw(yaw_rad)) * Rotation.from_quat(orientations_xyzw)
    ).as_quat(canonical=True)
    return turned


def base_positions(
    antenna_positions: FloatArray, orientations_xyzw: FloatArray, antenna_m: FloatArray
) -> FloatArray:
    """base_link positions (T, 3) from antenna positions (T, 3), base orientations (T, 4).

    ``antenna_m`` (3,) is the antenna in base_link: p_antenna = p_base + R_world_base @ antenna_m.
    """
    R = rotation_from_quaternion(orientations_xyzw).reshape(-1, 3, 3)  # (T, 3, 3)
    offsets: FloatArray = np.einsum("tij,j->ti", R, antenna_m)
    return antenna_positions - offsets


def match_nearest(query_ns: IntArray, stamps_ns: IntArray, tolerance_ns: int) -> IntArray:
    """For each query (Q,), the index into ``stamps_ns`` (M,) of the nearest stamp, or -1.

    ``stamps_ns`` need not be sorted. A stamp matches when it is at most ``tolerance_ns`` away;
    ties go to the earlier stamp.
    """
    out = np.full(len(query_ns), -1, dtype=np.int64)
    if len(stamps_ns) == 0 or len(query_ns) == 0:
        return out
    order = np.argsort(stamps_ns, kind="stable")
    sorted_ns = stamps_ns[order]
    right = np.clip(np.searchsorted(sorted_ns, query_ns, side="left"), 0, len(sorted_ns) - 1)
    left = np.clip(right - 1, 0, len(sorted_ns) - 1)
    d_left = np.abs(query_ns - sorted_ns[left])
    d_right = np.abs(sorted_ns[right] - query_ns)
    best = np.where(d_left <= d_right, left, right)
    distance = np.minimum(d_left, d_right)
    ok = distance <= tolerance_ns
    out[ok] = order[best[ok]]
    return out


def control_ticks(start_ns: int, end_ns: int, rate_hz: float) -> IntArray:
    """Stamps (F,) of a ``rate_hz`` clock from ``start_ns`` up to and including ``end_ns``."""
    if end_ns < start_ns:
        return np.zeros(0, dtype=np.int64)
    period_ns = round(1e9 / rate_hz)
    return np.arange(start_ns, end_ns + 1, period_ns, dtype=np.int64)


def hold_last(
    stamps_ns: IntArray, values: FloatArray, query_ns: IntArray, max_age_ns: int
) -> FloatArray:
    """Zero-order hold: the latest value (T, ...) at or before each query (Q,), 0 when too old."""
    out = np.zeros((len(query_ns), *values.shape[1:]))
    if len(stamps_ns) == 0:
        return out
    order = np.argsort(stamps_ns, kind="stable")
    sorted_ns = stamps_ns[order]
    index = np.searchsorted(sorted_ns, query_ns, side="right") - 1
    ok = index >= 0
    ok[ok] &= (query_ns[ok] - sorted_ns[index[ok]]) <= max_age_ns
    out[ok] = values[order[index[ok]]]
    return out


def clock_offset_ns(header_ns: IntArray, log_ns: IntArray) -> int:
    """Median of header stamp minus log time (ns): how far a topic's stamps are from bag time."""
    if len(header_ns) == 0:
        return 0
    return int(np.median(header_ns - log_ns))


def speeds_from_track(
    stamps_ns: IntArray, positions: FloatArray, yaw_rad: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Forward speed (T,) m/s and yaw rate (T,) rad/s by finite differences along a track."""
    n = len(stamps_ns)
    if n < 2:
        return np.zeros(n), np.zeros(n)
    dt = np.diff(stamps_ns).astype(np.float64) / 1e9
    dt[dt <= 0] = np.nan
    step = np.diff(positions[:, :2], axis=0)
    heading = np.stack([np.cos(yaw_rad[:-1]), np.sin(yaw_rad[:-1])], axis=-1)
    v = np.einsum("ti,ti->t", step, heading) / dt
    omega = wrap_angle(np.diff(yaw_rad)) / dt
    v_out = np.nan_to_num(np.concatenate([v, v[-1:]]))
    omega_out = np.nan_to_num(np.concatenate([omega, omega[-1:]]))
    return v_out, omega_out


class OnlineNodeSelector:
    """A causal twin of :func:`topomap.graph.select_nodes` for one pass over a recording.

    Fed GPS positions and image stamps in log-time order, it decides a fix once the log has
    moved ``lookahead_ns`` past it (so its images within tolerance have arrived), with the
    batch rule: the first eligible fix (every camera has an image within tolerance) at least
    ``spacing_m`` (horizontally) from the last node. The images it picks are the nearest within
    tolerance, ties to the earlier stamp, as :func:`match_nearest` picks them. It only predicts:
    the ingest keeps and decodes the picked images during the pass, and still checks them
    against the batch plan made from all the data.
    """

    def __init__(
        self, cameras: Sequence[str], spacing_m: float, tolerance_ns: int, lookahead_ns: int
    ) -> None:
        self.cameras = tuple(cameras)
        self.spacing_sq = spacing_m * spacing_m
        self.tolerance_ns = tolerance_ns
        self.lookahead_ns = lookahead_ns
        self._fixes: deque[tuple[int, int, float, float]] = deque()
        """Undecided fixes: (log_ns, stamp_ns, east_m, north_m)."""
        self._images: dict[str, deque[tuple[int, int, int]]] = {c: deque() for c in cameras}
        """Recent images per camera: (stamp_ns, ordinal, log_ns)."""
        self._last_xy: tuple[float, float] | None = None

    def add_image(self, camera: str, ordinal: int, stamp_ns: int, log_ns: int) -> None:
        """An image of ``camera`` (its ``ordinal``-th message) arrived."""
        images = self._images[camera]
        images.append((stamp_ns, ordinal, log_ns))
        horizon = log_ns - 2 * self.lookahead_ns - self.tolerance_ns
        while images[0][2] < horizon:
            images.popleft()

    def add_fix(self, stamp_ns: int, east_m: float, north_m: float, log_ns: int) -> None:
        """A valid GPS fix arrived (position in the map frame)."""
        self._fixes.append((log_ns, stamp_ns, east_m, north_m))

    def advance(self, log_ns: int) -> list[tuple[str, int]]:
        """Decide the fixes the log has moved past; (camera, ordinal) of the images picked."""
        fixes = self._fixes
        if not fixes or fixes[0][0] > log_ns - self.lookahead_ns:
            return []
        picked: list[tuple[str, int]] = []
        while fixes and fixes[0][0] <= log_ns - self.lookahead_ns:
            picked += self._decide(fixes.popleft())
        return picked

    def finish(self) -> list[tuple[str, int]]:
        """Decide every remaining fix (the recording ended)."""
        picked: list[tuple[str, int]] = []
        while self._fixes:
            picked += self._decide(self._fixes.popleft())
        return picked

    def _decide(self, fix: tuple[int, int, float, float]) -> list[tuple[str, int]]:
        _, stamp_ns, east, north = fix
        if self._last_xy is not None:
            de, dn = east - self._last_xy[0], north - self._last_xy[1]
            if de * de + dn * dn < self.spacing_sq:
                return []
        picks = []
        for camera in self.cameras:
            best: tuple[int, int, int] | None = None
            for image_stamp, ordinal, _ in self._images[camera]:
                distance = abs(image_stamp - stamp_ns)
                if distance <= self.tolerance_ns and (
                    best is None or (distance, image_stamp) < (best[0], best[1])
                ):
                    best = (distance, image_stamp, ordinal)
            if best is None:
                return []
            picks.append((camera, best[2]))
        self._last_xy = (east, north)
        return picks
