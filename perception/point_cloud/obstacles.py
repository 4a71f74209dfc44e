"""The planner's obstacles from the cloud: a height map of what stands on the table, merged
into upright boxes.

The table is cut into CELL x CELL columns. A column holding points of an obstacle is occupied
from the table up to its highest point (rounded up to HEIGHT_STEP, plus MARGIN): the camera
looks down, so the space under a seen surface, which it cannot see, counts as occupied. A column
the camera sees no point in at all (hidden behind something taller) takes the height of the
tallest occupied column within SHADOW_CELLS of it; unseen columns with no occupied column near
them, and everything outside the camera's view, count as free. Equal columns are merged, along
rows and then across rows, into as few boxes as that gives. A box's side is then cut back to
its points plus MARGIN where the camera saw past those points within the same columns (the
table or anything beyond): so a box is no wider than what the camera saw of the obstacle,
and rounded out to the grid only where it could not see.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

CELL = 0.02
HEIGHT_STEP = 0.01
MARGIN = 0.005
SHADOW_CELLS = 1


@dataclasses.dataclass
class ObstacleBox:
    """An axis-aligned box in the world: its centre and full size (metres)."""

    centre: np.ndarray
    size: np.ndarray


def height_map(
    obstacle_W: np.ndarray, seen_W: np.ndarray, table_height: float, cell: float = CELL,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights above the table (rows along x, columns along y), the grid's corner (x, y), and
    per column the x-y extent of its obstacle points that a box may be cut back to (lower x,
    lower y, upper x, upper y; NaN on a side the camera did not see past, or with no points).

    obstacle_W: the obstacles' points; seen_W: every point the camera returned (table included),
    which marks the columns it sees.
    """
    if len(seen_W) == 0:
        return np.zeros((0, 0)), np.zeros(2), np.zeros((0, 0, 4))
    corner = np.floor(seen_W[:, :2].min(axis=0) / cell) * cell
    shape = np.floor((seen_W[:, :2].max(axis=0) - corner) / cell).astype(int) + 1
    seen = np.zeros(shape, dtype=bool)
    seen_cells = np.floor((seen_W[:, :2] - corner) / cell).astype(int)
    seen[tuple(seen_cells.T)] = True
    heights = np.zeros(shape)
    extent = np.full((*shape, 4), np.nan)
    if len(obstacle_W):
        cells = np.clip(np.floor((obstacle_W[:, :2] - corner) / cell).astype(int), 0, shape - 1)
        np.maximum.at(heights, tuple(cells.T), obstacle_W[:, 2] - table_height)
        points = _extents(obstacle_W, cells, shape)
        # The seen points' extents matter only in columns that hold obstacle points.
        near = np.isfinite(points[0][..., 0])[tuple(seen_cells.T)]
        seen_lower, seen_upper = _extents(seen_W[near], seen_cells[near], shape)
        # A side of a column may be cut back to its points only where the camera saw past
        # them (a point of the table or of anything beyond, in the same column): a shadow
        # right behind an obstacle keeps the whole cell.
        lower, upper = points
        for axis in range(2):
            extent[..., axis] = np.where(seen_lower[..., axis] < lower[..., axis] - MARGIN, lower[..., axis], np.nan)
            extent[..., 2 + axis] = np.where(seen_upper[..., axis] > upper[..., axis] + MARGIN, upper[..., axis], np.nan)
    shadow = ndimage.maximum_filter(heights, size=2 * SHADOW_CELLS + 1, mode="constant")
    heights = np.where(seen, heights, shadow)
    extent[~seen] = np.nan
    occupied = heights > 0
    heights[occupied] = np.ceil(heights[occupied] / HEIGHT_STEP - 1e-9) * HEIGHT_STEP + MARGIN
    return heights, corner, extent


def _extents(p_W: np.ndarray, cells: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the smallest and largest x and y of the points in it (inf / -inf: none)."""
    lower = np.full((*shape, 2), np.inf)
    upper = np.full((*shape, 2), -np.inf)
    for axis in range(2):
        np.minimum.at(lower[..., axis], tuple(cells.T), p_W[:, axis])
        np.maximum.at(upper[..., axis], tuple(cells.T), p_W[:, axis])
    return lower, upper


def boxes_from_height_map(heights: np.ndarray, corner: np.ndarray, table_height: float,
                          cell: float = CELL, extent: np.ndarray | None = None) -> list[ObstacleBox]:
    """Runs of equal height along each row, then equal runs stacked across rows, as boxes;
    with `extent` (per column, its points' x-y extent, NaN for a hidden column), each box cut
    back to its points' extent plus MARGIN wherever no hidden column holds its side."""
    runs_by_row = []
    for row in heights:
        runs, start = [], None
        for j in range(len(row) + 1):
            value = row[j] if j < len(row) else 0.0
            if start is not None and value != row[start]:
                runs.append((start, j - 1, float(row[start])))
                start = None
            if start is None and value > 0:
                start = j
        runs_by_row.append(runs)
    rectangles = []  # (i0, i1, j0, j1, h)
    open_runs: dict[tuple, int] = {}
    for i, runs in enumerate(runs_by_row):
        still_open = {}
        for run in runs:
            if run in open_runs:
                still_open[run] = open_runs[run]
            else:
                still_open[run] = i
        for run, i0 in open_runs.items():
            if run not in still_open or still_open[run] != i0:
                rectangles.append((i0, i - 1, *run))
        open_runs = still_open
    for run, i0 in open_runs.items():
        rectangles.append((i0, len(runs_by_row) - 1, *run))
    boxes = []
    extent_lists = extent.tolist() if extent is not None else None
    for i0, i1, j0, j1, height in rectangles:
        lower = corner + np.array([i0, j0]) * cell
        upper = corner + np.array([i1 + 1, j1 + 1]) * cell
        if extent is not None:
            lower, upper = _cut_to_points(extent_lists, i0, i1, j0, j1, lower, upper)
        boxes.append(ObstacleBox(
            np.array([*(lower + upper) / 2, table_height + height / 2]),
            np.array([*(upper - lower), height]),
        ))
    return boxes


def _cut_to_points(extent: list, i0: int, i1: int, j0: int, j1: int, lower: np.ndarray,
                   upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of the box over columns [i0, i1] x [j0, j1] cut back to its points plus
    MARGIN, on each side where every column along that side (the rectangle's first or last
    row or column) may be cut there. `extent` is the per-column extent as nested lists (NaN
    where a side may not be cut): the sides are a few columns long, so plain floats are
    faster than array slices."""
    lower, upper = lower.copy(), upper.copy()
    sides = ((0, [extent[i0][j][0] for j in range(j0, j1 + 1)]), (1, [extent[i][j0][1] for i in range(i0, i1 + 1)]))
    for axis, values in sides:
        if all(v == v for v in values):
            lower[axis] = max(lower[axis], min(values) - MARGIN)
    sides = ((0, [extent[i1][j][2] for j in range(j0, j1 + 1)]), (1, [extent[i][j1][3] for i in range(i0, i1 + 1)]))
    for axis, values in sides:
        if all(v == v for v in values):
            upper[axis] = min(upper[axis], max(values) + MARGIN)
    return lower, upper


def obstacle_boxes(obstacle_W: np.ndarray, seen_W: np.ndarray, table_height: float,
                   cell: float = CELL) -> list[ObstacleBox]:
    heights, corner, extent = height_map(obstacle_W, seen_W, table_height, cell)
    return boxes_from_height_map(heights, corner, table_height, cell, extent)
