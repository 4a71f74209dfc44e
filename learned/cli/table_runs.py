"""`table-runs`: train every row of the paper's Tables I-III for seeds 0, 1, 2 and score each run's
final weights on test1/2/3, resumably (`learned.training.table_runs`); `meta-eval --table RUNS`
then writes the tables.

Every run trains with `meta-train --config TRAIN_CONFIG` (configs/table.yaml by default), then
the row's method and options, then the options after --config here."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.config import HelpFormatter, load_yaml
from learned.training.runs import spec_from_mappings
from learned.training.table_runs import CPU_TABLE_CONFIG, SEEDS, TablePlan, rows_named, run_table
from learned.cli.messages import run_command
from perception.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="table-runs", description=__doc__, formatter_class=HelpFormatter)
    splits = parser.add_argument_group("runs and data")
    splits.add_argument("--runs", type=Path, required=True, help="the directory of the runs, RUNS/<row>/seed<k> (required)")
    splits.add_argument("--train", type=Path, nargs="+", required=True, help="train split file(s) (required)")
    splits.add_argument("--val", type=Path, help="validation split of human demos, e.g. test1 made with --seed 1 (default: none)")
    splits.add_argument("--val-robot", type=Path, help="validation split of robot demos for MIL, e.g. test3 made with --seed 1 (default: none)")
    splits.add_argument("--test1", type=Path, help="Test Set 1 split to score the runs on (default: not scored)")
    splits.add_argument("--test2", type=Path, help="Test Set 2 split, every 4th pair of each task (default: not scored)")
    splits.add_argument("--test3", type=Path, help="Test Set 3 split, robot demos (default: not scored)")
    which = parser.add_argument_group("what to run")
    which.add_argument("--rows", nargs="*", help="labels of TABLE_ROWS to run (default: all)")
    which.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS), help="seeds of each row")
    which.add_argument("--jobs", type=int, default=2, help="runs at a time, one thread each")
    which.add_argument("--train-config", type=Path, metavar="FILE.yaml",
                       help="the meta-train --config file of every run (default: configs/table.yaml of the "
                            "checkout the package runs from)")
    which.add_argument("--config", nargs=argparse.REMAINDER, default=[], metavar="OPTION",
                       help="meta-train options over the train config's, to the end of the line "
                            "(e.g. --config --iterations 30000 --batch 16)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        rows = rows_named(args.rows)
        if args.train_config is None:
            args.train_config = CPU_TABLE_CONFIG
            if not args.train_config.is_file():
                raise UserError("configs/table.yaml is not beside this installation (run from a checkout, "
                                 "or pass --train-config FILE.yaml)")
        if not args.train_config.is_file():
            raise UserError(f"{args.train_config}: no such config file (pass --train-config FILE.yaml)")
        spec_from_mappings(load_yaml(args.train_config), where=(str(args.train_config),))  # a bad file fails here
        plan = TablePlan(args.runs, list(args.train), args.val, args.val_robot, args.test1, args.test2, args.test3,
                         list(args.config), args.train_config)
        return run_table(plan, rows, args.seeds, args.jobs)

    return run_command("table-runs", body)


if __name__ == "__main__":
    sys.exit(main())
