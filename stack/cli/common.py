"""Options shared by the commands that build a goal predictor (pick-to-bin, eval-offline)."""

from __future__ import annotations

import argparse
from pathlib import Path

from learned.predictors.interface import GoalPredictor
from learned.predictors.registry import make_goal_predictor
from learned.runtime import reuse_freed_memory
from perception.errors import UserError


def add_predictor_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--checkpoint and --head (on a parser or an argument group), which predictor_from_args passes on."""
    parser.add_argument("--checkpoint", type=Path,
                        help="checkpoint (run directory) of a learned predictor (default: the shipped one, where "
                             "the predictor has one)")
    # Literal names: learned.training.train (GRID_READINGS) would import torch before --help.
    parser.add_argument("--head", choices=("F", "C", "C-peak"),
                        help="which head predicts (a meta-learned model's F or C; C-peak: a grid head or hue-histogram "
                             "read at its peak centroid, not Eq. 11's argmax cell centre; default: C where the "
                             "model has it, else F)")
    parser.add_argument("--predictor-option", action="append", default=[], metavar="NAME=VALUE",
                        help="any other option of the predictor, e.g. data=train.h5 for constant or seed=3 for random; "
                             "VALUE is read as YAML (3, 0.5, [0.4, 0.0, 0.08], text); repeatable")


def predictor_options(pairs: list[str]) -> dict:
    """NAME=VALUE strings -> keyword arguments, each VALUE read as YAML."""
    import yaml

    options = {}
    for pair in pairs:
        name, separator, text = pair.partition("=")
        if not separator or not name.isidentifier():
            raise UserError(f"--predictor-option {pair!r}: expected NAME=VALUE")
        try:
            options[name] = yaml.safe_load(text) if text else ""
        except yaml.YAMLError:
            raise UserError(f"--predictor-option {pair!r}: VALUE is not YAML") from None
    return options


def predictor_from_args(args) -> GoalPredictor:
    """The predictor named by --predictor, with --checkpoint, --head and --predictor-option when
    given. The process keeps freed tensor memory for reuse (learned.runtime), which speeds a
    learned predictor's adaptation."""
    reuse_freed_memory()
    kwargs = predictor_options(getattr(args, "predictor_option", []))
    if args.checkpoint:
        kwargs["checkpoint"] = args.checkpoint
    if args.head:
        kwargs["head"] = args.head
    return make_goal_predictor(args.predictor, **kwargs)
