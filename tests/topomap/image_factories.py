"""Test images whose colours say where they came from: for the codec and ingest tests."""

from __future__ import annotations

import numpy as np

RED, GREEN, BLUE = (220, 40, 20), (30, 200, 60), (10, 50, 230)


def quadrants(height: int, width: int) -> np.ndarray:
    """RGB image (H, W, 3): red, green, blue and white quadrants."""
    image = np.zeros((height, width, 3), np.uint8)
    image[: height // 2, : width // 2] = RED
    image[: height // 2, width // 2 :] = GREEN
    image[height // 2 :, : width // 2] = BLUE
    image[height // 2 :, width // 2 :] = 255
    return image
