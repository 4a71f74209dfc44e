"""What Meshcat shows beyond the scene: the planned grasp-centre path of every segment as a
line, the predicted goal and the true target bin as markers."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform

from perception.calibration import CameraCalibration
from planner.pick_place import PickPlacePlan
from planner.world import PlanningWorld

PLAN_PATH = "planned_path"
GOAL_PATH = "goal"
HEATMAP_PATH = "goal_heatmap"
# Drawn just above the bin rims, so the quads are seen over the bins.
HEATMAP_HEIGHT = 0.085
_SEGMENT_COLOURS = {
    "approach": Rgba(0.1, 0.6, 1.0, 1.0),
    "descend": Rgba(0.1, 0.9, 0.9, 1.0),
    "lift": Rgba(1.0, 0.7, 0.1, 1.0),
    "transfer": Rgba(1.0, 0.4, 0.1, 1.0),
    "lower": Rgba(0.9, 0.2, 0.6, 1.0),
    "retreat": Rgba(0.6, 0.6, 0.6, 1.0),
}


def draw_plan(meshcat: Meshcat, plan: PickPlacePlan, worlds: dict[str, PlanningWorld]) -> None:
    meshcat.Delete(PLAN_PATH)
    for segment in plan.segments:
        world = worlds[segment.world]
        times = np.linspace(segment.trajectory.start_time(), segment.trajectory.end_time(), 40)
        points = np.column_stack(
            [world.tcp_pose(segment.trajectory.value(t).ravel()).translation() for t in times]
        )
        meshcat.SetLine(
            f"{PLAN_PATH}/{segment.name}", points, 3.0,
            _SEGMENT_COLOURS.get(segment.name, Rgba(1, 1, 1, 1)),
        )


def draw_goal(meshcat: Meshcat, predicted_W: np.ndarray, true_target_W: np.ndarray) -> None:
    meshcat.SetObject(f"{GOAL_PATH}/predicted", Sphere(0.015), Rgba(1.0, 0.1, 0.1, 0.9))
    meshcat.SetTransform(f"{GOAL_PATH}/predicted", RigidTransform(np.asarray(predicted_W, dtype=float)))
    meshcat.SetObject(f"{GOAL_PATH}/true_target", Sphere(0.01), Rgba(0.1, 1.0, 0.2, 0.9))
    meshcat.SetTransform(f"{GOAL_PATH}/true_target", RigidTransform(np.asarray(true_target_W, dtype=float)))


def draw_heatmap(meshcat: Meshcat, heatmap: np.ndarray, calibration: CameraCalibration) -> None:
    """The M x M goal heatmap as M * M quads on the plane of the bin tops, each cell where
    the robot camera sees it, coloured from blue (low score) to red (high)."""
    heatmap = np.asarray(heatmap, dtype=float)
    m = heatmap.shape[0]
    scores = (heatmap - heatmap.min()) / max(float(np.ptp(heatmap)), 1e-12)
    vertices, faces, colours = [], [], []
    for row in range(m):
        for column in range(m):
            corners_uv = [
                ((column + du) * calibration.width / m - 0.5, (row + dv) * calibration.height / m - 0.5)
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1))
            ]
            base = len(vertices)
            vertices += [calibration.pixel_to_plane(np.array(uv), HEATMAP_HEIGHT) for uv in corners_uv]
            faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            score = scores[row, column]
            colours += [[score, 0.2, 1.0 - score]] * 4
    meshcat.SetTriangleColorMesh(
        HEATMAP_PATH,
        np.asfortranarray(np.array(vertices).T),
        np.asfortranarray(np.array(faces, dtype=np.int32).T),
        np.asfortranarray(np.array(colours).T),
    )
