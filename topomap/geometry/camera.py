"""Camera models and the projection P_I of the paper's Definition 1.

Two lens models: pinhole with OpenCV's radial-tangential distortion (``k1, k2, p1, p2[, k3]``,
ROS ``plumb_bob``) and the equidistant fisheye (``k1..k4``, OpenCV ``fisheye``, ROS
``equidistant``). Pixels follow OpenCV: (u, v) = (column, row), the centre of the top-left pixel
at (0, 0); a point is inside the image when ``0 <= u < width`` and ``0 <= v < height``.
Camera frames are optical frames (z forward, x right, y down), placed on the robot by
``T_base_camera``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import numpy.typing as npt

from topomap.errors import ConfigError
from topomap.geometry.frames import invert_transform, transform_points

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

MIN_DEPTH_M = 1e-6
"""Points closer than this along the optical axis are not visible."""


class Distortion(Enum):
    """Lens distortion models."""

    NONE = "none"
    RADTAN = "radtan"
    """OpenCV projectPoints: k1, k2, p1, p2 and optionally k3 (ROS plumb_bob)."""
    EQUIDISTANT = "equidistant"
    """OpenCV fisheye.projectPoints: k1, k2, k3, k4 (ROS equidistant)."""


_COEFF_COUNTS = {Distortion.NONE: (0,), Distortion.RADTAN: (4, 5), Distortion.EQUIDISTANT: (4,)}


def _radial_limit(coeffs: tuple[float, ...], upper: float) -> float:
    """Largest argument below ``upper`` over which the distortion stays monotonic.

    For radtan the argument is the undistorted radius r and the map r -> r(1 + k1 r^2 + ...);
    for equidistant it is the angle theta and theta -> theta(1 + k1 theta^2 + ...). Beyond the
    first turning point, far-away points fold back into the image, so they are not visible.
    """
    grid = np.linspace(0.0, upper, 20001)
    sq = grid * grid
    poly = np.ones_like(grid)
    power = np.ones_like(grid)
    for k in coeffs:
        power = power * sq
        poly = poly + k * power
    mapped = grid * poly
    turning = np.nonzero(np.diff(mapped) <= 0.0)[0]
    return float(grid[turning[0]]) if len(turning) else upper


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Intrinsics, image size and mounting of one camera."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: Distortion = Distortion.NONE
    coeffs: tuple[float, ...] = ()
    """Distortion coefficients in OpenCV order for ``distortion``."""
    T_base_camera: FloatArray = field(default_factory=lambda: np.eye(4))
    """(4, 4) pose of the camera's optical frame in base_link."""
    max_radius: float = field(init=False, repr=False, compare=False, default=math.inf)
    """Beyond this the lens model folds back: radtan radius (normalised), equidistant angle."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(
                f"camera {self.name!r}: image size {self.width}x{self.height} invalid"
            )
        for key in ("fx", "fy"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"camera {self.name!r}: {key}={value!r} must be positive")
        for key in ("cx", "cy"):
            if not math.isfinite(getattr(self, key)):
                raise ConfigError(f"camera {self.name!r}: {key} must be finite")
        counts = _COEFF_COUNTS[self.distortion]
        if len(self.coeffs) not in counts:
            raise ConfigError(
                f"camera {self.name!r}: distortion {self.distortion.value!r} takes "
                f"{' or '.join(map(str, counts))} coefficients, got {len(self.coeffs)}"
            )
        T = np.asarray(self.T_base_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
            raise ConfigError(f"camera {self.name!r}: T_base_camera must be a 4x4 rigid transform")
        T = T.copy()
        T.flags.writeable = False
        object.__setattr__(self, "T_base_camera", T)
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))
        if self.distortion is Distortion.RADTAN:
            radial = (self.coeffs[0], self.coeffs[1]) + (
                (self.coeffs[4],) if len(self.coeffs) == 5 else ()
            )
            limit = _radial_limit(radial, 20.0)
        elif self.distortion is Distortion.EQUIDISTANT:
            limit = _radial_limit(self.coeffs, math.pi / 2)
        else:
            limit = math.inf
        object.__setattr__(self, "max_radius", limit)

    @property
    def K(self) -> FloatArray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera for images resized to ``width`` x ``height`` pixels."""
        sx = width / self.width
        sy = height / self.height
        return replace(
            self,
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
        )


def project_camera(camera: CameraModel, points_camera: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Project points (N, 3) in the camera's optical frame to pixels.

    Returns:
        pixels (N, 2) as (u, v), and visible (N,): in front of the camera, within the lens's
        monotonic region, and inside the image after distortion.
    """
    p = np.atleast_2d(np.asarray(points_camera, dtype=np.float64))
    z = p[:, 2]
    in_front = z > MIN_DEPTH_M
    safe_z = np.where(in_front, z, 1.0)
    x = p[:, 0] / safe_z
    y = p[:, 1] / safe_z
    r2 = x * x + y * y
    if camera.distortion is Distortion.RADTAN:
        c = camera.coeffs
        k1, k2, p1, p2 = c[0], c[1], c[2], c[3]
        k3 = c[4] if len(c) == 5 else 0.0
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        in_lens = r2 <= camera.max_radius**2
    elif camera.distortion is Distortion.EQUIDISTANT:
        r = np.sqrt(r2)
        theta = np.arctan(r)
        t2 = theta * theta
        c = camera.coeffs
        theta_d = theta * (1.0 + t2 * (c[0] + t2 * (c[1] + t2 * (c[2] + t2 * c[3]))))
        scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
        xd = x * scale
        yd = y * scale
        in_lens = theta <= camera.max_radius
    else:
        xd, yd = x, y
        in_lens = np.ones(len(p), dtype=bool)
    u = camera.fx * xd + camera.cx
    v = camera.fy * yd + camera.cy
    pixels = np.stack([u, v], axis=1)
    inside = (u >= 0.0) & (u < camera.width) & (v >= 0.0) & (v < camera.height)
    visible: BoolArray = in_front & in_lens & inside
    return pixels, visible


def project(
    points_world: FloatArray, T_world_robot: FloatArray, camera: CameraModel
) -> tuple[FloatArray, BoolArray]:
    """P_I: project world points (N, 3) into ``camera`` on a robot at ``T_world_robot`` (4, 4).

    Returns:
        pixels (N, 2) and visible (N,), as :func:`project_camera`.
    """
    T_camera_world = invert_transform(T_world_robot @ camera.T_base_camera)
    return project_camera(camera, transform_points(T_camera_world, points_world))
