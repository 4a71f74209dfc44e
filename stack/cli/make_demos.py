"""`make-demos`: generate a split of the demonstration benchmark (resumably, in worker
processes: `stack.benchmark.generate`), or inspect one."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from learned.data.dataset import DatasetError, open_dataset


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="make-demos", description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=("train", "test1", "test2", "test3"))
    parser.add_argument("--tasks", type=int, help="number of tasks (default: the paper's size)")
    parser.add_argument("--scenes-per-task", type=int, help="default: 5 for train, 2 for tests")
    parser.add_argument("--resolution", type=int, default=128, help="square image side, pixels")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--chunk", type=int, default=8, help="scenes per part file")
    parser.add_argument("--inspect", type=Path, metavar="FILE.h5", help="summarise a split and draw a contact sheet")
    parser.add_argument("--sheet", type=Path, help="contact sheet path (default: FILE_sheet.png)")
    parser.add_argument("--rows", type=int, default=6, help="episodes on the contact sheet")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.inspect:
            return inspect(args)
        if not args.split or not args.out:
            raise ValueError("--split and --out are required (or --inspect FILE.h5)")
        return generate(args)
    except (DatasetError, ValueError, OSError) as error:
        print(f"make-demos: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("make-demos: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


def generate(args) -> int:
    from stack.benchmark.generate import generate_split

    generate_split(args.split, args.out, args.tasks, args.scenes_per_task, args.resolution, args.seed,
                   args.workers, args.chunk)
    return 0


def inspect(args) -> int:
    from stack.benchmark.contact_sheet import draw_contact_sheet
    from stack.benchmark.generate import summarize_split

    with open_dataset(args.inspect) as dataset:
        summary = summarize_split(dataset)
        sheet = args.sheet or args.inspect.with_name(args.inspect.stem + "_sheet.png")
        draw_contact_sheet(dataset, sheet, args.rows)
    summary["contact_sheet"] = str(sheet)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
