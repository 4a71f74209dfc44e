"""Pinhole camera models and poses, in numpy, with Drake's camera convention.

Camera frame C: x right, y down, z out of the lens (the convention of Drake's RgbdSensor and
of OpenCV), so pixel (u, v) = (fx * x / z + cx, fy * y / z + cy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    focal_x: float
    focal_y: float
    center_x: float
    center_y: float

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [
                [self.focal_x, 0.0, self.center_x],
                [0.0, self.focal_y, self.center_y],
                [0.0, 0.0, 1.0],
            ]
        )

    def scaled_to(self, width: int, height: int) -> "CameraIntrinsics":
        """The same lens at another resolution (what a camera's lower modes do)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            width,
            height,
            self.focal_x * sx,
            self.focal_y * sy,
            (self.center_x + 0.5) * sx - 0.5,
            (self.center_y + 0.5) * sy - 0.5,
        )

    def horizontal_fov(self) -> float:
        return 2.0 * np.arctan2(self.width / 2.0, self.focal_x)


# Intel RealSense D435 colour stream at 640 x 480: about 69 x 42 degrees at 16:9, which at
# 4:3 gives fx = fy of about 615 px (the values librealsense reports for typical units).
REALSENSE_D435_COLOR = CameraIntrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
# Microsoft Kinect V2 colour stream: 1920 x 1080, fx = fy of about 1081 px.
KINECT_V2_COLOR = CameraIntrinsics(1920, 1080, 1081.4, 1081.4, 959.5, 539.5)
# Square centre crops (480 x 480 and 1080 x 1080 pixels of the sensors): the benchmark's
# images are square so that the M x M goal grid has square cells.
REALSENSE_D435_SQUARE = CameraIntrinsics(480, 480, 615.0, 615.0, 239.5, 239.5)
KINECT_V2_SQUARE = CameraIntrinsics(1080, 1080, 1081.4, 1081.4, 539.5, 539.5)


def look_at(eye_W: np.ndarray, target_W: np.ndarray, up_W=(0.0, 0.0, 1.0)) -> np.ndarray:
    """X_WC (4 x 4) of a camera at eye_W whose optical axis passes through target_W."""
    eye_W, target_W, up_W = (np.asarray(v, dtype=float) for v in (eye_W, target_W, up_W))
    z_C = target_W - eye_W
    if np.linalg.norm(z_C) < 1e-9:
        raise ValueError("camera eye and target coincide")
    z_C /= np.linalg.norm(z_C)
    x_C = np.cross(z_C, up_W)
    if np.linalg.norm(x_C) < 1e-9:
        raise ValueError("camera looks along its up vector; choose another up")
    x_C /= np.linalg.norm(x_C)
    y_C = np.cross(z_C, x_C)
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.column_stack([x_C, y_C, z_C])
    X_WC[:3, 3] = eye_W
    return X_WC


def project_points(
    intrinsics: CameraIntrinsics, X_WC: np.ndarray, p_W: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N x 2) of world points (N x 3), and their depth along the optical axis."""
    p_W = np.atleast_2d(np.asarray(p_W, dtype=float))
    R_WC, p_WC = X_WC[:3, :3], X_WC[:3, 3]
    p_C = (p_W - p_WC) @ R_WC
    depth = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p_C @ intrinsics.K.T)[:, :2] / depth[:, None]
    return uv, depth


def points_in_view(
    intrinsics: CameraIntrinsics, X_WC: np.ndarray, p_W: np.ndarray, margin_px: float = 0.0
) -> bool:
    """True when every point is in front of the camera and inside the image by margin_px."""
    uv, depth = project_points(intrinsics, X_WC, p_W)
    inside_u = (uv[:, 0] >= margin_px) & (uv[:, 0] <= intrinsics.width - 1 - margin_px)
    inside_v = (uv[:, 1] >= margin_px) & (uv[:, 1] <= intrinsics.height - 1 - margin_px)
    return bool(np.all((depth > 0) & inside_u & inside_v))
