"""`meta-eval`: a checkpoint's offline success on a split, or the paper's Tables I-III.

    meta-eval --checkpoint runs/pp/best --data test1.h5 --json out/eval.json
    meta-eval --table runs/table128_final --markdown docs/results.md --png docs/tables.png

A table gathers RUNS/<row>/seed<k>/eval_<split>.json (written by `python -m
learned.training.table_runs`) as mean +/- std over the seeds found, one row per run label; the
markdown is written between table markers in the file (the rest of it is kept).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learned.data.dataset import DatasetError
from learned.reporting.markdown import write_between_markers
from learned.reporting.meta_tables import TABLE_BEGIN, TABLE_END, gather, plot_tables, table_markdown
from learned.training.checkpoint import CheckpointError
from learned.training.runs import evaluate_checkpoint

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="meta-eval", description="Offline success of a checkpoint, or the tables.")
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument("--data", type=Path)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--limit", type=int, help="score only the first N pairs")
    parser.add_argument("--stride", type=int, default=1, help="score every k-th pair of each task, the start rotating over tasks (test2: every corruption kind, fewer copies)")
    parser.add_argument("--domain", choices=("human", "robot"), help="support demos (default: the split's)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--table", type=Path, metavar="RUNS", help="gather the runs under RUNS into Tables I-III")
    parser.add_argument("--markdown", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--png", type=Path, default=Path("docs/tables.png"))
    args = parser.parse_args(argv)
    try:
        if args.table is not None:
            rows = gather(args.table)
            if not rows:
                raise ValueError(f"no runs under {args.table} (expected RUNS/<row>/seed<k>/config.json)")
            write_between_markers(args.markdown, table_markdown(rows, args.table), TABLE_BEGIN, TABLE_END)
            plot_tables(rows, args.png)
            print(f"wrote the tables of {len(rows)} rows to {args.markdown} and {args.png}")
            return 0
        if args.checkpoint is None or args.data is None:
            raise ValueError("give --checkpoint and --data (or --table RUNS)")
        summary = evaluate_checkpoint(args.checkpoint, args.data, args.limit, args.domain, args.device, args.stride)
    except (DatasetError, CheckpointError, ValueError) as error:
        print(f"meta-eval: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
