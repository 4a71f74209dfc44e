"""Tables I-III rebuilt from the committed run records match docs/results_schema1.md, and the PNG is
written."""

import json
from pathlib import Path

from learned.cli.meta_eval import main as meta_eval
from learned.reporting.meta_tables import TABLE_BEGIN, TABLE_END, read_records, run_records, write_records

ROOT = Path(__file__).resolve().parents[1]


def _block(text: str) -> list[str]:
    block = text[text.index(TABLE_BEGIN):text.index(TABLE_END)]
    return [line for line in block.splitlines() if line.startswith("| ")]


def test_tables_regenerated_from_the_records_match_the_results_page(tmp_path):
    page = tmp_path / "results.md"
    page.write_text("# Results\n\nkept text\n")
    png = tmp_path / "tables.png"
    assert meta_eval(["--table", str(ROOT / "results/tables_128px.jsonl"), "--markdown", str(page), "--png", str(png)]) == 0
    assert png.stat().st_size > 10_000
    generated = page.read_text()
    assert "kept text" in generated
    committed = (ROOT / "docs/results_schema1.md").read_text()
    for cell in ("| mlma-daml++ | 3 | 0.5 | C | 96.5 ± 0.3% (3 seeds) |",
                 "| mlma-daml | 3 | 0.5 | F | 59.0 ± 3.0% (3 seeds) |",
                 "| daml | - | - | F | 3.5 ± 0.3% (3 seeds) |"):
        assert cell in generated and cell in committed
    assert _block(generated) == _block(committed)


def test_a_runs_directory_round_trips_through_a_record_file(tmp_path):
    runs = tmp_path / "runs"
    source = [json.loads(line) for line in (ROOT / "results/tables_128px.jsonl").read_text().splitlines()][:2]
    for record in source:  # a runs directory as table-runs leaves it, from two records
        directory = runs / record["label"] / f"seed{record['seed']}"
        directory.mkdir(parents=True)
        config = {"method": record["method"], "model": record["model"], "heads": record["heads"],
                  "train": {**record["train"], "seed": record["seed"], "save_every": 100}, "data": record["data"], "val": record["val"]}
        (directory / "config.json").write_text(json.dumps(config))
        (directory / "training_state.json").write_text(json.dumps({"step": record["step"]}))
        for split, evaluation in record["eval"].items():
            (directory / f"eval_{split}.json").write_text(json.dumps({**evaluation, "split": split, "method": record["method"]}))
    (runs / source[0]["label"] / f"seed{source[0]['seed']}.log").write_text("100%|####| 1000/1000 [12:34<00:00,  1.3it/s]\n")
    records = run_records(runs)
    assert records[0]["training_seconds"] == 754 and "training_seconds" not in records[1]
    for record in records:
        record.pop("training_seconds", None)
        record.pop("version")
    assert records == [{key: value for key, value in record.items() if key != "version"} for record in source]
    assert meta_eval(["--table", str(runs), "--record", str(tmp_path / "x.jsonl")]) == 0
    assert len(read_records(tmp_path / "x.jsonl")) == 2
    write_records(read_records(tmp_path / "x.jsonl"), tmp_path / "y.jsonl")
    assert (tmp_path / "y.jsonl").read_text() == (tmp_path / "x.jsonl").read_text()


def test_swapped_demo_scores_and_schema_2_floors_join_the_tables(tmp_path):
    from learned.reporting.meta_tables import rows_from_records, table_markdown
    from learned.reporting.table_references import FLOORS

    runs = tmp_path / "runs"
    record = json.loads((ROOT / "results/tables_128px.jsonl").read_text().splitlines()[0])
    directory = runs / record["label"] / "seed0"
    directory.mkdir(parents=True)
    config = {"method": record["method"], "model": {**record["model"], "resolution": 64}, "heads": record["heads"],
              "train": record["train"], "data": record["data"], "val": record["val"]}
    (directory / "config.json").write_text(json.dumps(config))
    (directory / "schema_version").write_text("2\n")
    evaluation = {**record["eval"]["test1"], "split": "test1", "method": record["method"]}
    (directory / "eval_test1.json").write_text(json.dumps({**evaluation, "success": {"F": 0.5}}))
    (directory / "eval_test1_swapped.json").write_text(json.dumps({**evaluation, "success": {"F": 0.2}}))
    records = run_records(runs)
    assert records[0]["schema_version"] == 2 and records[0]["eval"]["test1"]["swapped_success"] == {"F": 0.2}
    table = table_markdown(rows_from_records(records), runs)
    assert "| own demo | another task's demo | gap |" in table
    assert "| daml | - | - | F | 50.0% (1 seed) | 20.0% (1 seed) | +30.0 |" in table
    random_bin = next(f for f in FLOORS[(64, 2)] if f["name"] == "random bin")
    assert f"| random bin (nothing learned) | - | - | - | {random_bin['values']['test1']:.1f}% |" in table
    # A row trained with robot demos mixed in says so in its name; the others keep theirs.
    from learned.reporting.meta_tables import row_options
    row = {"method": record["method"], "model": record["model"], "train": record["train"]}
    assert "robot_demo_fraction" not in row_options(row)
    assert row_options({**row, "train": {**record["train"], "robot_demo_fraction": 0.5}})["robot_demo_fraction"] == 0.5


def test_the_schema_2_tables_regenerate_from_their_record():
    from learned.reporting.meta_tables import rows_from_records, table_markdown

    records = read_records(ROOT / "results/tables_64px_schema2.jsonl")
    assert {r.get("schema_version") for r in records} == {2}
    assert all("swapped_success" in e for r in records for e in r["eval"].values())
    generated = table_markdown(rows_from_records(records), ROOT / "results/tables_64px_schema2.jsonl")
    committed = (ROOT / "docs/results.md").read_text()
    assert _block(generated) == _block(committed)
    assert "| random bin (nothing learned) | - | - | - | 20.6% | 20.6% | +0.0 |" in generated
