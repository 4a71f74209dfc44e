"""Throughput of demonstration generation: demos per second for each domain (one process),
and scenes per second of `make-demos` train runs with worker processes, projected to the
full train split (1920 tasks x 5 scenes, a human and a robot demo each). Two runs of
different sizes separate the per-scene rate from what each run pays once (worker start-up,
imports, the merge); the projection is that fixed cost plus the full split at the per-scene
rate. Prints a results
document (docs/results_schema.md).

    .venv/bin/python bench/bench_demos.py --scenes 12 --resolution 128 [--track conjunction]

Timings on a shared machine mislead: run it with nothing else busy.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path


import numpy as np
from json_report import bench_document, emit

from learned.config import HelpFormatter
from stack.benchmark.generate import generate_split
from stack.benchmark.demo_dataset import cameras, scene_for, split_spec, task_appearance
from stack.benchmark.demos import HumanLook, render_human_demo, render_robot_demo_and_query


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--scenes", type=int, default=12, help="scenes of the timed make-demos train run")
    parser.add_argument("--resolution", type=int, default=128, help="square image side, pixels")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="make-demos worker processes")
    parser.add_argument("--larger-run", type=int, default=3,
                        help="the second timed make-demos run has this many times --scenes; the difference of the "
                             "two runs' times gives the rate without each run's fixed start-up and merge")
    parser.add_argument("--track", default="paper", choices=("paper", "conjunction"), help="the benchmark track")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    robot_camera, human_camera = cameras(args.resolution, args.track)
    train = split_spec(args.track, "train")
    scenarios = [
        scene_for(train, 10_000 + k, task_appearance(train, 0, k), robot_camera, human_camera)
        for k in range(args.scenes)
    ]
    start = time.perf_counter()
    for k, scenario in enumerate(scenarios):
        render_human_demo(scenario, HumanLook.sample(np.random.default_rng(k)), human_camera)
    human_rate = args.scenes / (time.perf_counter() - start)
    start = time.perf_counter()
    for scenario in scenarios:
        render_robot_demo_and_query(scenario)
    robot_rate = args.scenes / (time.perf_counter() - start)

    # Two make-demos runs, of --scenes and of --larger-run times as many: the difference of
    # their times is the cost of the extra scenes alone, without what every run pays once
    # (starting the workers, importing Drake and torch in each, merging the parts).
    runs = []
    for factor in (1, args.larger_run):
        tasks = max(factor * args.scenes // 2, 1)
        with tempfile.TemporaryDirectory() as directory, contextlib.redirect_stdout(sys.stderr):
            start = time.perf_counter()
            generate_split("train", Path(directory) / "train.h5", tasks=tasks, scenes_per_task=2,
                           resolution=args.resolution, workers=args.workers, chunk=2, track=args.track)
            runs.append((tasks * 2, time.perf_counter() - start, Path(f"{directory}/train.h5").stat().st_size))
    (scenes, elapsed, size), (more_scenes, more_elapsed, _) = runs
    marginal = (more_scenes - scenes) / (more_elapsed - elapsed)
    fixed = max(elapsed - scenes / marginal, 0.0)
    full_scenes = train.num_tasks * train.scenes_per_task
    settings = {"track": args.track, "scenes": args.scenes, "larger_run": args.larger_run,
                "resolution": args.resolution, "workers": args.workers, "machine": {"cpus": os.cpu_count()}}
    metrics = {
        "human_demos_per_s_one_process": human_rate,
        "robot_demos_per_s_one_process": robot_rate,
        "train_scenes_per_s_with_workers": scenes / elapsed,
        "runs": [{"scenes": n, "seconds": t} for n, t, _ in runs],
        "marginal_train_scenes_per_s_with_workers": marginal,
        "fixed_seconds_per_run": fixed,
        "bytes_per_train_scene": size / scenes,
        "projected_full_train_split_hours": (fixed + full_scenes / marginal) / 3600,
        "projected_full_train_split_hours_at_small_run_rate": full_scenes / (scenes / elapsed) / 3600,
        "projected_full_train_split_gib": full_scenes * size / scenes / 2**30,
    }
    emit(bench_document("demos", settings, metrics=metrics), args.out)


if __name__ == "__main__":
    main()
