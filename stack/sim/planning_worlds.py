"""The planner's views of a scene: the arm (fingers welded open) among welded obstacles,
with the object to move either on the table ("approach") or in the hand ("carry").

The obstacles are either the scenario's exact geometry (privileged state) or what the robot
camera saw (perceived state, a PerceivedScene): the known robot and table, the height map's
boxes of everything else, and the object to pick as the upright box fitted to its points.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from pydrake.geometry import Box, CollisionFilterDeclaration, GeometrySet, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.planning import RobotDiagramBuilder

from planner.limits import JointLimits, joint_limits_from_plant
from planner.pick_place import PickPlaceOptions, PickPlacePlan, PickPlaceRequest, plan_pick_and_place
from planner.world import PlanningWorld
from perception.point_cloud.obstacles import ObstacleBox
from stack.sim.scenario import LooseObjectSpec, Scenario
from stack.sim.scene import (
    add_loose_object,
    add_robot,
    add_static_scene,
    add_table,
    filter_robot_self_collisions,
    loose_object_resting_pose,
)


# URDFs carry no acceleration limits. These are the planner's, with velocities at 60% of the
# URDF's, so that the held object rides without slipping.
ARM_ACCELERATION_LIMITS = np.full(6, 3.0)
VELOCITY_SCALE = 0.6

# The URDF allows +-2 pi on most joints, so IK could wander to an equivalent configuration
# two turns away or flip the elbow under the table. The planner keeps to one branch: shoulder
# above the table, elbow up, as the home configuration is.
UR5_PLANNING_POSITION_LIMITS = {
    "shoulder_pan_joint": (-math.pi, math.pi),
    "shoulder_lift_joint": (-math.pi, 0.0),
    "elbow_joint": (0.0, math.pi),
    "wrist_1_joint": (-2 * math.pi, math.pi / 2),
    "wrist_2_joint": (-math.pi, 0.0),
    "wrist_3_joint": (-math.pi, math.pi),
}


@dataclasses.dataclass
class PerceivedScene:
    """What the planner knows of a scene from the camera (the robot and table are known)."""

    object: LooseObjectSpec  # the object to pick, as the box fitted to its points
    obstacles: list[ObstacleBox]  # everything else standing on the table
    grasps: list[RigidTransform]  # chosen from the object's points, best first


def build_planning_world(
    scenario: Scenario, X_GO: RigidTransform | None = None, perceived: PerceivedScene | None = None,
) -> PlanningWorld:
    """With X_GO the object rides in the hand at X_GO; otherwise it stands where it starts.

    Distractors (or, with `perceived`, the seen obstacles) are welded where they stand. The
    planner asks distances only, so the table and bins carry no hydroelastic representation.
    """
    builder = RobotDiagramBuilder(time_step=0.0)
    plant, scene_graph = builder.plant(), builder.scene_graph()
    models = add_robot(plant, fingers_welded_open=True)
    for joint_name, (lower, upper) in UR5_PLANNING_POSITION_LIMITS.items():
        joint = plant.GetJointByName(joint_name, models.ur5)
        joint.set_position_limits(
            np.maximum([lower], joint.position_lower_limits()),
            np.minimum([upper], joint.position_upper_limits()),
        )
    if perceived is None:
        add_static_scene(plant, scenario, hydroelastic=False)
        for index, spec in enumerate(scenario.distractors):
            add_loose_object(
                plant, spec, f"distractor{index}", weld_to=plant.world_frame(),
                X_FO=loose_object_resting_pose(spec),
            )
        object_spec = scenario.object
    else:
        add_table(plant, scenario, hydroelastic=False)
        for index, box in enumerate(perceived.obstacles):
            plant.RegisterCollisionGeometry(
                plant.world_body(), RigidTransform(box.centre), Box(*box.size), f"seen{index}",
                ProximityProperties(),
            )
        object_spec = perceived.object
    tcp_frame = plant.GetFrameByName("tcp", models.gripper)
    if X_GO is None:
        held = None
        add_loose_object(
            plant, object_spec, "object", weld_to=plant.world_frame(),
            X_FO=loose_object_resting_pose(object_spec),
        )
    else:
        held = add_loose_object(plant, object_spec, "object", weld_to=tcp_frame, X_FO=X_GO)
    plant.Finalize()
    filter_robot_self_collisions(plant, scene_graph, models)
    if held is not None:
        # The held object leaves the table at the lift's first instant; its clearance to the
        # bins and distractors is still checked all the way.
        table = GeometrySet(
            [g for g in plant.GetCollisionGeometriesForBody(plant.world_body())
             if scene_graph.model_inspector().GetName(g) == "table"]
        )
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(
                GeometrySet(plant.GetCollisionGeometriesForBody(held)), table
            )
        )
    diagram = builder.Build()
    return PlanningWorld(diagram, plant, diagram.CreateDefaultContext(), tcp_frame)


def planner_limits(world: PlanningWorld) -> JointLimits:
    return joint_limits_from_plant(world.plant, ARM_ACCELERATION_LIMITS).scaled(VELOCITY_SCALE, 1.0)


@dataclasses.dataclass
class ScenePlan:
    plan: PickPlacePlan
    approach_world: PlanningWorld
    carry_world: PlanningWorld | None
    setup_time_s: float  # building the planner's plants

    @property
    def worlds(self) -> dict[str, PlanningWorld]:
        return {"approach": self.approach_world, "carry": self.carry_world}


def plan_in_scene(
    scenario: Scenario, goal_W: np.ndarray, options: PickPlaceOptions = PickPlaceOptions(),
    perceived: PerceivedScene | None = None,
) -> ScenePlan:
    """Plans moving the object to pick from where it stands to the goal: the scenario's object
    among the scenario's geometry, or with `perceived`, the seen object among the seen obstacles."""
    start = time.perf_counter()
    approach_world = build_planning_world(scenario, perceived=perceived)
    setup_time = time.perf_counter() - start
    carry = []

    def make_carry_world(X_GO):
        carry.append(build_planning_world(scenario, X_GO, perceived))
        return carry[-1]

    object_spec = scenario.object if perceived is None else perceived.object
    request = PickPlaceRequest(
        q_start=np.asarray(scenario.ur5_initial_positions, dtype=float),
        X_WO=loose_object_resting_pose(object_spec),
        object_height=object_spec.size[2],
        object_yaw=object_spec.yaw,
        goal_W=goal_W,
        grasps=None if perceived is None else perceived.grasps,
    )
    plan = plan_pick_and_place(approach_world, make_carry_world, request, planner_limits(approach_world), options)
    return ScenePlan(plan, approach_world, carry[-1] if carry else None, setup_time + plan.timings_s["carry_world"])
