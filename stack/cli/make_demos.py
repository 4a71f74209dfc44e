"""`make-demos`: generate a split of the demonstration benchmark (resumably, in worker
processes: `stack.benchmark.generate`), or inspect one."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from learned.config import HelpFormatter
from learned.data.dataset import open_dataset
from learned.cli.messages import run_command
from perception.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="make-demos", description=__doc__, formatter_class=HelpFormatter)
    split = parser.add_argument_group("generate a split", "with --split and --out; rerun the same command to resume")
    split.add_argument("--track", default="paper",
                       help="the benchmark track: paper (the paper's protocol: colour and shape, 3-5 bins) or "
                            "conjunction (colour x shape x pattern, 8 bins; splits train and test1-4)")
    split.add_argument("--split", help="which split of the track: train, test1, test2, test3 (test4 on the conjunction track)")
    split.add_argument("--out", type=Path, help="the split's HDF5 file (its parts are kept beside it until done)")
    split.add_argument("--tasks", type=int, help="number of tasks (default: the paper's size of the split)")
    split.add_argument("--scenes-per-task", type=int, help="scenes of each task (default: 5 for train, 2 for tests)")
    split.add_argument("--resolution", type=int, default=128, help="square image side, pixels")
    split.add_argument("--seed", type=int, default=0, help="seed of the tasks and scenes (1: the validation splits)")
    split.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="rendering processes")
    split.add_argument("--chunk", type=int, default=8, help="scenes per part file")
    shards = parser.add_argument_group("sharded generation", "one split made by several machines (docs/dataset.md)")
    shards.add_argument("--shard", metavar="K/N", help="make shard K of N (0 <= K < N) of the split into --out: a "
                        "contiguous run of its scenes; --merge joins the N shards")
    shards.add_argument("--merge", type=Path, nargs="+", metavar="SHARD.h5",
                        help="join shard files 0/N .. N-1/N of one split into --out, equal to one machine's output")
    inspect_group = parser.add_argument_group("inspect a split")
    inspect_group.add_argument("--inspect", type=Path, metavar="FILE.h5", help="summarise a split and draw a contact sheet")
    inspect_group.add_argument("--sheet", type=Path, help="contact sheet path (default: FILE_sheet.png beside FILE.h5)")
    inspect_group.add_argument("--rows", type=int, default=6, help="episodes on the contact sheet")
    inspect_group.add_argument("--against", type=Path, metavar="OTHER.h5",
                               help="also report the smallest hue distance between any bin of FILE.h5 and any bin of OTHER.h5")
    inspect_group.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from stack.benchmark.generate import WorkerDied

    def body() -> int:
        if args.inspect:
            return inspect(args, argv)
        if args.merge:
            return merge(args)
        if not args.split or not args.out:
            raise UserError("--split and --out are required (or --inspect FILE.h5)")
        return generate(args)

    try:
        # A worker that died is a fault of the machine (exit 1), like a disk that refuses.
        return run_command("make-demos", body, faults=(OSError, WorkerDied))
    except KeyboardInterrupt:
        print("make-demos: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


def generate(args) -> int:
    from stack.benchmark.generate import generate_split, parse_shard

    shard = parse_shard(args.shard) if args.shard else None
    generate_split(args.split, args.out, args.tasks, args.scenes_per_task, args.resolution, args.seed,
                   args.workers, args.chunk, track=args.track, shard=shard)
    return 0


def merge(args) -> int:
    from stack.benchmark.generate import merge_shards

    if not args.out:
        raise UserError("--merge needs --out FILE.h5, the merged split")
    merge_shards(args.merge, args.out)
    return 0


def inspect(args, argv=None) -> int:
    from stack.benchmark.contact_sheet import draw_contact_sheet
    from stack.benchmark.generate import summarize_split
    from stack.benchmark.inspection import hue_separation, targetness_check

    with open_dataset(args.inspect) as dataset:
        summary = summarize_split(dataset)
        summary["targetness_check"] = targetness_check(dataset)
        if args.against:
            with open_dataset(args.against) as other:
                summary["hue_separation_from"] = {"file": str(args.against), "min_hue_distance": hue_separation(dataset, other)}
        sheet = args.sheet or args.inspect.with_name(args.inspect.stem + "_sheet.png")
        draw_contact_sheet(dataset, sheet, args.rows)
    summary["contact_sheet"] = str(sheet)
    if args.json:
        from learned.reporting.results import command_line, results_document, tally

        solved = {"nearest_hue_bin_is_target": tally(summary["scenes_solved_by_nearest_hue"], summary["scenes"])}
        document = results_document("inspect-split", command_line("make-demos", argv), {"file": str(args.inspect),
                                    "sheet": str(sheet), "rows": args.rows}, [], solved, summary)
        print(json.dumps(document, indent=2))
    else:
        check = summary.pop("targetness_check")
        for key, value in summary.items():
            print(f"{key}: {value}")
        low, high = check["best_accuracy_ci95"]
        print(f"targetness check (scenes without demos): the reader of {check['best_reader']} picks the target in "
              f"{check['best_accuracy']:.1%} (95% CI {low:.1%}-{high:.1%}) of {check['scenes_scored']} held-out scenes; "
              f"chance {check['chance']:.1%}: {'at chance' if check['at_chance'] else 'NOT at chance'}; "
              f"structure reader {check['structure_reader_accuracy']:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
