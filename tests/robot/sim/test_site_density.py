from __future__ import annotations

import pytest

from robot.sim.site import SiteConfig, generate_site, parse_site_name, site_name
from topomap.errors import ConfigError


def test_obstacle_scale_multiplies_obstacles_and_is_named() -> None:
    plain = generate_site(48, SiteConfig(size_x_m=30.0, size_y_m=30.0))
    dense = generate_site(48, SiteConfig(size_x_m=30.0, size_y_m=30.0, obstacle_scale=2.5))
    assert plain.name == "sim-48-30x30"
    assert dense.name == "sim-48-30x30-o2.5"
    assert len(dense.trees) + len(dense.logs) + len(dense.rocks) > 1.8 * (
        len(plain.trees) + len(plain.logs) + len(plain.rocks)
    )


def test_scaled_site_rebuilds_from_its_name() -> None:
    config = SiteConfig(size_x_m=20.0, size_y_m=30.0, obstacle_scale=2.0)
    site = generate_site(49, config)
    seed, parsed = parse_site_name(site.name)
    assert seed == 49 and parsed.obstacle_scale == 2.0
    assert generate_site(seed, parsed).digest() == site.digest()
    assert parse_site_name(site_name(7, 20.0, 20.0))[1].obstacle_scale == 1.0


def test_scale_one_keeps_existing_sites_unchanged() -> None:
    default = generate_site(31, SiteConfig(size_x_m=30.0, size_y_m=30.0))
    explicit = generate_site(31, SiteConfig(size_x_m=30.0, size_y_m=30.0, obstacle_scale=1.0))
    assert default.digest() == explicit.digest()


def test_negative_scale_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"obstacle_scale=-1.0 must be >= 0"):
        SiteConfig(obstacle_scale=-1.0)
