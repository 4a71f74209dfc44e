"""The tuning sweep (`tune`): the shipped grid gives every method the same budget, a bad grid
is refused before anything trains, and a tiny sweep trains, scores, records, chooses and reports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from learned.cli.tune import DEFAULT_GRID, main as tune
from learned.reporting.tuning import MARKERS, choose, default_cell
from learned.training.runs import run_lock
from learned.training.tuning import load_grid
from perception.errors import UserError


def test_the_shipped_grid_gives_every_method_the_same_budget_around_its_factorial_cell():
    grid = load_grid(DEFAULT_GRID)
    cells = grid.cells()
    methods = [g.method for g in grid.methods]
    assert set(methods) >= {"daml", "tar-mil", "mil", "mlma-daml", "mlma-daml++", "mlma-daml++-faithful", "tecnets",
                            "contextual"}
    for method_grid in grid.methods:
        mine = [c for c in cells if c.grid is method_grid]
        assert len(mine) == 4 * 2  # 4 values of its adaptation scale x 2 outer learning rates
        value, outer = default_cell(method_grid.method, method_grid.axis)
        assert any(c.value == value and c.outer_lr == outer for c in mine), method_grid.method
    assert {g.method for g in grid.methods if g.robot_demos} == {"mil"}


def _grid(tmp_path: Path, methods: str, train: str = "channels: 8") -> Path:
    (tmp_path / "train.yaml").write_text(f"model:\n  {train}\ntrain:\n  batch: 2\n  save_every: 1\n"
                                         "  validation_pairs: 4\n")
    path = tmp_path / "grid.yaml"
    path.write_text(f"train_config: train.yaml\niterations: 2\nseed: 0\nouter_lr: [1.0e-3]\nmethods:\n{methods}")
    return path


@pytest.mark.parametrize("methods, message", [
    ("  dmal:\n    axis: inner_lr\n    values: [0.1]\n", "methods.dmal: unknown method"),
    ("  daml:\n    axis: margin\n    values: [0.1]\n", "axis 'margin' is neither inner_lr nor a field of daml"),
    ("  daml:\n    axis: inner_lr\n    values: []\n", "methods.daml.values: expected a non-empty list"),
    ("  daml:\n    options: [fcl_temperature=10]\n    axis: inner_lr\n    values: [0.1]\n", "fcl_temperature"),
    ("  daml:\n    options: [head=Q]\n    axis: inner_lr\n    values: [0.1]\n", "cell daml/step0.1_lr0.001"),
    # contextual has no hinge loss: a margin axis would train the same net at every value
    ("  contextual:\n    axis: margin\n    values: [0.3]\n", "margin is a TecNets option"),
])
def test_a_bad_grid_is_refused_in_one_line_before_anything_trains(tmp_path, capsys, methods, message):
    grid = _grid(tmp_path, methods)
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace("[", r"\[")):
        load_grid(grid)
    assert tune(["--grid", str(grid), "--runs", str(tmp_path / "runs"), "--train", str(grid), "--val", str(grid)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("tune: error:") and error.count("\n") == 1
    assert not (tmp_path / "runs").exists()


def test_a_method_on_robot_demos_needs_its_split(tmp_path, capsys, tiny_train):
    grid = _grid(tmp_path, "  mil:\n    options: [head=CL]\n    axis: inner_lr\n    values: [0.005]\n"
                           "    robot_demos: true\n")
    assert tune(["--grid", str(grid), "--runs", str(tmp_path / "runs"), "--train", str(tiny_train),
                 "--val", str(tiny_train)]) == 2
    assert "--val-robot" in capsys.readouterr().err


def test_a_tiny_sweep_trains_scores_records_chooses_and_reports(tmp_path, capsys, tiny_train):
    grid = _grid(tmp_path, "  daml:\n    options: [head=CL]\n    axis: inner_lr\n    values: [0.005, 0.05]\n")
    runs, record = tmp_path / "runs", tmp_path / "tuning.jsonl"
    argv = ["--grid", str(grid), "--runs", str(runs), "--train", str(tiny_train), "--val", str(tiny_train),
            "--jobs", "2", "--record", str(record)]
    assert tune(argv) == 0
    records = [json.loads(line) for line in record.read_text().splitlines()]
    assert sorted(r["tuning"]["value"] for r in records) == [0.005, 0.05]
    assert all(r["iterations"] == 2 and r["head"] == "CL" and len(r["own"]) == len(r["swapped"]) > 0 for r in records)
    assert all(r["curve"] and r["curve"][-1][0] == 2 for r in records)  # its validation curve, to the last step
    config = json.loads((runs / "daml/step0.05_lr0.001/config.json").read_text())
    assert config["train"]["inner"]["step_size"] == 0.05 and config["model"]["channels"] == 8
    # A rerun skips the finished cells: nothing is trained or scored again.
    scored = (runs / "daml/step0.005_lr0.001/eval_own.json").stat().st_mtime_ns
    assert tune(argv) == 0
    assert (runs / "daml/step0.005_lr0.001/eval_own.json").stat().st_mtime_ns == scored
    # The report, from the record alone.
    page = tmp_path / "results.md"
    page.write_text("# Results\n\nkept\n")
    capsys.readouterr()
    assert tune(["--record", str(record), "--markdown", str(page), "--png", str(tmp_path / "t.png"), "--json"]) == 0
    choice = json.loads(capsys.readouterr().out)["daml"]
    assert choice["axis"] == "inner_lr" and choice["value"] in (0.005, 0.05) and choice["outer_lr"] == 1e-3
    assert choose(records)["daml"]["tuning"]["value"] == choice["value"]
    text = page.read_text()
    assert "kept" in text and MARKERS[0] in text and "| inner step | Adam 0.001 |" in text
    assert "*" in text.split("| 0.005 |")[1].split("\n")[0]  # the factorial's cell is marked
    assert (tmp_path / "t.png").stat().st_size > 0
    assert tune(["--grid", str(grid), "--runs", str(runs), "--list"]) == 0
    assert capsys.readouterr().out.count("  scored") == 2


def test_nothing_to_do_and_a_missing_record_are_user_errors(tmp_path, capsys):
    assert tune([]) == 2
    assert "nothing to do" in capsys.readouterr().err
    assert tune(["--record", str(tmp_path / "none.jsonl")]) == 2
    assert "no such record" in capsys.readouterr().err


def test_the_choice_is_the_best_own_score_among_cells_that_read_the_demo():
    def cell(value, own, swapped):
        return {"method": "m", "tuning": {"axis": "inner_lr", "value": value, "outer_lr": 1e-3},
                "own": "1" * own + "0" * (20 - own), "swapped": "1" * swapped + "0" * (20 - swapped)}

    memoriser, reader, better_reader = cell(1, 18, 17), cell(2, 10, 4), cell(3, 12, 8)
    assert choose([memoriser, reader])["m"] is reader  # 90% own but the same with another demo
    assert choose([memoriser, reader, better_reader])["m"] is better_reader  # both read it: the better own score
    assert choose([memoriser, cell(4, 6, 4)])["m"]["tuning"]["value"] == 4  # none reads it: the largest gap


def test_duplicate_cells_are_refused_and_an_integer_axis_stays_an_integer(tmp_path):
    grid = _grid(tmp_path, "  daml:\n    axis: inner_lr\n    values: [0.1, 0.1]\n")
    with pytest.raises(UserError, match="lists a value twice"):
        load_grid(grid)
    grid = _grid(tmp_path, "  daml:\n    axis: fc_hidden\n    values: [50, 100]\n")
    cells = load_grid(grid).cells()
    assert [c.value for c in cells] == [50, 100] and cells[0].name == "fc_hidden50_lr0.001"


def test_a_run_of_an_edited_grid_an_interrupted_cell_and_a_foreign_record(tmp_path, capsys, tiny_train):
    grid = _grid(tmp_path, "  daml:\n    options: [head=CL]\n    axis: inner_lr\n    values: [0.005]\n")
    runs = tmp_path / "runs"
    argv = ["--grid", str(grid), "--runs", str(runs), "--train", str(tiny_train), "--val", str(tiny_train)]
    # A cell stopped before its first checkpoint (a directory without config.json) starts again.
    (runs / "daml/step0.005_lr0.001/tensorboard").mkdir(parents=True)
    assert tune(argv) == 0
    assert (runs / "daml/step0.005_lr0.001/eval_swapped.json").is_file()
    assert not (runs / "daml/step0.005_lr0.001/.lock").read_text()  # released: no pid left behind
    # A finished cell another process is scoring (its lock held) is left to that process.
    cell_dir = runs / "daml/step0.005_lr0.001"
    (cell_dir / "eval_own.json").unlink()
    capsys.readouterr()
    with run_lock(cell_dir, doing="scored"):
        assert tune(argv) == 1
    assert "skipped" in capsys.readouterr().out and not (cell_dir / "eval_own.json").exists()
    assert tune(argv) == 0 and (cell_dir / "eval_own.json").is_file()
    # The grid edited afterwards: its old run is not taken for the new cell.
    grid.write_text(grid.read_text().replace("iterations: 2", "iterations: 3"))
    capsys.readouterr()
    assert tune(argv) == 2
    err = capsys.readouterr().err
    assert "train.iterations = 2 where the grid gives 3" in err and err.count("\n") == 1
    # A record of another kind is neither read as nor merged into a tuning record.
    foreign = tmp_path / "factorial.jsonl"
    foreign.write_text('{"label": "x", "seed": 0, "method": "daml"}\n')
    assert tune(["--record", str(foreign)]) == 2
    assert "not a tuning record" in capsys.readouterr().err
    assert tune(["--grid", str(grid), "--runs", str(runs)]) == 2
    assert "nothing to do with --runs" in capsys.readouterr().err
