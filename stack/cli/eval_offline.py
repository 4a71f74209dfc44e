"""`eval-offline`: a goal predictor's offline success on a split (within 8 cm of the target
bin's centre), from the stored demonstrations and queries."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from learned.config import HelpFormatter
from learned.data.dataset import open_dataset
from learned.training.evaluation import check_limit, evaluate_offline
from learned.reporting.attributes import attributes_line, chosen_bin_attributes
from learned.reporting.results import OVERALL, command_line, results_document, tally_records, write_document
from stack.cli.common import add_predictor_options, predictor_from_args, predictor_options
from learned.cli.messages import run_command


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eval-offline", description=__doc__, formatter_class=HelpFormatter)
    predictor = parser.add_argument_group("predictor")
    predictor.add_argument("--predictor", required=True,
                           help="registry name (pick-to-bin --list-predictors) or module:Class (required)")
    add_predictor_options(predictor)
    scoring = parser.add_argument_group("data and scoring")
    scoring.add_argument("--data", type=Path, required=True, help="a split from make-demos (required)")
    scoring.add_argument("--limit", type=int, help="evaluate only the first N pairs (default: all)")
    scoring.add_argument("--swap-demos", action="store_true",
                         help="the swapped-demo control: show each query the demo of another task of the split")
    scoring.add_argument("--swap-seed", type=int, default=0, help="seed of the swapped-demo draw")
    output = parser.add_argument_group("output")
    output.add_argument("--json", type=Path, help="write the summary and every pair here (default: none)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        check_limit(args.limit)
        predictor = predictor_from_args(args)
        with open_dataset(args.data) as dataset:
            split = dataset.attrs["split"]
            results = evaluate_offline(predictor, dataset, args.limit, swap_demos=args.swap_demos,
                                       swap_seed=args.swap_seed)
            records = [dataclasses.asdict(r) for r in results]
            attributes = chosen_bin_attributes(records, dataset)
        overall = tally_records(records)
        low, high = overall["ci95"]
        swapped = " with swapped demos" if args.swap_demos else ""
        print(f"{args.predictor} on {split}{swapped}: {overall['successes']}/{overall['trials']} "
              f"({100 * overall['rate']:.1f}%, 95% CI {100 * low:.1f}-{100 * high:.1f}%)")
        if attributes is not None:
            print(attributes_line(attributes))
        if args.json:
            settings = {"predictor": args.predictor, "checkpoint": str(args.checkpoint) if args.checkpoint else None,
                        "weights_sha256": getattr(predictor, "weights_sha256", None),
                        "head": getattr(predictor, "head", None), "data": str(args.data), "split": split,
                        "limit": args.limit, "swap_demos": args.swap_demos,
                        "swap_seed": args.swap_seed if args.swap_demos else None,
                        "predictor_options": predictor_options(args.predictor_option)}
            write_document(results_document("eval-offline", command_line("eval-offline", argv), settings, records,
                                            {OVERALL: overall},
                                            {"chosen_bin_attributes": attributes} if attributes else None), args.json)

    return run_command("eval-offline", body)


if __name__ == "__main__":
    sys.exit(main())
