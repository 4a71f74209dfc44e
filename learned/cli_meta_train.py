"""`meta-train` for every registered method (`meta-train --list-methods`).

    meta-train --method mlma-daml++ --data train.h5 --out runs/mlma --iterations 2000
    meta-train --out runs/mlma --resume            # continues exactly where it stopped
    meta-train --out runs/mlma --resume --iterations 4000   # ... and on to 4000 iterations
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

from learned.checkpoint import (
    CheckpointError,
    load_config,
    load_training_state,
    load_weights,
    save_checkpoint,
)
from learned.dataset import DatasetError
from learned.evaluation import SUPPORT_DOMAIN
from learned.maml import InnerLoopConfig
from learned.meta_method import (
    METHODS,
    MetaModel,
    build_model,
    config_fields_of,
    method_entry,
    method_names,
)
from learned.task_data import ENHANCEMENTS, TaskData, enhance_images, sample_meta_batch
from learned.train import TrainConfig, evaluate_pairs, meta_loss, pick_device, selection_score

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
    parser.add_argument("--out", type=Path, required=True)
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


def model_options(method: str, options: list[str]) -> dict:
    """FIELD=VALUE strings -> config fields, each converted to its field's type."""
    types = {f.name: f.type for f in dataclasses.fields(method_entry(method).config_type)}
    parsed = {}
    for option in options:
        name, separator, text = option.partition("=")
        if not separator or name not in types or name == "method":
            raise ValueError(f"--model-option {option!r}: expected FIELD=VALUE with FIELD one of {sorted(set(types) - {'method'})}")
        kind = types[name] if isinstance(types[name], str) else types[name].__name__
        if kind == "bool":
            if text.lower() not in ("true", "false"):
                raise ValueError(f"--model-option {option!r}: {name} is true or false")
            parsed[name] = text.lower() == "true"
        else:
            parsed[name] = {"int": int, "float": float}.get(kind, str)(text)
    return parsed


def load_run(directory: Path) -> tuple[MetaModel, TrainConfig, dict]:
    """The untrained model a run describes (load_weights fills it), its training config and
    the raw config.json."""
    config = load_config(directory)
    method = config.get("method")
    if method not in method_names():
        raise CheckpointError(f"{directory}: unknown method '{method}' (known: {', '.join(method_names())})")
    try:
        model_fields = {k: v for k, v in config["model"].items() if k != "method"}
        model = build_model(method, **model_fields)
        train = dict(config["train"])
        train["inner"] = InnerLoopConfig(**train["inner"])
        train_config = TrainConfig(**train)
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{directory}: config.json does not describe a run ({error})") from None
    return model, train_config, config


def train_main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_methods:
        for name in method_names():
            print(f"{name:18s} {METHODS[name].description}")
        return 0
    try:
        return _train(args)
    except (DatasetError, CheckpointError, ValueError) as error:
        print(f"meta-train: error: {error}", file=sys.stderr)
        return 2


def _train(args) -> int:
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    if args.resume:
        _, train_config, saved = load_run(args.out)
        saved_data = saved["data"] if isinstance(saved["data"], list) else [saved["data"]]
        data_paths = [Path(p) for p in saved_data]
        val_path = Path(saved["val"]) if saved.get("val") else None
        fields = {k: v for k, v in saved["model"].items() if k != "method"}
        method = saved["method"]
        if args.iterations:
            train_config = dataclasses.replace(train_config, iterations=args.iterations)
    else:
        if args.data is None:
            raise ValueError("--data is required for a new run")
        if args.out.exists() and any(args.out.iterdir()):
            raise ValueError(f"{args.out} is not empty; use --resume or another --out")
        data_paths, val_path, method = list(args.data), args.val, args.method
    data = TaskData.load_all(data_paths)
    if not args.resume:
        fields, train_config = configs_from_args(args, data)
    device = pick_device(args.device)
    torch.manual_seed(train_config.seed)
    rng = np.random.default_rng(train_config.seed)
    model = build_model(method, **fields).to(device)
    model_config = model.config
    if data.resolution != model_config.resolution:
        raise ValueError(f"{data_paths[0]} is {data.resolution} px, the run expects {model_config.resolution}")
    if not data.has_demo[train_config.support_domain].any():
        raise ValueError(f"{method} trains on {train_config.support_domain} demos; the data has none")
    val = TaskData.load(val_path) if val_path else None
    val_domain = SUPPORT_DOMAIN[val.split] if val else None
    if val is not None and model.needs_demo_actions and val_domain != "robot":
        raise ValueError(f"{method} adapts from a robot demo's actions: validate on a split of robot demos (test3)")
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.outer_lr)
    step = 0
    if args.resume:
        load_weights(args.out, model)
        step = load_training_state(args.out, optimizer, rng)
    run_config = {
        "method": model_config.method, "model": dataclasses.asdict(model_config), "heads": list(model.output_heads),
        "train": dataclasses.asdict(train_config), "data": [str(p) for p in data_paths],
        "val": str(val_path) if val_path else None, "device_of_last_run": str(device),
    }
    writer = SummaryWriter(str(args.out / "tensorboard"))
    domain = train_config.support_domain
    progress = tqdm(total=train_config.iterations, initial=step, desc=model_config.method, unit="it")
    while step < train_config.iterations:
        batch = sample_meta_batch(data, rng, train_config.batch, domain, device)
        if train_config.enhance_images:
            batch = enhance_images(batch, rng, train_config.enhance_fraction, train_config.enhance_kinds)
        loss = meta_loss(model, batch, train_config.inner, model_config.cl_loss)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        step += 1
        progress.update(1)
        progress.set_postfix(loss=f"{loss.item():.3f}")
        writer.add_scalar("loss/outer", loss.item(), step)
        if step % train_config.save_every == 0 or step == train_config.iterations:
            if val is not None:
                pairs = val.pairs[: train_config.validation_pairs]
                rates = evaluate_pairs(model, val, pairs, val_domain, train_config.inner, device)
                for head, rate in rates.items():
                    writer.add_scalar(f"validation/success_{head}", rate, step)
                    progress.write(f"step {step}: validation success ({head} head) {rate:.3f}")
                # RUN/best keeps the weights with the best validation success so far.
                score = selection_score(rates)
                if score > best_score(args.out):
                    save_checkpoint(args.out / "best", {**run_config, "validation": rates, "step": step}, model)
            save_checkpoint(args.out, run_config, model, optimizer, step, rng)
    progress.close()
    writer.close()
    return 0


def best_score(run_directory: Path) -> float:
    path = run_directory / "best" / "config.json"
    if not path.is_file():
        return -1.0
    return selection_score(json.loads(path.read_text())["validation"])


if __name__ == "__main__":
    sys.exit(train_main())
