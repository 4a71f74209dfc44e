"""Every registered method trains through the one MAML core, serves as a goal predictor, and
keeps its paper's defining parts (learned loss, bias transformation, hinge loss, ...)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learned.cli.meta_eval import main as eval_main
from learned.cli.meta_train import train_main
from learned.training.runs import load_run
from learned.predictors.registry import available_goal_predictors, make_goal_predictor
from learned.training.maml import InnerLoopConfig
from learned.methods.base import SupportLabels
from learned.methods.registry import build_model, method_names
from learned.training.train import PEAK_HEAD, meta_loss
from learned.data.task_data import random_meta_batch
from stack.cli.make_demos import main as make_demos

R = 32


def _batch(tasks=3, seed=0):
    return random_meta_batch(tasks, R, seed)


def _inner(method):
    return InnerLoopConfig(step_size=50.0 if method.startswith("mlma") else 0.005)


def test_the_papers_methods_and_baselines_are_registered():
    expected = {"mil", "daml", "daml-linear", "daml-dagger", "daml-star", "tar-mil", "mlma-daml", "mlma-daml-dagger",
                "mlma-daml++", "mlma-daml++c", "mlma-daml++-faithful", "tecnets", "contextual"}
    assert set(method_names()) == expected
    assert expected <= set(available_goal_predictors())


@pytest.mark.parametrize("method", method_names())
def test_meta_loss_is_finite_and_reaches_every_trained_parameter(method):
    torch.manual_seed(0)
    model = build_model(method, resolution=R, channels=8)
    loss = meta_loss(model, _batch(), _inner(method))
    loss.backward()
    assert torch.isfinite(loss)
    untouched = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    # A few parameters get no gradient by design: MLMA-DAML's FCL-free ++C has no FCL, and the
    # learned attention of the unused colour prior may be saturated; everything else must train.
    assert len(untouched) <= 2, untouched


def test_daml_meta_learns_its_adaptation_loss_only_through_the_second_order_term():
    def loss_gradient(first_order):
        torch.manual_seed(0)
        model = build_model("daml", resolution=R, channels=8)
        meta_loss(model, _batch(), InnerLoopConfig(step_size=0.005, first_order=first_order)).backward()
        return model.loss_keypoints.output.weight.grad

    second, first = loss_gradient(False), loss_gradient(True)
    assert second is not None and second.abs().sum() > 0
    assert first is None or first.abs().sum() == 0


def test_mil_clones_a_robot_demos_actions_and_refuses_a_human_video():
    model = build_model("mil", resolution=R, channels=8)
    batch = _batch()
    assert "bias_transformation" in model.adapted_parameter_names()
    assert not any(n.startswith("post_update_head") for n in model.adapted_parameter_names())
    no_actions = SupportLabels(torch.full((3,), float("nan")), torch.tensor(-1))
    with pytest.raises(ValueError, match="actions"):
        model.inner_loss(batch.support[0], no_actions)
    assert torch.isfinite(model.inner_loss(batch.support[0], batch.support_labels.task(0)))


def test_tar_mil_recognition_is_supervised_only_where_the_target_is_known():
    model = build_model("tar-mil", resolution=R, channels=8)
    demo = torch.rand(3, 3, R, R)
    assert model.support_loss(demo, SupportLabels(torch.zeros(3), torch.tensor(5))) > 0
    assert model.support_loss(demo, SupportLabels(torch.zeros(3), torch.tensor(-1))) == 0


def test_tecnets_hinge_loss_vanishes_when_same_task_embeddings_match():
    model = build_model("tecnets", resolution=R, channels=8)
    batch = _batch(4)
    assert model.batch_loss(batch.support, batch.query_demo) > 0
    # q_i = s_i and unit vectors: s_i . q_i = 1, others below 1 - margin unless two embeddings coincide.
    with torch.no_grad():
        embeddings = model.embed(batch.support)
        similarity = embeddings @ embeddings.T
    expected = torch.relu(model.config.margin - 1 + similarity)[~torch.eye(4, dtype=torch.bool)].mean()
    torch.testing.assert_close(model.batch_loss(batch.support, batch.support), expected * model.config.hinge_weight)


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory):
    out = tmp_path_factory.mktemp("methods") / "train.h5"
    assert make_demos(["--split", "train", "--tasks", "3", "--scenes-per-task", "2", "--resolution", str(R),
                       "--out", str(out), "--workers", "1"]) == 0
    return out


@pytest.mark.parametrize("method", ["daml", "mil", "tar-mil", "tecnets", "contextual", "mlma-daml"])
def test_each_method_trains_evaluates_and_predicts_from_its_checkpoint(method, tiny_split, tmp_path):
    out = tmp_path / method
    assert train_main(["--method", method, "--data", str(tiny_split), "--out", str(out), "--iterations", "2",
                       "--batch", "2", "--channels", "8", "--save-every", "2"]) == 0
    model, _, config = load_run(out)
    assert config["method"] == method and config["heads"] == list(model.output_heads)
    from learned.data.dataset import open_dataset
    from learned.training.evaluation import evaluate_offline

    domain = model.training_domain  # MIL adapts from robot demos' actions
    with open_dataset(tiny_split) as dataset:
        predictor = make_goal_predictor(method, checkpoint=out)
        results = evaluate_offline(predictor, dataset, domain=domain)
    assert len(results) == 6 and all(np.isfinite(r.error_m) for r in results)
    assert eval_main(["--checkpoint", str(out), "--data", str(tiny_split), "--domain", domain,
                      "--json", str(tmp_path / "e.json")]) == 0
    # A grid head is scored twice: C (Eq. 11) and PEAK_HEAD.
    scored = set(model.output_heads) | ({PEAK_HEAD} if "C" in model.output_heads else set())
    assert set(json.loads((tmp_path / "e.json").read_text())["summary"]) == scored


def test_method_options_that_do_not_apply_are_refused(tiny_split, tmp_path, capsys):
    assert train_main(["--method", "daml", "--n", "5", "--data", str(tiny_split), "--out", str(tmp_path / "x")]) == 2
    assert "--n applies to the MLMA methods" in capsys.readouterr().err


def _evaluated_checkpoint(evaluation: Path) -> Path:
    return Path(json.loads(evaluation.read_text())["settings"]["checkpoint"])


def _set_evaluated_checkpoint(evaluation: Path, checkpoint: Path) -> None:
    document = json.loads(evaluation.read_text())
    document["settings"]["checkpoint"] = str(checkpoint)
    evaluation.write_text(json.dumps(document))


@pytest.mark.slow
def test_table_runs_train_evaluate_and_gather_into_the_papers_tables(tiny_split, tmp_path, capsys):
    from learned.reporting.meta_tables import TABLE_BEGIN
    from learned.cli.meta_eval import main as meta_eval
    from learned.cli.table_runs import main as table_runs

    runs = tmp_path / "runs"
    argv = ["--runs", str(runs), "--train", str(tiny_split), "--val", str(tiny_split), "--test1", str(tiny_split),
            "--rows", "daml", "mlma-daml++_n3_d0.5", "--seeds", "0", "1", "--jobs", "2",
            "--config", "--iterations", "2", "--batch", "2", "--channels", "8", "--save-every", "1"]
    assert table_runs(argv) == 0
    assert json.loads((runs / "daml/seed1/eval_test1.json").read_text())["summary"].keys() == {"F"}
    # A run that has not finished (a config, no eval yet) is not listed among the seeds.
    (runs / "daml/seed2").mkdir()
    (runs / "daml/seed2/config.json").write_text((runs / "daml/seed1/config.json").read_text())
    results = tmp_path / "results.md"
    results.write_text("# Results\n\nkept text\n")
    assert meta_eval(["--table", str(runs), "--markdown", str(results), "--png", str(tmp_path / "t.png")]) == 0
    text = results.read_text()
    assert "kept text" in text and TABLE_BEGIN in text and (tmp_path / "t.png").stat().st_size > 0
    assert "| mlma-daml++ | 3 | 0.5 | C |" in text and "(2 seeds)" in text
    assert text.index("| daml |") < text.index("| mlma-daml++ |")  # the table's row order, not the alphabet
    assert "`daml`: daml, seeds [0, 1]," in text
    assert " px, 8 channels, final weights" in text  # input size, width and the weights read: tables told apart
    # Rerunning skips finished runs and evaluations and rewrites the block in place.
    evaluation = runs / "daml/seed0/eval_test1.json"
    written = evaluation.stat().st_mtime_ns
    assert table_runs(argv) == 0
    assert evaluation.stat().st_mtime_ns == written
    assert meta_eval(["--table", str(runs), "--markdown", str(results), "--png", str(tmp_path / "t.png")]) == 0
    assert results.read_text().count(TABLE_BEGIN) == 1
    # The tables read each run's final weights, not RUN/best; an evaluation of another
    # checkpoint (an earlier table's RUN/best) is done again.
    assert _evaluated_checkpoint(evaluation) == runs / "daml/seed0"
    _set_evaluated_checkpoint(evaluation, runs / "daml/seed0/best")
    assert table_runs(argv) == 0
    assert _evaluated_checkpoint(evaluation) == runs / "daml/seed0"
    # A record copied back without its weights counts as done while its evaluations are
    # current; one that needs evaluating again is refused, clearly.
    (runs / "daml/seed1/model.safetensors").unlink()
    assert table_runs(argv) == 0
    stale = runs / "daml/seed1/eval_test1.json"
    _set_evaluated_checkpoint(stale, runs / "daml/seed1/best")
    capsys.readouterr()
    assert table_runs(argv) == 1
    assert "holds no model.safetensors to evaluate" in capsys.readouterr().err


def test_table_runs_log_starts_each_command_on_its_own_line(tmp_path):
    from learned.training.table_runs import run_logged

    log = tmp_path / "seed0.log"
    log.write_text("mlma-daml:  55%|#####     | 555/1000\r")  # a run killed mid progress bar
    assert run_logged([[sys.executable, "-c", "pass"]], log) == 0
    assert log.read_bytes().split(b"\n")[-2].startswith(b"$ ")  # not joined to the bar by its "\r"
