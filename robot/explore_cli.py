"""``topomap explore``: frontier exploration in the simulator (or on a ROS robot), with a report.

The command only parses and checks its options, hands them to one run function
(:func:`robot.explore_sim.run_sim`, :func:`robot.explore_ros.run_ros1` or
:func:`robot.explore_ros.run_ros2`) and prints the report. :func:`explore` is registered in the
``topomap.commands`` entry-point group as ``explore``. The simulator, MuJoCo and the store are
imported inside the functions, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import dataclasses
import math
import signal
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from topomap.planning.heuristic import Selection
from topomap.resources import SIM_ROBOT

if TYPE_CHECKING:
    from models.shipped import ModelKind
    from robot.explore_run import ExploreTuning, PlanThreshold, RecordTarget

SelectionName = Literal["kinematic", "euclidean", "path-time", "tour"]
"""The values of :class:`~topomap.planning.heuristic.Selection` (a test keeps them equal)."""


def _parse_threshold(text: str) -> PlanThreshold:
    from topomap.errors import ConfigError

    if text == "model":
        return "model"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise ConfigError(f"--plan-threshold {text}: give a probability in (0, 1) or 'model'")
    return value


def _sim_model(spec: str | None, kind: ModelKind) -> Path | None:
    """The checkpoint a simulated run uses: the shipped one by default, None for the oracle."""
    from models.shipped import ORACLE, resolve_model

    if spec == ORACLE:
        return None
    return resolve_model(spec or "shipped", kind)


def _tuning(paper: bool, stall_s: float, **options: float | None) -> ExploreTuning:
    """The run's :class:`ExploreTuning`: the paper's with ``--paper``, else the defaults.

    ``options`` are the ``ExploreTuning`` fields given on the command line (None: not given).
    """
    from dataclasses import replace

    from robot.explore_run import ExploreTuning
    from topomap.errors import ConfigError

    given: dict[str, Any] = {name: value for name, value in options.items() if value is not None}
    if paper:
        named = [f"--{name.replace('_', '-')} {value}" for name, value in given.items()]
        if math.isfinite(stall_s):
            named.insert(0, f"--stall-s {stall_s}")
        if named:
            raise ConfigError(f"--paper contradicts {', '.join(named)}; give one")
        return ExploreTuning.paper()
    return replace(ExploreTuning(stall_s=stall_s), **given)


def explore(
    db: str,
    out: Path,
    sim: int | None = None,
    ros1: str | None = None,
    ros2: bool = False,
    site: str = "field",
    size: str = "20x20",
    robot: Path = SIM_ROBOT,
    map: str | None = None,
    selection: SelectionName = "kinematic",
    max_minutes: float = 30.0,
    seed: int = 0,
    goal_timeout_s: float = 30.0,
    stall_s: float = math.inf,
    trav: str | None = None,
    bc: str | None = None,
    oracle: bool = False,
    backbone_weights: Path | None = None,
    json: bool = False,
    record: Path | None = None,
    mcap: bool = True,
    live: bool = False,
    port: int = 8081,
    plan_threshold: str = "0.5",
    incident_radius_m: float | None = None,
    confidence_cost_m: float | None = None,
    recheck_p: float | None = None,
    heading_check_m: float | None = None,
    recheck_second_tries: bool = True,
    paper: bool = False,
) -> None:
    """Explore a zone by frontiers, writing the map into the store as it grows, and report.

    With ``--sim SEED`` the robot is the simulated Husky in procedural site SEED (a 20 m x 20 m
    test site unless ``--size`` says otherwise). It explores with the shipped models
    (``data/models/trav-sim`` and ``bc-sim``, trained on simulated sites) unless ``--trav`` and
    ``--bc`` name other checkpoint folders; ``--oracle`` (or ``--trav oracle --bc oracle``)
    puts the simulator's ground-truth stand-ins in their place, an upper bound that the report
    labels as such. A ROS robot (``--ros1``, ``--ros2``) needs both models named. Writes
    ``OUT/report.json``, ``OUT/map.png`` and ``OUT/config.json``; ``--json`` prints the report as
    one JSON object instead of text. Ctrl-C or SIGTERM ends the run early with its report (end
    ``interrupted``); a second Ctrl-C aborts.

    The run is recorded as one MCAP file of ROS 2 messages on the robot config's topics (three
    cameras, GPS, IMU, odometry and cmd_vel): ``MAP.mcap`` next to the store unless ``--record``
    names another file; ``topomap ingest MAP.mcap --robot ROBOT.yaml`` reads it back. The file
    is flushed every second, so a killed run leaves every complete chunk readable.
    ``--live`` serves a viser view at http://127.0.0.1:PORT that shows the map growing (nodes by
    height, edges by state, frontiers), the robot with its command and the planned path.

    Examples:
        topomap explore --sim 11 --db runs/explore.sqlite --out runs/explore-11
        topomap explore --sim 11 --oracle --db runs/explore.sqlite --out runs/oracle-11
        topomap explore --sim 11 --trav runs/A --bc runs/B --db runs/x.sqlite --out runs/x11
        topomap explore --sim 12 --selection euclidean --db runs/explore.sqlite --out runs/e12
        topomap explore --sim 3 --size 30x30 --json --db runs/x.sqlite --out runs/x
        topomap explore --sim 11 --live --port 8081 --db runs/x.sqlite --out runs/x11
        topomap explore --sim 11 --record runs/x11.mcap --db runs/x.sqlite --out runs/x11
        topomap explore --ros1 http://husky:11311 --robot data/robots/husky-oakd.yaml
            --trav runs/A --bc runs/B --map gault-1 --db runs/field.sqlite --out runs/g1
        topomap explore --ros2 --robot data/robots/husky-oakd.yaml --trav runs/A --bc runs/B
            --map gault-2 --db runs/field.sqlite --out runs/g2

    Args:
        db: The store (SQLite path or database URL) the map is written into.
        out: Folder for the report, the map picture and the resolved config.
        sim: Seed of the simulated site to explore.
        ros1: ROS master URI of a ROS 1 robot to explore with (needs --trav and --bc).
        ros2: Explore with a ROS 2 robot (needs --trav and --bc; ROS_DOMAIN_ID picks the domain).
        site: Site name in the store, for ROS runs.
        size: Simulated site size, metres east x north; the zone is the whole site.
        robot: Robot config (cameras, topics, d, r, λ, limits).
        map: Name of the new map (default: explore-SITE-SELECTION).
        selection: Frontier ranking: kinematic (the paper's turn-then-drive time on the
            straight line), euclidean (straight-line distance), path-time (turn toward the
            path, then drive the planning graph's shortest path) or tour (the first frontier
            cluster of a greedy + 2-opt tour through all clusters from the robot).
        max_minutes: Stop after this much (simulated) time.
        seed: Seed of the sensor noise.
        goal_timeout_s: A waypoint not reached in this time marks its edge untraversable.
        stall_s: A waypoint the robot has come no 0.25 m closer to for this long fails at once,
            as a goal timeout (default: off; on 1 ha dev site 9201, 10 s drove 13 % further in
            an hour but failed 50 waypoints instead of 30, and covered the same).
        trav: Trav_θ checkpoint folder, a shipped model's name, or ``oracle`` (the simulator's
            ground truth); default the shipped ``trav-sim`` for --sim.
        bc: π_θ checkpoint folder, a shipped model's name, or ``oracle`` (the ground-truth
            controller); default the shipped ``bc-sim`` for --sim.
        oracle: Both ground-truth stand-ins (``--trav oracle --bc oracle``): an upper bound.
        backbone_weights: DINOv2 weights for checkpoints built on it.
        json: Print the report as one JSON object instead of text.
        record: The run's MCAP file (default: MAP.mcap next to the store; must not exist).
        mcap: Record the run as MCAP (``--no-mcap``: don't).
        live: Serve a live viser view of the run while it goes on.
        port: Port of the live view (the next free one if taken).
        plan_threshold: Probability a predicted edge needs to be planned on (the paper: 0.5),
            or ``model`` for the threshold Trav_θ was validated at (FP <= 5 %).
        incident_radius_m: Plan on no predicted edge that passes this close to where an
            intervention happened earlier in the run (default 0.5; 0: only the failed edge
            itself is marked, as in the paper).
        confidence_cost_m: Plan with Trav_θ's probability p as a cost: a predicted edge costs
            its length plus this many metres times -ln p (default 0: length alone).
        recheck_p: While driving a predicted edge, Trav_θ scores it again at every tick from
            the robot's view; below this probability the robot stops itself before the hazard
            (a self-stop, no human) and replans (default 0.5; 0: each edge is judged once,
            from its nodes' images, as in the paper).
        heading_check_m: With --recheck-p, also score the point this far straight ahead of
            the robot, on every hop (driven edges too), and stop below P as well (default 1.0;
            0: only the waypoint).
        recheck_second_tries: Look again on second tries too (``--no-recheck-second-tries``
            drives a reopened mark or frontier without a re-check: more coverage, more
            interventions).
        paper: The paper's explorer exactly (no incident memory, no doubt cost, no re-check,
            no stall rule), for comparisons; contradicts --stall-s, --incident-radius-m,
            --confidence-cost-m, --recheck-p and --heading-check-m.
    """
    from models.shipped import ORACLE, resolve_model
    from robot.live_view import LiveViewConfig
    from topomap.errors import ConfigError

    if [sim is not None, ros1 is not None, ros2].count(True) != 1:
        raise ConfigError("give exactly one of --sim SEED and --ros1 MASTER_URI, or --ros2 alone")
    if not mcap and record is not None:
        raise ConfigError(f"--record {record} and --no-mcap contradict each other; give one")
    if record is not None and record.suffix != ".mcap":
        raise ConfigError(f"--record {record}: the recording must be a file ending in '.mcap'")
    chosen = Selection(selection)
    # SIGTERM (a job scheduler, `timeout`, `kill`) ends the run as Ctrl-C does: with a report.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    target: RecordTarget = (record or "auto") if mcap else None
    view = LiveViewConfig(port=port) if live else None
    threshold = _parse_threshold(plan_threshold)
    tuning = _tuning(
        paper,
        stall_s,
        incident_radius_m=incident_radius_m,
        confidence_cost_m=confidence_cost_m,
        recheck_p=recheck_p,
        heading_check_m=heading_check_m,
    )
    if not paper:
        tuning = dataclasses.replace(tuning, recheck_second_tries=recheck_second_tries)
    if oracle and {trav, bc} - {None, ORACLE}:
        raise ConfigError(f"--oracle contradicts --trav {trav} / --bc {bc}; give one")
    if ros1 is not None or ros2:
        if trav in (None, ORACLE) or bc in (None, ORACLE) or oracle:
            raise ConfigError(
                f"--{'ros2' if ros2 else 'ros1'} needs trained models: --trav FOLDER and --bc "
                "FOLDER (the shipped models are trained on simulated sites only, and a real "
                "robot has no oracle)"
            )
        assert trav is not None and bc is not None
        from robot.explore_ros import run_ros1, run_ros2

        run_ros = partial(run_ros1, ros1) if ros1 is not None else run_ros2
        report = run_ros(
            db, out, robot_path=robot, trav=resolve_model(trav, "trav"),
            bc=resolve_model(bc, "bc"), map_name=map or f"explore-{site}",
            site=site, selection=chosen, max_minutes=max_minutes, goal_timeout_s=goal_timeout_s,
            tuning=tuning, backbone_weights=backbone_weights, record=target, live=view,
            plan_threshold=threshold,
        )  # fmt: skip
    else:
        assert sim is not None
        from robot.explore_sim import run_sim

        report = run_sim(
            sim, db, out, size=size, robot_path=robot, map_name=map, selection=chosen,
            max_minutes=max_minutes, sensor_seed=seed, goal_timeout_s=goal_timeout_s,
            tuning=tuning,
            trav=_sim_model(ORACLE if oracle else trav, "trav"),
            bc=_sim_model(ORACLE if oracle else bc, "bc"),
            backbone_weights=backbone_weights, record=target, live=view,
            plan_threshold=threshold,
        ).report  # fmt: skip
    if json:
        import json as json_module

        print(json_module.dumps(report.to_dict()))  # noqa: T201 (CLI output)
    else:
        print(report.to_text())  # noqa: T201 (CLI output)
