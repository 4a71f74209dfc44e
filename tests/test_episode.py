import json

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from learned.predictors.interface import GoalPrediction, GoalPredictor
from learned.predictors.registry import make_goal_predictor
from learned.reporting.intervals import wilson_interval
from stack.cli.pick_to_bin import main
from stack.sim.episode import run_episode
from stack.sim.meshcat_view import EXECUTED_PATH, GOAL_PATH, PERCEPTION_PATH, PLAN_PATH
from stack.sim.scenario import scenario_to_yaml_text
from stack.sim.success import judge_placement


class FixedGoal(GoalPredictor):
    name = "fixed"

    def __init__(self, goal):
        self.goal = goal

    def predict(self, query):
        return GoalPrediction(np.asarray(self.goal, dtype=float), head="fixed")


def test_full_seeded_episode_succeeds_with_the_oracle(scenario_seed0):
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    result = run_episode(scenario_seed0, make_goal_predictor("oracle"), meshcat)
    assert result.success, result.failure_reason
    assert result.simulated_time_s > 3.0 and result.planning_time_s > 0
    for segment in ("approach", "transfer", "retreat"):
        assert meshcat.HasPath(f"/drake/{PLAN_PATH}/{segment}")
    assert meshcat.HasPath(f"/drake/{GOAL_PATH}/predicted")
    assert meshcat.HasPath(f"/drake/{GOAL_PATH}/true_target")
    assert meshcat.HasPath(f"/drake/{EXECUTED_PATH}/grasp_centre")
    assert meshcat.HasPath(f"/drake/{PERCEPTION_PATH}/robot_camera")
    assert meshcat.HasPath(f"/drake/{PERCEPTION_PATH}/point_cloud") and meshcat.HasPath(f"/drake/{PERCEPTION_PATH}/grasp/finger0")
    assert result.state == "perceived" and result.object_position_error_cm < 0.5 and result.perception_time_s > 0
    html = meshcat.StaticHtml()
    assert "<html" in html.lower() and len(html) > 100_000  # the scene and its animation


def test_wrong_bin_is_not_a_success(scenario_seed0):
    other = (scenario_seed0.target_bin + 1) % len(scenario_seed0.bins)
    bin_spec = scenario_seed0.bins[other]
    result = run_episode(scenario_seed0, FixedGoal([bin_spec.x, bin_spec.y, bin_spec.height]))
    assert not result.success
    assert f"in bin {other}" in result.failure_reason


def test_unreachable_goal_fails_safely_without_simulating(scenario_seed0):
    result = run_episode(scenario_seed0, FixedGoal([0.85, 0.75, 0.08]))
    assert not result.success and result.failure_reason.startswith("unreachable")
    assert result.simulated_time_s == 0.0


@pytest.mark.parametrize("goal", [[np.nan, 0.0, 0.1], [3.0, 0.0, 0.1], [0.4, 0.1]])
def test_invalid_goal_is_rejected_before_planning(scenario_seed0, goal):
    result = run_episode(scenario_seed0, FixedGoal(goal))
    assert result.failure_reason.startswith("invalid_goal")
    assert result.planning_time_s == 0.0


def test_success_judge_uses_walls_and_rim(scenario_seed0):
    target = scenario_seed0.target
    inside = np.array([target.x, target.y, 0.03])
    assert judge_placement(scenario_seed0, inside, 0.0) == (True, None)
    assert not judge_placement(scenario_seed0, inside + [0, 0, 0.1], 0.0)[0]  # above the rim
    assert not judge_placement(scenario_seed0, inside, 0.5)[0]  # still falling
    assert not judge_placement(scenario_seed0, np.array([0.0, 0.7, 0.03]), 0.0)[0]


def test_cli_writes_json_and_a_summary(tmp_path, capsys):
    out = tmp_path / "run.json"
    html = tmp_path / "run.html"
    code = main(["--predictor", "oracle", "--episodes", "1", "--seed", "0", "--no-meshcat",
                 "--json", str(out), "--html", str(html)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "episode 1/1 seed 0: success" in printed and "1/1 succeeded" in printed
    payload = json.loads(out.read_text())
    assert payload["schema"] == "mlma-pick-to-bin/results" and payload["kind"] == "pick-to-bin"
    episode = payload["records"][0]
    for key in ("seed", "target_bin", "goal_W", "success", "failure_reason", "planning_time_s",
                "simulated_time_s", "wall_time_s", "state", "object_position_error_cm", "object_yaw_error_deg",
                "perception_time_s"):
        assert key in episode
    assert episode["state"] == "perceived" and payload["settings"]["state"] == "perceived"
    assert episode["object_position_error_cm"] < 0.5 and episode["object_yaw_error_deg"] < 3.0
    assert payload["metrics"]["median_perception_time_s"] > 0
    assert episode["success"] is True and payload["summary"]["overall"]["successes"] == 1
    assert html.read_text().lower().startswith("<!doctype html") or "<html" in html.read_text()[:500].lower()
    shown = tmp_path / "run_shown.png"
    assert shown.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert episode["files"] == {"html": str(html), "shown_frames": str(shown)}
    assert f"recording: {html}" in printed and f"what the robot was shown: {shown}" in printed
    assert payload["command"].startswith("pick-to-bin --predictor oracle") and payload["settings"]["appearances"] == "held-out"

    from stack.cli.closed_loop_table import main as closed_loop_table
    from stack.reporting.closed_loop_table import BEGIN

    results = tmp_path / "results.md"
    assert closed_loop_table([str(out), "--markdown", str(results), "--png", str(tmp_path / "c.png")]) == 0
    text = results.read_text()
    assert BEGIN in text and "| oracle | - | - | - | 1/1 (100%" in text and payload["command"] in text


def test_cli_errors_are_one_clear_line(tmp_path, capsys):
    assert main(["--predictor", "no-such", "--no-meshcat"]) == 2
    error = capsys.readouterr().err
    assert "unknown goal predictor 'no-such'" in error and "oracle" in error and "random" in error
    broken = tmp_path / "broken.yaml"
    broken.write_text("bins: [{x: oops}]\n")
    assert main(["--predictor", "oracle", "--scenario", str(broken), "--no-meshcat"]) == 2
    error = capsys.readouterr().err
    assert "bins[0].x" in error and "Traceback" not in error
    assert main(["--predictor", "oracle", "--scenario", str(tmp_path / "missing.yaml"), "--no-meshcat"]) == 2


def test_cli_runs_a_scenario_file(tmp_path, scenario_seed0, capsys):
    path = tmp_path / "scene.yaml"
    path.write_text(scenario_to_yaml_text(scenario_seed0))
    assert main(["--scenario", str(path), "--predictor", "random", "--no-meshcat"]) == 0
    assert "episode 1/1 seed 0" in capsys.readouterr().out


def test_wilson_interval_brackets_the_rate():
    low, high = wilson_interval(49, 50)
    assert low < 0.98 < high and high <= 1.0
    assert wilson_interval(0, 10)[0] == 0.0


@pytest.mark.parametrize("domain", ["human", "robot"])
def test_demonstrations_are_rendered_from_another_scene_of_the_task(scenario_seed0, domain):
    from stack.benchmark.demo_source import demonstration_for, task_of

    demo = demonstration_for(scenario_seed0, domain, noise="gaussian_noise" if domain == "human" else None)
    assert demo.frames.shape == (3, 128, 128, 3) and demo.domain == domain
    assert task_of(scenario_seed0).shape == scenario_seed0.target.shape
    with pytest.raises(ValueError, match="demo domain"):
        demonstration_for(scenario_seed0, "alien")


def test_color_match_closes_the_loop_from_a_human_demo(capsys):
    assert main(["--predictor", "color-match", "--episodes", "1", "--seed", "0", "--no-meshcat"]) == 0
    assert "episode 1/1 seed 0" in capsys.readouterr().out


def test_a_predictor_that_needs_a_demo_is_refused_without_one(scenario_seed0):
    with pytest.raises(ValueError, match="needs a demonstration"):
        run_episode(scenario_seed0, make_goal_predictor("color-match"))


def test_goal_port_carries_what_the_predictor_returned(scenario_seed0):
    from stack.sim.station import build_station, set_initial_state

    goal = np.array([0.41, -0.12, 0.08])
    station = build_station(scenario_seed0, predictor=FixedGoal(goal))
    context = station.diagram.CreateDefaultContext()
    set_initial_state(station, context, scenario_seed0)
    system_context = station.goal_system.GetMyContextFromRoot(context)
    np.testing.assert_allclose(station.goal_system.GetOutputPort("goal_position").Eval(system_context), goal)
    np.testing.assert_allclose(station.goal_system.GetOutputPort("goal_pose").Eval(system_context).translation(), goal)
    assert station.goal_system.GetOutputPort("goal_head").Eval(system_context) == "fixed"
    assert np.all(station.goal_system.GetOutputPort("goal_heatmap").Eval(system_context) == 0)
    oracle = build_station(scenario_seed0, predictor=make_goal_predictor("oracle"))
    oracle_context = oracle.diagram.CreateDefaultContext()
    target = scenario_seed0.target
    np.testing.assert_allclose(
        oracle.goal_system.GetOutputPort("goal_position").Eval(oracle.goal_system.GetMyContextFromRoot(oracle_context)),
        [target.x, target.y, target.height],
    )


def test_cli_plots_joint_trajectories_with_limits(tmp_path):
    plot = tmp_path / "joints.png"
    assert main(["--predictor", "oracle", "--episodes", "1", "--seed", "1", "--no-meshcat", "--plot", str(plot)]) == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 20_000
