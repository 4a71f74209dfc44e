"""The layers Meshcat shows beyond the scene, through Meshcat's API (tests/test_browser_view.py
opens a recording in a browser)."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from learned.predictors.interface import Demonstration
from stack.cli.pick_to_bin import main as pick_to_bin
from stack.reporting.shown_frames import save_shown_frames, shown_frames_path
from stack.sim.camera import camera_calibration
from stack.sim.meshcat_shapes import tube_mesh
from stack.sim.meshcat_view import (
    HEATMAP_HEIGHT,
    HEATMAP_MAX_CELLS,
    HEATMAP_PATH,
    LAYERS,
    bin_rim_outline,
    cell_corners_W,
    draw_heatmap,
    heatmap_cells,
    set_layer_visible,
)


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat(MeshcatParams(host="localhost"))


def test_only_the_meaningful_cells_are_coloured():
    heatmap = np.full((8, 8), 0.2 / 61)
    heatmap[2, 5], heatmap[2, 6], heatmap[3, 5] = 0.6, 0.15, 0.05
    cells = heatmap_cells(heatmap)
    assert [(r, c) for r, c, _ in cells] == [(2, 5), (2, 6), (3, 5)]
    assert cells[0][2] == 1.0 and cells[1][2] == pytest.approx(0.25)
    flat = np.full((8, 8), 1 / 64)
    assert len(heatmap_cells(flat)) == 1  # a flat heatmap: its first peak cell only
    assert len(heatmap_cells(np.random.default_rng(0).random((8, 8)))) <= HEATMAP_MAX_CELLS
    assert heatmap_cells(np.zeros((8, 8))) == []


def test_heatmap_draws_its_cells_the_peak_outline_and_the_grid(meshcat, scenario_seed0):
    heatmap = np.zeros((8, 8))
    heatmap[2, 5], heatmap[2, 6] = 0.9, 0.1
    meshcat.Delete()
    draw_heatmap(meshcat, heatmap, camera_calibration(scenario_seed0.camera))
    for path in ("grid", "cells/r2c5", "cells/r2c6", "peak_cell/edge_0"):
        assert meshcat.HasPath(f"/drake/{HEATMAP_PATH}/{path}"), path
    assert not meshcat.HasPath(f"/drake/{HEATMAP_PATH}/cells/r0c0")


def test_cells_lie_just_above_the_rims_where_the_camera_sees_them(scenario_seed0):
    calibration = camera_calibration(scenario_seed0.camera)
    corners = cell_corners_W(2, 5, 8, calibration, HEATMAP_HEIGHT)
    assert corners.shape == (4, 3) and np.allclose(corners[:, 2], HEATMAP_HEIGHT)
    centre_uv = calibration.world_to_pixel(corners.mean(axis=0))
    size = calibration.width / 8
    assert 5 * size < centre_uv[0] + 0.5 < 6 * size and 2 * size < centre_uv[1] + 0.5 < 3 * size


def test_every_layer_can_be_switched(meshcat):
    for layer in LAYERS:
        set_layer_visible(meshcat, layer, False)
        set_layer_visible(meshcat, layer, True)
    with pytest.raises(ValueError, match="unknown layer"):
        set_layer_visible(meshcat, "nope", False)


def test_rim_outline_follows_the_bin(scenario_seed0):
    for spec in scenario_seed0.bins:
        rim = bin_rim_outline(spec)
        assert np.allclose(rim[:, 2], spec.height)
        assert np.allclose(rim[:, :2].mean(axis=0), [spec.x, spec.y], atol=1e-9)
        extent = np.linalg.norm(rim[:, :2] - [spec.x, spec.y], axis=1).max()
        assert extent == pytest.approx(np.hypot(spec.length, spec.width) / 2 if spec.shape != "round" else spec.length / 2)


def test_tube_has_rings_around_the_path():
    points = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.2, 0.1, 0]])
    vertices, faces = tube_mesh(points, 0.01, sides=6)
    assert vertices.shape == (3, 18) and faces.shape == (3, 24)  # the repeated point dropped
    distances = np.linalg.norm(vertices[:, :6].T - points[0], axis=1)
    assert np.allclose(distances, 0.01)
    with pytest.raises(ValueError, match="two distinct points"):
        tube_mesh(np.zeros((3, 3)), 0.01)


def test_shown_frames_strip(tmp_path):
    rng = np.random.default_rng(0)
    demo = Demonstration(rng.integers(0, 255, (3, 32, 32, 3), dtype=np.uint8), "human")
    query = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
    heatmap = np.zeros((8, 8))
    heatmap[3, 4] = 1.0
    path = tmp_path / "strip.png"
    save_shown_frames(path, query, demo, heatmap, np.array([17.0, 13.0]), np.array([18.0, 14.0]), "seed 0")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert shown_frames_path(tmp_path / "run.html") == tmp_path / "run_shown.png"


def test_hide_layer_needs_meshcat(capsys):
    assert pick_to_bin(["--predictor", "oracle", "--no-meshcat", "--hide-layer", "heatmap"]) == 2
    assert "--hide-layer needs Meshcat" in capsys.readouterr().err
