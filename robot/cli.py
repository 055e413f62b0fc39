"""The simulator's commands: ``sim record``, ``sim label``, ``sim backbone-data``, ``eval bc``.

Registered in the ``topomap.commands`` entry-point group as ``sim.record``, ``sim.label``,
``sim.backbone-data`` and ``eval.bc`` (π_θ driven closed loop in the simulator). MuJoCo, the
simulator and torch are imported inside the functions, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Annotated, Literal

import tyro

from topomap.resources import SIM_ROBOT

logger = logging.getLogger(__name__)

"""The simulated Husky's robot config, shipped with topomap."""

RecordFormatName = Literal["mcap", "db3", "bag"]


def _headless() -> None:
    # MuJoCo chooses its GL backend on first import; EGL renders without a display.
    os.environ.setdefault("MUJOCO_GL", "egl")


def sim_record(
    site: int,
    out: Path,
    minutes: float = 2.0,
    size: str = "20x20",
    format: RecordFormatName = "mcap",
    robot: Path = SIM_ROBOT,
    seed: int = 0,
    gps_noise_m: float = 0.02,
    jpeg_quality: int = 90,
    images: bool = True,
    picture: bool = True,
    obstacle_scale: float = 1.0,
    action_noise: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> None:
    """Drive the simulated Husky through procedural forest site SITE and record it.

    The expert driver follows random routes on safe ground; the recording has the robot
    config's topics (three JPEG cameras, NavSatFix, Imu, Odometry, cmd_vel Twist, CameraInfo,
    /tf_static). Next to it go ``OUT.sim.json`` (summary and config) and, with ``--picture``,
    ``OUT.site.png`` and ``OUT.site.geojson``.

    Examples:
        topomap sim record --site 7 --minutes 2 --out data/sample/sample.mcap
        topomap sim record --site 3 --minutes 10 --size 40x40 --format bag --out runs/s3.bag
        topomap ingest runs/s3.bag --db runs/s3.sqlite --robot data/robots/sim-husky.yaml
            --site sim-3-40x40 --map s3    (one line)

    Args:
        site: Seed of the site; the same seed and size give the same site.
        out: Recording to create: a bag folder (mcap, db3) or a .bag file.
        minutes: Length of the drive in simulated minutes.
        size: Site size in metres, east x north, e.g. 20x20 (the paper's test zones).
        format: mcap (ROS 2 mcap folder), db3 (ROS 2 sqlite3 folder) or bag (ROS 1).
        robot: Robot config with the topics, cameras and limits.
        seed: Seed of the driver's choices and the sensor noise.
        gps_noise_m: Horizontal GPS error, 1 sigma (RTK: a few cm; plain GPS about 1 m).
        jpeg_quality: JPEG quality of the camera images, 1..100.
        images: Render and write the cameras (--no-images: a pose-only recording).
        picture: Also write a top-down picture and a GeoJSON outline of the site.
        obstacle_scale: Multiplies the density of trees, logs and rocks (2: twice as many);
            a scale other than 1 is part of the site's name, e.g. sim-48-30x30-o2.
        action_noise: DART-style recovery data: V_MPS OMEGA_RADPS TAU_S, the spread of
            correlated noise added to the command the robot executes (and its correlation
            time); cmd_vel records the expert's clean command. 0 0 1 (default): none.
    """
    _headless()
    from tqdm import tqdm

    from robot.sim.picture import save_site_geojson
    from robot.sim.record import RecordConfig, record_site
    from robot.sim.site import SiteConfig, parse_size
    from topomap.errors import ConfigError
    from topomap.ingest.recording import RecordingFormat
    from topomap.robot_config import load_robot_config

    formats = {
        "mcap": RecordingFormat.ROS2_MCAP,
        "db3": RecordingFormat.ROS2_SQLITE3,
        "bag": RecordingFormat.ROS1,
    }
    if format not in formats:
        raise ConfigError(f"--format {format!r}; choose one of {sorted(formats)}")
    if minutes <= 0:
        raise ConfigError(f"--minutes {minutes!r} must be positive")
    size_x, size_y = parse_size(size)
    site_config = SiteConfig(size_x_m=size_x, size_y_m=size_y, obstacle_scale=obstacle_scale)
    config = RecordConfig(
        duration_s=60.0 * minutes,
        format=formats[format],
        seed=seed,
        gps_noise_m=gps_noise_m,
        jpeg_quality=jpeg_quality,
        has_images=images,
        action_noise_v_mps=action_noise[0],
        action_noise_omega_radps=action_noise[1],
        action_noise_tau_s=action_noise[2],
    )
    robot_config = load_robot_config(robot)
    out.parent.mkdir(parents=True, exist_ok=True)
    ticks = round(config.duration_s * robot_config.control_hz)
    with tqdm(total=ticks, unit="tick", desc="sim record") as bar:

        def advance(done: int) -> None:
            bar.update(done - bar.n)

        summary = record_site(
            site,
            robot_config,
            out,
            config,
            site_config,
            on_progress=advance,
            picture=out.parent / f"{out.name}.site.png" if picture else None,
        )
    if picture:
        from robot.sim.site import generate_site

        save_site_geojson(generate_site(site, site_config), out.parent / f"{out.name}.site.geojson")
    print(
        f"recorded {summary.duration_s:.0f} s on site {summary.site}: {summary.distance_m:.1f} m "
        f"driven, {summary.goals_reached} goals, {summary.collisions} collisions, "
        f"{summary.images} images in {summary.wall_s:.1f} s -> {out}"
    )
    print(
        f"ingest with: topomap ingest {out} --db runs/{summary.site}.sqlite --robot {robot} "
        f"--site {summary.site} --map {out.stem}"
    )


def sim_label(
    db: str,
    map: str,
    site: str | None = None,
    view_range_m: float = 8.0,
    occlusion: bool = True,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Label a map's edges with the simulator's ground truth, as annotator 'oracle'.

    For every non-driven edge whose ends see each other, the oracle checks each image of
    either end (Definition 1: a safe path to the other end that stays in the image) and
    combines them (Definition 2). Edge labels and each image's own verdict (image labels, used
    as training targets) go into the store under annotator 'oracle', apart from human labels.

    Examples:
        topomap sim label --db runs/sim-7-20x20.sqlite --map sample
        topomap sim label --db runs/demo.sqlite --map sample --site sim-7-20x20

    Args:
        db: The store (SQLite path or database URL).
        map: The map to label.
        site: Simulated site of the map, e.g. sim-7-20x20 (default: the map's own site name).
        view_range_m: Ground farther than this from the camera does not count as in view.
        occlusion: Ground hidden behind trunks, logs, rocks or hills is out of view.
        json_output: Print the counts as one JSON object.
    """
    _headless()
    from robot.sim.oracle import OracleConfig, label_edges
    from robot.sim.render import CameraRig
    from robot.sim.site import generate_site, parse_site_name
    from robot.sim.truth import compute_truth
    from robot.sim.world import build_world
    from topomap.errors import StoreError
    from topomap.model import Traversability
    from topomap.store import ORACLE_ANNOTATOR, ImageLabelRecord, LabelRecord, Store

    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        seed, site_config = parse_site_name(site or info.site)
        sim_site = generate_site(seed, site_config)
        built = store.load_built(info.id)
        if built is None:
            raise StoreError(f"{store.target}: map {map!r} has no nodes to label")
        if not info.cameras:
            raise StoreError(
                f"{store.target}: map {map!r} has no cameras (a pose-only map has no images)"
            )
        config = OracleConfig(view_range_m=view_range_m)
        truth = compute_truth(sim_site)
        if occlusion:
            first = info.cameras[0]
            rig = CameraRig(build_world(sim_site, info.robot), first.width, first.height)
            with rig:
                labels = label_edges(
                    sim_site, truth, built, info.cameras, info.origin, config, rig.depth_at
                )
        else:
            labels = label_edges(sim_site, truth, built, info.cameras, info.origin, config)
        store.add_labels(
            info.id,
            [
                LabelRecord(
                    lab.edge_index, lab.state, ORACLE_ANNOTATOR, f"oracle over {lab.images} images"
                )
                for lab in labels
            ],
        )
        store.add_image_labels(
            info.id,
            [
                ImageLabelRecord(lab.edge_index, viewer, camera, state, ORACLE_ANNOTATOR)
                for lab in labels
                for viewer, camera, state in lab.views
            ],
        )
    counts = {
        state.value: sum(lab.state is state for lab in labels)
        for state in (Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE)
    }
    if json_output:
        print(json.dumps({"map": map, "site": sim_site.name, "labels": counts}))
    else:
        print(
            f"oracle labelled {len(labels)} edges of map {map!r} on site {sim_site.name}: "
            f"{counts['traversable']} traversable, {counts['untraversable']} untraversable"
        )


def sim_backbone_data(
    sites: str,
    out: Path,
    poses: int = 40,
    size: str = "20x20",
    robot: Path = SIM_ROBOT,
    max_range_m: float = 30.0,
    aim_fraction: float = 0.5,
    seed: int = 0,
) -> None:
    """Render per-patch targets for pre-training the small backbone (``topomap train backbone``).

    For POSES random poses on safe ground of each site, the three cameras are rendered and every
    14 px patch gets its class fractions, solid-scene log depth and the share of its ground that
    is safe for the robot. Writes ``OUT/site-SEED.npz`` shards and ``OUT/info.json``. Seeds start
    at 5000: lower seeds are other experiments' training and evaluation sites.

    Examples:
        topomap sim backbone-data --sites 5000-5059 --poses 40 --out runs/backbone-data

    Args:
        sites: Site seeds, ``A-B`` (inclusive) or one seed, all >= 5000.
        out: Folder to write.
        poses: Robot poses per site (three images each).
        size: Site size in metres, east x north.
        robot: Robot config with the cameras.
        max_range_m: Pixels farther than this get no depth or safety target.
        aim_fraction: Share of poses facing an obstacle or pond 2-8 m away.
        seed: Seed of the pose draws.
    """
    _headless()
    from tqdm import tqdm

    from robot.sim.patch_data import PatchDataConfig, parse_site_range, save_patch_data
    from robot.sim.site import SiteConfig, parse_size
    from topomap.robot_config import load_robot_config

    seeds = parse_site_range(sites)
    size_x, size_y = parse_size(size)
    config = PatchDataConfig(
        poses_per_site=poses, max_range_m=max_range_m, aim_fraction=aim_fraction, seed=seed
    )
    robot_config = load_robot_config(robot)
    with tqdm(total=len(seeds) * poses, unit="pose", desc="backbone data") as bar:

        def advance() -> None:
            bar.update(1)

        summary = save_patch_data(
            out,
            seeds,
            robot_config,
            config,
            SiteConfig(size_x_m=size_x, size_y_m=size_y),
            on_pose=advance,
        )
    print(
        f"wrote {summary.images} images of {summary.sites} sites -> {out} (digest {summary.digest})"
    )


def eval_bc(
    model: Path,
    sim: int = 1000,
    goals: int = 20,
    robot: Path = SIM_ROBOT,
    weights: Path | None = None,
    goal_radius_m: float = 0.5,
    timeout_s: float = 30.0,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    trials_out: Path | None = None,
    chunk_blend_decay: float | None = None,
    straight_edges: bool = False,
) -> None:
    """Closed-loop evaluation of π_θ in the simulator on one procedural site.

    Each goal is 3-6 m from a random safe start along a ground-truth-safe route; the robot
    drives from its rendered cameras at 5 Hz until it is within the goal radius, collides,
    leaves safe ground, or times out.

    For example:

        topomap eval bc --model runs/bc-small --sim 1000 --goals 20 --json

    Args:
        model: A BC checkpoint folder.
        sim: Seed of the simulated site (use one no training data came from).
        goals: Number of trials.
        robot: The simulated robot's config.
        weights: DINOv2 weights, for a DINOv2 policy.
        goal_radius_m: A goal is reached this close.
        timeout_s: Control time allowed per goal.
        json_output: Print success_rate, collisions, mean_time_s (and more) as one JSON object.
        trials_out: Also write the result with every trial (start, goal, route, outcome) as
            JSON to this file, for failure analysis.
        chunk_blend_decay: Blend the actions the last chunks predicted for each tick, weighted
            exp(-decay * age) (ACT's temporal ensembling; default: the newest chunk's first).
        straight_edges: Only goals whose straight line from the start is ground-truth
            traversable (default: any goal the safe route reaches, detours included).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo reads it on first import, below
    from models.policy.policy import load_policy
    from robot.sim.closed_loop import EvalConfig, evaluate_in_sim
    from topomap.robot_config import load_robot_config

    policy = load_policy(model, weights)
    config = EvalConfig(
        sim_seed=sim, goals=goals, goal_radius_m=goal_radius_m, timeout_s=timeout_s,
        chunk_blend_decay=chunk_blend_decay, has_straight_edge=straight_edges,
    )  # fmt: skip
    result = evaluate_in_sim(policy, load_robot_config(robot), config)
    if trials_out is not None:
        trials_out.parent.mkdir(parents=True, exist_ok=True)
        trials_out.write_text(json.dumps(result.to_dict(), indent=1))
    if json_output:
        out = result.to_dict()
        out.pop("trials")
        print(json.dumps(out))
        return
    print(
        f"success {result.success_rate:.0%} of {goals} goals, {result.collisions} collisions, "
        f"mean time to goal {result.mean_time_s:.1f} s, step latency p50 "
        f"{result.latency_p50_ms:.1f} ms / p95 {result.latency_p95_ms:.1f} ms"
    )
