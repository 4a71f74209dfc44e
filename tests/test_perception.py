import numpy as np
import pytest

from perception.augment import AUGMENTATIONS, augment, augmentation_of_test2_copy
from perception.calibration import CameraCalibration
from perception.camera_model import REALSENSE_D435_SQUARE, look_at
from perception.grid import (
    GRID_SIZE,
    cell_centre_pixel,
    cell_index,
    cell_of_pixel,
    cell_to_world,
    index_to_cell,
    peak_centroid,
    world_to_cell,
)


@pytest.fixture
def calibration():
    intrinsics = REALSENSE_D435_SQUARE.scaled_to(128, 128)
    return CameraCalibration(intrinsics.K, look_at([1.45, 0.0, 1.45], [0.38, 0.0, 0.0]), 128, 128)


def test_grid_to_world_and_back_round_trips_for_every_cell(calibration):
    for index in range(GRID_SIZE * GRID_SIZE):
        cell = index_to_cell(index)
        assert cell_index(cell) == index
        p_W = cell_to_world(cell, calibration, plane_z=0.08)
        assert abs(p_W[2] - 0.08) < 1e-9
        assert world_to_cell(p_W, calibration) == cell
        np.testing.assert_allclose(calibration.world_to_pixel(p_W), cell_centre_pixel(cell, 128, 128), atol=1e-6)



def test_peak_centroid_lies_between_the_cells_a_bin_spans():
    weights = np.zeros((GRID_SIZE, GRID_SIZE))
    weights[3, 4] = 0.5
    assert peak_centroid(weights) == (3.0, 4.0)
    weights[3, 5] = 0.5  # a bin over two cells: half-way between their centres
    assert peak_centroid(weights) == pytest.approx((3.0, 4.5))
    weights[0, 0] = 0.45  # outside the peak's neighbourhood: ignored
    assert peak_centroid(weights) == pytest.approx((3.0, 4.5))
    corner = np.zeros((GRID_SIZE, GRID_SIZE))
    corner[0, 0], corner[1, 1] = 3.0, 1.0
    assert peak_centroid(corner) == pytest.approx((0.25, 0.25))
    assert peak_centroid(corner[::-1, ::-1]) == pytest.approx((GRID_SIZE - 1.25, GRID_SIZE - 1.25))
    # Between two cells, the pixel lies between their centres.
    np.testing.assert_allclose(cell_centre_pixel((3.0, 4.5), 128, 128),
                               (cell_centre_pixel((3, 4), 128, 128) + cell_centre_pixel((3, 5), 128, 128)) / 2)

def test_pixel_to_plane_inverts_projection(calibration):
    rng = np.random.default_rng(0)
    for _ in range(20):
        p_W = np.array([rng.uniform(0.1, 0.7), rng.uniform(-0.4, 0.4), 0.08])
        np.testing.assert_allclose(calibration.pixel_to_plane(calibration.world_to_pixel(p_W), 0.08), p_W, atol=1e-9)


def test_cells_cover_the_image_edges():
    assert cell_of_pixel([-0.5, -0.5], 128, 128) == (0, 0)
    assert cell_of_pixel([127.49, 127.49], 128, 128) == (7, 7)
    with pytest.raises(ValueError, match="outside"):
        cell_of_pixel([130.0, 10.0], 128, 128)


@pytest.mark.parametrize("name", AUGMENTATIONS)
def test_augmentations_are_deterministic_and_keep_dtype_and_shape(name):
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    frames[:, :, :16] = [120, 90, 60]  # a flat "table" for the background repaint
    first, again, other = augment(frames, name, 5), augment(frames, name, 5), augment(frames, name, 6)
    assert first.dtype == np.uint8 and first.shape == frames.shape
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, frames)
    assert not np.array_equal(first, other)


def test_test2_cycles_through_every_augmentation():
    assert {augmentation_of_test2_copy(i) for i in range(20)} == set(AUGMENTATIONS)
    with pytest.raises(ValueError, match="unknown augmentation"):
        augment(np.zeros((1, 4, 4, 3), np.uint8), "blur", 0)
