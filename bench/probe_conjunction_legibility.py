"""Can a bin's shape and floor pattern be read at all from a split's frames? A supervised
probe, no meta-learning: a small CNN classifies the shape and, separately, the pattern of
crops centred on each bin (its centre projected with the camera's K and X_WC), trained on the
train split's bins and scored on a test split's. The test split's hues are held out of
training and a bin's colour is drawn independently of its shape and pattern, so a probe that
scores above the majority class on test1 reads the outline and the floor, not the hue (a
per-channel gain on the training crops also keeps it from keying on exact RGB values).
Prints a results document (docs/results_schema.md); docs/results.md quotes the two records
beside the learned rows of the conjunction track.

    .venv/bin/python bench/probe_conjunction_legibility.py --train data64/conjunction_train.h5 \\
        --test data64/conjunction_test1.h5 --frame query --out results/bench/legibility_64px_query.json
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np
import torch
from json_report import bench_document, emit
from torch import nn

from learned.config import HelpFormatter
from learned.data.dataset import open_dataset
from perception.calibration import CameraCalibration
from stack.benchmark.conjunction import PATTERNS, SHAPES

# The bins' centres are projected at half their height: the middle of what the camera sees of them.
FRAMES = {"query": ("query_frame", "robot"), "demo": ("human_frames", "human")}


def bin_crops(path: Path, frame: str, half: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Crops (N x 3 x 2 half x 2 half in [0, 1]) around every bin in view in `frame` of each
    episode (a demo: its first frame), with each bin's shape and pattern index."""
    key, camera = FRAMES[frame]
    crops, shapes, patterns = [], [], []
    with open_dataset(path) as dataset:
        for index in range(len(dataset)):
            episode = dataset.episode(index)
            if key not in episode or f"{camera}_camera_K" not in episode:
                continue
            image = episode[key][0] if episode[key].ndim == 4 else episode[key]
            height, width = image.shape[:2]
            calibration = CameraCalibration(episode[f"{camera}_camera_K"], episode[f"{camera}_camera_X_WC"], width, height)
            padded = np.pad(image, ((half, half), (half, half), (0, 0)))
            for pose, size, shape, pattern in zip(episode["bins_pose"], episode["bins_size"], episode["bins_shape"],
                                                  episode["bins_pattern"]):
                u, v = np.round(calibration.world_to_pixel(np.array([pose[0], pose[1], size[2] / 2]))).astype(int)
                if not (0 <= u < width and 0 <= v < height):
                    continue
                crops.append(padded[v : v + 2 * half, u : u + 2 * half])
                shapes.append(SHAPES.index(str(shape)))
                patterns.append(PATTERNS.index(str(pattern)))
    if not crops:
        raise SystemExit(f"{path}: no bin in view in any {frame} frame (is it a conjunction-track split?)")
    images = torch.tensor(np.stack(crops)).permute(0, 3, 1, 2).float() / 255
    return images, torch.tensor(shapes), torch.tensor(patterns)


def probe_network(half: int, classes: int) -> nn.Module:
    return nn.Sequential(
        nn.Conv2d(3, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2), nn.Flatten(),
        nn.Linear(64 * (half // 2) ** 2, 64), nn.ReLU(), nn.Linear(64, classes),
    )


def probe(train: tuple, test: tuple, half: int, classes: int, epochs: int, seed: int) -> dict:
    """Accuracy on the test crops (and on 2000 training crops) after `epochs` of Adam."""
    torch.manual_seed(seed)
    (x_train, y_train), (x_test, y_test) = train, test
    model = probe_network(half, classes)
    optimizer = torch.optim.Adam(model.parameters(), 1e-3)
    for _ in range(epochs):
        order = torch.randperm(len(x_train))
        for start in range(0, len(order), 128):
            batch = order[start : start + 128]
            jitter = 0.8 + 0.4 * torch.rand(len(batch), 3, 1, 1)  # per-channel gain: the hue moves
            loss = nn.functional.cross_entropy(model(x_train[batch] * jitter), y_train[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    model.eval()
    with torch.no_grad():
        accuracy = float((model(x_test).argmax(1) == y_test).float().mean())
        fit = float((model(x_train[:2000]).argmax(1) == y_train[:2000]).float().mean())
    majority = float(np.bincount(y_test.numpy()).max() / len(y_test))
    # The values the splits hold (train and test1 hold four of each attribute's five; the fifth
    # is test4's held-out value): chance is one in that many.
    present = sorted(set(y_train.tolist()) | set(y_test.tolist()))
    return {"test_accuracy": accuracy, "train_accuracy": fit, "majority_class": majority, "values_present": len(present)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--train", type=Path, required=True, help="a conjunction-track train split (required)")
    parser.add_argument("--test", type=Path, required=True, help="a conjunction-track test split (required)")
    parser.add_argument("--frame", choices=sorted(FRAMES), default="query",
                        help="the robot camera's query frame, or the first frame of the human demo")
    parser.add_argument("--half", type=int, default=8, help="half the crop's side, pixels")
    parser.add_argument("--epochs", type=int, default=15, help="training epochs of each probe")
    parser.add_argument("--seed", type=int, default=0, help="seed of the probes' initialisation and batches")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    x_train, shape_train, pattern_train = bin_crops(args.train, args.frame, args.half)
    x_test, shape_test, pattern_test = bin_crops(args.test, args.frame, args.half)
    records = [
        {"attribute": "shape", "classes": len(SHAPES), "train_crops": len(x_train), "test_crops": len(x_test),
         **probe((x_train, shape_train), (x_test, shape_test), args.half, len(SHAPES), args.epochs, args.seed)},
        {"attribute": "pattern", "classes": len(PATTERNS), "train_crops": len(x_train), "test_crops": len(x_test),
         **probe((x_train, pattern_train), (x_test, pattern_test), args.half, len(PATTERNS), args.epochs, args.seed)},
    ]
    settings = {"train": str(args.train), "test": str(args.test), "frame": args.frame, "half": args.half,
                "epochs": args.epochs, "seed": args.seed, "threads": args.threads,
                "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__}}
    emit(bench_document("conjunction-legibility", settings, records), args.out)


if __name__ == "__main__":
    main()
