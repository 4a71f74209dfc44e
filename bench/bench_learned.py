"""Benchmark of the learned methods: meta-training throughput (tasks per second, second-order
MAML, batch of tasks) and adapt + predict latency for one demonstration and one query, the
goal system's per-episode cost. Prints a results document
(docs/results_schema.md).

    .venv/bin/python bench/bench_learned.py --resolution 64 --batch 8 --threads 2
    .venv/bin/python bench/bench_learned.py --checkpoint learned/checkpoints/mlma_daml_pp
    .venv/bin/python bench/bench_learned.py --checkpoint learned/checkpoints/mlma_daml_pp \
        --adapt-data data/paper_test1_s0.h5 --methods   # adapt + predict only, also on a split's demos

Adapt + predict is timed on random frames (a demo of pure noise: the noisy-demo path, its
denoising included) and, with --adapt-data, on the first --repeats evaluation pairs of a split
(rendered demos and queries, as the goal system sees them).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path


import numpy as np
import torch
from json_report import OtherLoad, bench_document, emit, machine_settings

from learned.config import HelpFormatter
from learned.predictors.interface import Demonstration, GoalQuery
from learned.predictors.registry import make_goal_predictor
from learned.runtime import reuse_freed_memory
from learned.methods.registry import build_model, method_names
from learned.data.task_data import random_meta_batch
from learned.training.train import TrainConfig, meta_loss


def training_throughput(method: str, resolution: int, batch: int, iterations: int) -> dict:
    torch.manual_seed(0)
    model = build_model(method, resolution=resolution)
    train = TrainConfig.for_method(method)  # what meta-train trains the method with
    optimizer = torch.optim.Adam(model.parameters(), lr=train.outer_lr)
    inner = train.inner
    times = []
    for step in range(iterations + 1):
        data = random_meta_batch(batch, resolution, seed=step)
        start = time.perf_counter()
        loss = meta_loss(model, data, inner)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step:  # the first iteration warms up
            times.append(time.perf_counter() - start)
    seconds = statistics.median(times)
    return {"seconds_per_iteration": seconds, "tasks_per_second": batch / seconds}


def adapt_predict_latency(predictor, resolution: int, repeats: int) -> dict:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (resolution, resolution, 3), dtype=np.uint8)
    K = np.array([[resolution, 0, resolution / 2], [0, resolution, resolution / 2], [0, 0, 1.0]])
    X_WC = np.eye(4)
    X_WC[2, 3] = 1.0
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    times = []
    for _ in range(repeats + 1):
        demo = Demonstration(rng.integers(0, 255, (3, resolution, resolution, 3), dtype=np.uint8), "robot",
                             place_W=np.array([0.4, 0.0, 0.14]))
        query = GoalQuery(rgb, np.zeros((resolution, resolution), np.float32), K, X_WC, demonstration=demo)
        start = time.perf_counter()
        predictor.predict(query)  # adapts to the new demonstration, then predicts
        times.append(time.perf_counter() - start)
    times = times[1:]
    return {"median_ms": 1000 * statistics.median(times), "max_ms": 1000 * max(times)}


def split_adapt_predict_latency(predictor, path: Path, repeats: int) -> dict:
    """Adapt + predict on a split's own (demo, query) pairs: the first `repeats` + 1
    evaluation pairs, the first untimed."""
    from learned.data.dataset import open_dataset
    from learned.training.evaluation import SUPPORT_DOMAIN, evaluation_pairs, query_for_pair

    with open_dataset(path) as dataset:
        domain = SUPPORT_DOMAIN[dataset.attrs["split"]]
        pairs = evaluation_pairs(dataset)[: repeats + 1]
        queries = [query_for_pair(dataset.episode(s), dataset.episode(q), domain, predictor) for s, q in pairs]
    times = []
    for query in queries:
        start = time.perf_counter()
        predictor.predict(query)
        times.append(time.perf_counter() - start)
    times = times[1:]
    return {"data": str(path), "pairs": len(times), "median_ms": 1000 * statistics.median(times),
            "max_ms": 1000 * max(times)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--methods", nargs="*", default=None, help="methods whose meta-training to time (default: all; --methods alone: none)")
    parser.add_argument("--resolution", type=int, default=64, help="input size of the timed models, pixels")
    parser.add_argument("--batch", type=int, default=8, help="tasks per meta-batch (the table and shipped configs')")
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations after one warm-up")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="torch threads")
    parser.add_argument("--checkpoint", type=Path, help="also time the adapt + predict of this MLMA-DAML++ run (default: none)")
    parser.add_argument("--repeats", type=int, default=100, help="adapt + predict calls timed")
    parser.add_argument("--adapt-data", type=Path,
                        help="with --checkpoint, also time adapt + predict on this split's pairs (default: none)")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    parser.add_argument("--note", default="", help="what else ran on the machine, for the record")
    args = parser.parse_args()
    load = OtherLoad()
    torch.set_num_threads(args.threads)
    allocator_tuned = reuse_freed_memory()  # as pick-to-bin, eval-offline and meta-eval run
    settings = {
        "resolution": args.resolution,
        "batch": args.batch,
        "iterations": args.iterations,
        "threads": args.threads,
        "device": "cpu",
        "checkpoint": str(args.checkpoint) if args.checkpoint else None,
        "repeats": args.repeats,
        "adapt_data": str(args.adapt_data) if args.adapt_data else None,
        "reuse_freed_memory": allocator_tuned,
    }
    metrics = {}
    if args.checkpoint:  # first: the training runs below leave the heap many times larger
        predictor = make_goal_predictor("mlma-daml++", checkpoint=args.checkpoint)
        resolution = predictor.model.config.resolution
        metrics["adapt_and_predict"] = {"resolution": resolution,
                                        **adapt_predict_latency(predictor, resolution, args.repeats)}
        if args.adapt_data:
            metrics["adapt_and_predict_on_split"] = split_adapt_predict_latency(predictor, args.adapt_data, args.repeats)
        print(metrics, file=sys.stderr)
    records = []  # one per method: meta-training throughput
    for method in method_names() if args.methods is None else args.methods:
        records.append({"method": method, **training_throughput(method, args.resolution, args.batch, args.iterations)})
        print(records[-1], file=sys.stderr)
    settings["machine"] = machine_settings(load, args.note, torch=torch.__version__)
    emit(bench_document("learned", settings, records, metrics=metrics), args.out)


if __name__ == "__main__":
    main()
