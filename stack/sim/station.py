"""The simulation diagram: plant + scene graph (discrete SAP, hydroelastic with fallback),
UR5 + gripper with PD actuators fed by trajectory sources, the robot camera, the perception
system that reads it, and Meshcat.

Perception reads the robot camera at least PERCEPTION_MIN_WIDTH pixels wide: when the goal
predictor takes a smaller image (MLMA-DAML++ reads 64 px), the same camera's second stream
("robot_depth_camera", same pose and lens) feeds perception at that width.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from perception.point_cloud.system import PerceptionSystem
from stack.sim.camera import add_rgbd_camera, camera_intrinsics, camera_pose
from stack.sim.robot_filter import robot_self_filter
from stack.sim.goal_system import LearnedGoalSystem
from stack.sim.control import GravityCompensation, set_pd_gains
from stack.sim.scenario import Scenario
from stack.sim.scene import (
    GRIPPER_OPEN_HALF_GAP,
    TABLE_NEAR_EDGE_X,
    RobotModels,
    add_loose_object,
    add_robot,
    add_static_scene,
    filter_robot_self_collisions,
    loose_object_resting_pose,
)

# Compliant-hydroelastic grasps hold at a 2-5 ms step.
DEFAULT_TIME_STEP = 0.004
PERCEPTION_MIN_WIDTH = 128


@dataclasses.dataclass
class Station:
    diagram: object
    plant: object
    scene_graph: object
    models: RobotModels
    object_body: object
    camera: object
    goal_system: object | None
    arm_source: TrajectorySource
    gripper_source: TrajectorySource
    visualizer: MeshcatVisualizer | None
    ur5_state_log: object  # VectorLogSink of the arm's positions and velocities
    perception: PerceptionSystem
    perception_camera: object  # the RgbdSensor perception reads (the robot camera or its second stream)


def build_station(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    time_step: float = DEFAULT_TIME_STEP,
    predictor=None,
) -> Station:
    """With a predictor, a LearnedGoalSystem reads the robot camera and offers the goal."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=time_step,
            discrete_contact_approximation="sap",
            contact_model="hydroelastic_with_fallback",
        ),
        builder,
    )
    models = add_robot(plant)
    add_static_scene(plant, scenario)
    object_body = add_loose_object(plant, scenario.object, "object", compliant=True)
    for index, spec in enumerate(scenario.distractors):
        add_loose_object(plant, spec, f"distractor{index}")
    plant.Finalize()
    filter_robot_self_collisions(plant, scene_graph, models)
    set_pd_gains(plant, models)

    q_arm = np.asarray(scenario.ur5_initial_positions, dtype=float)
    arm_source = builder.AddNamedSystem(
        "ur5_trajectory", TrajectorySource(hold(q_arm), output_derivative_order=1)
    )
    gripper_source = builder.AddNamedSystem(
        "gripper_trajectory",
        TrajectorySource(hold(np.full(2, GRIPPER_OPEN_HALF_GAP)), output_derivative_order=1),
    )
    builder.Connect(arm_source.get_output_port(), plant.get_desired_state_input_port(models.ur5))
    builder.Connect(
        gripper_source.get_output_port(), plant.get_desired_state_input_port(models.gripper)
    )
    gravity = builder.AddNamedSystem("ur5_gravity_compensation", GravityCompensation())
    builder.Connect(plant.get_state_output_port(models.ur5), gravity.GetInputPort("ur5_state"))
    builder.Connect(
        gravity.GetOutputPort("ur5_actuation"), plant.get_actuation_input_port(models.ur5)
    )
    ur5_state_log = LogVectorOutput(plant.get_state_output_port(models.ur5), builder, publish_period=0.01)
    no_force = builder.AddSystem(ConstantVectorSource(np.zeros(2)))
    builder.Connect(no_force.get_output_port(), plant.get_actuation_input_port(models.gripper))

    camera = add_rgbd_camera(builder, scene_graph, scenario.camera)
    goal_system = None
    if predictor is not None:
        bins = np.array([[b.x, b.y, b.height] for b in scenario.bins])
        goal_system = builder.AddNamedSystem(
            "learned_goal_system",
            LearnedGoalSystem(
                predictor, camera_intrinsics(scenario.camera).K, camera_pose(scenario.camera),
                privileged={
                    "privileged_target_W": bins[scenario.target_bin],
                    "privileged_bin_centres_W": bins,
                },
            ),
        )
        builder.Connect(camera.color_image_output_port(), goal_system.GetInputPort("robot_camera_rgb"))
        builder.Connect(camera.depth_image_32F_output_port(), goal_system.GetInputPort("robot_camera_depth"))
    perception_spec = perception_camera_spec(scenario.camera)
    perception_camera = camera if perception_spec == scenario.camera else add_rgbd_camera(
        builder, scene_graph, perception_spec, name="robot_depth_camera"
    )
    length, width = scenario.table_size
    perception = builder.AddNamedSystem(
        "perception",
        PerceptionSystem(
            camera_intrinsics(perception_spec).K, camera_pose(perception_spec), scenario.pick_description(),
            tuple(perception_spec.depth_range),
            table_extent=(np.array([TABLE_NEAR_EDGE_X, -width / 2]), np.array([TABLE_NEAR_EDGE_X + length, width / 2])),
            robot_mask=robot_self_filter(tuple(float(q) for q in scenario.ur5_initial_positions)),
        ),
    )
    builder.Connect(perception_camera.color_image_output_port(), perception.GetInputPort("color_image"))
    builder.Connect(perception_camera.depth_image_32F_output_port(), perception.GetInputPort("depth_image"))
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=1 / 30)
        )
    diagram = builder.Build()
    return Station(
        diagram, plant, scene_graph, models, object_body, camera, goal_system, arm_source,
        gripper_source, visualizer, ur5_state_log, perception, perception_camera,
    )


def perception_camera_spec(spec):
    """The robot camera as perception reads it: at least PERCEPTION_MIN_WIDTH wide, same lens."""
    if spec.width >= PERCEPTION_MIN_WIDTH:
        return spec
    height = int(round(spec.height * PERCEPTION_MIN_WIDTH / spec.width))
    return dataclasses.replace(spec, width=PERCEPTION_MIN_WIDTH, height=height)


def set_initial_state(station: Station, context, scenario: Scenario) -> None:
    plant = station.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, station.models.ur5, scenario.ur5_initial_positions)
    plant.SetPositions(plant_context, station.models.gripper, np.full(2, GRIPPER_OPEN_HALF_GAP))
    plant.SetFreeBodyPose(plant_context, station.object_body, loose_object_resting_pose(scenario.object))
    for index, spec in enumerate(scenario.distractors):
        body = plant.GetBodyByName(f"distractor{index}")
        plant.SetFreeBodyPose(plant_context, body, loose_object_resting_pose(spec))


def hold(q: np.ndarray, duration: float = 1.0) -> PiecewisePolynomial:
    """A trajectory that stays at q."""
    q = np.asarray(q, dtype=float).reshape(-1, 1)
    return PiecewisePolynomial.ZeroOrderHold([0.0, duration], np.hstack([q, q]))
