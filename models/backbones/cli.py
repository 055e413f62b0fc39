"""``topomap train backbone``: pre-train the small backbone on simulator renderings.

Registered in the ``topomap.commands`` entry-point group as ``train.backbone``; torch loads
inside the command, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

from topomap.errors import ConfigError


def train_backbone(
    data: Path,
    out: Path,
    *,
    epochs: int = 6,
    batch_size: int = 32,
    learning_rate: float = 2e-3,
    embed_dim: int = 64,
    stem_width: int = 32,
    fine_blocks: int = 0,
    blocks: int = 2,
    val_sites: int = 8,
    seed: int = 0,
) -> None:
    """Pre-train the small backbone on simulator renderings (``topomap sim backbone-data``).

    A SmallEncoder with per-patch linear heads learns the scene classes, the solid-scene depth
    and whether each patch's ground is safe; the encoder of the epoch best on the held-out
    sites is saved as safetensors (OUT) with its metadata and metrics (OUT with ``.json``).
    Examples, the shipped weights: ``topomap sim backbone-data --sites 5000-5059 --poses 40
    --out runs/bb`` then ``topomap train backbone --data runs/bb --out
    data/backbones/small-sim.safetensors --epochs 12`` (π_θ's); ``topomap sim backbone-data
    --sites 5000-5179 --out runs/bb180`` then ``topomap train backbone --data runs/bb180 --out
    data/backbones/small-sim-deep.safetensors --embed-dim 96 --stem-width 48 --fine-blocks 2
    --blocks 4 --epochs 8`` (Trav_θ's).

    Args:
        data: Folder from ``topomap sim backbone-data``.
        out: Weights file to write (.safetensors).
        epochs: Passes over the training sites.
        batch_size: Images per step.
        learning_rate: Peak AdamW learning rate.
        embed_dim: Token width C.
        stem_width: Channels of the 7 px stem.
        fine_blocks: Residual 3 x 3 blocks on the 7 px grid (before the 14 px patchify).
        blocks: Residual 3 x 3 blocks on the 14 px patch grid.
        val_sites: The last sites (by seed) held out for validation.
        seed: Seed of the initialisation, the order and the augmentation.
    """
    from tqdm import tqdm

    from models.backbones.pretrain import EpochReport, PretrainConfig, pretrain_backbone

    config = PretrainConfig(
        embed_dim=embed_dim,
        stem_width=stem_width,
        fine_blocks=fine_blocks,
        blocks=blocks,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        val_sites=val_sites,
        seed=seed,
        init_seed=seed,
    )
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out {out} must end in .safetensors")
    bar = tqdm(unit="image", desc="train backbone")

    def report(r: EpochReport) -> None:
        shown = ", ".join(f"{k} {v:.4f}" for k, v in r.metrics.items())
        bar.write(f"epoch {r.epoch}: {shown} in {r.seconds:.0f} s")

    def advance(n: int) -> None:
        bar.update(n)

    result = pretrain_backbone(data, out, config, on_batch=advance, on_epoch=report)
    bar.close()
    print(
        f"small backbone {result.path} (best epoch {result.best_epoch}, version "
        f"{result.encoder.version}): "
        + ", ".join(f"{k} {v:.4f}" for k, v in result.metrics.items())
    )
