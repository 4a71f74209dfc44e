"""`meta-eval`: a checkpoint's offline success on a split, or the paper's Tables I-III.

    meta-eval --checkpoint runs/pp/best --data test1.h5 --json out/eval.json
    meta-eval --table results/tables_128px.jsonl --markdown docs/results.md --png docs/images/tables.png
    meta-eval --table runs/table128_final --record results/tables_128px.jsonl

A table gathers run records, either from a runs directory (RUNS/<row>/seed<k>/eval_<split>.json,
written by `table-runs`) or from a record file (JSON lines, one run a line), as mean +/- std over
the seeds found, one row per run label; the Markdown is written between the table markers in
the page (the rest of it is kept). `--record` writes a runs directory's records to a file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learned.config import HelpFormatter, add_options, given_options, load_file, merged
from learned.reporting.markdown import write_between_markers
from learned.runtime import reuse_freed_memory
from learned.reporting.results import command_line, evaluation_document, write_document
from learned.reporting.meta_tables import (TABLE_BEGIN, TABLE_END, load_records, plot_tables, rows_from_records,
                                           table_markdown, write_records)
from learned.training.evaluation import EvalConfig
from learned.training.runs import evaluate_checkpoint
from learned.cli.messages import run_command
from perception.errors import UserError


def _tables(args) -> int:
    records = load_records(args.table)
    if not records:
        raise UserError(f"no evaluated runs in {args.table} (expected RUNS/<row>/seed<k>/eval_<split>.json or JSON lines)")
    if args.record is not None:
        write_records(records, args.record)
        print(f"wrote {len(records)} run records to {args.record}")
        if args.markdown is None and args.png is None:
            return 0
    markdown = args.markdown or Path("out/tables.md")
    png = args.png or Path("out/tables.png")
    rows = rows_from_records(records)
    command = f"meta-eval --table {args.table} --markdown {markdown} --png {png}"
    write_between_markers(markdown, table_markdown(rows, args.table, command), TABLE_BEGIN, TABLE_END)
    plot_tables(rows, png)
    print(f"wrote the tables of {len(rows)} rows ({len(records)} runs) to {markdown} and {png}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meta-eval", description=__doc__, formatter_class=HelpFormatter)
    one = parser.add_argument_group("one checkpoint on one split")
    one.add_argument("--checkpoint", type=Path, help="a run directory or RUN/best to score (default: none; with --data)")
    one.add_argument("--data", type=Path, help="the split to score, an HDF5 file of make-demos (default: none; with --checkpoint)")
    one.add_argument("--json", type=Path, help="also write the results document, every pair with it, to this file "
                                               "(default: print the summary only)")
    scoring = parser.add_argument_group("scoring (also from --config FILE, a YAML mapping of these fields)")
    scoring.add_argument("--config", type=Path, metavar="FILE", help="an EvalConfig as YAML; options given here override it")
    add_options(scoring, EvalConfig)
    tables = parser.add_argument_group("Tables I-III")
    tables.add_argument("--table", type=Path, metavar="SOURCE",
                        help="gather Tables I-III from SOURCE: a runs directory (RUNS/<row>/seed<k>/eval_<split>.json, "
                             "written by table-runs) or a record file (results/*.jsonl)")
    tables.add_argument("--markdown", type=Path, default=None,
                        help="with --table: the page whose table markers receive the tables, the rest of it kept "
                             "(default: out/tables.md, unless only --record is given)")
    tables.add_argument("--png", type=Path, default=None,
                        help="with --table: the tables' picture, with the floors and the paper's figures marked "
                             "(default: out/tables.png, unless only --record is given)")
    tables.add_argument("--record", type=Path, default=None,
                        help="with --table: also write the run records to this JSON-lines file (one line per run)")
    return parser


def eval_config(args) -> EvalConfig:
    """EvalConfig's defaults, then --config FILE's fields, then the options given."""
    file = load_file(EvalConfig, args.config) if args.config else {}
    return merged(merged(EvalConfig(), file), given_options(args, EvalConfig))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        if args.table is not None:
            return _tables(args)
        if args.checkpoint is None or args.data is None:
            raise UserError("give --checkpoint and --data (or --table RUNS)")
        config = eval_config(args)
        reuse_freed_memory()
        summary = evaluate_checkpoint(args.checkpoint, args.data, config)
        print(json.dumps({key: value for key, value in summary.items() if key != "records"}))
        if args.json:
            write_document(evaluation_document(summary, command_line("meta-eval", argv), config.limit), args.json)

    return run_command("meta-eval", body)


if __name__ == "__main__":
    sys.exit(main())
