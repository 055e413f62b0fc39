from __future__ import annotations

import numpy as np
import pytest

from robot.sim.site import SiteConfig, generate_site, parse_size
from robot.sim.truth import compute_truth
from topomap.errors import ConfigError


def test_same_seed_gives_the_same_site_bit_for_bit() -> None:
    a = generate_site(7)
    b = generate_site(7)
    assert a.digest() == b.digest()
    assert a.heights_m.tobytes() == b.heights_m.tobytes()
    assert (a.trees, a.logs, a.rocks, a.brush, a.water) == (
        b.trees,
        b.logs,
        b.rocks,
        b.brush,
        b.water,
    )


def test_different_seeds_give_different_sites() -> None:
    digests = {generate_site(seed).digest() for seed in range(5)}
    assert len(digests) == 5


def test_site_has_the_configured_size_and_a_clear_start() -> None:
    config = SiteConfig(size_x_m=12.0, size_y_m=8.0)
    site = generate_site(3, config)
    assert site.heights_m.shape == (81, 121)
    assert site.size_x_m == pytest.approx(12.0)
    assert site.size_y_m == pytest.approx(8.0)
    truth = compute_truth(site)
    assert truth.is_traversable(site.centre_m[None, :])[0]


def test_sites_have_every_kind_of_feature_over_many_seeds() -> None:
    sites = [generate_site(seed) for seed in range(12)]
    assert all(len(s.trees) > 0 for s in sites)
    assert sum(len(s.logs) for s in sites) > 10
    assert sum(len(s.rocks) > 0 for s in sites) > 3
    assert sum(len(s.water) > 0 for s in sites) > 3
    assert all(len(s.brush) > 0 for s in sites)


def test_height_is_bilinear_between_vertices() -> None:
    site = generate_site(2, SiteConfig(size_x_m=6.0, size_y_m=6.0))
    h = site.heights_m
    mid = site.height_at(np.array([[0.05, 0.05]]))[0]
    assert mid == pytest.approx(h[:2, :2].mean())
    assert site.height_at(np.array([[0.3, 0.2]]))[0] == pytest.approx(h[2, 3])


def test_bad_site_config_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"SiteConfig.cell_m=-0.1"):
        SiteConfig(cell_m=-0.1)
    with pytest.raises(ConfigError, match=r"too small"):
        SiteConfig(size_x_m=2.0)


def test_parse_size() -> None:
    assert parse_size("20x30") == (20.0, 30.0)
    with pytest.raises(ConfigError, match=r"--size '20by20'"):
        parse_size("20by20")
    with pytest.raises(ConfigError, match=r"must be positive"):
        parse_size("0x20")
