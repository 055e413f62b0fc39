"""The torch view of an exported Trav_θ dataset, with the reference release's augmentation."""

from __future__ import annotations

import logging

import numpy as np
import numpy.typing as npt
import torch
from torch.utils.data import Dataset

from models.datasets.trav import TravIndex, camera_models
from models.trav.config import GoalEncoding, TrainConfig
from models.trav.network import encode_goal
from topomap.geometry.camera import project_camera

logger = logging.getLogger(__name__)

_GRAY = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def jitter_colour(
    image: npt.NDArray[np.float32], rng: np.random.Generator, config: TrainConfig
) -> npt.NDArray[np.float32]:
    """Random brightness, contrast and saturation (torchvision ``ColorJitter`` semantics).

    Args:
        image: (3, H, W) RGB in [0, 1].
        rng: source of the random factors.
        config: ranges (``brightness``, ``contrast``, ``saturation``).

    Returns:
        (3, H, W) RGB in [0, 1].
    """
    out = image * rng.uniform(1 - config.brightness, 1 + config.brightness)
    out = np.clip(out, 0.0, 1.0)
    gray = np.tensordot(_GRAY, out, axes=1)  # (H, W)
    c = rng.uniform(1 - config.contrast, 1 + config.contrast)
    out = np.clip(c * out + (1 - c) * gray.mean(), 0.0, 1.0)
    gray = np.tensordot(_GRAY, out, axes=1)
    s = rng.uniform(1 - config.saturation, 1 + config.saturation)
    jittered: npt.NDArray[np.float32] = np.clip(s * out + (1 - s) * gray[None], 0.0, 1.0)
    return jittered.astype(np.float32)


class TravSamples(Dataset[dict[str, torch.Tensor]]):
    """Samples of a :class:`TravIndex` as tensors.

    Each item: ``image_index`` (), position of the sample's image in :attr:`image_shas`;
    ``goal`` (W,) the encoded goal (with ``has_target_kind``, its last entry 1.0 where the
    target is a frontier node); ``label`` () 1 traversable / 0 untraversable; and, when
    ``with_images``, ``image`` (3, 224, 224) RGB in [0, 1]. With ``augment``, the goal moves by
    Gaussian noise (re-projected through the camera; kept if it would leave the image) and the
    image gets colour jitter. Randomness derives from (seed, epoch, item), so runs repeat.
    """

    def __init__(
        self,
        index: TravIndex,
        encoding: GoalEncoding,
        *,
        with_images: bool,
        augment: bool,
        config: TrainConfig,
        has_target_kind: bool = False,
    ) -> None:
        self.index = index
        self.encoding = encoding
        self.has_target_kind = has_target_kind
        self.with_images = with_images
        self.augment = augment
        self.config = config
        self.epoch = 0
        self.image_shas: list[str] = sorted(set(index.columns["image_sha256"].tolist()))
        position = {sha: i for i, sha in enumerate(self.image_shas)}
        self._image_of = np.array(
            [position[s] for s in index.columns["image_sha256"]], dtype=np.int64
        )
        cols = index.columns
        self._goal = np.stack([cols["goal_x_m"], cols["goal_y_m"], cols["goal_z_m"]], 1)
        self._pixel = np.stack([cols["u_px"], cols["v_px"]], 1).astype(np.float64)
        self._wh = np.stack([cols["camera_width_px"], cols["camera_height_px"]], 1)
        self._labels = cols["label"].astype(np.int64)
        self._is_frontier = cols["target_is_frontier"].astype(bool)
        self._cameras = camera_models(index)
        self._images: dict[int, npt.NDArray[np.uint8]] = {}

    def __len__(self) -> int:
        return len(self._labels)

    def set_epoch(self, epoch: int) -> None:
        """Draw new augmentation for the next pass."""
        self.epoch = epoch

    @property
    def labels(self) -> npt.NDArray[np.int64]:
        """(S,) labels."""
        return self._labels

    @property
    def image_of(self) -> npt.NDArray[np.int64]:
        """(S,) index into :attr:`image_shas` of each sample."""
        return self._image_of

    def image(self, image_index: int) -> npt.NDArray[np.uint8]:
        """(224, 224, 3) RGB uint8, decoded once and kept."""
        if image_index not in self._images:
            self._images[image_index] = self.index.load_image(self.image_shas[image_index])
        return self._images[image_index]

    def _noisy_goal(
        self, item: int, rng: np.random.Generator
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        goal, pixel = self._goal[item], self._pixel[item]
        if not self.augment or self.config.goal_noise_m == 0:
            return goal, pixel
        moved = goal + rng.normal(0.0, self.config.goal_noise_m, 3)
        camera = self._cameras[
            (str(self.index.columns["map"][item]), str(self.index.columns["camera"][item]))
        ]
        pixels, visible = project_camera(camera, moved[None])
        if not visible[0]:
            return goal, pixel
        return moved, pixels[0]

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.config.seed, self.epoch, item])
        goal, pixel = self._noisy_goal(item, rng)
        encoded = encode_goal(
            torch.from_numpy(goal[None]),
            torch.from_numpy(pixel[None]),
            torch.from_numpy(self._wh[item][None].astype(np.float64)),
            self.encoding,
            self._target_kind([item]),
        )[0]
        out = {
            "image_index": torch.tensor(self._image_of[item]),
            "goal": encoded,
            "label": torch.tensor(self._labels[item]),
        }
        if self.with_images:
            out["image"] = self.image_tensor(int(self._image_of[item]), rng)
        return out

    def _target_kind(self, items: list[int]) -> torch.Tensor | None:
        """(B,) whether each sample's target is a frontier node; None without target kinds."""
        if not self.has_target_kind:
            return None
        return torch.from_numpy(self._is_frontier[items])

    def image_tensor(self, image_index: int, rng: np.random.Generator) -> torch.Tensor:
        """(3, 224, 224) RGB in [0, 1] of one image, colour-jittered when augmenting."""
        image = self.image(image_index).transpose(2, 0, 1).astype(np.float32) / 255.0
        if self.augment:
            image = jitter_colour(image, rng, self.config)
        return torch.from_numpy(np.ascontiguousarray(image))

    def image_batches(self, batch_size: int, rank: int = 0, world: int = 1) -> list[list[int]]:
        """This epoch's batches of sample indices, grouped by image, for process ``rank``.

        Images are shuffled (seed, epoch) and dealt to the processes in turn; a batch takes
        whole images (all their samples) until it holds at least ``batch_size`` samples, so the
        backbone runs once per image and not once per sample. Every process gets the same
        number of batches (the shortest share), as DistributedDataParallel needs.
        """
        rng = np.random.default_rng([self.config.seed, self.epoch, 7])
        order = rng.permutation(len(self.image_shas))
        by_image: dict[int, list[int]] = {}
        for item, image in enumerate(self._image_of.tolist()):
            by_image.setdefault(image, []).append(item)
        shares: list[list[list[int]]] = []
        for r in range(world):
            batches: list[list[int]] = [[]]
            for image in order[r::world].tolist():
                if len(batches[-1]) >= batch_size:
                    batches.append([])
                batches[-1].extend(by_image.get(image, []))
            shares.append([b for b in batches if b])
        count = min(len(b) for b in shares)
        return shares[rank][:count]

    def collate_by_image(
        self, items: list[int]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Inputs of a batch whose samples share images.

        Returns:
            images (U, 3, 224, 224) of the U distinct images, image_of (B,) row of each sample
            in ``images``, goal (B, W), label (B,).
        """
        images, image_of, encoded, labels = self.collate_goals(items)
        tensors = [
            self.image_tensor(
                image, np.random.default_rng([self.config.seed, self.epoch, 1, image])
            )
            for image in images.tolist()
        ]
        return torch.stack(tensors), image_of, encoded, labels

    def collate_goals(
        self, items: list[int]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Like :meth:`collate_by_image` without decoding images (for cached tokens).

        Returns:
            images (U,) positions in :attr:`image_shas` of the U distinct images, image_of (B,)
            row of each sample in ``images``, goal (B, W), label (B,).
        """
        images = list(dict.fromkeys(int(self._image_of[i]) for i in items))
        row = {image: k for k, image in enumerate(images)}
        goals, pixels = [], []
        for item in items:
            goal, pixel = self._noisy_goal(
                item, np.random.default_rng([self.config.seed, self.epoch, item])
            )
            goals.append(goal)
            pixels.append(pixel)
        labels = self._labels[items]
        encoded = encode_goal(
            torch.from_numpy(np.stack(goals)),
            torch.from_numpy(np.stack(pixels)),
            torch.from_numpy(self._wh[items].astype(np.float64)),
            self.encoding,
            self._target_kind(items),
        )
        image_of = torch.tensor([row[int(self._image_of[i])] for i in items], dtype=torch.int64)
        return (
            torch.tensor(images, dtype=torch.int64),
            image_of,
            encoded,
            torch.from_numpy(labels.astype(np.int64)),
        )
