"""`eval-offline`: a goal predictor's offline success on a split (within 8 cm of the target
bin's centre), from the stored demonstrations and queries."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from learned.config import HelpFormatter
from learned.data.dataset import DatasetError, open_dataset
from learned.training.evaluation import evaluate_offline
from learned.reporting.intervals import wilson_interval
from stack.cli.common import add_predictor_options, predictor_from_args


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eval-offline", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--predictor", required=True,
                        help="registry name (pick-to-bin --list-predictors) or module:Class (required)")
    parser.add_argument("--data", type=Path, required=True, help="a split from make-demos (required)")
    parser.add_argument("--limit", type=int, help="evaluate only the first N pairs (default: all)")
    add_predictor_options(parser)
    parser.add_argument("--json", type=Path, help="write the summary and every pair here (default: none)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        predictor = predictor_from_args(args)
        with open_dataset(args.data) as dataset:
            split = dataset.attrs["split"]
            results = evaluate_offline(predictor, dataset, args.limit)
    except (DatasetError, ValueError) as error:
        print(f"eval-offline: error: {error}", file=sys.stderr)
        return 2
    successes = sum(r.success for r in results)
    low, high = wilson_interval(successes, len(results))
    summary = {
        "predictor": args.predictor, "data": str(args.data), "split": split, "pairs": len(results),
        "successes": successes, "success_rate": successes / max(len(results), 1), "success_rate_95ci": [low, high],
    }
    print(f"{args.predictor} on {split}: {successes}/{len(results)} "
          f"({100 * summary['success_rate']:.1f}%, 95% CI {100 * low:.1f}-{100 * high:.1f}%)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary, "pairs": [dataclasses.asdict(r) for r in results]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
