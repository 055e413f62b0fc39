"""A site as a top-down picture (terrain, obstacles, ground truth) and as a GeoJSON outline."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import numpy.typing as npt

from robot.sim.site import Site
from robot.sim.truth import Hazard, TruthGrid
from topomap.geometry.geodesy import LocalFrame

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_HAZARD_RGB = {
    Hazard.OBSTACLE: (0.55, 0.1, 0.1),
    Hazard.WATER: (0.15, 0.35, 0.75),
    Hazard.SLOPE: (0.9, 0.55, 0.1),
}


def site_picture_rgb(site: Site, truth: TruthGrid) -> npt.NDArray[np.uint8]:
    """(ny, nx, 3) top-down image, north up: shaded terrain, hazards, unsafe margins."""
    h = site.heights_m
    gy, gx = np.gradient(h, site.cell_m)
    light = np.array([-1.0, 1.0, 1.5]) / np.linalg.norm([-1.0, 1.0, 1.5])
    normal = np.stack([-gx, -gy, np.ones_like(h)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    shade = np.clip(normal @ light, 0.0, 1.0)
    span = max(float(h.max() - h.min()), 1e-6)
    tint = (h - h.min()) / span
    rgb = np.stack([0.35 + 0.25 * tint, 0.45 + 0.2 * tint, 0.25 + 0.1 * tint], axis=-1)
    rgb *= (0.55 + 0.45 * shade)[..., None]
    unsafe = ~truth.traversable & (truth.hazard == Hazard.NONE)
    rgb[unsafe] = 0.6 * rgb[unsafe] + 0.4 * np.array([0.95, 0.8, 0.8])
    for hazard, colour in _HAZARD_RGB.items():
        rgb[truth.hazard == hazard] = colour
    gxs, gys = site.grid_xy()
    for b in site.brush:
        inside = np.hypot(gxs - b.x_m, gys - b.y_m) <= b.radius_m
        rgb[inside & truth.traversable] = 0.5 * rgb[inside & truth.traversable] + 0.5 * np.array(
            [0.3, 0.75, 0.25]
        )
    image: npt.NDArray[np.uint8] = (np.clip(rgb, 0.0, 1.0) * 255).astype(np.uint8)[::-1]
    return np.ascontiguousarray(image)  # row 0 is north


def save_site_picture(
    site: Site,
    truth: TruthGrid,
    path: Path,
    trajectory_xy: FloatArray | None = None,
    pixels_per_m: float = 20.0,
) -> Path:
    """Write the site as a PNG at ``path``; ``trajectory_xy`` (N, 2) is drawn in white."""
    import cv2

    rgb = site_picture_rgb(site, truth)
    scale = pixels_per_m * site.cell_m
    size = (round(rgb.shape[1] * scale), round(rgb.shape[0] * scale))
    bgr = cv2.resize(np.ascontiguousarray(rgb[..., ::-1]), size, interpolation=cv2.INTER_NEAREST)
    if trajectory_xy is not None and len(trajectory_xy) > 1:
        px = np.asarray(trajectory_xy, dtype=np.float64) * pixels_per_m
        px[:, 1] = size[1] - 1 - px[:, 1]
        cv2.polylines(bgr, [np.rint(px).astype(np.int32)], False, (255, 255, 255), 2, cv2.LINE_AA)
        start = tuple(int(v) for v in np.rint(px[0]))
        cv2.circle(bgr, start, 5, (0, 200, 255), -1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), bgr):
        raise OSError(f"could not write {path}")
    return path


def site_geojson(site: Site) -> dict[str, object]:
    """The site's outline and obstacles as a GeoJSON FeatureCollection in WGS84 (fake frame)."""
    frame = LocalFrame(site.origin)

    def lonlat(points_xy: FloatArray) -> list[list[float]]:
        xy = np.atleast_2d(points_xy)
        z = site.height_at(xy)
        lat, lon, _ = frame.to_wgs84(np.column_stack([xy, z]))
        return [
            [float(a), float(b)]
            for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)
        ]

    sx, sy = site.size_x_m, site.size_y_m
    ring = lonlat(np.array([[0, 0], [sx, 0], [sx, sy], [0, sy], [0, 0]], dtype=np.float64))
    features: list[dict[str, object]] = [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [ring]},
            "properties": {
                "kind": "site",
                "name": site.name,
                "size_m": [sx, sy],
                "seed": site.seed,
            },
        }
    ]

    def point(kind: str, x: float, y: float, radius: float) -> dict[str, object]:
        return {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": lonlat(np.array([x, y]))[0]},
            "properties": {"kind": kind, "radius_m": radius},
        }

    features += [point("tree", t.x_m, t.y_m, t.radius_m) for t in site.trees]
    features += [point("rock", r.x_m, r.y_m, r.radius_m) for r in site.rocks]
    features += [point("water", w.x_m, w.y_m, w.radius_m) for w in site.water]
    features += [
        {
            "type": "Feature",
            "geometry": {
                "type": "LineString",
                "coordinates": lonlat(np.array([[g.x0_m, g.y0_m], [g.x1_m, g.y1_m]])),
            },
            "properties": {"kind": "log", "radius_m": g.radius_m},
        }
        for g in site.logs
    ]
    return {"type": "FeatureCollection", "features": features}


def save_site_geojson(site: Site, path: Path) -> Path:
    """Write :func:`site_geojson` to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(site_geojson(site), indent=1) + "\n", encoding="utf-8")
    return path
