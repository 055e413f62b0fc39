"""`topomap sim ros2` as a ROS 2 robot, and the explorer driving it over real rclpy into a store."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from polling import wait_for

from robot.backends.oracle import OracleController, OracleEdgeScorer
from robot.backends.ros2 import Ros2Backend, Ros2Node, sensor_qos
from robot.backends.ros2_sim import transform_messages
from robot.explore_cli import explore
from robot.explore_ros import explore_robot
from robot.sim.site import Site, SiteConfig, generate_site
from robot.sim.truth import compute_truth
from topomap.config import FrontierConfig
from topomap.errors import ConfigError
from topomap.geometry.geodesy import LocalFrame
from topomap.ingest import Recording
from topomap.robot_config import RobotConfig
from topomap.store import Store

SITE_SEED = 3
SITE_SIZE = "12x12"


@pytest.fixture(scope="module")
def sim_over_ros2(ros2_domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Site]:
    """``topomap sim ros2`` serving site 3 (12 m x 12 m) in the module's domain; the site."""
    log = tmp_path_factory.mktemp("sim-ros2") / "sim.log"
    command = [str(Path(sys.executable).with_name("topomap")), "sim", "ros2"]
    args = ["--site", str(SITE_SEED), "--size", SITE_SIZE, "--minutes", "5"]
    with log.open("wb") as out:
        server = subprocess.Popen(
            command + args,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
        )
    try:
        yield generate_site(SITE_SEED, SiteConfig(size_x_m=12.0, size_y_m=12.0))
        assert server.poll() is None, f"topomap sim ros2 died: {log.read_text()[-2000:]}"
    finally:
        server.send_signal(signal.SIGINT)  # closes its node, as Ctrl-C does
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def test_tf_static_transforms_are_the_camera_and_antenna_mounts(
    sim_robot: RobotConfig, ros2_domain: int
) -> None:
    messages = transform_messages(sim_robot, 1_500_000_000)
    frames = [(m.header.frame_id, m.child_frame_id) for m in messages]
    assert frames == [
        ("base_link", "left_optical"), ("base_link", "front_optical"),
        ("base_link", "right_optical"), ("base_link", "gps"),
    ]  # fmt: skip
    front = messages[1].transform
    assert (front.translation.x, front.translation.y, front.translation.z) == (0.2985, 0.0, 0.5)
    assert messages[3].transform.translation.z == 0.8
    assert (messages[0].header.stamp.sec, messages[0].header.stamp.nanosec) == (1, 500_000_000)


def test_sim_over_ros2_publishes_the_husky_and_obeys_cmd_vel(
    sim_robot: RobotConfig, sim_over_ros2: Site
) -> None:
    from sensor_msgs.msg import CameraInfo

    frame = LocalFrame(sim_over_ros2.origin)
    peer = Ros2Node("topomap_test_camera_info")
    infos: list[Any] = []
    peer.node.create_subscription(CameraInfo, "/cam_front/camera_info", infos.append, sensor_qos())
    try:
        with Ros2Backend(sim_robot) as backend:
            first = wait_for(
                lambda: (o := backend.observe(with_images=True)).gps and len(o.images) == 3 and o,
                90.0,
                "GPS and three images from topomap sim ros2",
            )
            assert {name: image.shape for name, image in first.images.items()} == dict.fromkeys(
                sim_robot.camera_names, (224, 224, 3)
            )
            assert first.imu_orientation_xyzw is not None and first.gps is not None
            assert float(np.mean(first.images["front"])) > 20.0  # a rendered forest, not black
            start = frame.to_enu(first.gps.lat_deg, first.gps.lon_deg, first.gps.alt_m)
            # The robot starts at the site's centre facing east, with 1.5 m clear around it.
            for _ in range(10):
                backend.command(0.5, 0.0)
                time.sleep(0.2)
            backend.command(0.0, 0.0)
            later = wait_for(
                lambda: (
                    (o := backend.observe()).gps
                    and o.gps.stamp_ns > first.gps.stamp_ns + 2_000_000_000
                    and o
                ),
                10.0,
                "a newer GPS fix",
            )
            assert later.gps is not None
            moved = frame.to_enu(later.gps.lat_deg, later.gps.lon_deg, later.gps.alt_m) - start
            assert moved[0] > 0.4 and abs(moved[1]) < 0.2
        info = wait_for(lambda: infos, 5.0, "a CameraInfo")[-1]
    finally:
        peer.close()
    front = sim_robot.cameras[1].model()
    assert (info.width, info.height, info.header.frame_id) == (224, 224, "front_optical")
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), front.K)


def test_explorer_over_ros2_maps_into_the_store_and_records_the_run(
    sim_robot: RobotConfig, sim_over_ros2: Site, tmp_path: Path
) -> None:
    site = sim_over_ros2
    truth = compute_truth(site)
    robot = dataclasses.replace(sim_robot, frontiers=FrontierConfig(cell_size_m=2.0, zone_cells=6))
    cameras = tuple(c.model() for c in robot.cameras)
    mcap, db, out = tmp_path / "over-ros2.mcap", tmp_path / "ros2.sqlite", tmp_path / "run"
    with Ros2Backend(robot) as backend:
        run = explore_robot(
            backend, robot, db, out,
            scorer=OracleEdgeScorer(site, truth, cameras, site.origin),
            controller=OracleController(site, truth, site.origin),
            map_name="over-ros2", site=site.name, settings={"robot": "sim-husky, 12 m zone"},
            models={"trav": "oracle", "bc": "oracle"}, max_minutes=0.4, origin=site.origin,
            record=mcap,
        )  # fmt: skip
    result = run.result
    assert run.recording == mcap
    assert result.nodes >= 3 and result.distance_m > 2.0
    # Real time: the loop never ran faster than the control rate.
    assert len(result.trajectory) <= 1.1 * result.duration_s * robot.control_hz + 2
    # Only start-up stops (before the first messages arrived) are allowed.
    assert all("yet" in stop.reason for stop in result.stops), result.stops
    with Store.open(db) as store:
        built = store.load_built(store.get_map("over-ros2").id)
    assert built is not None and int(built.topo.visited_mask.sum()) == result.nodes
    report = json.loads((out / "report.json").read_text())
    assert report["nodes"] == result.nodes and report["models"] == {
        "trav": "oracle",
        "bc": "oracle",
    }
    assert (out / "map.png").read_bytes()[:4] == b"\x89PNG"
    config = json.loads((out / "config.json").read_text())
    assert config["record"] == str(mcap) and config["explorer"]["is_realtime"]
    # The run over ROS 2 is recorded like a simulated one: a frame per camera per node, a
    # command per tick, and each new fix a tick saw (the simulator's 5 Hz and the explorer's are
    # not in step, so a tick now and then sees the fix of the one before, and the recorder may
    # keep a fix that arrived after the last tick: 113 fixes for 112 ticks was seen on CI).
    with Recording.open(mcap) as recording:
        topics = recording.topics
    for spec in robot.cameras:
        assert topics[spec.topic].count == result.nodes, spec.name
    assert robot.topics.cmd is not None and robot.topics.gps is not None
    ticks = len(result.trajectory)
    assert topics[robot.topics.cmd].count >= ticks - len(result.stops)
    assert 0.8 * (ticks - len(result.stops)) <= topics[robot.topics.gps].count <= ticks + 2


def _tiny_checkpoints(folder: Path) -> tuple[Path, Path]:
    """Untrained Trav_θ and π_θ checkpoint folders (small backbones, seeded): a real robot's
    models, but only the plumbing of the run is under test."""
    import torch

    from models.backbones.small import SmallEncoder
    from models.policy.config import BCConfig
    from models.policy.network import build_backbone
    from models.policy.policy import BCPolicy, save_policy
    from models.trav.checkpoint import save_trav_checkpoint
    from models.trav.config import PAPER_HEAD, BackboneKind, TravConfig
    from models.trav.network import TravModel

    torch.manual_seed(0)
    trav_config = TravConfig(
        backbone=BackboneKind.SMALL, embed_dim=64, hidden_dim=32, hidden_layers=1,
        freeze_backbone=False, **PAPER_HEAD,
    )  # fmt: skip
    trav = folder / "trav"
    model = TravModel(trav_config, SmallEncoder(64, seed=3)).eval()
    save_trav_checkpoint(trav, model, backbone_weights=None, meta={}, stats={})
    bc_config = BCConfig(
        image_size_px=56, embed_dim=16, reduce_dims=(8, 4), code_dim=8, hidden_dim=64,
        hidden_layers=1, freeze_backbone=False,
    )  # fmt: skip
    bc = folder / "bc"
    save_policy(BCPolicy(bc_config, build_backbone(bc_config, is_random_init=True)), bc)
    return trav, bc


def test_explore_ros2_runs_the_models_on_the_robot_into_the_store_and_a_recording(
    sim_robot: RobotConfig,
    sim_over_ros2: Site,
    ros2_domain: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    trav, bc = _tiny_checkpoints(tmp_path / "models")
    db, out = tmp_path / "field.sqlite", tmp_path / "run"
    robot = Path(__file__).resolve().parents[3] / "data" / "robots" / "sim-husky.yaml"
    explore(
        db=str(db), out=out, ros2=True, robot=robot, trav=str(trav), bc=str(bc),
        map="ros2-cli", site="field-sim", max_minutes=0.25, json=True,
    )  # fmt: skip
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "report.json").read_text())
    assert printed["models"] == {"trav": str(trav), "bc": str(bc)}
    assert not printed["is_upper_bound"] and printed["nodes"] >= 1
    config = json.loads((out / "config.json").read_text())
    assert config["ros2"] == {"domain_id": ros2_domain} and config["trav"] == str(trav)
    with Store.open(db) as store:
        info = store.get_map("ros2-cli")
        built = store.load_built(info.id)
    assert info.site == "field-sim"
    assert built is not None and int(built.topo.visited_mask.sum()) == printed["nodes"]
    # Recorded by default as MAP.mcap next to the store, readable by topomap ingest.
    with Recording.open(tmp_path / "ros2-cli.mcap") as recording:
        topics = recording.topics
    assert sim_robot.topics.gps is not None and topics[sim_robot.topics.gps].count > 10
    # π_θ looks at the cameras every tick, so each tick's frames are recorded, not only nodes'.
    for spec in sim_robot.cameras:
        assert topics[spec.topic].count >= max(printed["nodes"], 10), spec.name


def test_explore_ros2_needs_trained_models_and_no_other_robot(tmp_path: Path) -> None:
    db, out = str(tmp_path / "x.sqlite"), tmp_path / "x"
    with pytest.raises(ConfigError, match=r"--ros2 needs trained models: --trav FOLDER"):
        explore(db=db, out=out, ros2=True, trav="runs/A")
    with pytest.raises(ConfigError, match=r"--ros2 needs trained models"):
        explore(db=db, out=out, ros2=True, oracle=True)
    with pytest.raises(ConfigError, match=r"exactly one of --sim SEED and --ros1 .* or --ros2"):
        explore(db=db, out=out, ros2=True, sim=3)
