"""`closed-loop-table`: `pick-to-bin --json` results gathered into a Markdown table (written
between markers in a page) and a PNG (`stack.reporting.closed_loop_table`).

    closed-loop-table                  # results/closed_loop.jsonl -> out/closed_loop.md, out/closed_loop.png
    closed-loop-table --markdown docs/results.md --png docs/images/closed_loop.png   # the docs' table
    closed-loop-table results/closed_loop.jsonl out/closed_loop/new_cell.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.config import HelpFormatter
from learned.reporting.markdown import write_between_markers
from stack.reporting.closed_loop_table import gather, markdown, markers, plot
from learned.cli.messages import run_command
from perception.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="closed-loop-table", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("results", type=Path, nargs="*", default=[Path("results/closed_loop.jsonl")],
                        help="pick-to-bin --json documents (.json) or files of them, one a line (.jsonl); "
                             "a later one for the same cell wins (default: results/closed_loop.jsonl)")
    parser.add_argument("--markdown", type=Path, default=Path("out/closed_loop.md"),
                        help="the page whose closed-loop markers receive the table, the rest kept (default: %(default)s)")
    parser.add_argument("--png", type=Path, default=Path("out/closed_loop.png"),
                        help="the table as a bar chart (default: %(default)s)")
    parser.add_argument("--section", default=None,
                        help="write between the markers of this named table instead of the default one "
                             "(<!-- closed-loop table NAME: begin/end -->), for a second table in the page")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        missing = [path for path in args.results if not path.is_file()]
        if missing:
            raise UserError(f"{missing[0]}: no such file (the default, results/closed_loop.jsonl, is relative "
                             "to the working directory: run from the checkout, or name the files)")
        rows = gather(args.results)
        write_between_markers(args.markdown, markdown(rows, args.section), *markers(args.section))
        plot(rows, args.png)
        print(f"wrote {len(rows)} rows to {args.markdown} and {args.png}")

    return run_command("closed-loop-table", body)


if __name__ == "__main__":
    sys.exit(main())
