"""`train-colour-corrector`: trains the demo colour corrector on every demo of a training split
(learned.training.colour_corrector), checkpointing as it goes; `--resume` continues a run exactly.

    train-colour-corrector --data data64/train.h5 --validation data64/val.h5 \\
        --out out/colour_corrector --iterations 6000 --batch 32 --seed 0
    train-colour-corrector --config configs/colour_corrector.yaml --out out/colour_corrector  # the shipped one's

Precedence: the defaults, then --config FILE, then the options given here."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learned.config import HelpFormatter, add_options, given_options, load_file, merged
from learned.training.colour_corrector import CorrectorTrainConfig, resumed_config, train_corrector
from learned.training.train import TrainingDiverged
from learned.cli.messages import run_command
from perception.errors import UserError

# What --resume takes from the command line; the rest is the run's own.
RESUMABLE_OPTIONS = ("save_every", "validation")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="train-colour-corrector", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--config", type=Path, metavar="FILE.yaml",
                        help="a training config (the fields of CorrectorTrainConfig); the options given here override it")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory (required)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out exactly where it stopped (only --save-every and --validation apply)")
    parser.add_argument("--device", default="auto", help="torch device; auto picks cuda when present")
    parser.add_argument("--json", type=Path, help="write the validation report here too (default: none)")
    add_options(parser.add_argument_group("training"), CorrectorTrainConfig)
    return parser


def config_from_args(args) -> CorrectorTrainConfig:
    given = given_options(args, CorrectorTrainConfig)
    if args.resume:
        if args.config:
            raise UserError("--resume continues the run's own config; --config does not apply")
        return merged(resumed_config(args.out), {k: v for k, v in given.items() if k in RESUMABLE_OPTIONS})
    config = CorrectorTrainConfig()
    if args.config:
        config = merged(config, load_file(CorrectorTrainConfig, args.config))
    return merged(config, given)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        report = train_corrector(config_from_args(args), args.out, resume=args.resume, device=args.device)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(report, indent=2))

    return run_command("train-colour-corrector", body, faults=(TrainingDiverged, OSError))


if __name__ == "__main__":
    sys.exit(main())
