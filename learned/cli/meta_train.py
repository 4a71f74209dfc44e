"""`meta-train` for every registered method (`meta-train --list-methods`).

    meta-train --method mlma-daml++ --data train.h5 --out runs/mlma --iterations 2000
    meta-train --out runs/mlma --resume            # continues exactly where it stopped
    meta-train --out runs/mlma --resume --iterations 4000   # ... and on to 4000 iterations
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.data.dataset import DatasetError
from learned.data.task_data import ENHANCEMENTS, TaskData
from learned.methods.registry import config_fields_of, method_description, method_entry, method_names
from learned.training.checkpoint import CheckpointError
from learned.training.maml import InnerLoopConfig
from learned.training.runs import RunSpec, model_options, resume_spec, train_run
from learned.training.train import TrainConfig

# The MLMA methods adapt only their target prototypes, whose inner gradient is divided by the
# size of AO_k: a step of 50 (not the paper's 1e-4 over all weights) lets one step carry them
# most of the way to the demo's descriptor (validation C 83% at 50 and 82% at 200 alike).
# The others adapt all policy weights with MIL's step, 0.005.
DEFAULT_INNER_LR = {"mlma": 50.0, "other": 0.005}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meta-train", description="Meta-train a goal-prediction method.")
    parser.add_argument("--method", choices=method_names(), default="mlma-daml++")
    parser.add_argument("--list-methods", action="store_true", help="print the methods and exit")
    parser.add_argument("--n", type=int, help="attention heads (MLMA methods; default 3)")
    parser.add_argument("--d", type=float, help="decay factor of Eq. 5 (MLMA methods; default 0.5)")
    parser.add_argument("--channels", type=int, default=32)
    parser.add_argument("--model-option", action="append", default=[], metavar="FIELD=VALUE",
                        help="set any field of the method's config (e.g. hue_bins=0); repeatable")
    parser.add_argument("--data", type=Path, nargs="+", help="train split file(s) of one resolution")
    parser.add_argument("--val", type=Path, help="a split to report validation success on")
    parser.add_argument("--out", type=Path, help="the run directory (required to train)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, help=f"default {TrainConfig.iterations}; with --resume, extends the run to this many")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--inner-steps", type=int, default=1)
    parser.add_argument("--inner-lr", type=float, help="inner step size (default: 50 for MLMA, 0.005 otherwise)")
    parser.add_argument("--first-order", action="store_true")
    parser.add_argument("--enhance-images", action="store_true",
                        help="the paper's image enhancement on support demos: noise or an RGB transformation at Test Set 2's levels")
    parser.add_argument("--enhance-fraction", type=float, default=0.8, help="the fraction of support demos enhanced")
    parser.add_argument("--enhance-kinds", default=",".join(ENHANCEMENTS),
                        help=f"comma-separated enhancements to draw from (default: all of {', '.join(ENHANCEMENTS)})")
    parser.add_argument("--save-every", type=int, default=250, help="checkpoint and validate every N iterations")
    parser.add_argument("--validation-pairs", type=int, default=64, help="pairs of --val scored at each validation")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    return parser


def configs_from_args(args, data: TaskData) -> tuple[dict, TrainConfig]:
    fields = {"resolution": data.resolution, "grid_size": data.grid_size, "channels": args.channels}
    for flag, field in (("n", "num_heads"), ("d", "decay")):
        value = getattr(args, flag)
        if value is not None:
            if field not in config_fields_of(args.method):
                raise ValueError(f"--{flag} applies to the MLMA methods, not '{args.method}'")
            fields[field] = value
    fields.update(model_options(args.method, args.model_option))
    inner_lr = args.inner_lr
    if inner_lr is None:
        inner_lr = DEFAULT_INNER_LR["mlma" if args.method.startswith("mlma") else "other"]
    train_config = TrainConfig(
        iterations=args.iterations or TrainConfig.iterations, batch=args.batch, outer_lr=args.lr, seed=args.seed,
        support_domain=method_entry(args.method).model_type.training_domain, save_every=args.save_every,
        validation_pairs=args.validation_pairs, enhance_images=args.enhance_images,
        enhance_fraction=args.enhance_fraction, enhance_kinds=args.enhance_kinds.split(","),
        inner=InnerLoopConfig(steps=args.inner_steps, step_size=inner_lr, first_order=args.first_order),
    )
    return fields, train_config


def train_main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_methods:
        for name in method_names():
            print(f"{name:18s} {method_description(name)}")
        return 0
    try:
        if args.out is None:
            raise ValueError("--out RUN_DIR is required (the run's directory)")
        if args.resume:
            spec = resume_spec(args.out, args.iterations)
        else:
            if args.data is None:
                raise ValueError("--data is required for a new run")
            if args.out.exists() and any(args.out.iterdir()):
                raise ValueError(f"{args.out} is not empty; use --resume or another --out")
            data = TaskData.load_all(list(args.data))
            fields, train_config = configs_from_args(args, data)
            spec = RunSpec(args.method, fields, train_config, list(args.data), args.val)
            train_run(spec, args.out, device=args.device, data=data)
            return 0
        train_run(spec, args.out, resume=True, device=args.device)
        return 0
    except (DatasetError, CheckpointError, ValueError) as error:
        print(f"meta-train: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(train_main())
