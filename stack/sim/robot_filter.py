"""The robot's own points removed from a cloud: the known arm and gripper, at the joint
positions of the look, cover the points within SELF_MARGIN of their collision geometry.

Each collision geometry is taken as its convex hull (as the planner's collision checks take the
arm's meshes), in the world at the look's pose, as half-spaces: a point is on the robot when it
lies less than the margin outside every face plane of one hull (a slightly grown hull, whose
corners stick out a little further than the margin).
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.geometry import Box, Convex, Mesh, Role
from pydrake.planning import RobotDiagramBuilder
from scipy.spatial import ConvexHull

from stack.sim.scene import add_robot

SELF_MARGIN = 0.015


class RobotSelfFilter:
    def __init__(self, q_arm, margin: float = SELF_MARGIN):
        builder = RobotDiagramBuilder(time_step=0.0)
        plant = builder.plant()
        add_robot(plant, fingers_welded_open=True)
        plant.Finalize()
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, np.asarray(q_arm, dtype=float))
        query = plant.get_geometry_query_input_port().Eval(plant_context)
        # The grasp centre at the look's pose: where the wrist turns from.
        self.X_WTcp = plant.GetFrameByName("tcp").CalcPoseInWorld(plant_context)
        inspector = query.inspector()
        self._margin = margin
        self._hulls = []  # (lower, upper, equations): a bounding box and the face planes
        for geometry in inspector.GetAllGeometryIds(Role.kProximity):
            vertices_G = _shape_vertices(inspector.GetShape(geometry))
            X_WG = query.GetPoseInWorld(geometry)
            vertices_W = vertices_G @ X_WG.rotation().matrix().T + X_WG.translation()
            self._hulls.append((vertices_W.min(axis=0) - margin, vertices_W.max(axis=0) + margin,
                                ConvexHull(vertices_W).equations))

    def __call__(self, p_W: np.ndarray) -> np.ndarray:
        """True for the points on the robot."""
        p_W = np.asarray(p_W, dtype=float)
        on_robot = np.zeros(len(p_W), dtype=bool)
        for lower, upper, equations in self._hulls:
            near = np.flatnonzero(np.all((p_W >= lower) & (p_W <= upper), axis=1))
            if len(near):
                # equations: unit outward normals n and offsets c, n . p + c <= 0 inside.
                outside = p_W[near] @ equations[:, :3].T + equations[:, 3]
                on_robot[near[outside.max(axis=1) < self._margin]] = True
        return on_robot


@functools.lru_cache(maxsize=8)
def robot_self_filter(q_arm: tuple[float, ...]) -> RobotSelfFilter:
    """One filter per look pose (building one takes about 0.1 s)."""
    return RobotSelfFilter(q_arm)


def _shape_vertices(shape) -> np.ndarray:
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    if isinstance(shape, (Mesh, Convex)):
        hull = shape.GetConvexHull()
        return np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    raise ValueError(f"no bounding box for the robot's {type(shape).__name__} geometry")
