"""Options shared by the commands that build a goal predictor (pick-to-bin, eval-offline)."""

from __future__ import annotations

import argparse
from pathlib import Path

from learned.predictors.interface import GoalPredictor
from learned.predictors.registry import make_goal_predictor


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


def predictor_from_args(args) -> GoalPredictor:
    """The predictor named by --predictor, with --checkpoint and --head when given."""
    kwargs = {"checkpoint": args.checkpoint} if args.checkpoint else {}
    if args.head:
        kwargs["head"] = args.head
    return make_goal_predictor(args.predictor, **kwargs)
