"""Panoramas of an edge's ends with the other end projected in: pure image composition."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from topomap import palette
from topomap.codec import decode_rgb
from topomap.geometry.camera import CameraModel, project
from topomap.geometry.frames import invert_transform, transform_from_pose, transform_points

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
ImageArray = npt.NDArray[np.uint8]

NODE_A_RGB = palette.NODE_A_RGB
"""Blue: the edge's first node, in panoramas and the map view (the paper's Fig. 4)."""
NODE_B_RGB = palette.NODE_B_RGB
"""Yellow: the edge's second node."""
DIM_FACTOR = 0.35
"""Brightness of an image in which the other node is not visible."""
GROUND_SAMPLES = 24
"""Points along the ground line from the viewer toward the target."""


@dataclass(frozen=True, slots=True)
class Sighting:
    """Where the other node appears in one camera of the viewer."""

    camera: str
    pixel: FloatArray
    """(2,) (u, v) in the camera's full-resolution image."""
    is_visible: bool


@dataclass(frozen=True, slots=True)
class RelativePosition:
    """The other node as seen from the viewer."""

    distance_m: float
    """Straight-line distance between the two nodes' base_link origins."""
    bearing_rad: float
    """Angle of the other node from the viewer's heading, counter-clockwise (left) positive."""

    def describe(self) -> str:
        """Like ``2.4 m, 35° left``."""
        degrees = math.degrees(self.bearing_rad)
        side = "left" if degrees > 0.5 else "right" if degrees < -0.5 else "ahead"
        angle = f"{abs(degrees):.0f}° {side}" if side != "ahead" else "ahead"
        return f"{self.distance_m:.1f} m, {angle}"


def relative_position(
    position_viewer: FloatArray, orientation_viewer: FloatArray, position_target: FloatArray
) -> RelativePosition:
    """Distance and bearing of ``position_target`` (3,) from a viewer at a pose.

    Args:
        position_viewer: (3,) map-frame metres.
        orientation_viewer: (4,) quaternion x, y, z, w of T_world_viewer.
        position_target: (3,) map-frame metres.
    """
    T_world_viewer = transform_from_pose(position_viewer, orientation_viewer)
    target_viewer = transform_points(invert_transform(T_world_viewer), position_target[None])[0]
    return RelativePosition(
        distance_m=float(np.linalg.norm(target_viewer)),
        bearing_rad=math.atan2(float(target_viewer[1]), float(target_viewer[0])),
    )


def sightings(
    T_world_viewer: FloatArray, cameras: Sequence[CameraModel], position_target: FloatArray
) -> list[Sighting]:
    """Projection of the target (3,) into each camera of a viewer at T_world_viewer (4, 4)."""
    out = []
    for camera in cameras:
        pixels, visible = project(position_target[None], T_world_viewer, camera)
        out.append(Sighting(camera.name, pixels[0], bool(visible[0])))
    return out


def decode_image(data: bytes, max_width_px: int) -> ImageArray:
    """RGB (H, W, 3) of JPEG/PNG bytes, resized to ``max_width_px`` wide.

    Large JPEGs are decoded at 1/2, 1/4 or 1/8 scale by libjpeg itself, which is several
    times faster than decoding at full size and resizing.

    Raises:
        ImageDecodeError: the bytes are not an image.
    """
    rgb = decode_rgb(data, min_width_px=max_width_px)
    if rgb.shape[1] == max_width_px:
        return rgb
    height = round(rgb.shape[0] * max_width_px / rgb.shape[1])
    shrink = rgb.shape[1] > max_width_px
    resized = cv2.resize(
        rgb, (max_width_px, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    )
    return np.asarray(resized, np.uint8)


def _ground_line(
    T_world_viewer: FloatArray, position_target: FloatArray, camera: CameraModel
) -> FloatArray:
    """(K, 2, 2) visible pixel segments of the ground line from the viewer to the target."""
    start = T_world_viewer[:3, 3]
    t = np.linspace(0.0, 1.0, GROUND_SAMPLES)[:, None]
    points = start[None] + t * (position_target - start)[None]
    pixels, visible = project(points, T_world_viewer, camera)
    both = visible[:-1] & visible[1:]
    segments: FloatArray = np.stack([pixels[:-1][both], pixels[1:][both]], axis=1)
    return segments


def draw_view(
    image: ImageArray,
    camera: CameraModel,
    T_world_viewer: FloatArray,
    position_target: FloatArray,
    target_rgb: tuple[int, int, int],
    caption: str,
) -> tuple[ImageArray, bool]:
    """One camera image with the target's marker and ground line, dimmed if it is not seen.

    Args:
        image: (H, W, 3) RGB, any size (the camera model is scaled to it).
        camera: the camera at full resolution.
        T_world_viewer: (4, 4) pose of the viewer's base_link.
        position_target: (3,) map-frame metres.
        target_rgb: marker colour.
        caption: text drawn next to the marker.

    Returns:
        The drawn image (a new array) and whether the target is visible in it.
    """
    height, width = image.shape[:2]
    scaled = camera.scaled(width, height)
    pixels, visible = project(position_target[None], T_world_viewer, scaled)
    is_visible = bool(visible[0])
    out = np.ascontiguousarray(image.copy())
    if not is_visible:
        out = (out.astype(np.float32) * DIM_FACTOR).astype(np.uint8)
        return out, False
    thickness = max(1, round(width / 160))
    for (u0, v0), (u1, v1) in _ground_line(T_world_viewer, position_target, scaled):
        cv2.line(out, (round(u0), round(v0)), (round(u1), round(v1)), target_rgb, thickness)
    u, v = round(float(pixels[0, 0])), round(float(pixels[0, 1]))
    radius = max(4, round(width / 28))
    cv2.circle(out, (u, v), radius + thickness, (0, 0, 0), thickness + 2)
    cv2.circle(out, (u, v), radius, target_rgb, thickness + 1)
    cv2.drawMarker(out, (u, v), target_rgb, cv2.MARKER_CROSS, radius, thickness)
    scale = max(0.35, width / 700)
    origin = (max(2, min(u + radius + 2, width - round(120 * scale))), max(12, v - radius))
    cv2.putText(out, caption, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thickness + 2)
    cv2.putText(out, caption, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, target_rgb, thickness)
    return out, True


def compose_panorama(
    images: Sequence[ImageArray],
    cameras: Sequence[CameraModel],
    T_world_viewer: FloatArray,
    position_target: FloatArray,
    target_rgb: tuple[int, int, int],
    caption: str,
    *,
    border_rgb: tuple[int, int, int] | None = None,
) -> tuple[ImageArray, list[bool]]:
    """The viewer's images side by side (camera order, e.g. left | front | right).

    Args:
        images: one (H_i, W_i, 3) RGB image per camera; resized to the first one's height.
        cameras: the matching camera models.
        T_world_viewer: (4, 4) pose of the viewer's base_link.
        position_target: (3,) the other node, map-frame metres.
        target_rgb: colour of the other node's marker.
        caption: drawn next to the marker (distance and bearing).
        border_rgb: frame colour of the viewer node (its colour in the map view).

    Returns:
        (H, sum W, 3) panorama and, per camera, whether the target is visible in it.

    Raises:
        ValueError: images and cameras differ in number.
    """
    if len(images) != len(cameras) or not images:
        raise ValueError(f"{len(images)} images for {len(cameras)} cameras")
    height = images[0].shape[0]
    views, seen = [], []
    for image, camera in zip(images, cameras, strict=True):
        resized = image
        if image.shape[0] != height:
            width = round(image.shape[1] * height / image.shape[0])
            resized = np.asarray(
                cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA), np.uint8
            )
        view, is_visible = draw_view(
            resized, camera, T_world_viewer, position_target, target_rgb, caption
        )
        views.append(view)
        seen.append(is_visible)
    panorama: ImageArray = np.concatenate(views, axis=1)
    if border_rgb is not None:
        edge = max(2, height // 60)
        panorama[:edge] = border_rgb
        panorama[-edge:] = border_rgb
        panorama[:, :edge] = border_rgb
        panorama[:, -edge:] = border_rgb
    return panorama, seen


def placeholder_image(width: int, height: int, text: str) -> ImageArray:
    """A dark (height, width, 3) image with centred text, for "no images" or "no edge"."""
    out = np.full((height, width, 3), 40, np.uint8)
    scale = max(0.5, width / 900)
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    cv2.putText(
        out,
        text,
        ((width - tw) // 2, (height + th) // 2),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (220, 220, 220),
        2,
    )
    return out


__all__ = [
    "DIM_FACTOR",
    "NODE_A_RGB",
    "NODE_B_RGB",
    "RelativePosition",
    "Sighting",
    "compose_panorama",
    "decode_image",
    "draw_view",
    "placeholder_image",
    "relative_position",
    "sightings",
]
