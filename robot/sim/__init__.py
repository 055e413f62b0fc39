"""A MuJoCo simulator of forest sites and a Husky-like robot that writes real recordings.

MuJoCo itself is imported only when a world is built or rendered, so that the caller can set
``MUJOCO_GL`` (``egl`` on a headless machine) first.
"""

from __future__ import annotations

from robot.sim.driver import DriverConfig, ExpertDriver
from robot.sim.husky import (
    HuskyConfig,
    SimGpsFix,
    SimHusky,
    SimObservation,
    StepReport,
    pose_on_terrain,
)
from robot.sim.oracle import (
    OracleConfig,
    OracleLabel,
    image_traversable,
    label_edges,
    map_to_site,
    view_mask,
)
from robot.sim.picture import save_site_geojson, save_site_picture, site_geojson, site_picture_rgb
from robot.sim.record import RecordConfig, RecordSummary, record_drive, record_site
from robot.sim.render import CameraRig
from robot.sim.site import (
    Brush,
    Log,
    Rock,
    Site,
    SiteConfig,
    Tree,
    Water,
    generate_site,
    parse_site_name,
    parse_size,
    site_name,
)
from robot.sim.truth import FootprintConfig, Hazard, TruthGrid, compute_truth, has_safe_path
from robot.sim.world import Landmark, World, build_world

__all__ = [
    "Brush",
    "CameraRig",
    "DriverConfig",
    "ExpertDriver",
    "FootprintConfig",
    "Hazard",
    "HuskyConfig",
    "Landmark",
    "Log",
    "OracleConfig",
    "OracleLabel",
    "RecordConfig",
    "RecordSummary",
    "Rock",
    "SimGpsFix",
    "SimHusky",
    "SimObservation",
    "Site",
    "SiteConfig",
    "StepReport",
    "Tree",
    "TruthGrid",
    "Water",
    "World",
    "build_world",
    "compute_truth",
    "generate_site",
    "has_safe_path",
    "image_traversable",
    "label_edges",
    "map_to_site",
    "parse_site_name",
    "parse_size",
    "pose_on_terrain",
    "record_drive",
    "record_site",
    "save_site_geojson",
    "save_site_picture",
    "site_geojson",
    "site_name",
    "site_picture_rgb",
    "view_mask",
]
