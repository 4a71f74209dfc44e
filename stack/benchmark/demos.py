"""Renders the benchmark's demonstrations and queries.

Human domain: a demonstrator arm and hand we model (capsules and boxes, varied skin and sleeve
colours) carries the object into the target bin, seen by the "human camera" (Kinect V2 lens,
another pose) over another table colour, background and lighting; the UR5 is not in view.
Robot domain: the UR5 and gripper carry the object along the trajectory `planner/` plans,
seen by the robot camera. Each demonstration is 3 frames: start, middle, object in the bin.
Frames are rendered kinematically (poses set, no physics): the pick-to-bin simulation is the
physical test.
"""

from __future__ import annotations

import colorsys
import dataclasses
import math

import numpy as np
from pydrake.geometry import (
    Box,
    Capsule,
    GeometryInstance,
    LightParameter,
    PerceptionProperties,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder

from perception.camera_model import KINECT_V2_SQUARE
from planner.grasp import grasp_height
from planner.pick_place import PickPlaceOptions
from stack.sim.camera import add_rgbd_camera
from stack.sim.planning_worlds import plan_in_scene
from stack.sim.scenario import CameraSpec, Scenario
from stack.sim.scene import (
    GRIPPER_OPEN_HALF_GAP,
    add_loose_object,
    add_robot,
    add_static_scene,
    loose_object_resting_pose,
    loose_object_shape,
    static_scene_pieces,
)

HUMAN_CAMERA = CameraSpec(
    horizontal_fov_deg=math.degrees(KINECT_V2_SQUARE.horizontal_fov()),
    eye=[0.42, -1.1, 1.0],
    target=[0.4, 0.02, 0.0],
)
_UPPER_ARM_LENGTH, _FOREARM_LENGTH = 0.30, 0.27


class DemoFailure(RuntimeError):
    """The robot could not plan the demonstration in this scene."""


@dataclasses.dataclass
class HumanLook:
    """What varies about the demonstrator and the room in the human domain."""

    skin_rgba: list[float]
    sleeve_rgba: list[float]
    table_rgba: list[float]
    background_rgb: list[float]
    light_direction: list[float]
    light_intensity: float

    @staticmethod
    def sample(rng: np.random.Generator) -> "HumanLook":
        skin = colorsys.hsv_to_rgb(rng.uniform(0.03, 0.1), rng.uniform(0.3, 0.6), rng.uniform(0.35, 0.95))
        sleeve = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.8), rng.uniform(0.15, 0.9))
        table = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.25), rng.uniform(0.45, 0.95))
        background = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.4), rng.uniform(0.3, 1.0))
        direction = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), -1.0])
        return HumanLook(
            [*skin, 1.0], [*sleeve, 1.0], [*table, 1.0], list(background),
            (direction / np.linalg.norm(direction)).tolist(), float(rng.uniform(0.7, 1.3)),
        )


@dataclasses.dataclass
class RenderScene:
    diagram: object
    plant: object
    context: object
    camera: object
    object_body: object
    models: object | None
    arm_bodies: dict | None

    def render(self) -> np.ndarray:
        camera_context = self.camera.GetMyContextFromRoot(self.context)
        image = self.camera.color_image_output_port().Eval(camera_context)
        return np.array(image.data[:, :, :3], dtype=np.uint8)

    def set_object_pose(self, X_WO: RigidTransform) -> None:
        self.plant.SetFreeBodyPose(self.plant_context, self.object_body, X_WO)

    @property
    def plant_context(self):
        return self.plant.GetMyMutableContextFromRoot(self.context)


def build_render_scene(
    scenario: Scenario,
    camera_spec: CameraSpec,
    with_robot: bool,
    look: HumanLook | None = None,
) -> RenderScene:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    models = add_robot(plant) if with_robot else None
    if look is not None:
        scenario = dataclasses.replace(scenario, table_rgba=look.table_rgba)
    add_static_scene(plant, scenario, hydroelastic=False)
    object_body = add_loose_object(plant, scenario.object, "object")
    for index, spec in enumerate(scenario.distractors):
        add_loose_object(
            plant, spec, f"distractor{index}", weld_to=plant.world_frame(),
            X_FO=loose_object_resting_pose(spec),
        )
    arm_bodies = _add_demonstrator_arm(plant, look) if look is not None else None
    plant.Finalize()
    camera = add_rgbd_camera(builder, scene_graph, camera_spec, "demo_camera", renderer_params(look))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    scene = RenderScene(diagram, plant, context, camera, object_body, models, arm_bodies)
    if models is not None:
        plant.SetPositions(scene.plant_context, models.ur5, scenario.ur5_initial_positions)
        plant.SetPositions(scene.plant_context, models.gripper, np.full(2, GRIPPER_OPEN_HALF_GAP))
    scene.set_object_pose(loose_object_resting_pose(scenario.object))
    return scene


def renderer_params(look: HumanLook | None) -> RenderEngineVtkParams:
    """The renderer of the robot camera (None) or of a human demo's room: its background and
    lights."""
    params = RenderEngineVtkParams(backend="EGL")
    if look is not None:
        params.default_clear_color = look.background_rgb
        params.lights = [
            LightParameter(type="directional", direction=look.light_direction, intensity=look.light_intensity,
                           frame="world"),
            LightParameter(type="directional", direction=[0.0, 0.0, -1.0], intensity=0.35, frame="camera"),
        ]
    return params


class RobotStage:
    """The robot camera's view, built once and kept for many scenes: the diagram holds the
    UR5, the gripper and the object's body; each scene's table, bins, object and distractors
    are registered in the stage's context (visual role only) and removed when the next scene
    is set. Shapes, poses, colours and draw order are build_render_scene's, so the frames are
    its frames, without parsing the robot or starting a renderer for every scene."""

    def __init__(self, camera_spec: CameraSpec):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
        models = add_robot(plant)
        inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.05))
        object_body = plant.AddRigidBody("object", plant.AddModelInstance("object"), inertia)
        plant.Finalize()
        camera = add_rgbd_camera(builder, scene_graph, camera_spec, "demo_camera", renderer_params(None))
        diagram = builder.Build()
        self.scene = RenderScene(diagram, plant, diagram.CreateDefaultContext(), camera, object_body, models, None)
        self._scene_graph = scene_graph
        self._geometries = []

    def set_scenario(self, scenario: Scenario) -> RenderScene:
        """The stage holding `scenario`: the robot at its initial positions with the gripper
        open, the object where it starts."""
        scene, plant = self.scene, self.scene.plant
        self._clear()
        world = plant.world_body()
        visuals = [(world, piece.X_WG, piece.shape, piece.name, piece.rgba) for piece in static_scene_pieces(scenario)]
        spec = scenario.object
        visuals.append((scene.object_body, RigidTransform(), loose_object_shape(spec), "object", spec.rgba))
        for index, spec in enumerate(scenario.distractors):
            visuals.append((world, loose_object_resting_pose(spec), loose_object_shape(spec), f"distractor{index}",
                            spec.rgba))
        # A context made from a diagram holds a copy of its renderer that draws the geometry
        # in the reverse of the order of registration; the draw order decides which of two
        # coincident faces shows, so the stage registers in reverse too.
        for visual in reversed(visuals):
            self._add_visual(*visual)
        plant.SetPositions(scene.plant_context, scene.models.ur5, scenario.ur5_initial_positions)
        plant.SetPositions(scene.plant_context, scene.models.gripper, np.full(2, GRIPPER_OPEN_HALF_GAP))
        scene.set_object_pose(loose_object_resting_pose(scenario.object))
        return scene

    @property
    def _scene_graph_context(self):
        return self._scene_graph.GetMyMutableContextFromRoot(self.scene.context)

    def _add_visual(self, body, X_BG, shape, name, rgba) -> None:
        """What MultibodyPlant.RegisterVisualGeometry registers for the perception role."""
        plant, context = self.scene.plant, self._scene_graph_context
        source_id = plant.get_source_id()
        geometry_id = self._scene_graph.RegisterGeometry(
            context, source_id, plant.GetBodyFrameIdOrThrow(body.index()), GeometryInstance(X_BG, shape, name)
        )
        properties = PerceptionProperties()
        properties.AddProperty("phong", "diffuse", Rgba(*rgba))
        properties.AddProperty("label", "id", RenderLabel(int(body.index())))
        self._scene_graph.AssignRole(context, source_id, geometry_id, properties)
        self._geometries.append(geometry_id)

    def _clear(self) -> None:
        context, source_id = self._scene_graph_context, self.scene.plant.get_source_id()
        for geometry_id in self._geometries:
            self._scene_graph.RemoveGeometry(context, source_id, geometry_id)
        self._geometries = []


# This process's robot stage, for the robot camera of the scenes it renders.
_ROBOT_STAGE: dict[str, RobotStage] = {}


def robot_stage(scenario: Scenario) -> RenderScene:
    """The robot camera's render scene of `scenario`, on this process's stage for its camera."""
    key = repr(scenario.camera)
    if key not in _ROBOT_STAGE:
        _ROBOT_STAGE.clear()
        _ROBOT_STAGE[key] = RobotStage(scenario.camera)
    return _ROBOT_STAGE[key].set_scenario(scenario)


def _add_demonstrator_arm(plant, look: HumanLook) -> dict:
    """Visual-only bodies: upper arm and forearm (sleeve), hand with four fingers and a thumb."""
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.05))
    instance = plant.AddModelInstance("demonstrator")
    bodies = {name: plant.AddRigidBody(name, instance, inertia) for name in ("upper_arm", "forearm", "hand")}
    for body_name, X_BG, shape, name, rgba in _demonstrator_arm_pieces(look):
        plant.RegisterVisualGeometry(bodies[body_name], X_BG, shape, name, rgba)
    return bodies


def _demonstrator_arm_pieces(look: HumanLook) -> list[tuple]:
    """(body, X_BG, shape, name, rgba) of the arm's geometry: capsules for the upper arm and
    forearm (sleeve); the hand's palm, four fingers, thumb and wrist (skin)."""
    pieces = [
        ("upper_arm", RigidTransform(), Capsule(0.045, _UPPER_ARM_LENGTH), "upper_arm", look.sleeve_rgba),
        ("forearm", RigidTransform(), Capsule(0.037, _FOREARM_LENGTH), "forearm", look.sleeve_rgba),
    ]
    skin = look.skin_rgba
    # Hand frame: origin at the palm centre, x towards the finger tips, z up off the back.
    pieces.append(("hand", RigidTransform(), Box(0.09, 0.08, 0.03), "palm", skin))
    for k, y in enumerate((-0.03, -0.01, 0.01, 0.03)):
        X_HF = RigidTransform(RollPitchYaw(0.0, math.radians(120), 0.0), [0.055, y, -0.02])
        pieces.append(("hand", X_HF, Capsule(0.009, 0.05), f"finger{k}", skin))
    X_HT = RigidTransform(RollPitchYaw(math.radians(60), 0.0, 0.0), [0.01, -0.05, -0.025])
    pieces.append(("hand", X_HT, Capsule(0.011, 0.045), "thumb", skin))
    pieces.append(("hand", RigidTransform([-0.06, 0.0, 0.0]), Capsule(0.03, 0.03), "wrist", skin))
    return pieces


def _pose_demonstrator_arm(scene: RenderScene, p_WHand: np.ndarray) -> None:
    """Places the hand palm-down at p_WHand, reaching from the far (+x) end of the table."""
    plant, context = scene.plant, scene.plant_context
    towards_body = np.array([1.0, 0.3, 0.9]) / np.linalg.norm([1.0, 0.3, 0.9])
    wrist = p_WHand + 0.07 * np.array([towards_body[0], towards_body[1], 0.0]) / np.hypot(*towards_body[:2])
    shoulder = wrist + 0.45 * towards_body
    # Two-link arm: the elbow bends down and outwards.
    reach = np.linalg.norm(wrist - shoulder)
    a = (_UPPER_ARM_LENGTH**2 - _FOREARM_LENGTH**2 + reach**2) / (2 * reach)
    h = math.sqrt(max(_UPPER_ARM_LENGTH**2 - a**2, 0.0))
    axis = (wrist - shoulder) / reach
    bend = np.array([0.0, 0.6, -1.0])
    bend -= axis * bend.dot(axis)
    bend /= np.linalg.norm(bend)
    elbow = shoulder + a * axis + h * bend
    for name, start, end in (("upper_arm", shoulder, elbow), ("forearm", elbow, wrist)):
        direction = end - start
        X = RigidTransform(RotationMatrix.MakeFromOneVector(direction, 2), (start + end) / 2)
        plant.SetFreeBodyPose(context, scene.arm_bodies[name], X)
    forward = p_WHand - wrist
    forward[2] = 0.0
    yaw = math.atan2(forward[1], forward[0])
    plant.SetFreeBodyPose(context, scene.arm_bodies["hand"], RigidTransform(RollPitchYaw(0, 0, yaw), p_WHand))


def object_in_bin_pose(scenario: Scenario, place_xy: np.ndarray) -> RigidTransform:
    """Where the dropped object rests: on the target bin's floor under the place point."""
    spec = scenario.object
    z = scenario.target.wall_thickness + spec.size[2] / 2
    return RigidTransform(RollPitchYaw(0.0, 0.0, spec.yaw), [place_xy[0], place_xy[1], z])


def render_human_demo(scenario: Scenario, look: HumanLook, camera: CameraSpec) -> np.ndarray:
    """Three frames (3 x H x W x 3, uint8) of the demonstrator moving the object."""
    scene = build_render_scene(scenario, camera, with_robot=False, look=look)
    X_WO_start = loose_object_resting_pose(scenario.object)
    half_height = scenario.object.size[2] / 2
    palm_above_centre = np.array([0.0, 0.0, half_height + 0.016])
    target = scenario.target
    goal = np.array([target.x, target.y])
    frames = []
    start = X_WO_start.translation()
    middle = np.array([(start[0] + goal[0]) / 2, (start[1] + goal[1]) / 2, 0.26])
    X_WO_end = object_in_bin_pose(scenario, goal)
    for p_WObject, holding in ((start, True), (middle, True), (None, False)):
        if holding:
            scene.set_object_pose(RigidTransform(X_WO_start.rotation(), p_WObject))
            _pose_demonstrator_arm(scene, p_WObject + palm_above_centre)
        else:
            scene.set_object_pose(X_WO_end)
            _pose_demonstrator_arm(scene, np.array([goal[0], goal[1], 0.32]))
        frames.append(scene.render())
    return np.stack(frames)


def render_robot_demo_and_query(
    scenario: Scenario, options: PickPlaceOptions = PickPlaceOptions()
) -> tuple[np.ndarray, np.ndarray]:
    """Robot-domain demo frames (3 x H x W x 3) and the query frame (the first of them)."""
    target = scenario.target
    scene_plan = plan_in_scene(scenario, np.array([target.x, target.y, target.height]), options)
    plan = scene_plan.plan
    if not plan.success:
        raise DemoFailure(str(plan.failure))
    scene = robot_stage(scenario)
    plant, context, models = scene.plant, scene.plant_context, scene.models
    query = scene.render()
    transfer = next(s.trajectory for s in plan.segments if s.name == "transfer")
    q_middle = transfer.value((transfer.start_time() + transfer.end_time()) / 2).ravel()
    plant.SetPositions(context, models.ur5, q_middle)
    plant.SetPositions(context, models.gripper, np.full(2, scenario.object.size[0] / 2))
    X_WG = scene_plan.carry_world.tcp_pose(q_middle)
    scene.set_object_pose(X_WG @ plan.X_GO)
    middle = scene.render()
    plant.SetPositions(context, models.ur5, plan.waypoints["retreat"])
    plant.SetPositions(context, models.gripper, np.full(2, GRIPPER_OPEN_HALF_GAP))
    X_WPlace = scene_plan.approach_world.tcp_pose(plan.waypoints["place"])
    scene.set_object_pose(object_in_bin_pose(scenario, X_WPlace.translation()[:2]))
    end = scene.render()
    return np.stack([query, middle, end]), query


def render_query_only(scenario: Scenario) -> np.ndarray:
    return robot_stage(scenario).render()


def place_position(scenario: Scenario, options: PickPlaceOptions = PickPlaceOptions()) -> np.ndarray:
    """The grasp centre's place position for the target bin (the planner's rule)."""
    target = scenario.target
    return np.array(
        [target.x, target.y, target.height + options.release_clearance + grasp_height(scenario.object.size[2])]
    )

