"""One pick-to-bin episode: look, predict the goal, plan, execute physically, judge."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from learned.predictors.interface import Demonstration, GoalPredictor
from planner.pick_place import PickPlaceOptions
from perception.grid import GRID_SIZE
from stack.sim.camera import camera_calibration
from stack.sim.meshcat_view import draw_executed_path, draw_goal, draw_heatmap, draw_perception, draw_plan
from stack.sim.planning_worlds import plan_in_scene, planner_limits
from stack.reporting.joint_plots import plot_joint_trajectories
from stack.reporting.shown_frames import save_shown_frames
from stack.sim.scenario import Scenario
from stack.sim.station import DEFAULT_TIME_STEP, build_station, set_initial_state
from stack.sim.success import RESTING_SPEED, judge_placement
from stack.sim.timeline import build_timeline
from stack.sim.ur5_description import ur5_joint_limits, ur5_urdf_path
from perception.errors import UserError

# Goals outside this box (world, metres) are refused before planning.
WORKSPACE_LOWER = np.array([-0.2, -0.8, 0.0])
WORKSPACE_UPPER = np.array([0.9, 0.8, 0.4])
MAX_EXTRA_SETTLE_TIME = 2.0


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
) -> EpisodeResult:
    """`frames_path`: a PNG strip of what the robot was shown (save_shown_frames)."""
    wall_start = time.perf_counter()
    station = build_station(scenario, meshcat, time_step, predictor)
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, scenario)
    files = {}

    def finish(goal, success, reason, planning=0.0, setup=0.0, simulated=0.0, sim_wall=0.0):
        return EpisodeResult(
            seed=scenario.seed, predictor=predictor.name, target_bin=scenario.target_bin,
            goal_W=np.asarray(goal, dtype=float).tolist() if goal is not None and np.all(np.isfinite(goal)) else None,
            success=success, failure_reason=reason, planning_time_s=planning,
            planning_setup_time_s=setup, simulated_time_s=simulated,
            simulation_wall_time_s=sim_wall, wall_time_s=time.perf_counter() - wall_start, files=files,
        )

    if predictor.needs_demonstration and demonstration is None:
        raise UserError(f"predictor '{predictor.name}' needs a demonstration")
    station.goal_system.set_demonstration(demonstration)
    goal_context = station.goal_system.GetMyContextFromRoot(context)
    goal_W = station.goal_system.GetOutputPort("goal_position").Eval(goal_context).copy()
    heatmap = station.goal_system.GetOutputPort("goal_heatmap").Eval(goal_context).reshape(GRID_SIZE, GRID_SIZE)
    calibration = camera_calibration(scenario.camera)
    if meshcat is not None:
        draw_perception(meshcat, calibration)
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

    scene_plan = plan_in_scene(scenario, goal_W, options)
    plan, setup_time = scene_plan.plan, scene_plan.setup_time_s
    planning_time = plan.timings_s["ik"] + plan.timings_s["trajopt"] + plan.timings_s["check"]
    if meshcat is not None:
        draw_goal(meshcat, goal_W, scenario.target)
    if not plan.success:
        return finish(goal_W, False, str(plan.failure), planning_time, setup_time)
    if meshcat is not None:
        draw_plan(meshcat, plan, scene_plan.worlds)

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


def object_speed(station, context) -> float:
    plant_context = station.plant.GetMyContextFromRoot(context)
    velocity = station.plant.EvalBodySpatialVelocityInWorld(plant_context, station.object_body)
    return float(np.linalg.norm(velocity.translational()))
