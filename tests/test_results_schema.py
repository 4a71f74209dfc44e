"""One results document shape for every --json output (docs/results_schema.md), and the
closed-loop table rebuilt from the committed documents."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest

from learned.reporting.results import (
    OVERALL,
    SCHEMA,
    ResultsDocument,
    check_document,
    checkpoint_evaluation,
    evaluation_document,
    read_documents,
    results_document,
    tally,
    write_document,
)

ROOT = Path(__file__).resolve().parents[1]


def _assert_document(document: dict, kind: str) -> None:
    assert set(document) == set(ResultsDocument.__annotations__)
    assert document["schema"] == SCHEMA and document["schema_version"] == 1 and document["kind"] == kind
    assert document["created"].endswith("+00:00") and isinstance(document["command"], str)
    assert isinstance(document["records"], list) and isinstance(document["settings"], dict)
    for entry in document["summary"].values():
        assert set(entry) == {"trials", "successes", "rate", "ci95"}
        low, high = entry["ci95"]
        assert 0.0 <= low <= entry["rate"] + 1e-9 and entry["rate"] - 1e-9 <= high <= 1.0


def test_a_tally_has_a_wilson_interval():
    entry = tally(9, 10)
    assert entry["trials"] == 10 and entry["successes"] == 9 and entry["rate"] == 0.9
    assert entry["ci95"] == pytest.approx([0.5958, 0.9821], abs=1e-4)
    assert tally(0, 0) == {"trials": 0, "successes": 0, "rate": 0.0, "ci95": [0.0, 1.0]}


def test_documents_round_trip_and_foreign_json_is_refused(tmp_path):
    document = results_document("eval-offline", "eval-offline --data x.h5", {"data": "x.h5"},
                                [{"success": True}], {OVERALL: tally(1, 1)})
    _assert_document(document, "eval-offline")
    write_document(document, tmp_path / "a.json")
    assert read_documents(tmp_path / "a.json") == [document]
    (tmp_path / "b.jsonl").write_text(json.dumps(document) + "\n" + json.dumps(document) + "\n")
    assert len(read_documents(tmp_path / "b.jsonl")) == 2
    (tmp_path / "old.json").write_text(json.dumps({"summary": {}, "episodes": []}))
    with pytest.raises(ValueError, match="not a results document"):
        read_documents(tmp_path / "old.json")
    with pytest.raises(ValueError, match="missing records"):
        check_document({k: v for k, v in document.items() if k != "records"})


def test_a_meta_eval_summary_round_trips_through_its_document():
    evaluation = {"checkpoint": "runs/a", "data": "t.h5", "split": "test1", "method": "daml", "domain": "human",
                  "pairs": 16, "stride": 1, "success": {"F": 0.75, "C": 0.0625}}
    document = evaluation_document(evaluation, "meta-eval --checkpoint runs/a --data t.h5")
    _assert_document(document, "meta-eval")
    assert document["summary"]["F"]["successes"] == 12 and document["records"] == []
    assert checkpoint_evaluation(json.loads(json.dumps(document))) == evaluation
    assert checkpoint_evaluation(evaluation) is evaluation  # an older flat evaluation reads as it is


def test_eval_offline_writes_a_document_with_a_record_per_pair(test1_file, tmp_path, capsys):
    from stack.cli.eval_offline import main as eval_offline

    out = tmp_path / "eval.json"
    assert eval_offline(["--predictor", "color-match", "--data", str(test1_file), "--json", str(out)]) == 0
    document = json.loads(out.read_text())
    _assert_document(document, "eval-offline")
    assert len(document["records"]) == document["summary"][OVERALL]["trials"] >= 1
    assert {"support_id", "query_id", "error_m", "success"} <= set(document["records"][0])
    assert document["settings"]["split"] == "test1" and document["command"].startswith("eval-offline --predictor color-match")


def test_the_benchmarks_emit_documents(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("json_report", ROOT / "bench/json_report.py")
    json_report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(json_report)
    document = json_report.bench_document("learned", {"batch": 8}, [{"method": "daml", "tasks_per_second": 20.0}],
                                          metrics={"adapt_and_predict": {"median_ms": 30.0}})
    json_report.emit(document, tmp_path / "bench.json")
    assert json.loads(capsys.readouterr().out) == document == read_documents(tmp_path / "bench.json")[0]
    _assert_document(document, "bench-learned")
    # OtherLoad: the machine's busy time less this process's, in cores over the wall time.
    snapshots = iter([(10.0, 100.0, 5.0), (12.0, 103.5, 6.5)])  # (wall, machine busy, own) seconds
    json_report.OtherLoad._snapshot = staticmethod(lambda: next(snapshots))
    assert json_report.OtherLoad().cores() == 1.0  # (3.5 - 1.5) / 2
    snapshots = iter([(10.0, 100.0, 5.0), (10.1, 101.0, 5.0)])  # tick rounding over 0.1 s
    assert json_report.OtherLoad().cores() == float(os.cpu_count() or 1)
    snapshots = iter([None, (10.1, 101.0, 5.0)])  # no /proc/stat
    assert json_report.OtherLoad().cores() is None


def test_the_closed_loop_table_is_rebuilt_from_the_committed_documents(tmp_path):
    from stack.cli.closed_loop_table import main as closed_loop_table
    from stack.reporting.closed_loop_table import BEGIN, END

    documents = read_documents(ROOT / "results/closed_loop.jsonl")
    assert len(documents) == 30
    for document in documents:
        _assert_document(document, "pick-to-bin")
        overall = document["summary"][OVERALL]
        assert overall["trials"] == len(document["records"])
        assert overall["successes"] == sum(r["success"] for r in document["records"])
    page, png = tmp_path / "results.md", tmp_path / "closed_loop.png"
    page.write_text("# Results\n\nkept text\n")
    assert closed_loop_table([str(ROOT / "results/closed_loop.jsonl"), "--markdown", str(page), "--png", str(png)]) == 0
    generated, committed = page.read_text(), (ROOT / "docs/results.md").read_text()
    assert "kept text" in generated and png.stat().st_size > 10_000
    block = generated[generated.index(BEGIN):generated.index(END)]
    assert block == committed[committed.index(BEGIN):committed.index(END)]
    assert "| mlma-daml++ (C) | 99/100 (99%, CI 95-100) | 93/100 (93%, CI 86-97) | 96/100 (96%, CI 90-98) | - |" in block


@pytest.mark.parametrize("name, kind", [("pick_to_bin", "bench-pick-to-bin"), ("learned", "bench-learned"),
                                        ("demos", "bench-demos"), ("meshcat_view", "bench-meshcat-view"),
                                        ("perception", "bench-perception"), ("maml_core", "bench-maml-core"),
                                        ("distributed", "bench-distributed"), ("stream_memory", "bench-stream-memory"),
                                        ("legibility_64px_query", "bench-conjunction-legibility"),
                                        ("legibility_64px_demo", "bench-conjunction-legibility")])
def test_the_committed_benchmark_results_are_documents(name, kind):
    (document,) = read_documents(ROOT / f"results/bench/{name}.json")
    _assert_document(document, kind)


def test_the_adapt_and_predict_repeats_are_documents():
    documents = read_documents(ROOT / "results/bench/adapt_predict_repeats.jsonl")
    assert len(documents) == 3
    for document in documents:
        _assert_document(document, "bench-learned")
        assert document["metrics"]["adapt_and_predict"]["median_ms"] > 0


def test_the_perception_table_is_rebuilt_from_its_committed_record(tmp_path):
    """docs/perception.md's table is what docs/make_perception_table.py makes of its record."""
    import subprocess
    import sys

    documents = read_documents(ROOT / "results/perception.jsonl")
    assert {(d["settings"]["predictor"], d["settings"]["state"]) for d in documents} >= {
        ("oracle", "perceived"), ("oracle", "privileged")}
    for document in documents:
        # pick-to-bin --json documents, and bench/bench_pick_to_bin.py's (the 100-scene rows).
        assert document["kind"] in ("pick-to-bin", "bench-pick-to-bin")
        _assert_document(document, document["kind"])
        perceived = document["settings"]["state"] == "perceived"
        for record in document["records"]:
            assert record["state"] == document["settings"]["state"]
            assert (record["perception_time_s"] is not None) == perceived
    page = tmp_path / "perception.md"
    committed = (ROOT / "docs/perception.md").read_text()
    page.write_text(committed)
    subprocess.run([sys.executable, str(ROOT / "docs/make_perception_table.py"), "--out", str(page)], check=True,
                   capture_output=True)
    assert page.read_text() == committed


def test_the_schema_2_closed_loop_table_is_rebuilt_from_its_record(tmp_path):
    """docs/results.md's second closed-loop table (`closed-loop-table --section schema-2`)."""
    from stack.cli.closed_loop_table import main as closed_loop_table
    from stack.reporting.closed_loop_table import markers

    record = ROOT / "results/closed_loop_schema2.jsonl"
    for document in read_documents(record):
        _assert_document(document, "pick-to-bin")
        assert document["settings"]["state"] == "perceived"
    page, png = tmp_path / "results.md", tmp_path / "closed_loop.png"
    begin, end = markers("schema-2")
    page.write_text(f"# Results\n\n{begin}\n{end}\n")
    assert closed_loop_table([str(record), "--section", "schema-2", "--markdown", str(page), "--png", str(png)]) == 0
    generated, committed = page.read_text(), (ROOT / "docs/results.md").read_text()
    assert generated[generated.index(begin):generated.index(end)] == committed[committed.index(begin):committed.index(end)]
