"""Camera models as JSON, as the maps table keeps them."""

from __future__ import annotations

import numpy as np

from topomap.geometry.camera import CameraModel, Distortion


def camera_to_dict(camera: CameraModel) -> dict[str, object]:
    """A JSON-ready description of ``camera``."""
    return {
        "name": camera.name,
        "width": camera.width,
        "height": camera.height,
        "fx": camera.fx,
        "fy": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "distortion": camera.distortion.value,
        "coeffs": list(camera.coeffs),
        "T_base_camera": camera.T_base_camera.tolist(),
    }


def camera_from_dict(data: dict[str, object]) -> CameraModel:
    """The camera :func:`camera_to_dict` described."""
    coeffs = data["coeffs"]
    T = data["T_base_camera"]
    assert isinstance(coeffs, list) and isinstance(T, list)  # written by camera_to_dict
    return CameraModel(
        name=str(data["name"]),
        width=int(str(data["width"])),
        height=int(str(data["height"])),
        fx=float(str(data["fx"])),
        fy=float(str(data["fy"])),
        cx=float(str(data["cx"])),
        cy=float(str(data["cy"])),
        distortion=Distortion(str(data["distortion"])),
        coeffs=tuple(float(c) for c in coeffs),
        T_base_camera=np.array(T, dtype=np.float64),
    )
