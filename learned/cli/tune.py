"""`tune`: the factorial's tuning sweep (learned.training.tuning): every method's adaptation
scale x the outer learning rate on short runs, scored on validation only, resumably; then
each method's choice, a record, a table and a plot.

    tune --grid configs/tuning.yaml --list                      # the cells, nothing run
    tune --grid configs/tuning.yaml --runs runs/tuning --train data64/paper_train.h5 \\
        --val data64/paper_val.h5 --val-robot data64/paper_test3_val.h5 --jobs 2 \\
        --record results/tuning_64px.jsonl                     # runs, then records the scored cells
    tune --record results/tuning_64px.jsonl --markdown docs/results.md --png docs/images/tuning.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learned.cli.messages import run_command
from learned.config import HelpFormatter
from perception.errors import UserError

DEFAULT_GRID = Path(__file__).resolve().parents[2] / "configs" / "tuning.yaml"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tune", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--grid", type=Path, metavar="FILE.yaml",
                        help="the sweep: each method's frozen options, axis and values, the outer learning rates "
                             "(default: configs/tuning.yaml of the checkout the package runs from)")
    parser.add_argument("--methods", nargs="*", help="only these methods of the grid (default: all)")
    parser.add_argument("--list", action="store_true", help="print the cells (and, with --runs, their state) and exit")
    runs = parser.add_argument_group("running the sweep")
    runs.add_argument("--runs", type=Path, help="the sweep's run directory, RUNS/<method>/<cell> (default: none)")
    runs.add_argument("--train", type=Path, nargs="+", help="train split file(s); with --runs, trains the cells")
    runs.add_argument("--val", type=Path, help="the validation split the cells are scored on (human demos)")
    runs.add_argument("--val-robot", type=Path, help="the validation split of robot demos, for methods that need them")
    runs.add_argument("--jobs", type=int, default=2, help="cells at a time, one thread each")
    report = parser.add_argument_group("record and report")
    report.add_argument("--record", type=Path, help="the JSONL record of the scored cells: with --runs, the cells "
                        "scored so far are written to it (a cell's earlier row replaced); else it is read")
    report.add_argument("--markdown", type=Path, metavar="PAGE.md", help="write the table between PAGE.md's tuning markers")
    report.add_argument("--png", type=Path, help="draw each method's grid into this PNG")
    report.add_argument("--json", action="store_true", help="print each method's choice as JSON")
    return parser


def _plan(args, grid, training: bool):
    from learned.training.tuning import TuningPlan

    if training:
        if args.val is None:
            raise UserError("--val is required with --train (the split the cells are scored on)")
        for path in [*args.train, args.val, *([args.val_robot] if args.val_robot else [])]:
            if not path.is_file():
                raise UserError(f"{path}: no such split file")
    return TuningPlan(grid, args.runs, list(args.train or []), args.val, args.val_robot)


def _read_record(path: Path) -> list[dict]:
    from learned.reporting.factorial import read_records

    try:
        records = read_records(path)
    except ValueError as error:
        raise UserError(f"{path}: not a JSONL record ({error})") from None
    if any("tuning" not in r for r in records):
        raise UserError(f"{path}: not a tuning record (a row without its cell's 'tuning' settings)")
    return records


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        from learned.reporting import tuning as report
        from learned.reporting.factorial import write_records
        from learned.reporting.markdown import write_between_markers
        from learned.training.tuning import EVALUATIONS, load_grid, run_tuning

        if args.grid is None:
            args.grid = DEFAULT_GRID
        if args.jobs < 1:
            raise UserError(f"--jobs must be at least 1, got {args.jobs}")
        code = 0
        records = None
        if args.list or args.runs is not None:
            grid = load_grid(args.grid)
            unknown = set(args.methods or ()) - {g.method for g in grid.methods}
            if unknown:
                raise UserError(f"--methods {sorted(unknown)} are not in {args.grid} "
                                f"(it holds {[g.method for g in grid.methods]})")
            if args.list:
                plan = _plan(args, grid, training=False) if args.runs is not None else None
                for cell in grid.cells(args.methods):
                    state = ""
                    if plan is not None:
                        done = all((plan.directory(cell) / name).is_file() for name, _ in EVALUATIONS)
                        state = "  scored" if done else "  not scored"
                    print(f"{cell.grid.method:22s} {cell.name}{state}")
                return 0
            if not args.train and args.record is None:
                raise UserError("nothing to do with --runs: give --train to train the cells, --record to record "
                                "their scores, or --list")
            if args.train:
                code = run_tuning(_plan(args, grid, training=True), args.methods, args.jobs)
            if args.record is not None:
                if args.record.is_file():
                    _read_record(args.record)  # a file of another kind is not merged into
                write_records(args.record, report.cell_records(_plan(args, grid, training=False), args.methods))
                records = _read_record(args.record)
        elif args.record is not None:
            if not args.record.is_file():
                raise UserError(f"{args.record}: no such record (run the sweep with --runs and --record first)")
            records = _read_record(args.record)
        else:
            raise UserError("nothing to do: give --list, --runs (with --train to train) or --record")
        if records is not None:
            if args.methods:
                records = [r for r in records if r["method"] in args.methods]
            if not records:
                raise UserError("no scored cells in the record yet")
            if args.markdown:
                write_between_markers(args.markdown, report.tuning_markdown(records), *report.MARKERS)
            if args.png:
                report.plot_tuning(records, args.png)
            if args.json:
                chosen = report.choose(records)
                print(json.dumps({m: {**r["tuning"], "own": report.rate(r["own"]), "swapped": report.rate(r["swapped"]),
                                      "pairs": len(r["own"])} for m, r in chosen.items()}, indent=1))
            elif not (args.markdown or args.png):
                print(report.tuning_markdown(records))
        return code

    return run_command("tune", body)


if __name__ == "__main__":
    sys.exit(main())
