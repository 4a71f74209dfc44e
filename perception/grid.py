"""The M x M image grid of the goal-prediction head, and the paper's map T (Eq. 11) from a
grid cell to a world position: the ray through the cell's centre meets the bin-top plane.

Cells are (row, column) with row 0 at the top of the image; index = row * M + column.
"""

from __future__ import annotations

import numpy as np

from perception.calibration import CameraCalibration

GRID_SIZE = 8
# The plane of the bin rims (world z, metres), where T reads goals off the image.
BIN_TOP_HEIGHT = 0.08


def cell_of_pixel(uv: np.ndarray, width: int, height: int, grid_size: int = GRID_SIZE) -> tuple[int, int]:
    u, v = np.asarray(uv, dtype=float)
    # Pixel centres are integers, so the image spans [-0.5, width - 0.5).
    column = int(np.floor((u + 0.5) * grid_size / width))
    row = int(np.floor((v + 0.5) * grid_size / height))
    if not (0 <= row < grid_size and 0 <= column < grid_size):
        raise ValueError(f"pixel {np.round(uv, 1).tolist()} lies outside the {width} x {height} image")
    return row, column


def cell_centre_pixel(cell: tuple[float, float], width: int, height: int, grid_size: int = GRID_SIZE) -> np.ndarray:
    """The pixel at a cell's centre; a fractional (row, column), as from peak_centroid, lies
    between the centres of the cells around it."""
    row, column = cell
    if not (0 <= row <= grid_size - 1 and 0 <= column <= grid_size - 1):
        raise ValueError(f"cell {cell} is outside the {grid_size} x {grid_size} grid")
    return np.array(
        [(column + 0.5) * width / grid_size - 0.5, (row + 0.5) * height / grid_size - 0.5]
    )


def peak_centroid(weights: np.ndarray) -> tuple[float, float]:
    """The (row, column) centre of mass of non-negative cell weights (M x M) over the 3 x 3
    cells around the heaviest: between two cells when a bin spans both, the heaviest cell
    itself when its neighbours weigh nothing."""
    weights = np.asarray(weights, dtype=float)
    row, column = np.unravel_index(int(np.argmax(weights)), weights.shape)
    rows = slice(max(row - 1, 0), min(row + 2, weights.shape[0]))
    columns = slice(max(column - 1, 0), min(column + 2, weights.shape[1]))
    local = np.clip(weights[rows, columns], 0.0, None)
    if local.sum() <= 0.0:
        return float(row), float(column)
    row_indices, column_indices = np.mgrid[rows, columns]
    return float((local * row_indices).sum() / local.sum()), float((local * column_indices).sum() / local.sum())


def cell_to_world(
    cell: tuple[float, float], calibration: CameraCalibration, plane_z: float, grid_size: int = GRID_SIZE
) -> np.ndarray:
    """T(cell): the world point on the plane z = plane_z seen at the cell's centre."""
    uv = cell_centre_pixel(cell, calibration.width, calibration.height, grid_size)
    return calibration.pixel_to_plane(uv, plane_z)


def world_to_cell(p_W: np.ndarray, calibration: CameraCalibration, grid_size: int = GRID_SIZE) -> tuple[int, int]:
    return cell_of_pixel(calibration.world_to_pixel(np.asarray(p_W, dtype=float)), calibration.width, calibration.height, grid_size)


def cell_index(cell: tuple[int, int], grid_size: int = GRID_SIZE) -> int:
    return cell[0] * grid_size + cell[1]


def index_to_cell(index: int, grid_size: int = GRID_SIZE) -> tuple[int, int]:
    return divmod(int(index), grid_size)
