from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from robot.sim.picture import save_site_geojson, save_site_picture, site_picture_rgb
from robot.sim.site import SiteConfig, generate_site
from robot.sim.truth import Hazard, compute_truth
from topomap.geometry.geodesy import LocalFrame


def test_site_picture_marks_hazards_north_up(tmp_path: Path) -> None:
    site = next(s for s in (generate_site(k, SiteConfig(12.0, 10.0)) for k in range(30)) if s.water)
    truth = compute_truth(site)
    rgb = site_picture_rgb(site, truth)
    assert rgb.shape == (*site.heights_m.shape, 3)
    rows, cols = np.nonzero(truth.hazard == Hazard.WATER)
    # Row 0 of the picture is the site's north edge.
    assert tuple(rgb[rgb.shape[0] - 1 - rows[0], cols[0]]) == (38, 89, 191)
    path = save_site_picture(site, truth, tmp_path / "site.png", np.array([[6.0, 5.0], [8.0, 7.0]]))
    image = cv2.imread(str(path))
    assert image is not None
    assert image.shape == (202, 242, 3)  # 2 px per 0.1 m vertex


def test_site_geojson_outline_is_in_wgs84(tmp_path: Path) -> None:
    site = generate_site(1, SiteConfig(12.0, 10.0))
    data = json.loads(save_site_geojson(site, tmp_path / "site.geojson").read_text())
    outline = data["features"][0]
    assert outline["properties"]["name"] == "sim-1-12x10"
    ring = np.array(outline["geometry"]["coordinates"][0])
    assert ring.shape == (5, 2)
    enu = LocalFrame(site.origin).to_enu(ring[:, 1], ring[:, 0], np.zeros(5))
    np.testing.assert_allclose(enu[2, :2], [12.0, 10.0], atol=0.01)
    kinds = {f["properties"]["kind"] for f in data["features"]}
    assert "tree" in kinds
