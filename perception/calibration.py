"""A calibrated camera: pixels to world rays and back, and the pixel where a ray meets a
horizontal plane (the plane of the bin tops, for the paper's grid-to-world map T)."""

from __future__ import annotations

import dataclasses

import numpy as np

from perception.camera_model import CameraIntrinsics, project_points


@dataclasses.dataclass(frozen=True)
class CameraCalibration:
    K: np.ndarray  # 3 x 3
    X_WC: np.ndarray  # 4 x 4, camera frame: x right, y down, z forward
    width: int
    height: int

    def __post_init__(self):
        if np.shape(self.K) != (3, 3) or np.shape(self.X_WC) != (4, 4):
            raise ValueError(f"calibration needs K 3 x 3 and X_WC 4 x 4, got {np.shape(self.K)} {np.shape(self.X_WC)}")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(
            self.width, self.height, self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        )

    def world_to_pixel(self, p_W: np.ndarray) -> np.ndarray:
        uv, _ = project_points(self.intrinsics, self.X_WC, np.atleast_2d(p_W))
        return uv if np.ndim(p_W) == 2 else uv[0]

    def pixel_ray_W(self, uv: np.ndarray) -> np.ndarray:
        """Unit direction (world) of the ray through pixel uv (pixel centres at integers)."""
        u, v = np.asarray(uv, dtype=float)
        direction_C = np.linalg.solve(self.K, [u, v, 1.0])
        direction_W = self.X_WC[:3, :3] @ direction_C
        return direction_W / np.linalg.norm(direction_W)

    def pixel_to_plane(self, uv: np.ndarray, plane_z: float) -> np.ndarray:
        """World point where the ray through uv meets the plane z = plane_z."""
        direction_W = self.pixel_ray_W(uv)
        origin_W = self.X_WC[:3, 3]
        if abs(direction_W[2]) < 1e-9:
            raise ValueError("the pixel's ray is parallel to the plane")
        distance = (plane_z - origin_W[2]) / direction_W[2]
        if distance <= 0:
            raise ValueError("the plane is behind the camera along this pixel's ray")
        return origin_W + distance * direction_W
