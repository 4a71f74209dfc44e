"""`meta-train` and `meta-eval` for the MLMA methods (MLMA-DAML, MLMA-DAML++, ++C only).

    meta-train --method mlma-daml++ --data train.h5 --out runs/mlma --iterations 2000
    meta-train --out runs/mlma --resume            # continues exactly where it stopped
    meta-eval --checkpoint runs/mlma --data test1.h5 --json out/eval.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

from learned.checkpoint import CheckpointError, load_config, load_training_state, load_weights, save_checkpoint
from learned.dataset import DatasetError
from learned.evaluation import SUPPORT_DOMAIN
from learned.maml import InnerLoopConfig
from learned.mlma_daml import MlmaConfig, MlmaDaml
from learned.task_data import TaskData, sample_meta_batch
from learned.train import TrainConfig, evaluate_pairs, meta_loss, pick_device

MLMA_METHODS = ("mlma-daml", "mlma-daml++", "mlma-daml++c")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meta-train", description="Meta-train an MLMA method.")
    parser.add_argument("--method", choices=MLMA_METHODS, default="mlma-daml++")
    parser.add_argument("--n", type=int, default=3, help="attention heads")
    parser.add_argument("--d", type=float, default=0.5, help="decay factor of Eq. 5")
    parser.add_argument("--fixed-kernel", action="store_true", help="the dagger ablation: all kernels 3")
    parser.add_argument("--channels", type=int, default=32)
    parser.add_argument("--data", type=Path)
    parser.add_argument("--val", type=Path, help="a split to report validation success on")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--inner-steps", type=int, default=1)
    parser.add_argument("--inner-lr", type=float, default=1.0)
    parser.add_argument("--first-order", action="store_true")
    parser.add_argument("--save-every", type=int, default=250)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    return parser


def configs_from_args(args) -> tuple[MlmaConfig, TrainConfig, str]:
    data = TaskData.load(args.data)
    model_config = MlmaConfig(
        method=args.method, resolution=data.resolution, num_heads=args.n, decay=args.d,
        fixed_kernel=args.fixed_kernel, channels=args.channels, grid_size=data.grid_size,
    )
    train_config = TrainConfig(
        iterations=args.iterations, batch=args.batch, outer_lr=args.lr, seed=args.seed,
        save_every=args.save_every, validate_every=args.save_every,
        inner=InnerLoopConfig(steps=args.inner_steps, step_size=args.inner_lr, first_order=args.first_order),
    )
    return model_config, train_config, str(args.data)


def load_run(directory: Path) -> tuple[MlmaConfig, TrainConfig, dict]:
    config = load_config(directory)
    if config.get("method") not in MLMA_METHODS:
        raise CheckpointError(f"{directory}: method '{config.get('method')}' is not an MLMA method")
    try:
        model_config = MlmaConfig(**config["model"])
        train = dict(config["train"])
        train["inner"] = InnerLoopConfig(**train["inner"])
        train_config = TrainConfig(**train)
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{directory}: config.json does not describe a run ({error})") from None
    return model_config, train_config, config


def train_main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _train(args)
    except (DatasetError, CheckpointError, ValueError) as error:
        print(f"meta-train: error: {error}", file=sys.stderr)
        return 2


def _train(args) -> int:
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    if args.resume:
        model_config, train_config, saved = load_run(args.out)
        data_path, val_path = Path(saved["data"]), Path(saved["val"]) if saved.get("val") else None
    else:
        if args.data is None:
            raise ValueError("--data is required for a new run")
        if args.out.exists() and any(args.out.iterdir()):
            raise ValueError(f"{args.out} is not empty; use --resume or another --out")
        model_config, train_config, data_path = configs_from_args(args)
        data_path, val_path = Path(data_path), args.val
    device = pick_device(args.device)
    torch.manual_seed(train_config.seed)
    rng = np.random.default_rng(train_config.seed)
    data = TaskData.load(data_path)
    val = TaskData.load(val_path) if val_path else None
    if data.resolution != model_config.resolution:
        raise ValueError(f"{data_path} is {data.resolution} px, the run expects {model_config.resolution}")
    model = MlmaDaml(model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.outer_lr)
    step = 0
    if args.resume:
        load_weights(args.out, model)
        step = load_training_state(args.out, optimizer, rng)
    run_config = {
        "method": model_config.method, "model": dataclasses.asdict(model_config),
        "train": dataclasses.asdict(train_config), "data": str(data_path),
        "val": str(val_path) if val_path else None, "device_of_last_run": str(device),
    }
    writer = SummaryWriter(str(args.out / "tensorboard"))
    domain = train_config.support_domain
    progress = tqdm(total=train_config.iterations, initial=step, desc=model_config.method, unit="it")
    while step < train_config.iterations:
        batch = sample_meta_batch(data, rng, train_config.batch, domain, device)
        loss = meta_loss(model, batch, train_config.inner)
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
                rates = evaluate_pairs(model, val, pairs, SUPPORT_DOMAIN[val.split], train_config.inner, device)
                for head, rate in rates.items():
                    writer.add_scalar(f"validation/success_{head}", rate, step)
                    progress.write(f"step {step}: validation success ({head} head) {rate:.3f}")
                # RUN/best keeps the weights with the best validation success so far.
                score = max(rates.values())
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
    return max(json.loads(path.read_text())["validation"].values())


def eval_main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="meta-eval", description="Offline success of a checkpoint on a split.")
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--limit", type=int)
    parser.add_argument("--device", default="auto")
    args = parser.parse_args(argv)
    try:
        model_config, train_config, _ = load_run(args.checkpoint)
        device = pick_device(args.device)
        model = MlmaDaml(model_config).to(device)
        load_weights(args.checkpoint, model)
        data = TaskData.load(args.data)
        if data.resolution != model_config.resolution:
            raise ValueError(f"{args.data} is {data.resolution} px; the checkpoint expects {model_config.resolution}")
        pairs = data.pairs[: args.limit]
        rates = evaluate_pairs(model, data, pairs, SUPPORT_DOMAIN[data.split], train_config.inner, device)
    except (DatasetError, CheckpointError, ValueError) as error:
        print(f"meta-eval: error: {error}", file=sys.stderr)
        return 2
    summary = {"checkpoint": str(args.checkpoint), "data": str(args.data), "split": data.split,
               "method": model_config.method, "pairs": len(pairs), "success": rates}
    print(json.dumps(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(train_main())
