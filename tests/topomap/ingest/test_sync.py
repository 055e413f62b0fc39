from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.geometry.frames import quaternion_from_yaw, yaw_from_quaternion
from topomap.geometry.geodesy import GeoOrigin, LocalFrame
from topomap.graph import select_nodes
from topomap.ingest import sync

stamps = st.lists(st.integers(0, 10_000), min_size=0, max_size=40)


@given(stamps, stamps, st.integers(0, 500))
def test_match_nearest_agrees_with_brute_force(
    queries: list[int], images: list[int], tolerance: int
) -> None:
    query = np.array(queries, dtype=np.int64)
    image = np.array(images, dtype=np.int64)
    got = sync.match_nearest(query, image, tolerance)
    for q, index in zip(queries, got.tolist(), strict=True):
        candidates = [(abs(s - q), s, i) for i, s in enumerate(images) if abs(s - q) <= tolerance]
        if not candidates:
            assert index == -1
        else:
            best = min(candidates)
            assert index >= 0 and (abs(images[index] - q), images[index]) == best[:2]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.floats(0.3, 2.0),
    st.integers(0, 60),
)
def test_online_selector_matches_batch_selection(
    seed: int, speed_mps: float, drop_pct: int
) -> None:
    """Fed in log order with images arriving within the lookahead, it picks what the batch picks."""
    rng = np.random.default_rng(seed)
    gps_ns = np.arange(0, 20_000_000_000, 100_000_000, dtype=np.int64)  # 10 Hz for 20 s
    heading = np.cumsum(rng.normal(0, 0.2, len(gps_ns)))
    step = speed_mps * 0.1 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = np.cumsum(step, axis=0)
    cameras = ("left", "front")
    image_ns = {}
    for name in cameras:
        stamps_ns = np.arange(0, 20_000_000_000, 200_000_000, dtype=np.int64)
        stamps_ns = stamps_ns + rng.integers(-30_000_000, 30_000_000, len(stamps_ns))
        keep = rng.random(len(stamps_ns)) * 100 >= drop_pct
        image_ns[name] = stamps_ns[keep]
    tolerance_ns = 100_000_000
    # Batch: the pipeline's rule.
    matches = {n: sync.match_nearest(gps_ns, s, tolerance_ns) for n, s in image_ns.items()}
    eligible = np.all([m >= 0 for m in matches.values()], axis=0)
    positions = np.column_stack([xy, np.zeros(len(xy))])
    nodes = select_nodes(positions, 1.0, eligible)
    expected = sorted((n, int(matches[n][k])) for k in nodes for n in cameras)
    # Online: messages in log order (images logged 50 ms after their stamp).
    selector = sync.OnlineNodeSelector(cameras, 1.0, tolerance_ns, tolerance_ns + 1_000_000_000)
    events = [(int(t), 0, i) for i, t in enumerate(gps_ns)]
    events += [
        (int(t) + 50_000_000, 1 + c, i)
        for c, n in enumerate(cameras)
        for i, t in enumerate(image_ns[n])
    ]
    picked = []
    for log_ns, kind, i in sorted(events):
        picked += selector.advance(log_ns)
        if kind == 0:
            selector.add_fix(int(gps_ns[i]), float(xy[i, 0]), float(xy[i, 1]), log_ns)
        else:
            name = cameras[kind - 1]
            selector.add_image(name, i, int(image_ns[name][i]), log_ns)
    picked += selector.finish()
    assert sorted(picked) == expected


def test_filter_fixes_counts_each_reason() -> None:
    status = np.array([0, -1, 0, 2, 0])
    lat = np.array([45.0, 45.0, np.nan, 45.0, 45.0])
    lon = np.full(5, -73.0)
    alt = np.zeros(5)
    variance = np.array([[1, 1, 1], [1, 1, 1], [1, 1, 1], [400, 1, 1], [np.nan] * 3], float)
    result = sync.filter_fixes(status, lat, lon, alt, variance, 10.0)
    assert result.is_valid.tolist() == [True, False, False, False, True]
    assert result.skipped == {
        "no fix (status < 0)": 1,
        "NaN or infinite coordinates": 1,
        "horizontal std above 10 m": 1,
    }
    for i in range(5):
        assert (
            sync.is_fix_usable(int(status[i]), lat[i], lon[i], alt[i], variance[i], 10.0)
            == result.is_valid[i]
        )


def test_track_yaw_follows_a_circle_and_holds_when_stopped() -> None:
    angle = np.linspace(0, np.pi, 200)
    circle = np.column_stack([5 * np.sin(angle), 5 * (1 - np.cos(angle)), np.zeros(200)])
    stopped = np.repeat(circle[-1:], 20, axis=0)
    yaw, measured = sync.track_yaw(np.concatenate([circle, stopped]))
    assert measured[:200].all()
    # Centred chords follow the tangent (one-sided ones at the ends are 0.025 rad off).
    np.testing.assert_allclose(np.cos(yaw[10:190] - angle[10:190]), 1.0, atol=1e-5)
    # Standing still, the heading stays that of the end of the circle.
    np.testing.assert_allclose(np.cos(yaw[-20:] - angle[-1]), 1.0, atol=1e-3)
    assert sync.track_yaw(np.zeros((5, 3)))[1].tolist() == [False] * 5


def test_track_speed_of_a_uniform_drive() -> None:
    t = np.arange(0, 10**9 * 5, 10**8, dtype=np.int64)
    positions = np.column_stack([1.5 * t / 1e9, np.zeros(len(t)), np.zeros(len(t))])
    np.testing.assert_allclose(sync.track_speed(t, positions), 1.5)


def test_align_yaw_offset_recovers_a_rotation() -> None:
    rng = np.random.default_rng(1)
    reference = rng.uniform(-np.pi, np.pi, 100)
    source = sync.wrap_angle(reference - 2.5 + rng.normal(0, 0.01, 100))  # type: ignore[attr-defined]
    offset = sync.align_yaw_offset(source, reference, np.ones(100, bool))
    assert offset == pytest.approx(2.5, abs=0.01)
    turned = sync.rotate_yaw(quaternion_from_yaw(source), offset)
    np.testing.assert_allclose(np.cos(yaw_from_quaternion(turned) - reference), 1.0, atol=1e-3)


def test_base_positions_undo_the_antenna_lever_arm() -> None:
    yaw = np.array([0.0, np.pi / 2])
    antenna = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    base = sync.base_positions(antenna, quaternion_from_yaw(yaw), np.array([0.5, 0.0, 1.0]))
    np.testing.assert_allclose(base, [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]], atol=1e-12)


def test_interpolation_and_hold() -> None:
    t = np.array([0, 10, 20], dtype=np.int64)
    p = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0]], float)
    np.testing.assert_allclose(
        sync.interpolate_positions(t, p, np.array([5, 15, 30])),
        [[5, 0, 0], [10, 5, 0], [10, 10, 0]],
    )
    q = quaternion_from_yaw(np.array([0.0, 1.0, 2.0]))
    mid = sync.interpolate_orientations(t, q, np.array([5, 25]))
    np.testing.assert_allclose(yaw_from_quaternion(mid), [0.5, 2.0], atol=1e-9)
    held = sync.hold_last(t, np.array([[1.0], [2.0], [3.0]]), np.array([-1, 12, 40]), 15)
    assert held[:, 0].tolist() == [0.0, 2.0, 0.0]
    assert sync.control_ticks(0, 1_000_000_000, 5.0).tolist() == [
        0,
        200_000_000,
        400_000_000,
        600_000_000,
        800_000_000,
        1_000_000_000,
    ]


def test_clock_offset_is_the_median_difference() -> None:
    log = np.arange(0, 100, 10, dtype=np.int64) + 10**18
    header = log - 24_796_800 * 10**9
    header[3] += 10**9  # one late stamp does not move the median
    assert sync.clock_offset_ns(header, log) == -24_796_800 * 10**9


@given(st.floats(-0.01, 0.01), st.floats(-0.01, 0.01), st.floats(-np.pi, np.pi))
def test_tangent_plane_distances_agree_with_enu(dlat: float, dlon: float, bearing: float) -> None:
    """Within ~1 km of the origin, 1 m steps measure the same to 2e-4 relative."""
    origin = GeoOrigin(45.5, -73.6, 30.0)
    plane = sync.TangentPlane(origin.lat_deg, origin.lon_deg)
    frame = LocalFrame(origin)
    lat, lon = 45.5 + dlat, -73.6 + dlon
    lat2 = lat + np.cos(bearing) / 111_000.0
    lon2 = lon + np.sin(bearing) / 78_000.0
    exact = frame.to_enu(np.array([lat, lat2]), np.array([lon, lon2]), np.array([30.0, 30.0]))
    a, b = plane.to_east_north(lat, lon), plane.to_east_north(lat2, lon2)
    d_exact = float(np.hypot(*(exact[1, :2] - exact[0, :2])))
    d_plane = float(np.hypot(b[0] - a[0], b[1] - a[1]))
    assert abs(d_plane - d_exact) <= 2e-4 * d_exact
