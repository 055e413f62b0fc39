"""WGS84 latitude/longitude/altitude <-> a local East-North-Up frame anchored at a map origin.

Uses pyproj's exact geocentric pipeline (WGS84 ellipsoid -> ECEF -> topocentric ENU), which
works offline and round-trips to well below a millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pyproj import Transformer

from topomap.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The WGS84 point where a map's ENU frame has its origin."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    """Ellipsoidal height."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ConfigError(f"origin latitude {self.lat_deg!r} must be within [-90, 90] deg")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ConfigError(f"origin longitude {self.lon_deg!r} must be within [-180, 180] deg")
        if not math.isfinite(self.alt_m):
            raise ConfigError(f"origin altitude {self.alt_m!r} must be finite")


@dataclass(frozen=True)
class LocalFrame:
    """Converts between WGS84 and the ENU frame of ``origin`` (x east, y north, z up, metres)."""

    origin: GeoOrigin
    _forward: Transformer = field(init=False, repr=False, compare=False)
    _inverse: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        o = self.origin
        pipeline = (
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={o.lat_deg!r} +lon_0={o.lon_deg!r} "
            f"+h_0={o.alt_m!r}"
        )
        forward = Transformer.from_pipeline(pipeline)
        object.__setattr__(self, "_forward", forward)
        object.__setattr__(self, "_inverse", forward)

    def to_enu(
        self, lat_deg: FloatArray | float, lon_deg: FloatArray | float, alt_m: FloatArray | float
    ) -> FloatArray:
        """ENU positions (N, 3), or (3,) for scalars, of WGS84 coordinates."""
        e, n, u = self._forward.transform(
            np.asarray(lon_deg, dtype=np.float64),
            np.asarray(lat_deg, dtype=np.float64),
            np.asarray(alt_m, dtype=np.float64),
        )
        return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)

    def to_wgs84(self, enu: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Latitude (deg), longitude (deg) and ellipsoidal height (m) of ENU points (N, 3)."""
        points = np.asarray(enu, dtype=np.float64)
        lon, lat, alt = self._inverse.transform(
            points[..., 0], points[..., 1], points[..., 2], direction="INVERSE"
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)
