"""What every ``topomap explore`` run shares: the explorer's settings, recording and live view.

:mod:`robot.explore_sim` (the simulator) and :mod:`robot.explore_ros` (ROS robots) build their
runs from these; :mod:`robot.explore_cli` only parses. The recorder, the live view and the
explorer are imported inside the functions, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from topomap.planning.explore import (
    CONFIDENCE_COST_M,
    HEADING_CHECK_M,
    INCIDENT_RADIUS_M,
    RECHECK_P,
)
from topomap.planning.heuristic import Selection

if TYPE_CHECKING:
    from collections.abc import Callable
    from contextlib import ExitStack

    from robot.backends.base import RobotBackend
    from robot.backends.recording import RobotState
    from robot.explorer import Explorer, ExplorerConfig
    from robot.live_view import LiveViewConfig
    from topomap.robot_config import RobotConfig

logger = logging.getLogger(__name__)

PlanThreshold = float | Literal["model"]
"""The edge probability the explorer plans on: a number, or the Trav_θ's validation threshold."""

RecordTarget = Path | Literal["auto"] | None
"""Where a run's MCAP goes: a path, ``"auto"`` (``MAP.mcap`` next to the store) or nowhere."""


@dataclass(frozen=True, slots=True)
class ExploreTuning:
    """What a run changes beyond the paper's explorer: the defaults, or :meth:`paper`."""

    stall_s: float = math.inf
    """End a waypoint the robot makes no progress toward for this long
    (:attr:`~topomap.planning.explore.ExploreConfig.stall_s`)."""
    confidence_cost_m: float = CONFIDENCE_COST_M
    """Metres of cost per unit of -ln p on predicted edges
    (:attr:`~topomap.planning.explore.ExploreConfig.confidence_cost_m`)."""
    incident_radius_m: float = INCIDENT_RADIUS_M
    """Plan on no predicted edge this close to an earlier intervention
    (:attr:`~topomap.planning.explore.ExploreConfig.incident_radius_m`)."""

    recheck_p: float = RECHECK_P
    """Stop before a predicted edge that Trav_θ, scoring it again from the robot's view on the
    way, gives less than this (:attr:`~topomap.planning.explore.ExploreConfig.recheck_p`)."""
    heading_check_m: float = HEADING_CHECK_M
    """With ``recheck_p``, also look at the point this far straight ahead
    (:attr:`~topomap.planning.explore.ExploreConfig.heading_check_m`)."""
    recheck_second_tries: bool = True
    """Look again on second tries too
    (:attr:`~topomap.planning.explore.ExploreConfig.recheck_second_tries`)."""

    @classmethod
    def paper(cls) -> ExploreTuning:
        """The paper's explorer exactly.

        No stall rule, no incident memory, no doubt cost, no re-check on the way.
        """
        return cls(
            stall_s=math.inf,
            confidence_cost_m=0.0,
            incident_radius_m=0.0,
            recheck_p=0.0,
            heading_check_m=0.0,
        )


def explorer_config(
    robot: RobotConfig,
    selection: Selection,
    goal_timeout_s: float,
    max_minutes: float,
    *,
    is_realtime: bool,
    threshold: float = 0.5,
    tuning: ExploreTuning | None = None,
) -> ExplorerConfig:
    """The explorer's settings for ``robot``: frontier costs at its speed and turn-rate limits.

    ``threshold`` is the probability at or above which a predicted edge is planned on;
    ``tuning`` what the run changes beyond the paper (:class:`ExploreTuning`).
    """
    tuning = tuning or ExploreTuning()
    from robot.explorer import ExplorerConfig
    from topomap.planning.explore import ExploreConfig

    return ExplorerConfig(
        explore=ExploreConfig(
            selection=selection,
            max_speed_mps=robot.limits.v_max_mps,
            max_turn_radps=robot.limits.omega_max_radps,
            goal_timeout_s=goal_timeout_s,
            stall_s=tuning.stall_s,
            confidence_cost_m=tuning.confidence_cost_m,
            incident_radius_m=tuning.incident_radius_m,
            recheck_p=tuning.recheck_p,
            heading_check_m=tuning.heading_check_m,
            recheck_second_tries=tuning.recheck_second_tries,
        ),
        max_duration_s=max_minutes * 60.0,
        is_realtime=is_realtime,
        threshold=threshold,
    )


def plan_threshold_of(choice: PlanThreshold, trav: Path | None) -> float:
    """The probability the explorer plans at: ``choice``, or the model's validation threshold.

    Raises:
        ConfigError: ``"model"`` without a Trav_θ checkpoint, or one that records no threshold.
    """
    from topomap.errors import ConfigError

    if choice != "model":
        return float(choice)
    if trav is None:
        raise ConfigError("--plan-threshold model needs a Trav_θ checkpoint, not the oracle")
    stats = trav / "stats.json"
    value = json.loads(stats.read_text()).get("threshold") if stats.is_file() else None
    if not isinstance(value, int | float) or not 0.0 < value < 1.0:
        raise ConfigError(f"{stats}: no validation 'threshold' in (0, 1) to plan at ({value!r})")
    return float(value)


def warn_if_unfit(trav: Path) -> None:
    """Log a warning when Trav_θ's training judged it not fit to drive (stats.json ``fitness``)."""
    from models.trav.fitness import fitness_warning

    warning = fitness_warning(trav)
    if warning is not None:
        logger.warning("%s", warning)


def report_models(trav: Path | None, bc: Path | None) -> dict[str, str]:
    """The report's ``models``: what scored edges and drove, and ``trav_fitness`` when unfit.

    ``trav_fitness`` holds the NOT FIT TO DRIVE warning of a Trav_θ whose training judged it
    unable to separate the classes on its validation maps.
    """
    from models.trav.fitness import fitness_warning

    models = {"trav": str(trav) if trav else "oracle", "bc": str(bc) if bc else "oracle"}
    warning = fitness_warning(trav) if trav is not None else None
    if warning is not None:
        models["trav_fitness"] = warning
    return models


def recording_path(record: RecordTarget, db: str | Path, map_name: str) -> Path | None:
    """Where the run's MCAP goes: ``record``, ``MAP.mcap`` next to the store for ``"auto"``."""
    from robot.backends.recording import default_recording_path

    if record == "auto":
        return default_recording_path(db, map_name)
    return record if isinstance(record, Path) else None


def wrap_recorder(
    stack: ExitStack, backend: RobotBackend, robot: RobotConfig, recording: Path | None
) -> tuple[RobotBackend, Callable[[], RobotState | None] | None]:
    """Wrap ``backend`` in the MCAP recorder when asked; closed by ``stack``.

    Returns:
        The backend the explorer drives, and the recorder's latest state (None without one).
    """
    from robot.backends.recording import RecordingBackend

    if recording is None:
        return backend, None
    recorder = stack.enter_context(RecordingBackend(backend, robot, recording))
    logger.info("recording the run into %s", recording)
    return recorder, recorder.latest_state


def start_live_view(
    stack: ExitStack,
    db: str | Path,
    map_name: str,
    live: LiveViewConfig | None,
    model: str,
    config: ExplorerConfig,
    state: Callable[[], RobotState | None] | None,
    explorer: Explorer,
) -> None:
    """Serve the live view of the run when asked; stopped by ``stack``."""
    if live is None:
        return
    import dataclasses

    from robot.live_view import LiveView

    live = dataclasses.replace(live, threshold=config.threshold)  # draw as the run plans
    view = LiveView(
        db, map_name, config=live, model=model, robot_state=state, plan=explorer.current_plan
    )
    stack.enter_context(view)


def jsonable(value: object) -> object:
    """``value`` (from :func:`dataclasses.asdict`) for JSON: a Selection as its name."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, Selection):
        return value.value
    return value
