"""One pick-to-bin episode: look, predict the goal, perceive, plan, execute physically, judge.

State "perceived" (the default) plans from what the robot camera sees: the object to pick found
by its description, a grasp chosen from its points, obstacles from the cloud. State "privileged"
plans from the scenario's exact geometry: the ablation that bounds what perception costs.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from learned.predictors.interface import Demonstration, GoalPredictor
from perception.grid import GRID_SIZE
from perception.objects import yaw_error
from planner.cloud_grasp import sample_grasps, spread_grasps
from planner.grasp import gripper_yaw
from planner.pick_place import PickPlaceOptions
from stack.sim.camera import camera_calibration
from stack.sim.meshcat_view import draw_camera_view, draw_executed_path, draw_goal, draw_heatmap, draw_plan
from stack.sim.perception_view import draw_perception
from stack.sim.planning_worlds import PerceivedScene, plan_in_scene, planner_limits
from stack.sim.robot_filter import robot_self_filter
from stack.reporting.joint_plots import plot_joint_trajectories
from stack.reporting.shown_frames import save_shown_frames
from stack.sim.scenario import LooseObjectSpec, Scenario
from stack.sim.station import DEFAULT_TIME_STEP, build_station, set_initial_state
from stack.sim.success import RESTING_SPEED, judge_placement
from stack.sim.timeline import build_timeline
from stack.sim.ur5_description import ur5_joint_limits, ur5_urdf_path
from perception.errors import UserError

# Goals outside this box (world, metres) are refused before planning.
WORKSPACE_LOWER = np.array([-0.2, -0.8, 0.0])
WORKSPACE_UPPER = np.array([0.9, 0.8, 0.4])
MAX_EXTRA_SETTLE_TIME = 2.0
STATES = ("perceived", "privileged")
# The planner tries at most this many of the grasps chosen from the cloud, best first, their
# closing directions spread apart (planner.cloud_grasp.spread_grasps).
MAX_GRASPS_TRIED = 8


@dataclasses.dataclass
class EpisodeResult:
    seed: int
    predictor: str
    target_bin: int
    goal_W: list[float] | None
    success: bool
    failure_reason: str | None
    planning_time_s: float
    planning_setup_time_s: float
    simulated_time_s: float
    simulation_wall_time_s: float
    wall_time_s: float
    # Files the episode wrote, by kind ("shown_frames", and "html" from pick-to-bin).
    files: dict[str, str] = dataclasses.field(default_factory=dict)
    state: str = "privileged"
    # Perceived state: the estimated object's error against the plant's true pose (centre, cm;
    # yaw modulo the object's symmetry, degrees; None for a cylinder), and perception's time.
    object_position_error_cm: float | None = None
    object_yaw_error_deg: float | None = None
    perception_time_s: float | None = None

    @property
    def real_time_factor(self) -> float:
        if self.simulation_wall_time_s <= 0:
            return 0.0
        return self.simulated_time_s / self.simulation_wall_time_s


def validate_goal(goal_W) -> str | None:
    goal_W = np.asarray(goal_W, dtype=float)
    if goal_W.shape != (3,):
        return f"goal must be 3 numbers, got shape {goal_W.shape}"
    if not np.all(np.isfinite(goal_W)):
        return f"goal is not finite: {goal_W.tolist()}"
    if np.any(goal_W < WORKSPACE_LOWER) or np.any(goal_W > WORKSPACE_UPPER):
        return f"goal {np.round(goal_W, 3).tolist()} is outside the workspace"
    return None


def run_episode(
    scenario: Scenario,
    predictor: GoalPredictor,
    meshcat=None,
    time_step: float = DEFAULT_TIME_STEP,
    options: PickPlaceOptions = PickPlaceOptions(),
    demonstration: Demonstration | None = None,
    plot_path=None,
    frames_path=None,
    state: str = "perceived",
    actual: Scenario | None = None,
) -> EpisodeResult:
    """`frames_path`: a PNG strip of what the robot was shown (save_shown_frames). `actual`,
    when given, is the scene the plant holds, where `scenario` is what the robot is told (a
    test of a scenario that is wrong about where the object stands)."""
    if state not in STATES:
        raise UserError(f"state must be one of {STATES}, got '{state}'")
    wall_start = time.perf_counter()
    actual = actual or scenario
    station = build_station(actual, meshcat, time_step, predictor)
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, actual)
    files = {}
    perception_record = {}

    def finish(goal, success, reason, planning=0.0, setup=0.0, simulated=0.0, sim_wall=0.0):
        return EpisodeResult(
            seed=scenario.seed, predictor=predictor.name, target_bin=scenario.target_bin,
            goal_W=np.asarray(goal, dtype=float).tolist() if goal is not None and np.all(np.isfinite(goal)) else None,
            success=success, failure_reason=reason, planning_time_s=planning,
            planning_setup_time_s=setup, simulated_time_s=simulated,
            simulation_wall_time_s=sim_wall, wall_time_s=time.perf_counter() - wall_start, files=files,
            state=state, **perception_record,
        )

    if predictor.needs_demonstration and demonstration is None:
        raise UserError(f"predictor '{predictor.name}' needs a demonstration")
    station.goal_system.set_demonstration(demonstration)
    goal_context = station.goal_system.GetMyContextFromRoot(context)
    goal_W = station.goal_system.GetOutputPort("goal_position").Eval(goal_context).copy()
    heatmap = station.goal_system.GetOutputPort("goal_heatmap").Eval(goal_context).reshape(GRID_SIZE, GRID_SIZE)
    calibration = camera_calibration(scenario.camera)
    if meshcat is not None:
        draw_camera_view(meshcat, calibration)
        if np.any(heatmap):
            draw_heatmap(meshcat, heatmap, calibration)
    if frames_path is not None:
        camera_context = station.camera.GetMyContextFromRoot(context)
        query_rgb = np.array(station.camera.color_image_output_port().Eval(camera_context).data)[:, :, :3]
        save_shown_frames(
            frames_path, query_rgb, demonstration, heatmap if np.any(heatmap) else None,
            _pixel_or_none(calibration, goal_W), _pixel_or_none(calibration, _target_top_W(scenario)),
            title=f"seed {scenario.seed}: {predictor.name}, target bin {scenario.target_bin}",
        )
        files["shown_frames"] = str(frames_path)
    problem = validate_goal(goal_W)
    if problem:
        return finish(goal_W, False, "invalid_goal: " + problem)

    perceived = None
    if state == "perceived":
        perceived, failure = perceive(station, context, actual, perception_record, options.pregrasp_height)
        if meshcat is not None:
            draw_perception(meshcat, station.perception.estimate(station.perception.GetMyContextFromRoot(context)))
        if failure:
            return finish(goal_W, False, failure)
    scene_plan = plan_in_scene(scenario, goal_W, options, perceived)
    plan, setup_time = scene_plan.plan, scene_plan.setup_time_s
    planning_time = plan.timings_s["ik"] + plan.timings_s["trajopt"] + plan.timings_s["check"]
    if meshcat is not None:
        draw_goal(meshcat, goal_W, scenario.target)
    if not plan.success:
        return finish(goal_W, False, str(plan.failure), planning_time, setup_time)
    if meshcat is not None:
        draw_plan(meshcat, plan, scene_plan.worlds)
        if perceived is not None:
            draw_perception(
                meshcat, station.perception.estimate(station.perception.GetMyContextFromRoot(context)),
                scene_plan.approach_world.tcp_pose(plan.waypoints["grasp"]),
            )

    timeline = build_timeline(plan)
    station.arm_source.UpdateTrajectory(timeline.arm)
    station.gripper_source.UpdateTrajectory(timeline.gripper)
    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    if station.visualizer is not None:
        station.visualizer.StartRecording()
    sim_start = time.perf_counter()
    simulator.AdvanceTo(timeline.end_time)
    # A dropped object may still roll or slide: give it up to MAX_EXTRA_SETTLE_TIME to rest.
    while (
        object_speed(station, context) > RESTING_SPEED
        and context.get_time() < timeline.end_time + MAX_EXTRA_SETTLE_TIME
    ):
        simulator.AdvanceTo(context.get_time() + 0.25)
    sim_wall = time.perf_counter() - sim_start
    if station.visualizer is not None:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
        draw_executed_path(meshcat, executed_grasp_centre_path(station, context, scene_plan.approach_world))

    if plot_path is not None:
        log = station.ur5_state_log.FindLog(context)
        urdf_velocity = np.array([v[2] for v in ur5_joint_limits(ur5_urdf_path()).values()])
        plot_joint_trajectories(
            log.sample_times(), log.data(), planner_limits(scene_plan.approach_world), urdf_velocity, plot_path
        )
    plant_context = station.plant.GetMyContextFromRoot(context)
    X_WO = station.plant.EvalBodyPoseInWorld(plant_context, station.object_body)
    success, reason = judge_placement(scenario, X_WO.translation(), object_speed(station, context))
    return finish(goal_W, success, reason, planning_time, setup_time, context.get_time(), sim_wall)


def executed_grasp_centre_path(station, context, world) -> np.ndarray:
    """The grasp centre (K x 3, world) at the logged arm positions: the arm as simulated, through
    the planner's kinematics."""
    log = station.ur5_state_log.FindLog(context)
    positions = log.data()[: station.plant.num_positions(station.models.ur5)]
    return np.array([world.tcp_pose(q).translation() for q in positions.T])


def _target_top_W(scenario: Scenario) -> np.ndarray:
    return np.array([scenario.target.x, scenario.target.y, scenario.target.height])


def _pixel_or_none(calibration, p_W) -> np.ndarray | None:
    p_W = np.asarray(p_W, dtype=float)
    if p_W.shape != (3,) or not np.all(np.isfinite(p_W)):
        return None
    return calibration.world_to_pixel(p_W)


def perceive(station, context, actual: Scenario, record: dict, pregrasp_height: float):
    """(PerceivedScene, None), or (None, failure reason) when the camera gives no object to pick
    or no grasp of it; `record` gets the pose error and perception's time."""
    perception_context = station.perception.GetMyContextFromRoot(context)
    camera_context = station.perception_camera.GetMyContextFromRoot(context)
    # The frame is rendered first: its time is the camera's, not perception's.
    station.perception_camera.color_image_output_port().Eval(camera_context)
    station.perception_camera.depth_image_32F_output_port().Eval(camera_context)
    start = time.perf_counter()
    estimate = station.perception.estimate(perception_context)
    found = estimate.object_to_pick
    grasps = []
    if found is not None:
        scene_points = estimate.cloud.p_W[estimate.labels >= 0]
        look = robot_self_filter(tuple(float(q) for q in actual.ur5_initial_positions))
        grasps = sample_grasps(found.points, scene_points, estimate.table.height,
                               gripper_yaw(look.X_WTcp.rotation()), pregrasp_height)
    record["perception_time_s"] = time.perf_counter() - start
    if estimate.failure:
        return None, f"{estimate.failure[0]}: {estimate.failure[1]}"
    plant_context = station.plant.GetMyContextFromRoot(context)
    X_WO_true = station.plant.EvalBodyPoseInWorld(plant_context, station.object_body)
    record["object_position_error_cm"] = float(np.linalg.norm(found.p_WO - X_WO_true.translation()) * 100)
    spec = actual.object
    if spec.shape == "box":
        symmetry = math.pi / 2 if abs(spec.size[0] - spec.size[1]) < 1e-3 else math.pi
        true_yaw = X_WO_true.rotation().ToRollPitchYaw().yaw_angle()
        record["object_yaw_error_deg"] = math.degrees(yaw_error(found.yaw, true_yaw, symmetry))
    if not grasps:
        return None, "no_grasp: no collision-free top-down grasp of the object's points"
    seen = LooseObjectSpec(name="object", shape="box", size=[float(v) for v in found.size],
                           x=float(found.p_WO[0]), y=float(found.p_WO[1]), yaw=float(found.yaw))
    return PerceivedScene(seen, estimate.obstacles, [g.X_WG for g in spread_grasps(grasps, MAX_GRASPS_TRIED)]), None


def object_speed(station, context) -> float:
    plant_context = station.plant.GetMyContextFromRoot(context)
    velocity = station.plant.EvalBodySpatialVelocityInWorld(plant_context, station.object_body)
    return float(np.linalg.norm(velocity.translational()))
