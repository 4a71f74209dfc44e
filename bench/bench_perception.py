"""Benchmark of perception alone: the PerceptionSystem's estimate and the grasp choice from one
rendered frame of the robot camera (128 px), per seeded scene; rendering is not timed. Prints a
results document (docs/results_schema.md).

    .venv/bin/python bench/bench_perception.py --episodes 30 --seed 1000
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from json_report import bench_document, emit
from tqdm import tqdm

from learned.config import HelpFormatter
from planner.cloud_grasp import sample_grasps
from planner.grasp import gripper_yaw
from stack.benchmark.scenario_sampler import sample_scenario
from stack.sim.robot_filter import robot_self_filter
from stack.sim.scenario import CameraSpec
from stack.sim.station import build_station, set_initial_state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--episodes", type=int, default=30, help="seeded scenes to perceive")
    parser.add_argument("--seed", type=int, default=1000, help="scene seed of the first one")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    # The scenes pick-to-bin runs with MLMA-DAML++ (64 px goal camera, 128 px perception stream).
    camera = dataclasses.replace(CameraSpec(), width=64, height=64)
    records = []
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc="scenes", file=sys.stderr):
        scenario = sample_scenario(seed, camera=camera, held_out=True)
        station = build_station(scenario)
        context = station.diagram.CreateDefaultContext()
        set_initial_state(station, context, scenario)
        camera_context = station.perception_camera.GetMyContextFromRoot(context)
        station.perception_camera.color_image_output_port().Eval(camera_context)
        station.perception_camera.depth_image_32F_output_port().Eval(camera_context)
        look = robot_self_filter(tuple(float(q) for q in scenario.ur5_initial_positions))
        start = time.perf_counter()
        estimate = station.perception.estimate(station.perception.GetMyContextFromRoot(context))
        estimated = time.perf_counter()
        grasps = []
        if estimate.object_to_pick is not None:
            grasps = sample_grasps(estimate.object_to_pick.points, estimate.cloud.p_W[estimate.labels >= 0],
                                   estimate.table.height, gripper_yaw(look.X_WTcp.rotation()))
        done = time.perf_counter()
        records.append({"seed": seed, "estimate_s": estimated - start, "grasps_s": done - estimated,
                        "total_s": done - start, "points": len(estimate.cloud), "objects": len(estimate.objects),
                        "obstacle_boxes": len(estimate.obstacles), "grasps": len(grasps),
                        "failure": None if estimate.failure is None else estimate.failure[0]})
    metrics = {}
    for key in ("estimate_s", "grasps_s", "total_s"):
        values = [r[key] for r in records]
        metrics[f"median_{key}"], metrics[f"max_{key}"] = statistics.median(values), max(values)
    metrics["median_obstacle_boxes"] = statistics.median(r["obstacle_boxes"] for r in records)
    settings = {"first_seed": args.seed, "perception_width": 128,
                "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                            "load_average": os.getloadavg()[0]}}
    emit(bench_document("perception", settings, records, {}, metrics), args.out)


if __name__ == "__main__":
    main()
