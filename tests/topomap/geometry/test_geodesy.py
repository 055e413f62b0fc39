from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import ConfigError
from topomap.geometry.geodesy import GeoOrigin, LocalFrame


@settings(max_examples=50, deadline=None)
@given(
    lat=st.floats(-85, 85),
    lon=st.floats(-179, 179),
    alt=st.floats(-100, 3000),
)
def test_enu_round_trip_is_sub_millimetre(lat: float, lon: float, alt: float) -> None:
    frame = LocalFrame(GeoOrigin(lat, lon, alt))
    rng = np.random.default_rng(0)
    enu = rng.uniform(-2000, 2000, (200, 3)) * [1, 1, 0.05]
    back = frame.to_enu(*frame.to_wgs84(enu))
    assert np.abs(back - enu).max() < 1e-3


def test_origin_is_zero_and_north_is_plus_y() -> None:
    frame = LocalFrame(GeoOrigin(45.535, -73.15, 100.0))
    np.testing.assert_allclose(frame.to_enu(45.535, -73.15, 100.0), [0, 0, 0], atol=1e-6)
    north = frame.to_enu(45.536, -73.15, 100.0)
    # One thousandth of a degree of latitude is about 111 m at 45 degrees.
    assert abs(north[0]) < 1e-6
    assert 110.0 < north[1] < 112.0
    east = frame.to_enu(45.535, -73.149, 100.0)
    assert 77.0 < east[0] < 79.0


def test_bad_origin_is_named() -> None:
    with pytest.raises(ConfigError, match="origin latitude 95"):
        GeoOrigin(95.0, 0.0)
