"""The demo-free floors: constant, bin centroid, random cell."""

from __future__ import annotations

import numpy as np
import pytest

from learned.predictors.interface import PrivilegedGoalQuery
from learned.predictors.registry import make_goal_predictor
from perception.camera_model import look_at


def _query(bins=((0.4, -0.2, 0.08), (0.5, 0.2, 0.08), (0.3, 0.0, 0.08))) -> GoalQuery:
    K = np.array([[60.0, 0, 31.5], [0, 60.0, 31.5], [0, 0, 1]])
    X_WC = look_at(np.array([-0.1, 0.0, 0.9]), np.array([0.4, 0.0, 0.0]))
    return PrivilegedGoalQuery(rgb=np.zeros((64, 64, 3), np.uint8), depth=np.zeros((64, 64), np.float32), K=K,
                     X_WC=np.asarray(X_WC), privileged_target_W=np.array(bins[0]),
                     privileged_bin_centres_W=np.array(bins))


def test_constant_returns_one_point_for_every_query():
    constant = make_goal_predictor("constant", position=(0.42, 0.0, 0.08))
    first = constant.predict(_query()).position_W
    other = constant.predict(_query(((0.2, 0.3, 0.08),))).position_W
    np.testing.assert_array_equal(first, other)
    np.testing.assert_allclose(first, (0.42, 0.0, 0.08))


def test_constant_refuses_to_guess_its_position():
    with pytest.raises(ValueError, match="exactly one of"):
        make_goal_predictor("constant")
    with pytest.raises(ValueError, match="3 finite numbers"):
        make_goal_predictor("constant", position=(0.4, 0.0))


def test_constant_from_a_split_is_its_mean_target(test1_file):
    from learned.data.dataset import open_dataset

    with open_dataset(test1_file) as dataset:
        mean = np.mean([dataset.episode(i)["target_centre_W"] for i in range(len(dataset))], axis=0)
    np.testing.assert_allclose(make_goal_predictor("constant", data=test1_file).predict(_query()).position_W, mean)


def test_bin_centroid_is_the_mean_of_the_bin_centres():
    prediction = make_goal_predictor("bin-centroid").predict(_query())
    np.testing.assert_allclose(prediction.position_W, (0.4, 0.0, 0.08))


def test_random_cell_is_seeded_and_lies_on_the_bin_top_plane():
    a = [make_goal_predictor("random-cell", seed=3).predict(_query()) for _ in range(2)]
    assert np.allclose(a[0].position_W, a[1].position_W)
    draws = make_goal_predictor("random-cell", seed=3)
    points = np.array([draws.predict(_query()).position_W for _ in range(40)])
    np.testing.assert_allclose(points[:, 2], 0.08, atol=1e-9)
    assert len({tuple(np.round(p, 6)) for p in points}) > 10
    assert a[0].heatmap.shape == (8, 8) and a[0].heatmap.sum() == 1.0
