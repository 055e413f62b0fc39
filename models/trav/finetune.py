"""Fine-tuning Trav_θ from a checkpoint: which model ``--init`` names, and what it fixes.

The init model fixes the architecture and the backbone (a fine-tuned model loads its weights,
so it must be built alike); the optimisation defaults drop to :data:`FINETUNE_EPOCHS` epochs at
:data:`FINETUNE_LEARNING_RATE`, as training continues from a good start. The new checkpoint
records its parent (the name it has in the store, the shipped model's name, or its path) in
config.json and stats.json (``lineage``), and the store's model row keeps it (``parent``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

from models.shipped import SHIPPED_MODELS, shipped_names
from models.trav.config import BackboneKind, TrainConfig, TravConfig
from topomap.errors import ConfigError

if TYPE_CHECKING:
    from topomap.store import Store

FINETUNE_EPOCHS = 8
"""``--train.epochs`` with ``--init`` unless given (training anew: 20)."""
FINETUNE_LEARNING_RATE = 3e-4
"""``--train.learning-rate`` with ``--init`` unless given (training anew: 1e-3)."""

_TRAV = TravConfig()
_TRAIN = TrainConfig()


@dataclass(frozen=True, slots=True)
class InitModel:
    """The checkpoint a run fine-tunes from."""

    path: Path
    """Its checkpoint folder (absolute)."""
    name: str
    """How the lineage names it: its store name, the shipped model's name, or its path."""
    trav: TravConfig
    """Its architecture, which the fine-tuned model keeps."""
    backbone_weights: Path | None
    """The DINOv2 file it was trained on (None for the small backbone, kept in the folder)."""
    label_snapshot_id: object
    """The label snapshot it was trained on (of its own store), as recorded."""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form, config.json's and stats.json's ``lineage.parent``."""
        return {
            "name": self.name,
            "path": str(self.path),
            "label_snapshot_id": self.label_snapshot_id,
        }


def _read(path: Path, name: str) -> InitModel:
    from models.trav.checkpoint import CONFIG_FILE, read_checkpoint_config
    from topomap.errors import CheckpointError

    config = read_checkpoint_config(path)
    try:
        trav = TravConfig.from_dict(dict(config["trav"]))  # type: ignore[call-overload]
    except (ConfigError, KeyError, TypeError) as err:
        raise CheckpointError(f"{path / CONFIG_FILE}: bad 'trav' section: {err}") from err
    backbone = config.get("backbone")
    recorded = backbone.get("weights") if isinstance(backbone, dict) else None
    data = config.get("data")
    snapshot = data.get("label_snapshot_id") if isinstance(data, dict) else None
    return InitModel(
        path=path.resolve(),
        name=name,
        trav=trav,
        backbone_weights=Path(str(recorded)) if recorded else None,
        label_snapshot_id=snapshot,
    )


def resolve_init(spec: str, store: Store | None) -> InitModel:
    """The checkpoint ``--init`` names: a folder, a model name in the store, or a shipped name.

    Args:
        spec: The ``--init`` value.
        store: The store trained from (its registered models are looked up), if open.

    Raises:
        ConfigError: nothing of that name; the message lists the store's and shipped models.
        CheckpointError: the folder is not a Trav_θ checkpoint.
    """
    given = Path(spec)
    registered = {m.name: m for m in store.list_models()} if store is not None else {}
    if given.is_dir():
        resolved = given.resolve()
        by_path = [
            m.name
            for m in registered.values()
            if m.kind == "trav" and Path(m.path).resolve() == resolved
        ]
        if by_path:
            name = by_path[0]
        elif resolved.parent == SHIPPED_MODELS.resolve():
            name = resolved.name
        else:
            name = str(resolved)
        return _read(given, name)
    if spec in registered:
        model = registered[spec]
        if model.kind != "trav":
            raise ConfigError(f"--init {spec}: the store's model {spec!r} is a {model.kind} model")
        if not Path(model.path).is_dir():
            raise ConfigError(
                f"--init {spec}: the store's model {spec!r} lives at {model.path}, which is not "
                f"a folder here; pass its checkpoint folder"
            )
        return _read(Path(model.path), spec)
    if "/" not in spec and spec in shipped_names():
        return _read(SHIPPED_MODELS / spec, spec)
    raise ConfigError(
        f"--init {spec}: no such checkpoint folder, model in the store "
        f"({', '.join(sorted(registered)) or 'none'}) or shipped model "
        f"({', '.join(shipped_names()) or 'none'})"
    )


def init_trav_config(
    init: InitModel, trav: TravConfig, backbone: str | None, weights: Path | None
) -> TravConfig:
    """The architecture of a fine-tuning run: the init model's; other flags must agree.

    Args:
        init: The model fine-tuned from.
        trav: The ``--trav.*`` given (the defaults when none were).
        backbone: ``--backbone``, if given.
        weights: ``--weights``, if given.

    Raises:
        ConfigError: ``--backbone``, ``--weights`` or a ``--trav.*`` field contradicts the init
            model; the message names each and the init model's value.
    """
    problems: list[str] = []
    if backbone is not None and BackboneKind(backbone) is not init.trav.backbone:
        problems.append(f"--backbone {backbone} (it has {init.trav.backbone.value})")
    if weights is not None and init.trav.backbone is BackboneKind.SMALL:
        problems.append(f"--weights {weights} (its small backbone's weights are in the folder)")
    for f in fields(TravConfig):
        value = getattr(trav, f.name)
        if value != getattr(_TRAV, f.name) and value != getattr(init.trav, f.name):
            problems.append(
                f"--trav.{f.name.replace('_', '-')} {_spelt(value)} "
                f"(it has {_spelt(getattr(init.trav, f.name))})"
            )
    if problems:
        raise ConfigError(
            f"--init {init.name}: the architecture and backbone come from the init model; "
            f"drop {', '.join(problems)}"
        )
    return init.trav


def _spelt(value: object) -> str:
    return str(getattr(value, "value", value))


def finetune_train_config(train: TrainConfig) -> TrainConfig:
    """``train`` with the fine-tuning defaults where it has the training-anew ones."""
    changes: dict[str, object] = {}
    if train.epochs == _TRAIN.epochs:
        changes["epochs"] = FINETUNE_EPOCHS
    if train.learning_rate == _TRAIN.learning_rate:
        changes["learning_rate"] = FINETUNE_LEARNING_RATE
    return replace(train, **changes)  # type: ignore[arg-type]  # fields of TrainConfig
