"""The planner's obstacles from the cloud: a height map of what stands on the table, merged
into upright boxes.

The table is cut into CELL x CELL columns. A column holding points of an obstacle is occupied
from the table up to its highest point (rounded up to HEIGHT_STEP, plus MARGIN): the camera
looks down, so the space under a seen surface, which it cannot see, counts as occupied. A column
the camera sees no point in at all (hidden behind something taller) takes the height of the
tallest occupied column within SHADOW_CELLS of it; unseen columns with no occupied column near
them, and everything outside the camera's view, count as free. Equal columns are merged, along
rows and then across rows, into as few boxes as that gives.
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
) -> tuple[np.ndarray, np.ndarray]:
    """Heights above the table (rows along x, columns along y) and the grid's corner (x, y).

    obstacle_W: the obstacles' points; seen_W: every point the camera returned (table included),
    which marks the columns it sees.
    """
    if len(seen_W) == 0:
        return np.zeros((0, 0)), np.zeros(2)
    corner = np.floor(seen_W[:, :2].min(axis=0) / cell) * cell
    shape = np.floor((seen_W[:, :2].max(axis=0) - corner) / cell).astype(int) + 1
    seen = np.zeros(shape, dtype=bool)
    seen_cells = np.floor((seen_W[:, :2] - corner) / cell).astype(int)
    seen[tuple(seen_cells.T)] = True
    heights = np.zeros(shape)
    if len(obstacle_W):
        cells = np.clip(np.floor((obstacle_W[:, :2] - corner) / cell).astype(int), 0, shape - 1)
        np.maximum.at(heights, tuple(cells.T), obstacle_W[:, 2] - table_height)
    shadow = ndimage.maximum_filter(heights, size=2 * SHADOW_CELLS + 1, mode="constant")
    heights = np.where(seen, heights, shadow)
    occupied = heights > 0
    heights[occupied] = np.ceil(heights[occupied] / HEIGHT_STEP - 1e-9) * HEIGHT_STEP + MARGIN
    return heights, corner


def boxes_from_height_map(heights: np.ndarray, corner: np.ndarray, table_height: float,
                          cell: float = CELL) -> list[ObstacleBox]:
    """Runs of equal height along each row, then equal runs stacked across rows, as boxes."""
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
    for i0, i1, j0, j1, height in rectangles:
        lower = corner + np.array([i0, j0]) * cell
        upper = corner + np.array([i1 + 1, j1 + 1]) * cell
        boxes.append(ObstacleBox(
            np.array([*(lower + upper) / 2, table_height + height / 2]),
            np.array([*(upper - lower), height]),
        ))
    return boxes


def obstacle_boxes(obstacle_W: np.ndarray, seen_W: np.ndarray, table_height: float,
                   cell: float = CELL) -> list[ObstacleBox]:
    heights, corner = height_map(obstacle_W, seen_W, table_height, cell)
    return boxes_from_height_map(heights, corner, table_height, cell)
