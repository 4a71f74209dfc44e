"""factorial-table: a scored run becomes one compact record (per-pair outcomes kept), and the
table and learning curves are regenerated from the record alone."""

import json
from pathlib import Path

import pytest

from learned.cli.factorial_table import main as factorial_main
from learned.cli.meta_eval import main as eval_main
from learned.cli.meta_train import train_main
from learned.reporting.factorial import mcnemar_exact, read_records
from stack.cli.make_demos import main as make_demos

ROOT = Path(__file__).resolve().parents[1]


def test_mcnemar_exact_counts_discordant_pairs_and_is_two_sided():
    assert mcnemar_exact("1100", "1100") == (0, 0, 1.0)
    only_a, only_b, p = mcnemar_exact("1" * 10 + "0" * 10, "0" * 20)
    assert (only_a, only_b) == (10, 0) and p == pytest.approx(2 / 2**10)
    assert mcnemar_exact("10", "01")[2] == 1.0
    with pytest.raises(ValueError):
        mcnemar_exact("1", "10")


def test_a_scored_run_becomes_a_record_and_a_table(tmp_path, capsys):
    data = tmp_path / "train.h5"
    assert make_demos(["--split", "train", "--tasks", "3", "--scenes-per-task", "2", "--resolution", "32",
                       "--out", str(data), "--workers", "1"]) == 0
    run = tmp_path / "daml_cl"
    assert train_main(["--method", "daml", "--data", str(data), "--val", str(data), "--out", str(run),
                       "--iterations", "2", "--batch", "2", "--channels", "8", "--save-every", "1",
                       "--model-option", "head=CL", "--model-option", "hue_bins=4"]) == 0
    curve = [json.loads(line) for line in (run / "validation.jsonl").read_text().splitlines()]
    assert [c["step"] for c in curve] == [1, 2]
    assert eval_main(["--checkpoint", str(run), "--data", str(data), "--json", str(run / "eval_own.json")]) == 0
    assert factorial_main(["--run", str(run), "--record", str(tmp_path / "r.jsonl")]) == 2
    assert "eval_swapped.json is missing" in capsys.readouterr().err
    assert eval_main(["--checkpoint", str(run), "--data", str(data), "--swap-demos",
                      "--json", str(run / "eval_swapped.json")]) == 0
    record = tmp_path / "r.jsonl"
    assert factorial_main(["--run", str(run), "--record", str(record), "--diagnose", str(data), "--diagnose-pairs", "4"]) == 0
    (row,) = read_records(record)
    assert row["method"] == "daml" and row["head"] == "CL" and row["hue_bins"] == 4 and row["main_head"] == "C"
    assert len(row["own"]) == len(row["swapped"]) == 6 and set(row["own"]) <= {"0", "1"}
    assert [step for step, _ in row["curve"]] == [1, 2]
    assert row["diagnostics"]["head"] == "C" and 0 <= row["diagnostics"]["same_cell_when_swapped"] <= 1
    # An eval-offline document of the final split joins the record only if it scored the final
    # scores' pairs, with the run's own demos.
    from stack.cli.eval_offline import main as offline_main

    for name in ("own", "swapped"):
        (run / f"test1_{name}.json").write_text((run / f"eval_{name}.json").read_text())
    assert offline_main(["--predictor", "daml", "--checkpoint", str(run), "--data", str(data),
                         "--json", str(run / "test1_offline.json")]) == 0
    offline = json.loads((run / "test1_offline.json").read_text())
    (run / "test1_offline.json").write_text(json.dumps({**offline, "settings": {**offline["settings"], "swap_demos": True}}))
    capsys.readouterr()
    assert factorial_main(["--run", str(run), "--record", str(tmp_path / "other.jsonl")]) == 2
    assert "not the final scoring's eval-offline run: swapped demos" in capsys.readouterr().err
    (run / "test1_offline.json").write_text(json.dumps(offline))
    assert factorial_main(["--run", str(run), "--record", str(record), "--diagnose", str(data), "--diagnose-pairs", "4"]) == 0
    (row,) = read_records(record)
    assert row["final"]["own"] == row["own"] and "attributes" not in row["final"]  # a paper-track split has none
    page = tmp_path / "page.md"
    page.write_text("# Results\n")
    capsys.readouterr()
    assert factorial_main(["--record", str(record), "--table", "--markdown", str(page),
                           "--png", str(tmp_path / "curves.png")]) == 0
    printed = capsys.readouterr().out
    assert "| daml_cl | CL | RGB + hue | none |" in printed
    assert "factorial table: begin" in page.read_text() and (tmp_path / "curves.png").stat().st_size > 0


def test_rows_are_tested_against_the_best_floors_on_the_same_pairs():
    from learned.reporting.factorial import factorial_markdown

    row = {"label": "r", "method": "daml", "head": "CL", "hue_bins": 0, "designed": [], "inner_step": 0.005,
           "iterations": 2, "seed": 0, "data": "v.h5", "own": "1111100000", "swapped": "1000000000"}
    floors = [{"predictor": "random", "data": "v.h5", "own": [2, 10], "swapped": [2, 10],
               "own_bits": "1100000000", "swapped_bits": "1100000000"},
              {"predictor": "hue-histogram", "data": "v.h5", "own": [5, 10], "swapped": [1, 10],
               "own_bits": "0000011111", "swapped_bits": "1000000000"}]
    table = factorial_markdown([row], floors)
    assert "vs random (20.0%)" in table and "vs hue-histogram (50.0%)" in table
    assert "| r seed 0 | 3 / 0, p = 0.25 | 5 / 5, p = 1 |" in table


def test_the_final_table_counts_the_seeds_that_read_the_demo():
    from learned.reporting.factorial import final_markdown

    def seed(number, own, swapped):
        return {"label": f"cell_s{number}", "method": "tar-mil", "head": "CL", "hue_bins": 0, "switches": [],
                "inner_step": 0.005, "iterations": 1500, "seed": number, "data": "v.h5", "own": "1", "swapped": "0",
                "final": {"data": "t.h5", "split": "test1", "own": own, "swapped": swapped}}

    floors = [{"predictor": "random", "data": "t.h5", "own": [2, 10], "swapped": [2, 10], "own_bits": "1100000000"},
              {"predictor": "hue-histogram", "data": "t.h5", "own": [9, 10], "swapped": [1, 10]},
              {"predictor": "constant", "data": "other.h5", "own": [9, 10], "swapped": [9, 10]}]
    table = final_markdown([seed(0, "1111100000", "1000000000"), seed(1, "1110000000", "1100000000"),
                            seed(2, "1111000000", "0000000000")], floors)
    # seed 0: 50 vs floor 20 and gap 40; seed 1: 30 (10 over the floor); seed 2: 40 vs 20, gap 40.
    assert "| tar-mil, CL, RGB, step 0.005, 1500 iterations | test1 (10 pairs) | 0 (cell_s0) | 50.0 [24-76] | 10.0 | +40.0 | random 20.0 | 3 / 0, p = 0.25 | yes |" in table
    assert "| 1 (cell_s1) | 30.0" in table and table.count("| no |") == 1
    assert "- tar-mil, CL, RGB, step 0.005, 1500 iterations: 2 of 3 seeds read the demo." in table
    # The same cell scored on a second test split counts its seeds there apart.
    robot = {**seed(3, "1111100000", "0000000000"), "label": "cell_s3_robot"}
    robot["final"] = {**robot["final"], "data": "t3.h5", "split": "test3"}
    both = final_markdown([seed(0, "1111100000", "1000000000"), robot], floors)
    assert "- tar-mil, CL, RGB, step 0.005, 1500 iterations on test1: 1 of 1 seeds read the demo." in both
    assert "- tar-mil, CL, RGB, step 0.005, 1500 iterations on test3: 0 of 1 seeds read the demo." in both
    assert final_markdown([], floors) == "No run has a final score yet."


def test_a_run_at_another_outer_learning_rate_is_its_own_cell():
    from learned.reporting.factorial import cell_of, training_switches

    base = {"method": "mlma-daml", "head": "F", "hue_bins": 32, "switches": [], "inner_step": 50.0,
            "iterations": 1500, "outer_lr": 1e-3}
    faster = {**base, "outer_lr": 3e-3}
    assert training_switches(base) == [] and training_switches({k: v for k, v in base.items() if k != "outer_lr"}) == []
    assert training_switches(faster) == ["outer learning rate 0.003"]
    assert cell_of(base) != cell_of(faster)
    # So is a run that mixed robot demos into its meta-batches.
    mixed = {**base, "robot_demo_fraction": 0.5}
    assert training_switches(mixed) == ["robot demos in 50% of meta-batches"] and cell_of(base) != cell_of(mixed)


def test_the_diagnostics_count_the_f_heads_live_units_and_see_a_dead_head(tmp_path):
    import torch

    from learned.data.task_data import TaskData
    from learned.methods.registry import build_model
    from learned.reporting.diagnostics import adaptation_diagnostics
    from learned.training.train import TrainConfig

    data_path = tmp_path / "train.h5"
    assert make_demos(["--split", "train", "--tasks", "2", "--scenes-per-task", "2", "--resolution", "32",
                       "--out", str(data_path), "--workers", "1"]) == 0
    data = TaskData.load(data_path)
    model = build_model("mlma-daml", resolution=32, grid_size=data.grid_size, channels=8, fc_hidden=20)
    inner = TrainConfig.for_method("mlma-daml").inner
    pairs = data.pairs[:3]
    result = adaptation_diagnostics(model, data, pairs, "human", inner)
    assert result["head"] == "F" and result["units"] == 20 and 0 < result["live_units"] <= 20
    with torch.no_grad():
        model.fcl[0].bias.fill_(-1e3)  # every unit of the first hidden layer dead
    dead = adaptation_diagnostics(model, data, pairs, "human", inner)
    assert dead["live_units"] == 0 and dead["demo_effect"] == 0.0
    # A grid head has no such count; beside an F head (MLMA-DAML++) it has.
    grid_model = build_model("daml", resolution=32, grid_size=data.grid_size, channels=8, head="CL")
    assert "live_units" not in adaptation_diagnostics(grid_model, data, pairs, "human",
                                                       TrainConfig.for_method("daml").inner)
    both = build_model("mlma-daml++", resolution=32, grid_size=data.grid_size, channels=8, fc_hidden=20)
    assert adaptation_diagnostics(both, data, pairs, "human", inner)["units"] == 20
    grid_only = build_model("mlma-daml++c", resolution=32, grid_size=data.grid_size, channels=8)
    assert "live_units" not in adaptation_diagnostics(grid_only, data, pairs, "human", inner)


def test_the_final_table_tests_against_the_best_reader_and_shows_the_chosen_bins_attributes():
    from learned.reporting.factorial import final_markdown, training_switches

    record = {"label": "pp_s0", "method": "mlma-daml++", "head": "F+CL", "hue_bins": 32, "switches": [],
              "designed": ["hue histogram"], "inner_step": 50.0, "iterations": 1500, "seed": 0, "data": "v.h5",
              "own": "1", "swapped": "0", "pretrain_matching_steps": 100,
              "final": {"data": "t.h5", "split": "test1", "own": "1111100000", "swapped": "1000000000",
                        "attributes": {"pairs": 10, "on_a_bin": 0.9,
                                       "same_as_target": {"colour": 0.9, "shape": 0.5, "pattern": 0.55}}}}
    floors = [{"predictor": "random", "data": "t.h5", "own": [2, 10], "swapped": [2, 10], "own_bits": "1100000000"},
              {"predictor": "hue-histogram", "data": "t.h5", "own": [4, 10], "swapped": [1, 10], "own_bits": "0000011110"},
              {"predictor": "shape-pattern", "data": "t.h5", "own": [1, 10], "swapped": [1, 10], "own_bits": "1000000000"}]
    assert training_switches(record) == ["pretrained on appearance matching (100 steps)"]
    both = {**record, "switches": ["appearance matching 1 (auxiliary)", "attribute supervision 1 (auxiliary)"]}
    assert training_switches(both) == ["pretrained on appearance matching and attribute supervision (100 steps)"]
    table = final_markdown([record], floors)
    assert "| vs best nothing-learned reader | chosen bin shares colour / shape / pattern |" in table
    assert "| hue-histogram 40.0: 5 / 4, p = 1 | 90% / 50% / 55% (90%) | yes |" in table
    # Without reader outcomes or attributes the table keeps its plain columns.
    plain = {**record, "final": {k: v for k, v in record["final"].items() if k != "attributes"}}
    assert "chosen bin" not in final_markdown([plain], floors[:1]) and "reader" not in final_markdown([plain], floors[:1])


def test_each_section_writes_between_its_own_markers(tmp_path):
    from learned.cli.factorial_table import markers

    record = tmp_path / "r.jsonl"
    record.write_text(json.dumps({"label": "c", "method": "daml", "head": "CL", "hue_bins": 0, "designed": [],
                                  "switches": [], "inner_step": 0.005, "iterations": 2, "seed": 0, "data": "v.h5",
                                  "own": "10", "swapped": "00"}) + "\n")
    page = tmp_path / "page.md"
    page.write_text("# Results\n\n<!-- factorial table: begin -->\nkept\n<!-- factorial table: end -->\n")
    assert factorial_main(["--record", str(record), "--markdown", str(page), "--section", "conjunction"]) == 0
    text = page.read_text()
    (begin, end), (final_begin, _) = markers("conjunction")
    assert "kept" in text and begin in text and end in text and final_begin in text
    assert text.index(begin) < text.index("| c | CL | RGB | none |") < text.index(end)


def test_a_record_names_what_its_run_turned_on(tmp_path):
    from learned.reporting.factorial import run_record, training_switches

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({
        "method": "mlma-daml++", "heads": ["F", "C"],
        "model": {"channels": 8, "resolution": 32, "hue_bins": 0, "appearance_matching": 1.0},
        "train": {"inner": {"step_size": 50.0, "steps": 1}, "outer_lr": 1e-3, "iterations": 2, "batch": 2, "seed": 0,
                  "pretrain_matching_steps": 10, "pretrain_batch": 4}}))
    document = {"settings": {"data": "v.h5", "split": "train"}, "records": [{"query": 1, "success": {"C": True}}]}
    record = run_record(run, document, document)
    assert "hue histogram" not in record["designed"] and "prototype step" in record["designed"]
    assert record["switches"] == ["appearance matching 1 (auxiliary)"]
    assert training_switches(record) == ["pretrained on appearance matching (10 steps, batch 4)"]


@pytest.mark.parametrize("section", ["closed-loop", "Conjunction", "a -->"])
def test_a_section_that_would_take_other_markers_is_refused(tmp_path, capsys, section):
    record = tmp_path / "r.jsonl"
    record.write_text("")
    assert factorial_main(["--record", str(record), "--section", section]) == 2
    assert "--section" in capsys.readouterr().err


@pytest.mark.parametrize("record, floors, section", [
    ("factorial_64px.jsonl", "factorial_floors_64px.jsonl", None),
    ("factorial_64px_conjunction.jsonl", "factorial_floors_64px_conjunction.jsonl", "conjunction")])
def test_the_committed_tables_regenerate_from_their_records(tmp_path, record, floors, section):
    committed = (ROOT / "docs/results.md").read_text()
    page = tmp_path / "results.md"
    page.write_text(committed)
    argv = ["--record", str(ROOT / "results" / record), "--floors", str(ROOT / "results" / floors),
            "--markdown", str(page)] + (["--section", section] if section else [])
    assert factorial_main(argv) == 0
    assert page.read_text() == committed
