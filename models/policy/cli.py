"""Subcommands of π_θ: ``export bc-dataset``, ``train bc``, ``export bc``.

Only config dataclasses are imported here; torch and the store are imported in the function
bodies so that ``topomap --help`` stays fast. ``eval bc``, which drives π_θ in the simulator,
is ``robot.cli.eval_bc``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Literal

from models.policy.config import BCConfig, TrainConfig
from topomap.errors import ConfigError

logger = logging.getLogger(__name__)

_POLICY = BCConfig()
_TRAIN = TrainConfig()


def _maps(text: str | None, available: list[str]) -> list[str]:
    if text is None:
        return available
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in available]
    if unknown:
        raise ConfigError(f"--maps: no map(s) {unknown} in the store; maps: {available}")
    return names


def _load_marks(path: Path | None) -> list[object]:
    from models.datasets.bc import EpisodeMark

    if path is None:
        return []
    if not path.is_file():
        raise ConfigError(f"--marks {path}: no such file")
    rows = json.loads(path.read_text())
    try:
        return [
            EpisodeMark(str(r["recording_path"]), int(r["stamp_ns"]), str(r["kind"])) for r in rows
        ]
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(
            f"--marks {path}: each entry needs recording_path, stamp_ns and kind ({err})"
        ) from err


def export_bc_dataset(
    db: str,
    out: Path,
    maps: str | None = None,
    image_size_px: int = _POLICY.image_size_px,
    marks: Path | None = None,
) -> None:
    """Export the 5 Hz episodes of maps as a self-contained behaviour-cloning dataset folder.

    The store indexes every 5 Hz tick (pose, commanded and measured velocities, camera frame
    stamps); the recordings are read again for the indexed frames, which are resized and
    written with Parquet tables, ``info.json`` and normalisation stats.

    For example:

        topomap export bc-dataset --db forest.sqlite --maps site-a,site-b --out runs/bc-data
        topomap export bc-dataset --db forest.sqlite --out runs/bc-data --marks events.json

    Args:
        db: The store (SQLite path or database URL).
        out: Folder to create (must be new or empty).
        maps: Comma-separated map names (default: every map).
        image_size_px: Side of the square images written (the policy's input size).
        marks: JSON list of {recording_path, stamp_ns, kind} interventions/collisions; episodes
            holding one are flagged and left out of training unless asked for.
    """
    from tqdm import tqdm

    from models.datasets.bc import EpisodeMark
    from models.datasets.bc import export_bc_dataset as export
    from topomap.store import Store

    with Store.open(db, create=False) as store:
        names = _maps(maps, [m.name for m in store.list_maps()])
        total = sum(
            len(store.samples(r.id)) for n in names for r in store.recordings(store.get_map(n).id)
        )
        with tqdm(total=total, unit="frame", desc="export") as bar:

            def advance(frames: int) -> None:
                bar.update(frames)

            summary = export(
                store, names, out, image_size_px=image_size_px,
                marks=[m for m in _load_marks(marks) if isinstance(m, EpisodeMark)],
                on_progress=advance,
            )  # fmt: skip
    print(
        f"wrote {summary.frames} frames in {summary.episodes} episodes "
        f"({summary.flagged_episodes} flagged, {summary.skipped_ticks} ticks skipped) to {out}"
    )


def train_bc(
    db: str,
    out: Path,
    maps: str | None = None,
    backbone: Literal["small", "dinov2-s14"] = "small",
    weights: Path | None = None,
    dataset: Path | None = None,
    policy: BCConfig = _POLICY,
    train: TrainConfig = _TRAIN,
    resume: bool = True,
) -> None:
    """Train the goal-conditioned behaviour-cloning policy π_θ (masked MSE over the chunk).

    Exports the maps' 5 Hz episodes to ``OUT/dataset`` first (or uses ``--dataset``), then
    trains with a progress bar, validation each epoch, the best checkpoint in ``OUT`` and the
    latest in ``OUT/last``; rerunning the same command resumes.

    For example:

        topomap train bc --db forest.sqlite --out runs/bc-small --maps site-a,site-b
        topomap train bc --db forest.sqlite --out runs/bc-dino --backbone dinov2-s14
            --weights dinov2_vits14_pretrain.pth
        topomap train bc --db x.sqlite --out runs/bc --dataset runs/bc-data --train.epochs 5

    Args:
        db: The store (SQLite path or database URL).
        out: Run folder.
        maps: Comma-separated training maps (default: every map).
        backbone: Image backbone ('small': pre-trained, frozen unless
            --policy.no-freeze-backbone; DINOv2 always stays frozen).
        weights: DINOv2 ViT-S/14 weights file or Hugging Face folder.
        dataset: An exported BC dataset to train on instead of exporting from the store.
        policy: Architecture.
        train: Optimisation.
        resume: Continue from OUT/last when present.
    """
    from dataclasses import replace

    from tqdm import tqdm

    from models.datasets.bc import export_bc_dataset as export
    from models.policy.config import DINOV2_IMAGE_PX
    from models.policy.train import train_bc_policy
    from topomap.store import Store

    config = replace(policy, backbone=backbone)
    if backbone == "dinov2-s14":  # its token width and input size, whatever the small defaults
        config = replace(config, embed_dim=384, image_size_px=DINOV2_IMAGE_PX)
    if dataset is None:
        dataset = out / "dataset"
        if not (dataset / "info.json").is_file():
            with Store.open(db, create=False) as store:
                names = _maps(maps, [m.name for m in store.list_maps()])
                robot = store.get_map(names[0]).robot
                config = config.with_robot(robot)
                export(store, names, dataset, cameras=config.cameras,
                       image_size_px=config.image_size_px)  # fmt: skip
    with tqdm(unit="batch", desc="train") as bar:

        def on_batch(done: int, loss: float) -> None:
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.4f}")

        result = train_bc_policy(
            dataset, out, config, train, weights=weights, resume=resume, on_batch=on_batch
        )
    print(
        f"trained {result.epochs_run} epochs on {result.train_windows} windows: best val loss "
        f"{result.best_val_loss:.4f}; checkpoint in {out}"
    )


def export_bc(
    model: Path,
    out: Path | None = None,
    format: Literal["onnx", "torchscript"] = "onnx",
    weights: Path | None = None,
) -> None:
    """Export a BC checkpoint as ONNX or TorchScript (encoder and fusion graphs), checked.

    For example:

        topomap export bc --model runs/bc-small --format onnx
        topomap export bc --model runs/bc-small --format torchscript --out robot/bc-ts

    Args:
        model: A BC checkpoint folder.
        out: Folder for the graphs (default: MODEL/export-FORMAT).
        format: 'onnx' (onnxruntime, TensorRT) or 'torchscript'.
        weights: DINOv2 weights, for a DINOv2 policy.
    """
    from models.policy.export import export_policy
    from models.policy.policy import load_policy

    folder = out or model / f"export-{format}"
    result = export_policy(load_policy(model, weights), folder, format)
    print(
        f"wrote {', '.join(str(f) for f in result.files)}; max |exported - torch| = "
        f"{result.max_abs_error:.2e}"
    )
