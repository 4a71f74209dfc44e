"""The robot stage, kept across scenes, draws the frames a render scene built for one scene
draws; the sampler's overlap test agrees with the numpy separating-axis test."""

import numpy as np
import pytest

from stack.benchmark.demo_dataset import cameras, scene_for, split_spec, task_appearance
from stack.benchmark.demos import build_render_scene, robot_stage
from stack.sim.scenario import polygons_overlap, rectangle_corners


@pytest.mark.parametrize("track", ["paper", "conjunction"])
def test_robot_stage_frames_equal_a_fresh_render_scene(track):
    robot_camera, human_camera = cameras(64, track)
    train = split_spec(track, "train")
    for k in range(3):
        scenario = scene_for(train, 20_000 + k, task_appearance(train, 0, k), robot_camera, human_camera)
        fresh = build_render_scene(scenario, scenario.camera, with_robot=True)
        staged = robot_stage(scenario)
        np.testing.assert_array_equal(staged.render(), fresh.render())
        q = np.array([0.3, -1.6, 1.5, -1.4, -1.5708, 0.4])
        for scene in (fresh, staged):
            scene.plant.SetPositions(scene.plant_context, scene.models.ur5, q)
        np.testing.assert_array_equal(staged.render(), fresh.render())


def _numpy_overlap(a, b):
    for polygon in (a, b):
        for edge in np.roll(polygon, -1, axis=0) - polygon:
            axis = np.array([-edge[1], edge[0]])
            if (a @ axis).max() <= (b @ axis).min() or (b @ axis).max() <= (a @ axis).min():
                return False
    return True


def test_polygons_overlap_agrees_with_the_numpy_test():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a = rectangle_corners(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-np.pi, np.pi), *rng.uniform(0.02, 0.3, 2))
        b = rectangle_corners(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-np.pi, np.pi), *rng.uniform(0.02, 0.3, 2))
        assert polygons_overlap(a, b) == _numpy_overlap(a, b)
    square = rectangle_corners(0.0, 0.0, 0.0, 1.0, 1.0)
    assert not polygons_overlap(square, square + [1.0, 0.0])  # touching is apart
