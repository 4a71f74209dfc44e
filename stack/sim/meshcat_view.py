"""What Meshcat shows beyond the scene, one layer per Meshcat path so the scene tree's
checkboxes (live, and in a saved recording) switch each on and off:

- `heatmap`: the goal heatmap's meaningful cells, translucent, just above the bin rims, the
  peak cell outlined, and the grid's lines;
- `planned_path`: the planned grasp-centre path, one tube per segment, one colour each;
- `executed_path`: the grasp centre as the simulation moved it;
- `goal`: the predicted goal (sphere and pole) and, when the scene knows it, the true target
  bin's rim outlined;
- `perception`: the robot camera, its pose and the edges of what it sees.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform

from perception.calibration import CameraCalibration
from planner.pick_place import PickPlacePlan
from planner.world import PlanningWorld
from stack.sim.meshcat_shapes import set_outline, set_tube
from stack.sim.scenario import POLYGON_SIDES, BinSpec, polygon_corners_B

HEATMAP_PATH = "heatmap"
PLAN_PATH = "planned_path"
EXECUTED_PATH = "executed_path"
GOAL_PATH = "goal"
PERCEPTION_PATH = "perception"
LAYERS = (HEATMAP_PATH, PLAN_PATH, EXECUTED_PATH, GOAL_PATH, PERCEPTION_PATH)

# Just above the bin rims (0.08 m), so the cells lie over the bins, not inside them.
HEATMAP_HEIGHT = 0.085
# A cell is coloured when its score is at least this fraction of the peak's and above the
# uniform score; at most HEATMAP_MAX_CELLS cells, the highest.
HEATMAP_FLOOR = 0.02
HEATMAP_MAX_CELLS = 6
_HEATMAP_LOW = np.array([0.1, 0.85, 1.0])
_HEATMAP_HIGH = np.array([1.0, 0.15, 0.55])
_HEATMAP_ALPHA = (0.3, 0.45)  # at the floor, at the peak
_PEAK_CELL_RGBA = Rgba(1.0, 1.0, 1.0, 1.0)
_GRID_RGBA = Rgba(0.85, 0.85, 0.85, 0.6)

_SEGMENT_COLOURS = {
    "approach": Rgba(0.1, 0.6, 1.0, 0.6),
    "descend": Rgba(0.1, 0.9, 0.9, 0.6),
    "lift": Rgba(1.0, 0.7, 0.1, 0.6),
    "transfer": Rgba(1.0, 0.4, 0.1, 0.6),
    "lower": Rgba(0.9, 0.2, 0.6, 0.6),
    "retreat": Rgba(0.6, 0.6, 0.6, 0.6),
}
_PLAN_RADIUS = 0.004
_EXECUTED_RADIUS = 0.0018
_EXECUTED_RGBA = Rgba(0.05, 0.05, 0.05, 1.0)
_PREDICTED_RGBA = Rgba(1.0, 0.1, 0.1, 1.0)
_TRUE_TARGET_RGBA = Rgba(0.1, 0.95, 0.25, 1.0)
_PERCEPTION_RGBA = Rgba(0.35, 0.35, 0.85, 0.55)


def set_layer_visible(meshcat: Meshcat, layer: str, visible: bool) -> None:
    """What the layer's checkbox does; a saved recording starts with the layer so."""
    if layer not in LAYERS:
        raise ValueError(f"unknown layer '{layer}'; the layers are {', '.join(LAYERS)}")
    meshcat.SetProperty(layer, "visible", visible)


def draw_plan(meshcat: Meshcat, plan: PickPlacePlan, worlds: dict[str, PlanningWorld]) -> None:
    meshcat.Delete(PLAN_PATH)
    for segment in plan.segments:
        world = worlds[segment.world]
        times = np.linspace(segment.trajectory.start_time(), segment.trajectory.end_time(), 40)
        points = np.array([world.tcp_pose(segment.trajectory.value(t).ravel()).translation() for t in times])
        set_tube(meshcat, f"{PLAN_PATH}/{segment.name}", points, _PLAN_RADIUS,
                 _SEGMENT_COLOURS.get(segment.name, Rgba(1, 1, 1, 0.6)))


def draw_executed_path(meshcat: Meshcat, points_W: np.ndarray) -> None:
    """The grasp centre as simulated (K x 3), a thin dark tube inside the planned ones."""
    meshcat.Delete(EXECUTED_PATH)
    set_tube(meshcat, f"{EXECUTED_PATH}/grasp_centre", points_W, _EXECUTED_RADIUS, _EXECUTED_RGBA)


def draw_goal(meshcat: Meshcat, predicted_W: np.ndarray, true_target: BinSpec | None = None) -> None:
    """The predicted goal as a sphere on a pole (seen over the arm); the true target bin's rim
    outlined, when the scene knows it."""
    meshcat.Delete(GOAL_PATH)
    predicted_W = np.asarray(predicted_W, dtype=float)
    meshcat.SetObject(f"{GOAL_PATH}/predicted", Sphere(0.016), _PREDICTED_RGBA)
    meshcat.SetTransform(f"{GOAL_PATH}/predicted", RigidTransform(predicted_W))
    pole = 0.25
    meshcat.SetObject(f"{GOAL_PATH}/predicted_pole", Cylinder(0.003, pole), _PREDICTED_RGBA)
    meshcat.SetTransform(f"{GOAL_PATH}/predicted_pole", RigidTransform(predicted_W + [0.0, 0.0, pole / 2]))
    if true_target is None:
        return
    rim = bin_rim_outline(true_target)
    set_outline(meshcat, f"{GOAL_PATH}/true_target", rim + [0.0, 0.0, 0.004], 0.006, _TRUE_TARGET_RGBA)


def bin_rim_outline(bin_spec: BinSpec, sides: int = 24) -> np.ndarray:
    """The bin's outer rim (K x 3, world): a circle for a round bin, its polygon for a hexagonal
    or triangular one, else its rectangle."""
    if bin_spec.shape == "round":
        angles = 2 * np.pi * np.arange(sides) / sides
        local = 0.5 * bin_spec.length * np.column_stack([np.cos(angles), np.sin(angles)])
    elif bin_spec.shape in POLYGON_SIDES:
        local = polygon_corners_B(POLYGON_SIDES[bin_spec.shape], bin_spec.length)
    else:
        half = 0.5 * np.array([bin_spec.length, bin_spec.width])
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    c, s = np.cos(bin_spec.yaw), np.sin(bin_spec.yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + [bin_spec.x, bin_spec.y]
    return np.column_stack([xy, np.full(len(xy), bin_spec.height)])


def heatmap_cells(heatmap: np.ndarray) -> list[tuple[int, int, float]]:
    """The cells worth colouring, highest first: (row, column, score / peak score)."""
    heatmap = np.asarray(heatmap, dtype=float)
    peak = float(heatmap.max())
    if not np.isfinite(peak) or peak <= 0:
        return []
    uniform = heatmap.sum() / heatmap.size
    order = np.argsort(heatmap, axis=None)[::-1][:HEATMAP_MAX_CELLS]
    cells = []
    for index in order:
        row, column = np.unravel_index(int(index), heatmap.shape)
        score = float(heatmap[row, column])
        if score >= HEATMAP_FLOOR * peak and (score > uniform or index == order[0]):
            cells.append((int(row), int(column), score / peak))
    return cells


def heatmap_cell_rgba(score: float) -> tuple[float, float, float, float]:
    """A cell's colour at `score` (its score / the peak's): cyan and fainter at the floor,
    magenta and denser at the peak."""
    colour = _HEATMAP_LOW + score * (_HEATMAP_HIGH - _HEATMAP_LOW)
    alpha = _HEATMAP_ALPHA[0] + score * (_HEATMAP_ALPHA[1] - _HEATMAP_ALPHA[0])
    return (*colour.tolist(), float(alpha))


def cell_corners_W(row: int, column: int, m: int, calibration: CameraCalibration, plane_z: float) -> np.ndarray:
    """The 4 world corners (4 x 3) of grid cell (row, column) where the camera sees them on
    the plane z = plane_z."""
    corners_uv = [
        ((column + du) * calibration.width / m - 0.5, (row + dv) * calibration.height / m - 0.5)
        for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1))
    ]
    return np.array([calibration.pixel_to_plane(np.array(uv), plane_z) for uv in corners_uv])


def draw_heatmap(meshcat: Meshcat, heatmap: np.ndarray, calibration: CameraCalibration) -> None:
    """The M x M goal heatmap on the plane just above the bin rims, each cell where the robot
    camera sees it: the grid's lines, the meaningful cells (heatmap_cells) translucent from
    cyan (at the floor) to magenta (the peak), and the peak cell outlined in white."""
    heatmap = np.asarray(heatmap, dtype=float)
    m = heatmap.shape[0]
    meshcat.Delete(HEATMAP_PATH)
    starts, ends = [], []
    for k in range(m + 1):
        for a, b in (((k, 0), (k, m)), ((0, k), (m, k))):
            starts.append(_grid_point(a, m, calibration))
            ends.append(_grid_point(b, m, calibration))
    meshcat.SetLineSegments(f"{HEATMAP_PATH}/grid", np.asfortranarray(np.array(starts).T),
                            np.asfortranarray(np.array(ends).T), 1.0, _GRID_RGBA)
    faces = np.asfortranarray(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32).T)
    cells = heatmap_cells(heatmap)
    for row, column, score in cells:
        corners = cell_corners_W(row, column, m, calibration, HEATMAP_HEIGHT)
        meshcat.SetTriangleMesh(f"{HEATMAP_PATH}/cells/r{row}c{column}", np.asfortranarray(corners.T), faces,
                                Rgba(*heatmap_cell_rgba(score)))
    if cells:
        row, column, _ = cells[0]
        corners = cell_corners_W(row, column, m, calibration, HEATMAP_HEIGHT + 0.002)
        set_outline(meshcat, f"{HEATMAP_PATH}/peak_cell", corners, 0.004, _PEAK_CELL_RGBA)


def _grid_point(vertex: tuple[int, int], m: int, calibration: CameraCalibration) -> np.ndarray:
    row, column = vertex
    uv = np.array([column * calibration.width / m - 0.5, row * calibration.height / m - 0.5])
    return calibration.pixel_to_plane(uv, HEATMAP_HEIGHT)


def draw_camera_view(meshcat: Meshcat, calibration: CameraCalibration, plane_z: float = HEATMAP_HEIGHT) -> None:
    """The robot camera as a small box at its pose and the edges of its view down to the
    plane z = plane_z, in the perception layer (beside what stack.sim.perception_view draws)."""
    meshcat.Delete(f"{PERCEPTION_PATH}/robot_camera")
    meshcat.Delete(f"{PERCEPTION_PATH}/robot_camera_view")
    X_WC = RigidTransform(np.asarray(calibration.X_WC, dtype=float))
    meshcat.SetObject(f"{PERCEPTION_PATH}/robot_camera", Box(0.09, 0.025, 0.025), _PERCEPTION_RGBA)
    meshcat.SetTransform(f"{PERCEPTION_PATH}/robot_camera", X_WC)
    w, h = calibration.width, calibration.height
    corners = np.array([
        calibration.pixel_to_plane(np.array(uv), plane_z)
        for uv in ((-0.5, -0.5), (w - 0.5, -0.5), (w - 0.5, h - 0.5), (-0.5, h - 0.5))
    ])
    origin = X_WC.translation()
    starts = np.vstack([np.tile(origin, (4, 1)), corners])
    ends = np.vstack([corners, np.roll(corners, -1, axis=0)])
    meshcat.SetLineSegments(f"{PERCEPTION_PATH}/robot_camera_view", np.asfortranarray(starts.T),
                            np.asfortranarray(ends.T), 1.0, _PERCEPTION_RGBA)

