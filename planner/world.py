"""What the planner plans in: a plant (arm joints only), its diagram context (collision
queries need the scene graph's), and the frame to place (the gripper's grasp centre)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class PlanningWorld:
    diagram: object
    plant: object
    diagram_context: object
    tcp_frame: object

    @property
    def plant_context(self):
        return self.plant.GetMyMutableContextFromRoot(self.diagram_context)

    def tcp_pose(self, q: np.ndarray):
        """X_WG of the grasp centre at joint positions q."""
        self.plant.SetPositions(self.plant_context, q)
        return self.tcp_frame.CalcPoseInWorld(self.plant_context)

    def clearance(self, q: np.ndarray, influence: float) -> float:
        """The smallest signed distance between two geometries that may collide at q, or
        `influence` when every pair is at least that far apart."""
        self.plant.SetPositions(self.plant_context, q)
        query_object = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        pairs = query_object.ComputeSignedDistancePairwiseClosestPoints(influence)
        return min((pair.distance for pair in pairs), default=influence)

    def geometry_name(self, geometry_id) -> str:
        query_object = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        inspector = query_object.inspector()
        frame_name = inspector.GetName(inspector.GetFrameId(geometry_id))
        return f"{frame_name}/{inspector.GetName(geometry_id)}"


@dataclasses.dataclass
class PlanFailure:
    """Why planning stopped: reason is one of REASONS, detail says where."""

    reason: str
    detail: str

    REASONS = ("unreachable", "in_collision", "solver_failed", "invalid_goal")

    def __post_init__(self):
        if self.reason not in self.REASONS:
            raise ValueError(f"unknown failure reason '{self.reason}'")

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}"
