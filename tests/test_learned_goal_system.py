"""A trained model in the Drake diagram: pick-to-bin runs an episode with it, the shipped
checkpoint loads by default, and checkpoints of another method or input size are refused."""

import json

import numpy as np
import pytest

from learned.training.checkpoint import CheckpointError
from learned.cli.meta_train import train_main
from learned.predictors.interface import Demonstration, GoalQuery
from learned.predictors.registry import make_goal_predictor
from learned.predictors.meta_predictor import SHIPPED
from stack.cli.make_demos import main as make_demos
from stack.cli.pick_to_bin import main as pick_to_bin


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("goal_system")
    data = root / "train.h5"
    assert make_demos(["--split", "train", "--tasks", "2", "--scenes-per-task", "2", "--resolution", "32",
                       "--out", str(data), "--workers", "1"]) == 0
    run = root / "run"
    assert train_main(["--method", "mlma-daml++", "--data", str(data), "--out", str(run), "--iterations", "2",
                       "--batch", "2", "--channels", "8", "--save-every", "2"]) == 0
    return run


def test_pick_to_bin_runs_an_episode_with_a_trained_model_in_the_diagram(tiny_run, tmp_path, capsys):
    out = tmp_path / "episode.json"
    assert pick_to_bin(["--predictor", "mlma-daml++", "--checkpoint", str(tiny_run), "--episodes", "1",
                        "--seed", "3", "--no-meshcat", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    episode = payload["records"][0]
    assert payload["settings"]["head"] == "C" and payload["settings"]["demo_domain"] == "human"
    # The document names the weights it ran with (the run's manifest digest).
    assert payload["settings"]["weights_sha256"] == json.loads((tiny_run / "manifest.json").read_text())["files"]["model.safetensors"]
    # A tiny model's goal may miss, but it must have produced one and the episode an outcome.
    assert episode["goal_W"] is not None or episode["failure_reason"] is not None
    assert "episode 1/1 seed 3" in capsys.readouterr().out


@pytest.mark.parametrize("method", sorted(SHIPPED))
def test_the_shipped_checkpoint_loads_by_default_and_predicts_on_its_input_size(method):
    assert (SHIPPED[method] / "model.safetensors").is_file() and (SHIPPED[method] / "evaluation.json").is_file()
    predictor = make_goal_predictor(method)
    assert predictor.model.config.method == method
    size = predictor.resolution
    rng = np.random.default_rng(0)
    # MIL adapts by cloning a robot demo's actions; the others read a human video.
    domain = "robot" if predictor.model.needs_demo_actions else "human"
    demo = Demonstration(rng.integers(0, 255, (3, size, size, 3), dtype=np.uint8), domain,
                         place_W=np.array([0.4, 0.0, 0.14]) if domain == "robot" else None)
    K = np.array([[size, 0, size / 2], [0, size, size / 2], [0, 0, 1.0]])
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_WC[2, 3] = 1.2
    query = GoalQuery(rng.integers(0, 255, (size, size, 3), dtype=np.uint8), np.zeros((size, size), np.float32),
                      K, X_WC, demonstration=demo)
    prediction = predictor.predict(query)
    assert np.all(np.isfinite(prediction.position_W))
    if "C" in predictor.model.output_heads:
        assert prediction.head == "C" and prediction.heatmap.shape == (8, 8)
    else:
        assert prediction.head == "F" and prediction.heatmap is None
    small = GoalQuery(np.zeros((size // 2, size // 2, 3), np.uint8), np.zeros((size // 2, size // 2), np.float32),
                      K, X_WC, demonstration=demo)
    with pytest.raises(ValueError, match=f"must be {size} x {size}"):
        predictor.predict(small)


def test_a_checkpoint_of_another_method_is_refused(tiny_run):
    with pytest.raises(CheckpointError, match="not 'daml'"):
        make_goal_predictor("daml", checkpoint=tiny_run)
    with pytest.raises(ValueError, match="ships no checkpoint"):
        make_goal_predictor("daml-linear")


def test_a_stored_demo_sets_the_task_and_bad_specs_are_one_line(tiny_run, tmp_path, capsys):
    data = tiny_run.parent / "train.h5"
    out = tmp_path / "stored.json"
    assert pick_to_bin(["--predictor", "mlma-daml++", "--checkpoint", str(tiny_run), "--demo", f"{data}:1",
                        "--demo-domain", "robot", "--episodes", "1", "--seed", "4", "--no-meshcat", "--json", str(out)]) == 0
    settings = json.loads(out.read_text())["settings"]
    assert settings["demo_file"] == f"{data}:1" and settings["demo_domain"] == "robot"
    capsys.readouterr()
    assert pick_to_bin(["--predictor", "color-match", "--demo", f"{data}:99", "--no-meshcat"]) == 2
    assert "there is no index 99" in capsys.readouterr().err
    assert pick_to_bin(["--predictor", "color-match", "--demo", str(tmp_path / "none.h5:0"), "--no-meshcat"]) == 2
    assert "none.h5" in capsys.readouterr().err
