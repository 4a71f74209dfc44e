"""Is a bin's shape and floor pattern in a trained MLMA run's features, and does it matter how
they are read? Probes on the frozen fused conv channels of F_k (MlmaDaml._fused_conv) of the
query frames: each bin in view, read at its grid cell in five ways, classified by a probe
trained (Adam, full batch, standardised inputs) on the bins of a train split and scored on the
bins of another split:
- cell mean: the channels averaged over the cell (what attribute supervision reads);
- cell max: their maximum over the cell;
- 3 x 3 cells: the averages of the cell and its eight neighbours, concatenated (the layout
  around the bin);
- cell locations: every F_k location of the cell, concatenated (the layout inside it);
- MLP on cell mean: one hidden layer of 128 ReLUs on the cell mean.
The first four probes are linear. If every reading scores alike on the test bins, what is
missing is in the features, not in how a bin is pooled from them. Prints a results document
(docs/results_schema.md).

    .venv/bin/python bench/probe_frozen_features.py --checkpoint runs/conjunction/RUN \\
        --train data64/conjunction_train.h5 --test data64/conjunction_val.h5 --out FILE.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from json_report import bench_document, emit
from mlma_run import load_mlma_run
from torch import nn

from learned.config import HelpFormatter
from learned.data.task_data import TaskData, to_images
from learned.methods.mlma_daml import MlmaDaml
from perception.errors import UserError
from perception.bin_attributes import PATTERNS, SHAPES

READINGS = ("cell mean", "cell max", "3 x 3 cells", "cell locations", "MLP on cell mean")


@torch.no_grad()
def bin_readings(model: MlmaDaml, data: TaskData, limit: int) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Each reading of every bin in view in the first `limit` query frames, and the bins'
    shape and pattern indices (bins x 2)."""
    m = model.config.grid_size
    readings = {name: [] for name in READINGS[:4]}
    labels = []
    for index in range(min(limit, len(data.queries))):
        maps = model._fused_conv(to_images(data.queries[index][None], "cpu"))[0]  # C x S x S
        side = maps.shape[-1]
        k = side // m  # locations a cell is wide
        padded = nn.functional.pad(maps, (k, k, k, k))
        for cell, attributes in zip(data.bin_cells["query"][index], data.bin_attributes[index]):
            if cell < 0 or (attributes < 0).any():
                continue
            row, col = divmod(int(cell), m)
            block = maps[:, k * row:k * (row + 1), k * col:k * (col + 1)]
            around = padded[:, k * row:k * (row + 3), k * col:k * (col + 3)]
            readings["cell mean"].append(block.mean((1, 2)))
            readings["cell max"].append(block.amax((1, 2)))
            readings["3 x 3 cells"].append(nn.functional.avg_pool2d(around[None], k)[0].flatten())
            readings["cell locations"].append(block.flatten())
            labels.append(torch.as_tensor(attributes))
    if not labels:
        raise UserError(f"no labelled bin in view in the {data.split} split (a conjunction-track split?)")
    return {name: torch.stack(rows) for name, rows in readings.items()}, torch.stack(labels).long()


def fit(probe: nn.Module, x_train, y_train, x_test, y_test, steps: int) -> dict:
    mean, scale = x_train.mean(0), x_train.std(0) + 1e-6
    optimiser = torch.optim.Adam(probe.parameters(), 1e-2, weight_decay=1e-4)
    for _ in range(steps):
        optimiser.zero_grad()
        nn.functional.cross_entropy(probe((x_train - mean) / scale), y_train).backward()
        optimiser.step()
    with torch.no_grad():
        return {"train_accuracy": float((probe((x_train - mean) / scale).argmax(1) == y_train).float().mean()),
                "test_accuracy": float((probe((x_test - mean) / scale).argmax(1) == y_test).float().mean())}


def probe_run(model: MlmaDaml, train: TaskData, test: TaskData, queries: int, steps: int, seed: int) -> list[dict]:
    x_train, y_train = bin_readings(model, train, queries)
    x_test, y_test = bin_readings(model, test, len(test.queries))
    channels = model.config.channels
    records = []
    for column, (attribute, classes) in enumerate((("shape", len(SHAPES)), ("pattern", len(PATTERNS)))):
        majority = float(np.bincount(y_test[:, column].numpy()).max() / len(y_test))
        for name in READINGS:
            torch.manual_seed(seed)
            source = "cell mean" if name == "MLP on cell mean" else name
            width = x_train[source].shape[1]
            probe = (nn.Sequential(nn.Linear(channels, 128), nn.ReLU(), nn.Linear(128, classes))
                     if name == "MLP on cell mean" else nn.Linear(width, classes))
            records.append({"attribute": attribute, "reading": name, "train_bins": len(y_train),
                            "test_bins": len(y_test), "majority_class": majority,
                            **fit(probe, x_train[source], y_train[:, column], x_test[source], y_test[:, column], steps)})
    return records


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    parser.add_argument("--checkpoint", type=Path, nargs="+", required=True, help="MLMA run folder(s) (required)")
    parser.add_argument("--train", type=Path, required=True, help="the split the probes train on (required)")
    parser.add_argument("--test", type=Path, required=True, help="the split they are scored on (required)")
    parser.add_argument("--queries", type=int, default=600, help="query frames of --train read")
    parser.add_argument("--steps", type=int, default=1500, help="Adam steps of each probe")
    parser.add_argument("--seed", type=int, default=0, help="seed of each probe's initialisation")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        train, test = TaskData.load(args.train), TaskData.load(args.test)
    except (UserError, OSError) as error:
        print(f"probe_frozen_features: {error}", file=sys.stderr)
        return 2
    records = []
    for run in args.checkpoint:
        try:
            model, _, _ = load_mlma_run(run)
        except UserError as error:
            print(f"probe_frozen_features: {error}", file=sys.stderr)
            return 2
        for data in (train, test):
            if (data.resolution, data.grid_size) != (model.config.resolution, model.config.grid_size):
                print(f"probe_frozen_features: {run} reads {model.config.resolution} px frames on a {model.config.grid_size} "
                      f"x {model.config.grid_size} grid; the {data.split} split is {data.resolution} px, grid "
                      f"{data.grid_size}", file=sys.stderr)
                return 2
        if (model.config.resolution // 4) % model.config.grid_size:
            print(f"probe_frozen_features: {run}'s grid does not divide its feature map", file=sys.stderr)
            return 2
        try:
            records += [{"run": str(run), **record}
                        for record in probe_run(model, train, test, args.queries, args.steps, args.seed)]
        except UserError as error:
            print(f"probe_frozen_features: {error}", file=sys.stderr)
            return 2
    settings = {"train": str(args.train), "test": str(args.test), "queries": args.queries, "steps": args.steps,
                "seed": args.seed, "threads": args.threads}
    emit(bench_document("frozen-feature-probe", settings, records), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
