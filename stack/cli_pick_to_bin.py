"""`pick-to-bin`: run seeded pick-to-bin episodes with a chosen goal predictor."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import stack.predictors  # noqa: F401  (registers the perception-based predictors)
from learned.goal_predictor import (
    GoalPredictor,
    available_goal_predictors,
    make_goal_predictor,
)
from perception.augment import AUGMENTATIONS
from stack.demo_source import demonstration_for, demonstration_from_file
from stack.episode import EpisodeResult, run_episode
from stack.scenario import CameraSpec, Scenario, ScenarioError, load_scenario
from stack.scenario_sampler import SamplingError, sample_scenario
from stack.station import DEFAULT_TIME_STEP


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate: honest at 0% and 100%."""
    if trials == 0:
        return 0.0, 1.0
    rate = successes / trials
    denominator = 1 + z * z / trials
    centre = (rate + z * z / (2 * trials)) / denominator
    half_width = z * math.sqrt(rate * (1 - rate) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half_width), min(1.0, centre + half_width)


def summarize(results: list[EpisodeResult]) -> dict:
    successes = sum(r.success for r in results)
    low, high = wilson_interval(successes, len(results))
    planned = [r.planning_time_s for r in results if r.planning_time_s > 0]
    simulated = [r for r in results if r.simulated_time_s > 0]
    return {
        "episodes": len(results),
        "successes": successes,
        "success_rate": successes / len(results) if results else 0.0,
        "success_rate_95ci": [low, high],
        "mean_planning_time_s": sum(planned) / len(planned) if planned else None,
        "max_planning_time_s": max(planned) if planned else None,
        "real_time_factor": (
            sum(r.simulated_time_s for r in simulated) / sum(r.simulation_wall_time_s for r in simulated)
            if simulated else None
        ),
    }


def add_predictor_options(parser: argparse.ArgumentParser) -> None:
    """--checkpoint and --head, which predictor_from_args passes on."""
    parser.add_argument("--checkpoint", type=Path, help="checkpoint of a learned predictor")
    # Literal names: learned.train (GRID_READINGS) would import torch before --help.
    parser.add_argument("--head", choices=("F", "C", "C-peak"),
                        help="which head predicts (a meta-learned model's F or C; C-peak: a grid head or hue-histogram "
                             "read at its peak centroid, not Eq. 11's argmax cell centre)")


def predictor_from_args(args) -> GoalPredictor:
    """The predictor named by --predictor, with --checkpoint and --head when given."""
    kwargs = {"checkpoint": args.checkpoint} if args.checkpoint else {}
    if args.head:
        kwargs["head"] = args.head
    return make_goal_predictor(args.predictor, **kwargs)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="pick-to-bin",
        description="A UR5 picks an object and puts it in the bin a goal predictor chooses.",
    )
    parser.add_argument("--predictor", default="mlma-daml++",
                        help="registry name or module:Class (default: MLMA-DAML++ from the shipped checkpoint)")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0, help="scene seed of the first episode")
    parser.add_argument("--scenario", type=Path, help="a scenario YAML instead of sampled scenes")
    parser.add_argument("--appearances", choices=("held-out", "training"), default="held-out",
                        help="target bins of sampled scenes: the test splits' held-out hues (default) or training ones")
    parser.add_argument("--json", type=Path, help="write per-episode results and a summary here")
    parser.add_argument("--html", type=Path, help="save Meshcat's recording as one HTML file")
    parser.add_argument("--no-meshcat", action="store_true", help="no live Meshcat (batch runs)")
    parser.add_argument("--plot", type=Path, help="PNG of joint positions and velocities with their limits")
    parser.add_argument("--time-step", type=float, default=DEFAULT_TIME_STEP)
    parser.add_argument("--demo-domain", choices=("human", "robot"),
                        help="domain of the demo for predictors that need one (default: human)")
    parser.add_argument("--noise", choices=AUGMENTATIONS, help="corrupt the demo as test2 does")
    parser.add_argument("--demo", metavar="FILE.h5:INDEX",
                        help="use this stored demo (its task sets the target bin of every sampled scene)")
    add_predictor_options(parser)
    parser.add_argument("--list-predictors", action="store_true")
    return parser.parse_args(argv)


def camera_for(predictor: GoalPredictor, camera: CameraSpec) -> CameraSpec:
    """The robot camera, rendering at the learned predictor's input size when it has one."""
    resolution = getattr(predictor, "resolution", None)
    if resolution is None:
        return camera
    return dataclasses.replace(camera, width=resolution, height=resolution)


def scenario_for(args, predictor: GoalPredictor, fixed: Scenario | None, seed: int, task=None) -> Scenario:
    if fixed is not None:
        return dataclasses.replace(fixed, camera=camera_for(predictor, fixed.camera))
    camera = camera_for(predictor, CameraSpec())
    return sample_scenario(seed, task=task, camera=camera, held_out=args.appearances == "held-out")


def html_path_for(base: Path, seed: int, episodes: int) -> Path:
    return base if episodes == 1 else base.with_name(f"{base.stem}_seed{seed}{base.suffix}")


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list_predictors:
        print("\n".join(available_goal_predictors()))
        return 0
    try:
        if args.episodes < 1:
            raise ValueError("--episodes must be at least 1")
        if not 0.0005 <= args.time_step <= 0.01:
            raise ValueError("--time-step must lie in [0.0005, 0.01] s")
        predictor = predictor_from_args(args)
        fixed_scenario = load_scenario(args.scenario) if args.scenario else None
        stored_demo, stored_task = None, None
        if args.demo:
            if args.scenario or args.noise:
                raise ValueError("--demo sets the task of sampled scenes; it does not combine with --scenario or --noise")
            stored_demo, stored_task = demonstration_from_file(args.demo, args.demo_domain)
        meshcat = None
        if args.html or not args.no_meshcat:
            from pydrake.geometry import Meshcat, MeshcatParams

            meshcat = Meshcat(MeshcatParams(host="localhost"))
            meshcat.SetCameraPose([1.5, -1.1, 1.1], [0.4, 0.0, 0.1])
            if not args.no_meshcat:
                print(f"Meshcat: {meshcat.web_url()}", flush=True)
        results = []
        for index in range(args.episodes):
            seed = args.seed + index
            scenario = scenario_for(args, predictor, fixed_scenario, seed, stored_task)
            if meshcat is not None:
                meshcat.Delete()
            demonstration = stored_demo
            if predictor.needs_demonstration and demonstration is None:
                demonstration = demonstration_for(scenario, args.demo_domain or "human", args.noise)
            plot = html_path_for(args.plot, scenario.seed, args.episodes) if args.plot else None
            result = run_episode(
                scenario, predictor, meshcat, args.time_step, demonstration=demonstration, plot_path=plot
            )
            results.append(result)
            print(format_result(index, args.episodes, result), flush=True)
            if args.html:
                path = html_path_for(args.html, scenario.seed, args.episodes)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(meshcat.StaticHtml())
        summary = summarize(results)
        low, high = summary["success_rate_95ci"]
        print(
            f"{args.predictor}: {summary['successes']}/{summary['episodes']} succeeded "
            f"({100 * summary['success_rate']:.0f}%, 95% CI {100 * low:.0f}-{100 * high:.0f}%)"
        )
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            payload = {
                "predictor": args.predictor,
                "command": "pick-to-bin " + " ".join(sys.argv[1:] if argv is None else argv),
                "settings": {
                    "checkpoint": str(args.checkpoint) if args.checkpoint else None,
                    "head": getattr(predictor, "head", None),
                    "demo_domain": (stored_demo.domain if stored_demo else args.demo_domain or "human")
                    if predictor.needs_demonstration else None,
                    "demo_file": args.demo,
                    "noise": args.noise,
                    "appearances": None if args.scenario else args.appearances,
                    "first_seed": args.seed,
                },
                "summary": summary,
                "episodes": [dataclasses.asdict(r) for r in results],
            }
            args.json.write_text(json.dumps(payload, indent=2))
        if meshcat is not None and not args.no_meshcat and sys.stdin.isatty():
            print("Meshcat keeps serving the recording; press Ctrl+C to quit.")
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    except (ScenarioError, SamplingError, ValueError, FileNotFoundError, OSError) as error:
        print(f"pick-to-bin: error: {error}", file=sys.stderr)
        return 2
    return 0


def format_result(index: int, count: int, result: EpisodeResult) -> str:
    goal = "none" if result.goal_W is None else "[" + ", ".join(f"{v:.3f}" for v in result.goal_W) + "]"
    outcome = "success" if result.success else f"FAILED ({result.failure_reason})"
    timing = f"plan {result.planning_time_s:.2f} s"
    if result.simulated_time_s > 0:
        timing += (
            f", sim {result.simulated_time_s:.1f} s in {result.simulation_wall_time_s:.1f} s "
            f"(RTF {result.real_time_factor:.1f})"
        )
    return (
        f"episode {index + 1}/{count} seed {result.seed}: {outcome}; target bin "
        f"{result.target_bin}, goal {goal}; {timing}"
    )


if __name__ == "__main__":
    sys.exit(main())
