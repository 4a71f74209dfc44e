"""`meta-train` for every registered method (`meta-train --list-methods`).

    meta-train --method mlma-daml++ --data train.h5 --out runs/mlma --iterations 2000
    meta-train --config configs/shipped.yaml --out runs/shipped   # a run config from a file
    meta-train --config configs/table.yaml --method daml --data data128/train.h5 --out runs/daml
    meta-train --config configs/table.yaml --method daml --print-config   # the run config, as YAML
    meta-train --config configs/paper_gpu.yaml --check-config  # checks it without training
    torchrun --standalone --nproc_per_node 2 .venv/bin/meta-train --data train.h5 --out runs/r --batch 8
    meta-train --out runs/mlma --resume            # continues exactly where it stopped
    meta-train --out runs/mlma --resume --iterations 4000   # ... and on to 4000 iterations

Precedence: the method's defaults, then --config FILE, then the options given here.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.config import HelpFormatter, add_options, as_mapping, dump_yaml, given_options, load_yaml
from learned.data.dataset import open_dataset
from learned.data.task_data import TaskData
from learned.methods.base import MethodConfig
from learned.methods.registry import (
    DEFAULT_METHOD,
    MLMA_INNER_STEP_SIZE,
    POLICY_INNER_STEP_SIZE,
    config_fields_of,
    method_description,
    method_entry,
    method_names,
)
from learned.training.distributed import check_divides, launched_world
from learned.training.runs import (RunSpec, check_new_run_directory, check_spec, model_options, resume_spec,
                                   spec_from_mappings, train_run)
from learned.training.train import TrainConfig, TrainingDiverged
from learned.cli.messages import run_command
from perception.errors import UserError

# The MLMA methods' own model options: flag -> (MlmaConfig's field, help).
_MLMA_OPTIONS = {"n": ("num_heads", "attention heads n"), "d": ("decay", "decay factor d of Eq. 5")}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meta-train", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--list-methods", action="store_true", help="print the methods and exit")
    parser.add_argument("--config", type=Path, metavar="FILE.yaml",
                        help="a run config (configs/*.yaml; the keys of a run's config.json: method, model, train, "
                             "data, val, device); the options given here override it")
    parser.add_argument("--print-config", action="store_true",
                        help="print the run config the other options give, as YAML for --config, and exit")
    parser.add_argument("--check-config", action="store_true",
                        help="check the run config the other options give without training (the model it builds, "
                             "the meta-batch over the ranks, the data files when present, one meta-gradient of one "
                             "random task on CPU) and print what it found as YAML; exit 2 if it cannot run")
    run = parser.add_argument_group("run")
    run.add_argument("--method", choices=method_names(), help=f"the method to train (default: {DEFAULT_METHOD})")
    run.add_argument("--data", type=Path, nargs="+",
                     help="train split file(s) of one resolution (required for a new run, here or in --config)")
    run.add_argument("--val", type=Path, help="a split to report validation success on (default: none)")
    run.add_argument("--out", type=Path, help="the run directory (required)")
    run.add_argument("--resume", action="store_true",
                     help="continue the run in --out with its own config (only --iterations and --device apply)")
    run.add_argument("--device", help="torch device; auto picks cuda when present (default: auto)")
    model = parser.add_argument_group("model", "fields of the method's config; resolution and grid size are the data's")
    model.add_argument("--channels", type=int, help=f"conv channels (default: {MethodConfig.channels})")
    mlma_defaults = method_entry(DEFAULT_METHOD).config_type()
    for flag, (field, text) in _MLMA_OPTIONS.items():
        default = getattr(mlma_defaults, field)
        model.add_argument(f"--{flag}", type=type(default), help=f"{text}, MLMA methods only (default: {default})")
    model.add_argument("--model-option", action="append", default=[], metavar="FIELD=VALUE",
                       help="set any field of the method's config (e.g. hue_bins=0); repeatable")
    train = parser.add_argument_group("training", "learned.training.train.TrainConfig and its inner loop")
    add_options(train, TrainConfig, default_notes={
        "inner.step_size": f"the method's: {MLMA_INNER_STEP_SIZE:g} for mlma-*, {POLICY_INNER_STEP_SIZE:g} for the others"})
    return parser


def _given_mapping(args, file: dict) -> dict:
    """The run config fields given on the command line, as a mapping over the file's."""
    given: dict = {"train": given_options(args, TrainConfig)}
    for name in ("method", "val", "device"):
        if getattr(args, name) is not None:
            given[name] = str(getattr(args, name))
    if args.data is not None:
        given["data"] = [str(path) for path in args.data]
    method = args.method or file.get("method") or DEFAULT_METHOD
    model = {}
    if args.channels is not None:
        model["channels"] = args.channels
    for flag, (field, _) in _MLMA_OPTIONS.items():
        value = getattr(args, flag)
        if value is not None:
            if field not in config_fields_of(method):
                raise UserError(f"--{flag} applies to the MLMA methods, not '{method}'")
            model[field] = value
    model.update(model_options(method, args.model_option))
    if model:
        given["model"] = model
    return given


def spec_from_args(args) -> RunSpec:
    """The spec of a new run: the method's defaults, then --config, then the options given."""
    file = load_yaml(args.config) if args.config else {}
    return spec_from_mappings(file, _given_mapping(args, file), where=(str(args.config), "command line"))


def new_run_spec(args) -> tuple[RunSpec, TaskData | None]:
    """spec_from_args, and the run's data (which sets the model's input size); with
    loader_workers, only the first file's attributes are read (the batches stream)."""
    spec = spec_from_args(args)
    if not spec.data:
        raise UserError("--data is required for a new run (or 'data' in --config)")
    if spec.train.loader_workers:
        with open_dataset(spec.data[0]) as dataset:
            resolution, grid_size = int(dataset.attrs["resolution"]), int(dataset.attrs["grid_size"])
        data = None
    else:
        data = TaskData.load_all(list(spec.data))
        resolution, grid_size = data.resolution, data.grid_size
    spec.model = {"resolution": resolution, "grid_size": grid_size, **spec.model}
    return spec, data


def train_main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_methods:
        for name in method_names():
            print(f"{name:18s} {method_description(name)}")
        return 0
    def body() -> int:
        if args.print_config:
            print(dump_yaml(as_mapping(spec_from_args(args))), end="")
            return 0
        if args.check_config:
            print(dump_yaml(check_spec(spec_from_args(args))), end="")
            return 0
        if args.out is None:
            raise UserError("--out RUN_DIR is required (the run's directory)")
        world = launched_world()  # torchrun's ranks, or one process
        if args.resume:
            if args.config:
                raise UserError("--resume continues the run's own config; --config does not apply")
            given = given_options(args, TrainConfig)
            ignored = sorted(set(given) - {"iterations"})
            if ignored:
                print(f"meta-train: note: --resume keeps the run's own {', '.join(ignored)}", file=sys.stderr)
            spec = resume_spec(args.out, given.get("iterations"))
            check_divides(spec.train.batch, world.size)
            train_run(spec, args.out, resume=True, device=args.device)
            return 0
        check_new_run_directory(args.out)  # before the data is loaded
        check_divides(spec_from_args(args).train.batch, world.size)
        spec, data = new_run_spec(args)
        train_run(spec, args.out, data=data)
        return 0

    return run_command("meta-train", body, faults=(TrainingDiverged, OSError))

if __name__ == "__main__":
    sys.exit(train_main())
