"""`floor-battery`: score the nothing-learned battery (learned.reporting.battery) on split
files, own demos and swapped demos, into one compact JSONL record; or print its tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.cli.messages import run_command
from learned.config import HelpFormatter
from perception.errors import UserError

DEFAULT_RECORD = Path("results/battery.jsonl")
MARKERS = ("<!-- floor-battery tables: begin -->", "<!-- floor-battery tables: end -->")


def build_parser() -> argparse.ArgumentParser:
    from learned.reporting.battery import BATTERY

    parser = argparse.ArgumentParser(prog="floor-battery", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--data", type=Path, nargs="+", metavar="SPLIT.h5",
                        help="test split files to score (any track); omit with --table to only print the tables")
    parser.add_argument("--train", action="append", default=[], metavar="TRACK=TRAIN.h5",
                        help="the training split of a track, for the constant (the mean place position); "
                             "without it the constant is left out for that track")
    parser.add_argument("--predictors", nargs="+", default=list(BATTERY), choices=BATTERY,
                        help="which predictors of the battery to score")
    parser.add_argument("--limit", type=int, help="score only the first N pairs of each split (default: all)")
    parser.add_argument("--record", type=Path, default=DEFAULT_RECORD,
                        help="the JSONL record; records of the same track, split, seed, resolution and "
                             "predictor are replaced, others kept")
    parser.add_argument("--table", action="store_true", help="print the markdown tables of the record")
    parser.add_argument("--markdown", type=Path, metavar="PAGE.md",
                        help="write the tables into PAGE.md between its battery markers (added at the end if absent)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from learned.reporting.battery import battery_markdown, read_records, score_battery, write_records
    from learned.training.evaluation import check_limit

    def body():
        check_limit(args.limit)
        train = {}
        for item in args.train:
            track, separator, path = item.partition("=")
            if not separator or track not in ("paper", "conjunction"):
                raise UserError(f"--train expects TRACK=TRAIN.h5 with TRACK paper or conjunction, got '{item}'")
            train[track] = Path(path)
        if not args.data and not args.table and not args.markdown:
            raise UserError("give --data SPLIT.h5 ... to score, or --table / --markdown for the record's tables")
        for data in args.data or []:
            from learned.data.dataset import open_dataset

            with open_dataset(data) as dataset:
                track = dataset.attrs["track"]

            def show(record):
                own, swapped = record["own"], record["swapped"]
                print(f"{record['track']} {record['split']} seed {record['seed']}: {record['predictor']}: "
                      f"{own[0]}/{own[1]} own demo, {swapped[0]}/{swapped[1]} swapped", flush=True)

            records = score_battery(data, train.get(track), args.predictors, args.limit, progress=show)
            write_records(args.record, records)
        if args.table or args.markdown:
            tables = battery_markdown(read_records(args.record))
            if args.table:
                print(tables)
            if args.markdown:
                from learned.reporting.markdown import write_between_markers

                block = f"{MARKERS[0]}\n{tables}\n{MARKERS[1]}"
                write_between_markers(args.markdown, block, *MARKERS)

    return run_command("floor-battery", body)


if __name__ == "__main__":
    sys.exit(main())
