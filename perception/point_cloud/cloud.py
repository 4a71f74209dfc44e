"""A depth image (and its colour image) as a point cloud in the world frame.

Numpy back-projection with the pinhole model of perception.camera_model: pixel (u, v) at depth
z is p_C = (z (u - cx) / fx, z (v - cy) / fy, z), then p_W = X_WC p_C. Pixels with no valid
return (NaN, infinite, or outside the sensor's depth range) give no point.
"""

from __future__ import annotations

import dataclasses

import numpy as np

# Drake's RgbdSensor puts the centre of pixel (u, v) at (u + 0.5, v + 0.5) in its CameraInfo's
# coordinates: with it, the table comes out at z = 0 to 1e-7 m; without it, 1.1 mm high and the
# objects 5 mm off.
PIXEL_CENTRE = 0.5


@dataclasses.dataclass
class PointCloud:
    """N points in the world frame, their colours, and the pixel each came from."""

    p_W: np.ndarray  # N x 3, metres
    rgb: np.ndarray  # N x 3, uint8
    pixel: np.ndarray  # N x 2, (row, column)

    def __len__(self) -> int:
        return len(self.p_W)

    def subset(self, mask: np.ndarray) -> "PointCloud":
        return PointCloud(self.p_W[mask], self.rgb[mask], self.pixel[mask])


def depth_to_point_cloud(
    depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
    depth_range: tuple[float, float] = (0.0, np.inf),
) -> PointCloud:
    """The valid pixels of `depth` (H x W metres along the optical axis) as world points."""
    depth = np.asarray(depth, dtype=float)
    if depth.ndim != 2:
        raise ValueError(f"depth must be H x W, got shape {depth.shape}")
    if rgb.shape[:2] != depth.shape:
        raise ValueError(f"colour image {rgb.shape[:2]} and depth image {depth.shape} differ in size")
    rows, columns = np.nonzero(np.isfinite(depth) & (depth > depth_range[0]) & (depth < depth_range[1]))
    z = depth[rows, columns]
    p_C = np.column_stack([z * (columns + PIXEL_CENTRE - K[0, 2]) / K[0, 0], z * (rows + PIXEL_CENTRE - K[1, 2]) / K[1, 1], z])
    p_W = p_C @ np.asarray(X_WC)[:3, :3].T + np.asarray(X_WC)[:3, 3]
    return PointCloud(p_W, np.asarray(rgb)[rows, columns, :3].astype(np.uint8), np.column_stack([rows, columns]))


def ground_sample_distance(depth: float, K: np.ndarray) -> float:
    """The size of one pixel at `depth` metres from the camera."""
    return float(depth / K[0, 0])
