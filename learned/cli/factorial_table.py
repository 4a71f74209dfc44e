"""`factorial-table`: gather scored runs of the factorial (learned.reporting.factorial) into one
compact JSONL record, and write its table and learning curves from the record.

    factorial-table --run runs/daml_cl_hue --record results/factorial_64px.jsonl
    factorial-table --record results/factorial_64px.jsonl --floors results/factorial_floors_64px.jsonl \\
        --markdown docs/results.md --png docs/images/factorial_curves.png

A run directory is scored first, with and without the swapped-demo control, into
RUN/eval_own.json and RUN/eval_swapped.json:

    meta-eval --checkpoint RUN --data VAL.h5 --json RUN/eval_own.json
    meta-eval --checkpoint RUN --data VAL.h5 --swap-demos --json RUN/eval_swapped.json

and, for the held-out-hue columns, the same into RUN/heldout_own.json and
RUN/heldout_swapped.json on a validation split of held-out hues (make-demos --split test1 --seed 1).
Once a cell's config is frozen, its final scores on the test split go into RUN/test1_own.json
and RUN/test1_swapped.json (RUN/test3_*.json for MIL); the final table lists them by seed. On
the conjunction track, `eval-offline --predictor METHOD --checkpoint RUN --data TEST1.h5 --json
RUN/test1_offline.json` (RUN/test3_offline.json for MIL) adds which attributes the chosen bin
shares with the target. A page can hold several such tables, one per record, each between the
markers of its --section:

    factorial-table --record results/factorial_64px_conjunction.jsonl \\
        --floors results/factorial_floors_64px_conjunction.jsonl --markdown docs/results.md \\
        --section conjunction --png docs/images/conjunction_curves.png
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from learned.cli.messages import run_command
from learned.config import HelpFormatter
from perception.errors import UserError

OWN, SWAPPED = "eval_own.json", "eval_swapped.json"
# Optional: the same two scores on a validation split of held-out hues (make-demos --split test1 --seed 1).
HELDOUT_OWN, HELDOUT_SWAPPED = "heldout_own.json", "heldout_swapped.json"
# Optional: the final scoring on the method's test split (test1; test3 for MIL, whose demos are
# the robot's), once the cell's config is frozen.
FINAL = {"test1": ("test1_own.json", "test1_swapped.json"), "test3": ("test3_own.json", "test3_swapped.json")}
# eval-offline's document of the final split (conjunction track: which attributes the chosen
# bin shares with the target), optional.
FINAL_OFFLINE = {"test1": "test1_offline.json", "test3": "test3_offline.json"}


def markers(section: str) -> tuple[tuple[str, str], tuple[str, str]]:
    """The markers of a section's table and final table in the Markdown page."""
    return ((f"<!-- {section} table: begin -->", f"<!-- {section} table: end -->"),
            (f"<!-- {section} final: begin -->", f"<!-- {section} final: end -->"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="factorial-table", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--run", type=Path, nargs="+", default=[], metavar="RUN",
                        help=f"scored run directories (each with {OWN} and {SWAPPED}) to add to the record")
    parser.add_argument("--record", type=Path, required=True, help="the JSONL record of the runs (rows of the "
                        "same label and seed are replaced)")
    parser.add_argument("--diagnose", type=Path, metavar="SPLIT.h5",
                        help="also measure each --run's adaptation on this split (learned.reporting.diagnostics)")
    parser.add_argument("--diagnose-pairs", type=int, default=64, help="pairs of --diagnose, spread over its tasks")
    parser.add_argument("--floors", type=Path, help="a floor-battery record of the same split, for the floor rows")
    parser.add_argument("--table", action="store_true", help="print the table")
    parser.add_argument("--markdown", type=Path, metavar="PAGE.md", help="write the table between PAGE.md's markers of "
                        "--section")
    parser.add_argument("--section", default="factorial", help="the markers' name in PAGE.md: <!-- SECTION table: "
                        "begin --> and <!-- SECTION final: begin --> (one page holds the tables of several records)")
    parser.add_argument("--png", type=Path, help="draw every run's validation curve into this PNG")
    return parser


def diagnose(run: Path, data_path: Path, count: int) -> dict:
    from learned.data.task_data import TaskData
    from learned.data.dataset import open_dataset
    from learned.reporting.diagnostics import adaptation_diagnostics
    from learned.training.checkpoint import load_weights
    from learned.training.evaluation import SUPPORT_DOMAIN, evaluation_pairs, spread_pairs
    from learned.training.runs import load_run

    model, train, _ = load_run(run)
    load_weights(run, model)
    data = TaskData.load(data_path)
    with open_dataset(data_path) as dataset:
        pairs = evaluation_pairs(dataset)
    pairs = spread_pairs(pairs, data.task_ids, max(1, len(pairs) // count))[:count]
    domain = "robot" if model.needs_demo_actions else SUPPORT_DOMAIN[data.split]
    return adaptation_diagnostics(model, data, pairs, domain, train.inner)


def final_attributes(path: Path, record: dict) -> dict | None:
    """The chosen-bin attributes of an eval-offline document of the run's final split, refused
    unless it scored the same pairs as the final scores, with the run's own demos and main head,
    and got each pair as they did."""
    offline = json.loads(path.read_text())
    settings, final = offline.get("settings", {}), record["final"]
    outcomes = "".join("1" if r["success"] else "0" for r in offline.get("records") or [])
    problems = [what for what, bad in (
        (f"another split ({settings.get('data')}, not {final['data']})", settings.get("data") != final["data"]),
        ("swapped demos", bool(settings.get("swap_demos"))),
        (f"--limit {settings.get('limit')}", settings.get("limit") is not None),
        (f"head {settings.get('head')}, not the main head {record['main_head']}",
         settings.get("head") not in (None, record["main_head"])),
        ("per-pair outcomes other than the final scores'", outcomes != final["own"])) if bad]
    if problems:
        raise UserError(f"{path} is not the final scoring's eval-offline run: {'; '.join(problems)} "
                        "(score it with eval-offline --predictor METHOD --checkpoint RUN --data SPLIT.h5 --json FILE)")
    return (offline.get("metrics") or {}).get("chosen_bin_attributes")


# The markers other generators write into docs/results.md, which a section must not take.
TAKEN_SECTIONS = ("closed-loop", "schema-2")


def check_section(section: str) -> str:
    if not re.fullmatch(r"[a-z0-9_-]+", section) or section in TAKEN_SECTIONS or section.startswith("closed-loop"):
        raise UserError(f"--section '{section}': give lower-case letters, digits, '_' or '-', and not the name of "
                        f"another generator's markers ({', '.join(TAKEN_SECTIONS)})")
    return section


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from learned.reporting import factorial

    def body():
        check_section(args.section)
        records = []
        for run in args.run:
            documents = []
            for name in (OWN, SWAPPED):
                path = run / name
                if not path.is_file():
                    raise UserError(f"{path} is missing: score the run with meta-eval first (factorial-table --help)")
                documents.append(json.loads(path.read_text()))
            heldout = None
            if (run / HELDOUT_OWN).is_file() and (run / HELDOUT_SWAPPED).is_file():
                heldout = tuple(json.loads((run / name).read_text()) for name in (HELDOUT_OWN, HELDOUT_SWAPPED))
            split = next((split for split, names in FINAL.items() if all((run / name).is_file() for name in names)), None)
            final = tuple(json.loads((run / name).read_text()) for name in FINAL[split]) if split else None
            record = factorial.run_record(run, *documents, heldout=heldout, final=final)
            if split and (run / FINAL_OFFLINE[split]).is_file():
                attributes = final_attributes(run / FINAL_OFFLINE[split], record)
                if attributes:
                    record["final"]["attributes"] = attributes
            from learned.training.runs import read_validation

            record["curve"] = [[v["step"], v["success"].get(record["main_head"])] for v in read_validation(run)]
            if args.diagnose:
                record["diagnostics"] = diagnose(run, args.diagnose, args.diagnose_pairs)
            records.append(record)
        if records:
            factorial.write_records(args.record, records)
        if not args.record.is_file():
            raise UserError(f"{args.record} does not exist: give --run RUN ... to make it")
        everything = factorial.read_records(args.record)
        floors = []
        if args.floors:
            from learned.reporting.battery import read_records

            floors = read_records(args.floors)
        table = factorial.factorial_markdown(everything, floors)
        final_table = factorial.final_markdown(everything, floors)
        if args.table:
            print(table)
            print(final_table)
        if args.markdown:
            from learned.reporting.markdown import write_between_markers

            table_markers, final_markers = markers(args.section)
            write_between_markers(args.markdown, f"{table_markers[0]}\n{table}\n{table_markers[1]}", *table_markers)
            write_between_markers(args.markdown, f"{final_markers[0]}\n{final_table}\n{final_markers[1]}", *final_markers)
        if args.png:
            factorial.plot_curves(everything, args.png, floors)

    return run_command("factorial-table", body)


if __name__ == "__main__":
    sys.exit(main())
