"""One RGB-D frame to a scene estimate: the cloud, the table, the objects, the one to pick and
the obstacles around it.

The robot is known: `robot_mask` (a self-filter, e.g. stack.sim.robot_filter) marks the points
on the arm and gripper at the pose of the look, and they are left to the planner's own model of
the robot.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from perception.objects import EstimatedObject, ObjectDescription, PickChoice, choose_object, fit_object
from perception.point_cloud.cloud import PointCloud, depth_to_point_cloud, ground_sample_distance
from perception.point_cloud.obstacles import ObstacleBox, obstacle_boxes
from perception.point_cloud.segment import TableFit, above_table, cluster_labels, fit_table_plane

# Fewer valid depth pixels than this: the frame is not an image of the scene.
MIN_VALID_FRACTION = 0.05
PICK_CLEARANCE = 0.01


@dataclasses.dataclass
class SceneEstimate:
    cloud: PointCloud  # every valid point, world frame
    table: TableFit
    labels: np.ndarray  # cluster of each point of `cloud` (-1: table, robot or noise)
    objects: list[EstimatedObject]  # one per cluster, the robot's left out
    pick: PickChoice
    obstacles: list[ObstacleBox]  # the height map's boxes, the object to pick left out
    failure: tuple[str, str] | None  # (reason, detail) when the frame gives no object to pick

    @property
    def object_to_pick(self) -> EstimatedObject | None:
        return self.pick.object


def estimate_scene(
    depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, X_WC: np.ndarray, description: ObjectDescription,
    depth_range: tuple[float, float] = (0.0, np.inf), table_extent=None, table_height: float = 0.0,
    robot_mask: Callable[[np.ndarray], np.ndarray] | None = None,
) -> SceneEstimate:
    cloud = depth_to_point_cloud(depth, rgb, K, X_WC, depth_range)
    table = fit_table_plane(cloud, table_height)
    labels = np.full(len(cloud), -1)
    if len(cloud) < MIN_VALID_FRACTION * np.size(depth):
        failure = ("no_depth", f"{len(cloud)} of {np.size(depth)} depth pixels are valid")
        return SceneEstimate(cloud, table, labels, [], PickChoice(None, None, failure), [], failure)
    standing = above_table(cloud, table, table_extent)
    if robot_mask is not None and np.any(standing):
        standing[standing] = ~robot_mask(cloud.p_W[standing])
    standing = np.flatnonzero(standing)
    labels[standing] = cluster_labels(cloud.p_W[standing])
    objects, kept = [], []
    for label in range(labels.max() + 1):
        members = labels == label
        depth_there = float(np.median(
            (cloud.p_W[members] - np.asarray(X_WC)[:3, 3]) @ np.asarray(X_WC)[:3, 2]
        ))
        objects.append(fit_object(cloud.subset(members), table.height, ground_sample_distance(depth_there, K)))
        kept.append(label)
    renumbered = np.full(labels.max() + 2, -1)
    renumbered[kept] = np.arange(len(kept))
    labels = np.where(labels >= 0, renumbered[labels], -1)
    pick = choose_object(objects, description)
    obstacle = labels >= 0
    if pick.object is not None:
        # The object to pick is the planner's own box; points in it (a face split off its
        # cluster) are not also an obstacle.
        obstacle &= (labels != pick.index) & ~inside_box(cloud.p_W, pick.object, PICK_CLEARANCE)
    obstacles = obstacle_boxes(cloud.p_W[obstacle], cloud.p_W, table.height)
    return SceneEstimate(cloud, table, labels, objects, pick, obstacles, pick.failure)


def inside_box(p_W: np.ndarray, box: EstimatedObject, margin: float) -> np.ndarray:
    """The points within `margin` of the object's upright box."""
    X_WO = box.X_WO
    p_O = (p_W - X_WO[:3, 3]) @ X_WO[:3, :3]
    return np.all(np.abs(p_O) <= box.size / 2 + margin, axis=1)
