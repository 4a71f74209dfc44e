"""What Meshcat shows of perception: the robot camera's point cloud (coloured), each cluster's
fitted box (the object to pick in green, the rest grey), the obstacle boxes the planner avoids,
and the chosen grasp as the gripper's two finger pads. Each is its own path under PERCEPTION_PATH,
so Meshcat's control panel shows or hides it, and a recording's HTML keeps it."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Meshcat, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import BaseField, Fields, PointCloud

from perception.point_cloud.scene_estimate import SceneEstimate
from planner.cloud_grasp import FINGER_VOLUMES

PERCEPTION_PATH = "perception"


def draw_perception(meshcat: Meshcat, estimate: SceneEstimate, X_WGrasp: RigidTransform | None = None) -> None:
    # The robot camera's box and view edges (meshcat_view.draw_camera_view) share the layer.
    for child in ("point_cloud", "clusters", "obstacles", "grasp"):
        meshcat.Delete(f"{PERCEPTION_PATH}/{child}")
    cloud = PointCloud(len(estimate.cloud), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = estimate.cloud.p_W.T
    cloud.mutable_rgbs()[:] = estimate.cloud.rgb.T
    meshcat.SetObject(f"{PERCEPTION_PATH}/point_cloud", cloud, point_size=0.004)
    chosen = estimate.pick.index
    for index, found in enumerate(estimate.objects):
        path = f"{PERCEPTION_PATH}/clusters/{index}"
        colour = Rgba(0.1, 0.9, 0.2, 0.5) if index == chosen else Rgba(0.6, 0.6, 0.6, 0.25)
        meshcat.SetObject(path, Box(*found.size), colour)
        meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(found.yaw), found.p_WO))
    for index, box in enumerate(estimate.obstacles):
        path = f"{PERCEPTION_PATH}/obstacles/{index}"
        meshcat.SetObject(path, Box(*box.size), Rgba(0.9, 0.3, 0.1, 0.2))
        meshcat.SetTransform(path, RigidTransform(np.asarray(box.centre)))
    if X_WGrasp is not None:
        for side, (lower, upper) in enumerate(FINGER_VOLUMES):
            path = f"{PERCEPTION_PATH}/grasp/finger{side}"
            meshcat.SetObject(path, Box(*(upper - lower)), Rgba(1.0, 0.8, 0.1, 0.8))
            meshcat.SetTransform(path, X_WGrasp @ RigidTransform((lower + upper) / 2))
