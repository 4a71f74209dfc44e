import dataclasses
import sys
import types

import numpy as np
import pytest

from learned.predictors.interface import GoalPrediction, GoalPredictor, GoalQuery, PrivilegedGoalQuery
from learned.predictors.registry import available_goal_predictors, make_goal_predictor


def _query(**kwargs):
    return PrivilegedGoalQuery(
        rgb=np.zeros((8, 8, 3), np.uint8), depth=np.zeros((8, 8), np.float32), K=np.eye(3),
        X_WC=np.eye(4), **kwargs,
    )


def test_registry_lists_the_first_entries():
    assert {"oracle", "oracle-cell", "random", "hue-histogram"} <= set(available_goal_predictors())


def test_an_option_a_predictor_does_not_take_is_one_clear_error():
    with pytest.raises(ValueError, match="'oracle' takes no option head"):
        make_goal_predictor("oracle", head="C-peak")
    with pytest.raises(ValueError, match="its options: .*head"):
        make_goal_predictor("hue-histogram", checkpoint="runs/x")


def test_oracle_returns_the_privileged_target():
    prediction = make_goal_predictor("oracle").predict(_query(privileged_target_W=np.array([0.5, 0.1, 0.08])))
    np.testing.assert_allclose(prediction.position_W, [0.5, 0.1, 0.08])
    with pytest.raises(ValueError, match="privileged"):
        make_goal_predictor("oracle").predict(_query())


def test_oracle_cell_gives_the_centre_of_the_targets_grid_cell():
    # A 64 px camera 1 m above the table, looking down: a cell is 8 px, 0.115 m at the bin tops.
    K = np.array([[64.0, 0.0, 32.0], [0.0, 64.0, 32.0], [0.0, 0.0, 1.0]])
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_WC[:3, 3] = [0.5, 0.0, 1.0]
    query = PrivilegedGoalQuery(np.zeros((64, 64, 3), np.uint8), np.zeros((64, 64), np.float32), K, X_WC,
                                privileged_target_W=np.array([0.52, 0.03, 0.08]))
    position = make_goal_predictor("oracle-cell").predict(query).position_W
    # The target projects into cell (3, 4), right of and above the image centre. That cell's
    # centre pixel is 3.5 px right and 4.5 px above the principal point (pixel centres at integers).
    np.testing.assert_allclose(position, [0.5 + 0.92 * 3.5 / 64, 0.92 * 4.5 / 64, 0.08], atol=1e-9)


def test_random_picks_every_bin_at_about_chance():
    bins = np.array([[0.4, -0.2, 0.08], [0.5, 0.0, 0.08], [0.4, 0.2, 0.08]])
    predictor = make_goal_predictor("random", seed=1)
    picks = [tuple(predictor.predict(_query(privileged_bin_centres_W=bins)).position_W) for _ in range(300)]
    counts = [picks.count(tuple(b)) for b in bins]
    assert sum(counts) == 300 and min(counts) > 70


def test_outside_predictor_plugs_in_as_module_and_class():
    module = types.ModuleType("my_lab_predictors")

    class Centre(GoalPredictor):
        def predict(self, query):
            return GoalPrediction(np.array([0.45, 0.0, 0.08]), head="centre")

    module.Centre = Centre
    sys.modules["my_lab_predictors"] = module
    predictor = make_goal_predictor("my_lab_predictors:Centre")
    assert predictor.predict(_query()).head == "centre"
    with pytest.raises(ValueError, match="cannot load"):
        make_goal_predictor("my_lab_predictors:Missing")
    # Anything else is refused before it is called (os.abort would end the process).
    with pytest.raises(ValueError, match="not a GoalPredictor subclass"):
        make_goal_predictor("os:abort")
    with pytest.raises(ValueError, match="abstract"):
        make_goal_predictor("learned.predictors.interface:GoalPredictor")


def test_a_predictor_added_at_run_time_is_listed_and_built():
    from learned.predictors import registry

    class Fixed(GoalPredictor):
        def predict(self, query):
            return GoalPrediction(np.array([0.4, 0.1, 0.08]), head="fixed")

    registry.register_goal_predictor("fixed-for-test", Fixed)
    try:
        assert "fixed-for-test" in registry.available_goal_predictors()
        assert make_goal_predictor("fixed-for-test").predict(_query()).head == "fixed"
        with pytest.raises(ValueError, match="already registered"):
            registry.register_goal_predictor("oracle", Fixed)
    finally:
        registry._ADDED.pop("fixed-for-test")


def test_query_shapes_are_checked():
    with pytest.raises(ValueError, match="rgb"):
        GoalQuery(rgb=np.zeros((8, 8), np.uint8), depth=np.zeros((8, 8)), K=np.eye(3), X_WC=np.eye(4))


def test_a_predictor_without_the_declaration_cannot_read_the_true_target(scenario_seed0):
    """The station passes scene truth only to a predictor declaring needs_privileged_scene."""
    from learned.predictors.interface import make_goal_query
    from stack.sim.station import build_station, set_initial_state

    seen = {}

    class Curious(GoalPredictor):
        def predict(self, query):
            seen["type"] = type(query)
            seen["fields"] = {f.name for f in dataclasses.fields(query)}
            return GoalPrediction(np.array([0.45, 0.0, 0.08]), head="curious")

    class Declared(Curious):
        needs_privileged_scene = True

    for predictor, privileged in ((Curious(), False), (Declared(), True)):
        station = build_station(scenario_seed0, predictor=predictor)
        context = station.diagram.CreateDefaultContext()
        set_initial_state(station, context, scenario_seed0)
        station.goal_system.GetOutputPort("goal_position").Eval(station.goal_system.GetMyContextFromRoot(context))
        assert ("privileged_target_W" in seen["fields"]) == privileged
        assert (seen["type"] is PrivilegedGoalQuery) == privileged
    plain = make_goal_query(Curious(), {"privileged_target_W": np.zeros(3)}, rgb=np.zeros((8, 8, 3), np.uint8),
                            depth=np.zeros((8, 8), np.float32), K=np.eye(3), X_WC=np.eye(4))
    assert not hasattr(plain, "privileged_target_W")
    with pytest.raises(ValueError, match="privileged"):
        make_goal_predictor("oracle").predict(plain)
    for name in ("oracle", "oracle-cell", "random", "bin-centroid"):
        assert make_goal_predictor(name).needs_privileged_scene
    for name in ("color-match", "hue-histogram", "random-cell"):
        assert not make_goal_predictor(name).needs_privileged_scene
