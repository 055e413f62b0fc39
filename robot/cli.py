"""The simulator's commands: ``sim record``, ``sim label``, ``sim backbone-data``, ``eval bc``.

Registered in the ``topomap.commands`` entry-point group as ``sim.record``, ``sim.label``,
``sim.backbone-data`` and ``eval.bc`` (π_θ driven closed loop in the simulator). MuJoCo, the
simulator and torch are imported inside the functions, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import json
import logging
import os
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from topomap.resources import SIM_ROBOT

if TYPE_CHECKING:
    from robot.sim.oracle import OracleConfig
    from topomap.model import Traversability
    from topomap.queue import QueueKind

logger = logging.getLogger(__name__)

"""The simulated Husky's robot config, shipped with topomap."""

RecordFormatName = Literal["mcap", "db3", "bag"]
QueueName = Literal["frontier", "uncertain", "disagreement", "all", "frontier-paths"]
"""The values of :class:`topomap.queue.QueueKind` (``sim label --queue``)."""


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
    queue: QueueName | None = None,
    model: str | None = None,
    limit: int | None = None,
    annotator: str | None = None,
    shuffle_seed: int | None = None,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Label a map's edges with the simulator's ground truth, as the oracle or as an annotator.

    Without --queue, for every non-driven edge whose ends see each other, the oracle checks
    each image of either end (Definition 1: a safe path to the other end that stays in the
    image) and combines them (Definition 2). Edge labels and each image's own verdict (image
    labels, used as training targets) go into the store under annotator 'oracle', apart from
    human labels.

    With --queue, a simulated annotator labels only the first --limit edges that the labeling
    app's queue would offer a person (ranked by the app's own code), with the same ground
    truth, as annotator --annotator (default sim-annotator): edge labels only, and they count
    as a person's. --model is a model in the store, or what ``predict trav --model`` takes (a
    checkpoint folder or a shipped model's name, stored under the folder's name); when the
    store has no predictions of it on the map, the map is scored first, as ``predict trav``
    would.

    Examples:
        topomap sim label --db runs/sim-7-20x20.sqlite --map sample
        topomap sim label --db runs/demo.sqlite --map sample --site sim-7-20x20
        topomap sim label --db runs/s3.sqlite --map s3 --queue uncertain --model trav-sim
            --limit 50    (one line)

    Args:
        db: The store (SQLite path or database URL).
        map: The map to label.
        site: Simulated site of the map, e.g. sim-7-20x20 (default: the map's own site name).
        view_range_m: Ground farther than this from the camera does not count as in view.
        occlusion: Ground hidden behind trunks, logs, rocks or hills is out of view.
        queue: Be a simulated annotator on this queue of the labeling app: frontier,
            uncertain, disagreement, all or frontier-paths.
        model: With --queue: the model whose predictions rank it (uncertain and
            frontier-paths need one): a model in the store, a checkpoint folder or a shipped
            model's name.
        limit: With --queue: how many edges to label from its top (default: all of it).
        annotator: With --queue: the name stored with the labels (default sim-annotator).
        shuffle_seed: With --queue: label --limit edges drawn uniformly at random (with this
            seed) from the queue instead of its first ones: the random-choice baseline that a
            queue's order is measured against.
        json_output: Print the counts as one JSON object.
    """
    _headless()
    from robot.sim.oracle import OracleConfig
    from topomap.errors import ConfigError
    from topomap.queue import QueueKind

    config = OracleConfig(view_range_m=view_range_m)
    if queue is not None:
        _label_as_annotator(
            db, map, QueueKind.parse(queue), model, limit, annotator, site, config,
            has_occlusion=occlusion, json_output=json_output, shuffle_seed=shuffle_seed,
        )  # fmt: skip
        return
    given = [name for name, v in (("model", model), ("limit", limit), ("annotator", annotator),
             ("shuffle-seed", shuffle_seed)) if v is not None]  # fmt: skip
    if given:
        raise ConfigError(
            f"--{given[0]} goes with --queue (the simulated annotator); without --queue the "
            f"oracle labels every edge"
        )
    _label_as_oracle(db, map, site, config, has_occlusion=occlusion, json_output=json_output)


def _label_as_oracle(
    db: str,
    map: str,
    site: str | None,
    config: OracleConfig,
    *,
    has_occlusion: bool,
    json_output: bool,
) -> None:
    """``sim label`` without --queue: every edge, edge and image labels, as 'oracle'."""
    from robot.sim.annotator import judge_edges
    from topomap.store import ORACLE_ANNOTATOR, ImageLabelRecord, LabelRecord, Store

    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        run = judge_edges(store, info, site=site, config=config, has_occlusion=has_occlusion)
        labels = run.labels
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
    counts = _state_counts(lab.state for lab in labels)
    if json_output:
        print(json.dumps({"map": map, "site": run.site, "labels": counts}))
    else:
        print(
            f"oracle labelled {len(labels)} edges of map {map!r} on site {run.site}: "
            f"{counts['traversable']} traversable, {counts['untraversable']} untraversable"
        )


def _label_as_annotator(
    db: str,
    map: str,
    queue: QueueKind,
    model: str | None,
    limit: int | None,
    annotator: str | None,
    site: str | None,
    config: OracleConfig,
    *,
    has_occlusion: bool,
    json_output: bool,
    shuffle_seed: int | None = None,
) -> None:
    """``sim label --queue``: the queue's first --limit edges, edge labels, as --annotator."""
    from robot.sim.annotator import SIM_ANNOTATOR, label_queue, queue_model
    from topomap.store import Store

    who = annotator if annotator is not None else SIM_ANNOTATOR
    with Store.open(db, create=False) as store:
        info = store.get_map(map)
        stored = queue_model(db, store, info, model) if model else None
        done = label_queue(
            store, info, queue, model=stored, limit=limit, annotator=who, site=site,
            config=config, has_occlusion=has_occlusion, shuffle_seed=shuffle_seed,
        )  # fmt: skip
    counts = _state_counts(r.state for r in done.labels)
    if json_output:
        summary = {
            "map": map, "site": done.site, "annotator": who, "queue": queue.value,
            "model": stored, "queue_length": done.queue_length, "shuffle_seed": shuffle_seed,
            "edges": [r.edge_index for r in done.labels], "labels": counts,
        }  # fmt: skip
        print(json.dumps(summary))
    else:
        print(
            f"{who} labelled {len(done.labels)} of the {done.queue_length} edges in the "
            f"{queue.value} queue of map {map!r} on site {done.site}: "
            f"{counts['traversable']} traversable, {counts['untraversable']} untraversable"
        )


def _state_counts(states: Iterable[Traversability]) -> dict[str, int]:
    """Labels per state: traversable, untraversable (and unknown, for "can't tell")."""
    from topomap.model import Traversability

    found = Counter(states)
    counts = {s.value: found[s] for s in (Traversability.TRAVERSABLE, Traversability.UNTRAVERSABLE)}
    if found[Traversability.UNKNOWN]:
        counts[Traversability.UNKNOWN.value] = found[Traversability.UNKNOWN]
    return counts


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
