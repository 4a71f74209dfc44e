"""Benchmark of the pick-to-bin stack with the oracle goal: planning time per episode,
real-time factor with the camera on, success over N seeded episodes. Prints a results
document (docs/results_schema.md).

    .venv/bin/python bench/bench_pick_to_bin.py --episodes 50 --seed 1000
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path


from json_report import OtherLoad, bench_document, emit, machine_settings
from tqdm import tqdm

from learned.config import HelpFormatter
from learned.predictors.registry import make_goal_predictor
from stack.reporting.episodes import episode_metrics, episode_summary
from stack.sim.episode import STATES, run_episode
from stack.benchmark.scenario_sampler import episode_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--episodes", type=int, default=50, help="seeded episodes to run")
    parser.add_argument("--seed", type=int, default=1000, help="scene seed of the first episode")
    parser.add_argument("--predictor", default="oracle", help="goal predictor (pick-to-bin --list-predictors)")
    parser.add_argument("--state", choices=STATES, default="perceived",
                        help="plan from the robot camera's view or from the scenario's exact geometry")
    parser.add_argument("--note", default="", help="what else ran on the machine, for the record")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    load = OtherLoad()
    predictor = make_goal_predictor(args.predictor)
    results = []
    start = time.perf_counter()
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc="episodes", file=sys.stderr):
        scenario = episode_scenario(seed, resolution=getattr(predictor, "resolution", None))
        results.append(run_episode(scenario, predictor, state=args.state))
    planning = sorted(r.planning_time_s for r in results if r.planning_time_s > 0)
    settings = {
        "predictor": args.predictor,
        "state": args.state,
        "first_seed": args.seed,
        "machine": machine_settings(load, args.note),
    }
    metrics = {
        **episode_metrics(results),
        "median_planning_time_s": statistics.median(planning) if planning else None,
        "p90_planning_time_s": planning[int(0.9 * (len(planning) - 1))] if planning else None,
        "median_planning_setup_time_s": statistics.median(r.planning_setup_time_s for r in results),
        "median_episode_wall_time_s": statistics.median(r.wall_time_s for r in results),
        "total_wall_time_s": time.perf_counter() - start,
    }
    records = [dataclasses.asdict(r) for r in results]
    emit(bench_document("pick-to-bin", settings, records, episode_summary(results), metrics), args.out)


if __name__ == "__main__":
    main()
