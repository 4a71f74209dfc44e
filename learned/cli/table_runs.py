"""`table-runs`: train every row of the paper's Tables I-III for seeds 0, 1, 2 and score each run's
final weights on test1/2/3, resumably (`learned.training.table_runs`); `meta-eval --table RUNS`
then writes the tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.training.table_runs import SEEDS, TablePlan, rows_named, run_table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="table-runs", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--train", type=Path, nargs="+", required=True)
    parser.add_argument("--val", type=Path, help="validation split of human demos (e.g. test1 generated with --seed 1)")
    parser.add_argument("--val-robot", type=Path, help="validation split of robot demos, for MIL (test3, --seed 1)")
    parser.add_argument("--test1", type=Path)
    parser.add_argument("--test2", type=Path)
    parser.add_argument("--test3", type=Path)
    parser.add_argument("--rows", nargs="*", help="labels of TABLE_ROWS to run (default: all)")
    parser.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--config", nargs=argparse.REMAINDER, default=[],
                        help="meta-train options replacing the CPU table config's (e.g. --iterations 30000 ...)")
    args = parser.parse_args(argv)
    try:
        rows = rows_named(args.rows)
    except ValueError as error:
        print(f"table-runs: error: {error}", file=sys.stderr)
        return 2
    plan = TablePlan(args.runs, list(args.train), args.val, args.val_robot, args.test1, args.test2, args.test3,
                     list(args.config))
    return run_table(plan, rows, args.seeds, args.jobs)


if __name__ == "__main__":
    sys.exit(main())
