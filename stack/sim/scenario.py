"""Typed scene descriptions, loaded from YAML with `yaml_load_typed` like the manipulation
course's Scenario, and checked so that a mistake names the field that holds it.

World frame W: origin at the UR5's base on the table top (z = 0), x pointing away from the
robot over the table.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.

import dataclasses
import functools
import math
import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load, yaml_load_typed

from perception.camera_model import REALSENSE_D435_SQUARE
from perception.errors import UserError
from perception.objects import ObjectDescription

# A joint configuration with the gripper pointing down over the near table, out of the
# camera's view of the bins.
UR5_HOME_POSITIONS = [0.0, -2.0, 1.9, -1.47, -1.5708, 0.0]
LOOSE_OBJECT_SHAPES = ("box", "cylinder")

# The bin shapes the scene builder knows (stack/sim/scene.py). "striped" is the paper track's
# rectangular bin with two white bands round its walls; the polygonal shapes are regular
# polygons whose `length` (= `width`) is the distance across flats.
BIN_SHAPES = ("rectangular", "square", "round", "striped", "hexagonal", "triangular")
POLYGON_SIDES = {"round": 16, "hexagonal": 6, "triangular": 3}
# Surface patterns drawn in white on a bin's floor (visual only): the conjunction track's
# third attribute. "plain" draws nothing.
BIN_PATTERNS = ("plain", "stripes", "checks", "dots", "cross")


class ScenarioError(UserError):
    """A scenario that cannot be built; the message names the offending field."""


@dataclasses.dataclass
class BinSpec:
    """An open-top bin welded to the table; (x, y) is its centre, yaw about +z."""

    name: str = "bin"
    x: float = 0.5
    y: float = 0.0
    yaw: float = 0.0
    length: float = 0.25
    width: float = 0.17
    height: float = 0.08
    wall_thickness: float = 0.008
    rgba: typing.List[float] = dataclasses.field(default_factory=lambda: [0.8, 0.2, 0.2, 1.0])
    shape: str = "rectangular"
    pattern: str = "plain"


@dataclasses.dataclass
class LooseObjectSpec:
    """A free rigid body on the table. size: box (x, y, z) or cylinder (diameter, -, height)."""

    name: str = "object"
    shape: str = "box"
    size: typing.List[float] = dataclasses.field(default_factory=lambda: [0.045, 0.045, 0.06])
    x: float = 0.4
    y: float = 0.0
    yaw: float = 0.0
    mass: float = 0.1
    rgba: typing.List[float] = dataclasses.field(default_factory=lambda: [0.9, 0.9, 0.1, 1.0])


@dataclasses.dataclass
class PickDescription:
    """The object to pick named by its appearance, as an operator would ("the yellow box"):
    rgb in [0, 1] and shape ("box" or "cylinder"); an empty field takes the scenario object's own
    (its rgba's colour, its shape). Perception finds the object by it among the distractors."""

    rgb: typing.List[float] = dataclasses.field(default_factory=list)
    shape: str = ""


@dataclasses.dataclass
class CameraSpec:
    """A pinhole RGB-D camera at `eye` looking at `target`: by default the robot camera, a
    RealSense D435 lens (square centre crop) above the far end of the table."""

    width: int = 128
    height: int = 128
    horizontal_fov_deg: float = math.degrees(REALSENSE_D435_SQUARE.horizontal_fov())
    eye: typing.List[float] = dataclasses.field(default_factory=lambda: [0.8, 0.0, 1.38])
    target: typing.List[float] = dataclasses.field(default_factory=lambda: [0.41, 0.0, 0.0])
    depth_range: typing.List[float] = dataclasses.field(default_factory=lambda: [0.105, 3.0])


@dataclasses.dataclass
class Scenario:
    seed: int = 0
    table_size: typing.List[float] = dataclasses.field(default_factory=lambda: [1.3, 1.6])
    table_rgba: typing.List[float] = dataclasses.field(
        default_factory=lambda: [0.55, 0.45, 0.35, 1.0]
    )
    ur5_initial_positions: typing.List[float] = dataclasses.field(
        default_factory=lambda: list(UR5_HOME_POSITIONS)
    )
    bins: typing.List[BinSpec] = dataclasses.field(default_factory=list)
    target_bin: int = 0
    object: LooseObjectSpec = dataclasses.field(default_factory=LooseObjectSpec)
    pick: PickDescription = dataclasses.field(default_factory=PickDescription)
    distractors: typing.List[LooseObjectSpec] = dataclasses.field(default_factory=list)
    camera: CameraSpec = dataclasses.field(default_factory=CameraSpec)

    @property
    def target(self) -> BinSpec:
        return self.bins[self.target_bin]

    def pick_description(self) -> ObjectDescription:
        """What the operator asks for: `pick`, its empty fields filled from `object`."""
        rgb = self.pick.rgb or self.object.rgba[:3]
        return ObjectDescription(tuple(float(c) for c in rgb), self.pick.shape or self.object.shape)


def load_scenario(path: str | Path) -> Scenario:
    """Reads and validates a scenario YAML file; raises ScenarioError naming the field."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    return scenario_from_yaml_text(path.read_text(), source=str(path))


def scenario_from_yaml_text(text: str, source: str = "<string>") -> Scenario:
    if not text.strip():
        raise ScenarioError(f"{source}: the scenario file is empty")
    try:
        raw = yaml_load(data=text)
    except Exception as error:  # yaml's parser errors carry the line; keep only the message
        raise ScenarioError(f"{source}: not valid YAML: {error}") from None
    if raw is None:
        raw = {}
    _check_against_schema(raw, Scenario, path="", source=source)
    scenario = yaml_load_typed(schema=Scenario, data=text)
    validate_scenario(scenario, source=source)
    return scenario


def scenario_to_yaml_text(scenario: Scenario) -> str:
    return yaml_dump_typed(scenario)


def _check_against_schema(value, schema, path: str, source: str) -> None:
    """Type-checks raw YAML against a dataclass schema so errors can name the field."""
    where = path or "scenario"
    origin = typing.get_origin(schema)
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"{source}: field '{where}' must be a mapping")
        hints = typing.get_type_hints(schema)
        for key, item in value.items():
            if key not in hints:
                raise ScenarioError(f"{source}: unknown field '{_join(path, key)}'")
            _check_against_schema(item, hints[key], _join(path, key), source)
    elif origin in (list, typing.List):
        if not isinstance(value, list):
            raise ScenarioError(f"{source}: field '{where}' must be a list")
        (item_schema,) = typing.get_args(schema)
        for index, item in enumerate(value):
            _check_against_schema(item, item_schema, f"{path}[{index}]", source)
    elif schema is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{source}: field '{where}' must be a number, got {value!r}")
    elif schema is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{source}: field '{where}' must be an integer, got {value!r}")
    elif schema is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: field '{where}' must be a string, got {value!r}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def validate_scenario(scenario: Scenario, source: str = "scenario") -> None:
    """Checks values that types cannot: sizes, counts, ranges, overlaps."""

    def fail(message: str) -> typing.NoReturn:
        raise ScenarioError(f"{source}: {message}")

    def check_vector(field: str, values, length: int, positive: bool = False) -> None:
        if len(values) != length:
            fail(f"field '{field}' needs {length} numbers, got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            fail(f"field '{field}' has a value that is not finite")
        if positive and not all(v > 0 for v in values):
            fail(f"field '{field}' must be positive")

    def check_rgba(field: str, rgba) -> None:
        check_vector(field, rgba, 4)
        if not all(0.0 <= c <= 1.0 for c in rgba):
            fail(f"field '{field}' must lie in [0, 1]")

    check_vector("table_size", scenario.table_size, 2, positive=True)
    check_rgba("table_rgba", scenario.table_rgba)
    check_vector("ur5_initial_positions", scenario.ur5_initial_positions, 6)
    if not 1 <= len(scenario.bins) <= 8:
        fail(f"field 'bins' needs 1 to 8 bins, got {len(scenario.bins)}")
    if not 0 <= scenario.target_bin < len(scenario.bins):
        fail(f"field 'target_bin' is {scenario.target_bin} but there are {len(scenario.bins)} bins")
    for index, bin_spec in enumerate(scenario.bins):
        field = f"bins[{index}]"
        for name in ("x", "y", "yaw"):
            if not math.isfinite(getattr(bin_spec, name)):
                fail(f"field '{field}.{name}' is not finite")
        for name in ("length", "width", "height", "wall_thickness"):
            if not getattr(bin_spec, name) > 0:
                fail(f"field '{field}.{name}' must be positive")
        if 2 * bin_spec.wall_thickness >= min(bin_spec.length, bin_spec.width):
            fail(f"field '{field}.wall_thickness' leaves no inside")
        if bin_spec.shape in POLYGON_SIDES and bin_spec.length != bin_spec.width:
            fail(f"field '{field}.width' of a {bin_spec.shape} bin must equal its length (across flats)")
        check_rgba(f"{field}.rgba", bin_spec.rgba)
        if bin_spec.shape not in BIN_SHAPES:
            fail(f"field '{field}.shape' must be one of {BIN_SHAPES}, got '{bin_spec.shape}'")
        if bin_spec.pattern not in BIN_PATTERNS:
            fail(f"field '{field}.pattern' must be one of {BIN_PATTERNS}, got '{bin_spec.pattern}'")
    loose = [("object", scenario.object)] + [
        (f"distractors[{i}]", spec) for i, spec in enumerate(scenario.distractors)
    ]
    for field, spec in loose:
        check_vector(f"{field}.size", spec.size, 3, positive=True)
        check_rgba(f"{field}.rgba", spec.rgba)
        if not spec.mass > 0:
            fail(f"field '{field}.mass' must be positive")
        if spec.shape not in LOOSE_OBJECT_SHAPES:
            fail(f"field '{field}.shape' must be one of {LOOSE_OBJECT_SHAPES}, got '{spec.shape}'")
        for name in ("x", "y", "yaw"):
            if not math.isfinite(getattr(spec, name)):
                fail(f"field '{field}.{name}' is not finite")
    if scenario.pick.rgb:
        check_vector("pick.rgb", scenario.pick.rgb, 3)
        if not all(0.0 <= c <= 1.0 for c in scenario.pick.rgb) or sum(scenario.pick.rgb) <= 0:
            fail("field 'pick.rgb' must lie in [0, 1] and not be black")
    if scenario.pick.shape and scenario.pick.shape not in LOOSE_OBJECT_SHAPES:
        fail(f"field 'pick.shape' must be one of {LOOSE_OBJECT_SHAPES} or empty, got '{scenario.pick.shape}'")
    camera = scenario.camera
    if camera.width < 16 or camera.height < 16:
        fail("field 'camera.width'/'camera.height' must be at least 16 pixels")
    if not 1.0 < camera.horizontal_fov_deg < 170.0:
        fail("field 'camera.horizontal_fov_deg' must lie in (1, 170)")
    check_vector("camera.eye", camera.eye, 3)
    check_vector("camera.target", camera.target, 3)
    check_vector("camera.depth_range", camera.depth_range, 2, positive=True)
    if camera.depth_range[0] >= camera.depth_range[1]:
        fail("field 'camera.depth_range' must be increasing")
    check_scenario_limits(scenario, fail)  # before the pairwise overlaps, which grow as n^2
    footprints = [(f"bins[{i}]", bin_footprint(b)) for i, b in enumerate(scenario.bins)]
    footprints += [(field, object_footprint(spec)) for field, spec in loose]
    for i in range(len(footprints)):
        for j in range(i + 1, len(footprints)):
            if polygons_overlap(footprints[i][1], footprints[j][1]):
                fail(f"'{footprints[i][0]}' overlaps '{footprints[j][0]}'")
    check_scenario_placement(scenario, footprints, fail)


# Upper bounds validate_scenario enforces, beside the fields they bound: past them a scene
# exhausts memory (camera), takes hours to build (distractors) or falls through the table
# (masses).
MAX_CAMERA_SIDE = 1024  # pixels, camera.width and camera.height each
MAX_DISTRACTORS = 30
MAX_MASS = 5.0  # kg, object.mass and each distractors[i].mass
TABLE_SIDE_RANGE = (0.5, 3.0)  # m, each of table_size; the table also holds every bin and object
# The table's near edge, behind the UR5's base (stack/sim/scene.py places the table from it).
TABLE_NEAR_EDGE_X = -0.25
# Half-side of the square around the UR5's base (W's origin) that bins and objects keep off.
ROBOT_BASE_HALF_SIDE = 0.12


def check_scenario_limits(scenario: "Scenario", fail) -> None:
    """validate_scenario's upper bounds: camera size and direction, distractor count, masses,
    table size, and the initial joint angles within the URDF's limits. `fail(message)` raises."""
    camera = scenario.camera
    for name in ("width", "height"):
        if getattr(camera, name) > MAX_CAMERA_SIDE:
            fail(f"field 'camera.{name}' is {getattr(camera, name)} pixels; at most {MAX_CAMERA_SIDE}")
    offset = np.subtract(camera.target, camera.eye)
    if np.linalg.norm(offset[:2]) < 1e-3 * max(1.0, abs(offset[2])):
        fail("field 'camera.target' must not lie straight below or above 'camera.eye' (nor coincide with it)")
    if len(scenario.distractors) > MAX_DISTRACTORS:
        fail(f"field 'distractors' holds {len(scenario.distractors)} objects; at most {MAX_DISTRACTORS}")
    loose = [("object", scenario.object)] + [(f"distractors[{i}]", s) for i, s in enumerate(scenario.distractors)]
    for field, spec in loose:
        if spec.mass > MAX_MASS:
            fail(f"field '{field}.mass' is {spec.mass:g} kg; at most {MAX_MASS:g}")
    low, high = TABLE_SIDE_RANGE
    for index, side in enumerate(scenario.table_size):
        if not low <= side <= high:
            fail(f"field 'table_size[{index}]' is {side:g} m; it must lie in [{low:g}, {high:g}]")
    limits = ur5_position_limits()
    for index, (angle, (name, lower, upper)) in enumerate(zip(scenario.ur5_initial_positions, limits)):
        if not lower <= angle <= upper:
            fail(f"field 'ur5_initial_positions[{index}]' ({name}) is {angle:g} rad; the URDF allows "
                 f"[{lower:g}, {upper:g}]")


def check_scenario_placement(scenario: "Scenario", footprints: list, fail) -> None:
    """validate_scenario's placements: every footprint ((field, corners) pairs) on the table and
    off the robot base. `fail(message)` raises."""
    length, width = scenario.table_size
    x_range = (TABLE_NEAR_EDGE_X, TABLE_NEAR_EDGE_X + length)
    base = rectangle_corners(0.0, 0.0, 0.0, 2 * ROBOT_BASE_HALF_SIDE, 2 * ROBOT_BASE_HALF_SIDE)
    for field, corners in footprints:
        if (corners[:, 0].min() < x_range[0] or corners[:, 0].max() > x_range[1]
                or np.abs(corners[:, 1]).max() > width / 2):
            fail(f"'{field}' does not lie on the table (x in [{x_range[0]:g}, {x_range[1]:g}] m, "
                 f"y in [{-width / 2:g}, {width / 2:g}] m for table_size {length:g} x {width:g})")
        if polygons_overlap(corners, base):
            fail(f"'{field}' lies on the robot base (keep {ROBOT_BASE_HALF_SIDE:g} m clear of x = y = 0)")


@functools.lru_cache(maxsize=1)
def ur5_position_limits() -> tuple[tuple[str, float, float], ...]:
    """(joint, lower, upper) of the UR5's six joints in ur5_initial_positions' order, from the
    URDF example-robot-data ships."""
    from stack.sim.ur5_description import example_robot_data_share_dir, ur5_joint_limits

    limits = ur5_joint_limits(example_robot_data_share_dir() / "robots/ur_description/urdf/ur5_robot.urdf")
    return tuple((name, lower, upper) for name, (lower, upper, _) in limits.items())


def rectangle_corners(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """Corners (4 x 2) of a yawed rectangle centred at (x, y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
    return half @ np.array([[c, s], [-s, c]]) + [x, y]


def polygon_corners_B(sides: int, across_flats: float) -> np.ndarray:
    """Corners (sides x 2), in the bin frame, of a regular polygon with a flat facing +x
    (the walls of stack/sim/scene.py's polygonal bins stand on its edges)."""
    radius = across_flats / 2 / math.cos(math.pi / sides)
    angles = math.pi / sides + 2 * math.pi * np.arange(sides) / sides
    return radius * np.column_stack([np.cos(angles), np.sin(angles)])


def bin_footprint(bin_spec: BinSpec, margin: float = 0.0) -> np.ndarray:
    """The bin's outline on the table (corners, world frame), grown by `margin`. A round bin
    takes its bounding square; hexagonal and triangular bins their polygon."""
    sides = POLYGON_SIDES.get(bin_spec.shape)
    if sides is None or bin_spec.shape == "round":
        return rectangle_corners(
            bin_spec.x, bin_spec.y, bin_spec.yaw, bin_spec.length + 2 * margin, bin_spec.width + 2 * margin
        )
    corners = polygon_corners_B(sides, bin_spec.length + 2 * margin)
    c, s = math.cos(bin_spec.yaw), math.sin(bin_spec.yaw)
    return corners @ np.array([[c, s], [-s, c]]) + [bin_spec.x, bin_spec.y]


def point_within_bin_walls_B(p_B: np.ndarray, bin_spec: BinSpec) -> bool:
    """Whether the point (bin frame, x and y) lies inside the bin's walls."""
    t = bin_spec.wall_thickness
    sides = POLYGON_SIDES.get(bin_spec.shape)
    if sides is None:
        return abs(p_B[0]) < bin_spec.length / 2 - t and abs(p_B[1]) < bin_spec.width / 2 - t
    apothem = bin_spec.length / 2 - t
    angles = 2 * math.pi * np.arange(sides) / sides  # the outward normals of the walls
    return bool(np.all(np.cos(angles) * p_B[0] + np.sin(angles) * p_B[1] < apothem))


def object_footprint(spec: LooseObjectSpec, margin: float = 0.0) -> np.ndarray:
    # A cylinder's footprint is taken as its bounding square: conservative for overlaps.
    return rectangle_corners(
        spec.x, spec.y, spec.yaw, spec.size[0] + 2 * margin, spec.size[1] + 2 * margin
    )


def polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons given as corner arrays (touching is
    apart). Plain floats: a scene's sampler asks this tens of thousands of times."""
    corners_a, corners_b = a.tolist(), b.tolist()
    for polygon in (corners_a, corners_b):
        for (x0, y0), (x1, y1) in zip(polygon, polygon[1:] + polygon[:1]):
            axis_x, axis_y = y0 - y1, x1 - x0
            projection_a = [x * axis_x + y * axis_y for x, y in corners_a]
            projection_b = [x * axis_x + y * axis_y for x, y in corners_b]
            if max(projection_a) <= min(projection_b) or max(projection_b) <= min(projection_a):
                return False
    return True
