"""The table plane removed from a world-frame cloud, and what stands on it clustered.

The table is known (its top is the world's z = 0 plane, as the robot's base stands on it); the
plane's height is still re-estimated from the cloud (the median of the points near it), so that
a small calibration offset does not leave a skin of table points. Points closer to the plane
than TABLE_TOLERANCE are the table. The rest are clustered by connected components of a voxel
grid (26-neighbourhood): two points belong to one cluster when a chain of occupied voxels
joins them. The voxels are taller than wide: the camera looks down steeply, so one pixel spans
a few centimetres of a vertical face, and an object's side comes as points far apart in z.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from perception.point_cloud.cloud import PointCloud

TABLE_TOLERANCE = 0.006
# Points this far from the known table plane take part in re-estimating it.
TABLE_SEARCH = 0.02
VOXEL_SIZE = (0.01, 0.01, 0.03)
MIN_CLUSTER_POINTS = 4
# Nothing on the table stands taller than this (bins, objects); higher points are not the scene's.
MAX_HEIGHT = 0.5


@dataclasses.dataclass
class TableFit:
    height: float  # the table top's z in the world, as seen
    inliers: int


def fit_table_plane(cloud: PointCloud, known_height: float = 0.0) -> TableFit:
    near = np.abs(cloud.p_W[:, 2] - known_height) < TABLE_SEARCH
    if not np.any(near):
        return TableFit(known_height, 0)
    # The table is the densest layer near the known height: the median of the lowest points.
    z = cloud.p_W[near, 2]
    low = z[z <= np.percentile(z, 60)]
    return TableFit(float(np.median(low)), int(near.sum()))


def above_table(cloud: PointCloud, table: TableFit, table_extent: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """A mask of the points standing on the table: above its plane, over its extent (xy)."""
    height = cloud.p_W[:, 2] - table.height
    mask = (height > TABLE_TOLERANCE) & (height < MAX_HEIGHT)
    if table_extent is not None:
        lower, upper = table_extent
        xy = cloud.p_W[:, :2]
        mask &= np.all((xy >= lower) & (xy <= upper), axis=1)
    return mask


def cluster_labels(p_W: np.ndarray, voxel_size=VOXEL_SIZE, min_points: int = MIN_CLUSTER_POINTS) -> np.ndarray:
    """A cluster index per point (0, 1, ... by decreasing size), -1 for clusters smaller than
    min_points."""
    if len(p_W) == 0:
        return np.zeros(0, dtype=int)
    cells = np.floor((p_W - p_W.min(axis=0)) / np.asarray(voxel_size)).astype(int)
    grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    grid[tuple(cells.T)] = True
    labelled, count = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    per_point = labelled[tuple(cells.T)] - 1
    sizes = np.bincount(per_point, minlength=count)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty(count, dtype=int)
    rank[order] = np.arange(count)
    labels = rank[per_point]
    labels[sizes[per_point] < min_points] = -1
    return labels
