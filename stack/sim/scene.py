"""Adds the UR5, the gripper, the table, the bins and the loose objects of a Scenario to a
MultibodyPlant. The same functions build the simulation plant and the planner's plants, so
both see identical geometry.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    Convex,
    Cylinder,
    GeometrySet,
    ProximityProperties,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex, SpatialInertia, UnitInertia

from stack.sim.scenario import POLYGON_SIDES, TABLE_NEAR_EDGE_X, BinSpec, LooseObjectSpec, Scenario, polygon_corners_B
from stack.sim.ur5_description import ur5_urdf_path

GRIPPER_SDF = Path(__file__).resolve().parents[1] / "models" / "wsg50_gripper.sdf"
GRIPPER_FINGER_JOINTS = ("left_finger_slider", "right_finger_slider")
GRIPPER_OPEN_HALF_GAP = 0.05
TABLE_THICKNESS = 0.05
PATTERN_RGBA = [0.96, 0.96, 0.96, 1.0]
PATTERN_THICKNESS = 0.002
_FRICTION = CoulombFriction(static_friction=1.0, dynamic_friction=1.0)
# The package's collision meshes act as convex hulls, which overlap or nearly touch at
# ordinary poses where the real, rounded links are clear: the wrist links among themselves,
# and the upper arm's shoulder end over the base (1.4 cm apart with the arm over a bin).
# Pairs within a group are not checked for self-collision.
_UR5_SELF_COLLISION_FILTER_GROUPS = (
    ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", "ee_link"),
    ("base_link", "shoulder_link", "upper_arm_link"),
)


@dataclasses.dataclass
class RobotModels:
    ur5: ModelInstanceIndex
    gripper: ModelInstanceIndex


def add_robot(plant: MultibodyPlant, *, fingers_welded_open: bool = False) -> RobotModels:
    """UR5 welded to the world at its base, the gripper welded to `tool0`.

    With `fingers_welded_open` the finger sliders are replaced by welds at the open width:
    the planner's plants then have exactly the six arm joints as positions.
    """
    from pydrake.multibody.parsing import Parser

    parser = Parser(plant)
    parser.SetAutoRenaming(False)
    (ur5,) = parser.AddModels(str(ur5_urdf_path()))
    (gripper,) = parser.AddModelsFromString(_gripper_sdf_text(), "sdf")
    plant.WeldFrames(
        plant.GetFrameByName("tool0", ur5), plant.GetFrameByName("body", gripper), RigidTransform()
    )
    if fingers_welded_open:
        body = plant.GetBodyByName("body", gripper)
        finger_joint_list = [plant.GetJointByName(name, gripper) for name in GRIPPER_FINGER_JOINTS]
        finger_joint_indices = {joint.index() for joint in finger_joint_list}
        # GetJointActuatorIndices(model) is empty before Finalize(): scan every index.
        actuators = [
            plant.get_joint_actuator(JointActuatorIndex(i)) for i in range(plant.num_actuators())
        ]
        for actuator in actuators:
            if actuator.joint().index() in finger_joint_indices:
                plant.RemoveJointActuator(actuator)
        for joint, sign in zip(finger_joint_list, (-1.0, 1.0)):
            finger = joint.child_body()
            X_BJ = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            plant.RemoveJoint(joint)
            plant.WeldFrames(
                body.body_frame(),
                finger.body_frame(),
                X_BJ @ RigidTransform([sign * GRIPPER_OPEN_HALF_GAP, 0.0, 0.0]),
            )
    return RobotModels(ur5=ur5, gripper=gripper)


@functools.cache
def _gripper_sdf_text() -> str:
    """The gripper's SDF (it names no files). Parsed from a string it takes a tenth of the
    time the parser takes on the file."""
    return GRIPPER_SDF.read_text()


def filter_robot_self_collisions(plant: MultibodyPlant, scene_graph, models: RobotModels) -> None:
    """Declares the wrist-cluster self-collision filter (call after Finalize)."""
    manager = scene_graph.collision_filter_manager()
    for group in _UR5_SELF_COLLISION_FILTER_GROUPS:
        geometries = GeometrySet()
        for link_name in group:
            body = plant.GetBodyByName(link_name, models.ur5)
            geometries.Add(plant.GetCollisionGeometriesForBody(body))
        manager.Apply(CollisionFilterDeclaration().ExcludeWithin(geometries))


@dataclasses.dataclass
class ScenePiece:
    """One geometry of the static scene, world frame: drawn in `rgba`, and a collision
    geometry too when `collides`."""

    name: str
    X_WG: RigidTransform
    shape: object
    rgba: list[float]
    collides: bool


def table_piece(scenario: Scenario) -> ScenePiece:
    length, width = scenario.table_size
    X_WT = RigidTransform([TABLE_NEAR_EDGE_X + length / 2, 0.0, -TABLE_THICKNESS / 2])
    return ScenePiece("table", X_WT, Box(length, width, TABLE_THICKNESS), scenario.table_rgba, True)


def add_table(plant: MultibodyPlant, scenario: Scenario, *, hydroelastic: bool = True) -> None:
    _register_pieces(plant, [table_piece(scenario)], hydroelastic)


def _register_pieces(plant: MultibodyPlant, pieces: list[ScenePiece], hydroelastic: bool) -> None:
    for piece in pieces:
        plant.RegisterVisualGeometry(plant.world_body(), piece.X_WG, piece.shape, piece.name, piece.rgba)
        if piece.collides:
            plant.RegisterCollisionGeometry(
                plant.world_body(), piece.X_WG, piece.shape, piece.name, _rigid_properties(hydroelastic)
            )


def add_bin(plant: MultibodyPlant, bin_spec: BinSpec, name: str, *, hydroelastic: bool = True) -> None:
    """An open-top bin welded to the world (bin_pieces)."""
    _register_pieces(plant, bin_pieces(bin_spec, name), hydroelastic)


def bin_pieces(bin_spec: BinSpec, name: str) -> list[ScenePiece]:
    """An open-top bin's geometry: a floor and walls (one panel per edge of a polygonal bin,
    16 when round); a striped bin wears two white bands around its walls, and a patterned
    bin its pattern in white on the floor."""
    X_WB = bin_pose(bin_spec)
    t, height = bin_spec.wall_thickness, bin_spec.height
    panels = []  # (name, X_BP, size)
    sides = POLYGON_SIDES.get(bin_spec.shape)
    if sides is not None:
        apothem = bin_spec.length / 2
        if bin_spec.shape == "round":
            floor = Cylinder(apothem, t)
        else:
            corners = polygon_corners_B(sides, bin_spec.length)
            points = np.vstack([np.hstack([corners, np.full((sides, 1), z)]) for z in (-t / 2, t / 2)])
            floor = Convex(points.T, f"{name}_floor")
        panels.append(("floor", RigidTransform([0.0, 0.0, t / 2]), floor))
        chord = 2 * apothem * math.tan(math.pi / sides) + t
        for k in range(sides):
            angle = 2 * math.pi * k / sides
            X_BP = RigidTransform(
                RotationMatrix.MakeZRotation(angle),
                [(apothem - t / 2) * math.cos(angle), (apothem - t / 2) * math.sin(angle), height / 2],
            )
            panels.append((f"wall_{k}", X_BP, Box(t, chord, height)))
    else:
        length, width = bin_spec.length, bin_spec.width
        panels += [
            ("floor", RigidTransform([0.0, 0.0, t / 2]), Box(length, width, t)),
            ("wall_px", RigidTransform([length / 2 - t / 2, 0.0, height / 2]), Box(t, width, height)),
            ("wall_nx", RigidTransform([-length / 2 + t / 2, 0.0, height / 2]), Box(t, width, height)),
            ("wall_py", RigidTransform([0.0, width / 2 - t / 2, height / 2]), Box(length - 2 * t, t, height)),
            ("wall_ny", RigidTransform([0.0, -width / 2 + t / 2, height / 2]), Box(length - 2 * t, t, height)),
        ]
    pieces = [ScenePiece(f"{name}/{panel}", X_WB @ X_BP, shape, bin_spec.rgba, True) for panel, X_BP, shape in panels]
    if bin_spec.shape == "striped":
        pieces += _stripes(bin_spec, name, X_WB)
    for k, (X_BE, shape) in enumerate(floor_pattern_elements(bin_spec)):
        pieces.append(ScenePiece(f"{name}/pattern_{k}", X_WB @ X_BE, shape, PATTERN_RGBA, False))
    return pieces


def floor_pattern_panel(bin_spec: BinSpec) -> tuple[float, float]:
    """(length, width) of the rectangle, centred on the floor, that a pattern fills: the
    floor's inside for a rectangular bin, the square inscribed in the inside's circle for a
    polygonal one."""
    t = bin_spec.wall_thickness
    sides = POLYGON_SIDES.get(bin_spec.shape)
    if sides is None:
        return bin_spec.length - 2 * t, bin_spec.width - 2 * t
    side = math.sqrt(2.0) * (bin_spec.length / 2 - t)
    return side, side


def floor_pattern_elements(bin_spec: BinSpec) -> list[tuple[RigidTransform, object]]:
    """The pattern's thin white pieces (pose in the bin frame, shape), laid on the floor. The
    patterns are coarse (a few pieces across a bin) so that they read at 64 px."""
    if bin_spec.pattern == "plain":
        return []
    length, width = floor_pattern_panel(bin_spec)
    z = bin_spec.wall_thickness + PATTERN_THICKNESS / 2
    elements = []
    if bin_spec.pattern == "stripes":  # three bands across the bin
        band = length / 6
        for k in (-1, 0, 1):
            elements.append((RigidTransform([k * 2 * band, 0.0, z]), Box(band, width, PATTERN_THICKNESS)))
    elif bin_spec.pattern == "checks":  # a 3 x 3 checkerboard with white corners and centre
        cell_x, cell_y = length / 3, width / 3
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                if (i + j) % 2 == 0:
                    elements.append((RigidTransform([i * cell_x, j * cell_y, z]), Box(cell_x, cell_y, PATTERN_THICKNESS)))
    elif bin_spec.pattern == "dots":  # a 2 x 2 grid of discs
        radius = 0.19 * min(length, width)
        for i in (-1, 1):
            for j in (-1, 1):
                elements.append((RigidTransform([i * length / 4, j * width / 4, z]), Cylinder(radius, PATTERN_THICKNESS)))
    elif bin_spec.pattern == "cross":  # a plus sign
        bar = min(length, width) / 4
        elements.append((RigidTransform([0.0, 0.0, z]), Box(length, bar, PATTERN_THICKNESS)))
        elements.append((RigidTransform([0.0, 0.0, z + PATTERN_THICKNESS]), Box(bar, width, PATTERN_THICKNESS)))
    else:
        raise ValueError(f"unknown bin pattern '{bin_spec.pattern}'")
    return elements


def _stripes(bin_spec: BinSpec, name: str, X_WB: RigidTransform) -> list[ScenePiece]:
    length, width, height = bin_spec.length, bin_spec.width, bin_spec.height
    band, offset = 0.012, 0.001
    pieces = []
    for level, z in enumerate((0.3 * height, 0.7 * height)):
        for side, (center, size) in enumerate(
            (
                ((length / 2 + offset, 0.0, z), (0.002, width, band)),
                ((-length / 2 - offset, 0.0, z), (0.002, width, band)),
                ((0.0, width / 2 + offset, z), (length, 0.002, band)),
                ((0.0, -width / 2 - offset, z), (length, 0.002, band)),
            )
        ):
            pieces.append(ScenePiece(
                f"{name}/stripe_{level}_{side}", X_WB @ RigidTransform(center), Box(*size),
                [0.95, 0.95, 0.95, 1.0], False,
            ))
    return pieces


def bin_pose(bin_spec: BinSpec) -> RigidTransform:
    """X_WB: bin frame at the centre of its floor's underside, on the table."""
    return RigidTransform(RotationMatrix.MakeZRotation(bin_spec.yaw), [bin_spec.x, bin_spec.y, 0.0])


def loose_object_shape(spec: LooseObjectSpec):
    if spec.shape == "cylinder":
        return Cylinder(spec.size[0] / 2, spec.size[2])
    return Box(*spec.size)


def loose_object_resting_pose(spec: LooseObjectSpec) -> RigidTransform:
    """X_WO of an object standing on the table (its frame at its centre)."""
    return RigidTransform(RollPitchYaw(0.0, 0.0, spec.yaw), [spec.x, spec.y, spec.size[2] / 2])


def add_loose_object(
    plant: MultibodyPlant,
    spec: LooseObjectSpec,
    name: str,
    *,
    compliant: bool = False,
    weld_to=None,
    X_FO: RigidTransform | None = None,
):
    """A rigid body for `spec`. Free by default; welded to frame `weld_to` at X_FO if given.

    `compliant` gives it compliant-hydroelastic contact: the measured way to keep a stable
    two-finger grasp at a few-millisecond step.
    """
    instance = plant.AddModelInstance(name)
    shape = loose_object_shape(spec)
    if spec.shape == "cylinder":
        unit_inertia = UnitInertia.SolidCylinder(spec.size[0] / 2, spec.size[2], [0.0, 0.0, 1.0])
    else:
        unit_inertia = UnitInertia.SolidBox(*spec.size)
    body = plant.AddRigidBody(
        name, instance, SpatialInertia(spec.mass, np.zeros(3), unit_inertia)
    )
    plant.RegisterVisualGeometry(body, RigidTransform(), shape, name, spec.rgba)
    properties = ProximityProperties()
    AddContactMaterial(friction=_FRICTION, properties=properties)
    if compliant:
        AddCompliantHydroelasticProperties(
            resolution_hint=0.01, hydroelastic_modulus=5e6, properties=properties
        )
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, name, properties)
    if weld_to is not None:
        plant.WeldFrames(weld_to, body.body_frame(), X_FO or RigidTransform())
    return body


def add_static_scene(plant: MultibodyPlant, scenario: Scenario, *, hydroelastic: bool = True) -> None:
    """Table and bins, which never move. Without `hydroelastic` their collision geometry has
    no hydroelastic representation: enough for distance queries (the planner's plants) and
    cheaper to build."""
    _register_pieces(plant, static_scene_pieces(scenario), hydroelastic)


def static_scene_pieces(scenario: Scenario) -> list[ScenePiece]:
    """The table's and the bins' geometry, in the order add_static_scene registers it."""
    pieces = [table_piece(scenario)]
    for index, bin_spec in enumerate(scenario.bins):
        pieces += bin_pieces(bin_spec, f"bin{index}")
    return pieces


def _rigid_properties(hydroelastic: bool = True) -> ProximityProperties:
    properties = ProximityProperties()
    AddContactMaterial(friction=_FRICTION, properties=properties)
    if hydroelastic:
        # The hint is needed by round shapes (a round bin's floor) and ignored by boxes.
        AddRigidHydroelasticProperties(resolution_hint=0.02, properties=properties)
    return properties

