"""`pick-to-bin`: run seeded pick-to-bin episodes with a chosen goal predictor."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from learned.config import HelpFormatter
from learned.predictors.interface import GoalPredictor
from learned.predictors.registry import builtin_goal_predictors
from stack.cli.common import add_predictor_options, predictor_from_args
from learned.reporting.results import OVERALL, command_line, write_document
from stack.reporting.episodes import episodes_document
from perception.augment import AUGMENTATIONS
from stack.benchmark.demo_source import demonstration_for, demonstration_from_file
from stack.reporting.shown_frames import shown_frames_path
from stack.sim.episode import STATES, EpisodeResult, run_episode
from stack.sim.meshcat_view import LAYERS, set_layer_visible
from stack.sim.scenario import Scenario, load_scenario
from stack.benchmark.scenario_sampler import SamplingError, episode_scenario, with_camera_resolution
from stack.sim.station import DEFAULT_TIME_STEP
from learned.cli.messages import one_line
from perception.errors import UserError

# Meshcat's view: from the robot's right, over the bins' side of the table.
MESHCAT_CAMERA_EYE = [1.15, -0.8, 0.8]
MESHCAT_CAMERA_TARGET = [0.35, -0.05, 0.05]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pick-to-bin",
        description="A UR5 picks an object and puts it in the bin a goal predictor chooses.",
        formatter_class=HelpFormatter,
    )
    predictor = parser.add_argument_group("predictor")
    predictor.add_argument("--predictor", default="mlma-daml++",
                           help="registry name (--list-predictors) or module:Class; mlma-daml++ reads the shipped "
                                "checkpoint unless --checkpoint is given")
    add_predictor_options(predictor)
    predictor.add_argument("--list-predictors", action="store_true", help="print the registered predictors and exit")
    scene = parser.add_argument_group("scene")
    scene.add_argument("--episodes", type=int, default=1, help="episodes to run, seeds --seed, --seed + 1, ...")
    scene.add_argument("--seed", type=int, default=0, help="scene seed of the first episode")
    scene.add_argument("--scenario", type=Path, help="a scenario YAML instead of sampled scenes (default: sampled)")
    scene.add_argument("--state", choices=STATES, default="perceived",
                       help="what the planner plans from: the robot camera's view (the object to pick found by the "
                            "scenario's description of it, its grasp and the obstacles from the point cloud) or the "
                            "scenario's exact geometry (the ablation that bounds what perception costs)")
    scene.add_argument("--appearances", choices=("held-out", "training"), default="held-out",
                       help="target bins of sampled scenes: the test splits' held-out hues or training ones")
    demo = parser.add_argument_group("demonstration", "for predictors that need one")
    demo.add_argument("--demo-domain", choices=("human", "robot"),
                      help="domain of the demo (default: human; with --demo, the episode's human demo where it "
                           "holds one, else its robot demo)")
    demo.add_argument("--noise", choices=AUGMENTATIONS, help="corrupt the demo as test2 does (default: none)")
    demo.add_argument("--demo", metavar="FILE.h5:INDEX",
                      help="use this stored demo; its task sets the target bin of every sampled scene (default: "
                           "a demo rendered for each scene)")
    output = parser.add_argument_group("output", "nothing is written unless asked for")
    output.add_argument("--json", type=Path, help="write per-episode results and a summary here (default: none)")
    output.add_argument("--html", type=Path,
                        help="save Meshcat's recording as one HTML file, PATH_seed<k>.html for several episodes, "
                             "and beside it what the robot was shown (the demo's frames, the query frame, the "
                             "heatmap) as <stem>_shown.png (default: none)")
    output.add_argument("--hide-layer", action="append", choices=LAYERS, default=[], metavar="LAYER",
                        help=f"start the recording with this layer switched off (its scene-tree checkbox "
                             f"unticked), repeatable; one of {', '.join(LAYERS)} (default: all shown)")
    output.add_argument("--plot", type=Path,
                        help="PNG of joint positions and velocities with their limits, per episode as --html "
                             "(default: none)")
    output.add_argument("--no-meshcat", action="store_true", help="no live Meshcat (batch runs)")
    simulation = parser.add_argument_group("simulation")
    simulation.add_argument("--time-step", type=float, default=DEFAULT_TIME_STEP,
                            help="the plant's discrete time step in seconds, in [0.0005, 0.01]")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def scenario_for(args, predictor: GoalPredictor, fixed: Scenario | None, seed: int, task=None) -> Scenario:
    """The episode's scene (`episode_scenario`, or the --scenario file's), rendered at the
    learned predictor's input size when it has one."""
    resolution = getattr(predictor, "resolution", None)
    if fixed is not None:
        return with_camera_resolution(fixed, resolution)
    return episode_scenario(seed, task=task, held_out=args.appearances == "held-out", resolution=resolution)


def html_path_for(base: Path, seed: int, episodes: int) -> Path:
    return base if episodes == 1 else base.with_name(f"{base.stem}_seed{seed}{base.suffix}")


def _interrupt_once(signum, frame):
    """The first Ctrl+C: KeyboardInterrupt, and the system's default for the next, which stops
    the process at once (while the finished episodes are being written, say)."""
    _stop_at_next_interrupt()
    raise KeyboardInterrupt


def _stop_at_next_interrupt() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_DFL)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list_predictors:
        for name, description in builtin_goal_predictors().items():
            print(f"{name:16s} {description}")
        return 0
    if threading.current_thread() is not threading.main_thread():
        return _main(args, argv)
    previous = signal.signal(signal.SIGINT, _interrupt_once)
    try:
        return _main(args, argv)
    finally:
        signal.signal(signal.SIGINT, previous)


def _main(args, argv) -> int:
    try:
        if args.episodes < 1:
            raise UserError("--episodes must be at least 1")
        if not 0.0005 <= args.time_step <= 0.01:
            raise UserError("--time-step must lie in [0.0005, 0.01] s")
        check_outputs(args)
        if args.hide_layer and args.no_meshcat and not args.html:
            raise UserError("--hide-layer needs Meshcat: give --html, or leave out --no-meshcat")
        predictor = predictor_from_args(args)
        fixed_scenario = load_scenario(args.scenario) if args.scenario else None
        stored_demo, stored_task = None, None
        if args.demo:
            if args.scenario or args.noise:
                raise UserError("--demo sets the task of sampled scenes; it does not combine with --scenario or --noise")
            stored_demo, stored_task = demonstration_from_file(args.demo, args.demo_domain)
        meshcat = None
        if args.html or not args.no_meshcat:
            from pydrake.geometry import Meshcat, MeshcatParams

            meshcat = Meshcat(MeshcatParams(host="localhost"))
            meshcat.SetCameraPose(MESHCAT_CAMERA_EYE, MESHCAT_CAMERA_TARGET)
            if not args.no_meshcat:
                print(f"Meshcat: {meshcat.web_url()}", flush=True)
        results = []
        try:
            for index in range(args.episodes):
                seed = args.seed + index
                scenario = scenario_for(args, predictor, fixed_scenario, seed, stored_task)
                if meshcat is not None:
                    meshcat.Delete()
                demonstration = stored_demo
                if predictor.needs_demonstration and demonstration is None:
                    demonstration = demonstration_for(scenario, args.demo_domain or "human", args.noise)
                plot = html_path_for(args.plot, scenario.seed, args.episodes) if args.plot else None
                html = html_path_for(args.html, scenario.seed, args.episodes) if args.html else None
                result = run_episode(
                    scenario, predictor, meshcat, args.time_step, demonstration=demonstration, plot_path=plot,
                    frames_path=shown_frames_path(html) if html else None,
                    state=args.state,
                )
                results.append(result)
                print(format_result(index, args.episodes, result), flush=True)
                for layer in args.hide_layer:
                    set_layer_visible(meshcat, layer, False)
                if html:
                    html.write_text(meshcat.StaticHtml())
                    result.files["html"] = str(html)
                    print(f"  recording: {html}\n  what the robot was shown: {result.files['shown_frames']}",
                          flush=True)
        except KeyboardInterrupt:
            # The finished episodes still get their summary and --json; the exit code says so.
            # A second Ctrl+C meanwhile stops the process at once.
            _stop_at_next_interrupt()
            print(f"pick-to-bin: interrupted after {len(results)} of {args.episodes} episodes (Ctrl+C again stops "
                  f"at once)", file=sys.stderr)
            if results:
                _report(args, argv, predictor, stored_demo, results)
            return 130
        _report(args, argv, predictor, stored_demo, results)
        if meshcat is not None and not args.no_meshcat and sys.stdin.isatty():
            print("Meshcat keeps serving the recording; press Ctrl+C to quit.")
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    except UserError as error:
        print(f"pick-to-bin: error: {one_line(error)}", file=sys.stderr)
        return 2
    except (SamplingError, OSError) as error:
        print(f"pick-to-bin: error: {one_line(error)}", file=sys.stderr)
        return 1
    return 0


def _report(args, argv, predictor, stored_demo, results: list[EpisodeResult]) -> None:
    """The summary line, and the results document in --json."""
    settings = {
        "predictor": args.predictor,
        "checkpoint": str(args.checkpoint) if args.checkpoint else None,
        "weights_sha256": getattr(predictor, "weights_sha256", None),  # a learned predictor's weights, shipped or not
        "head": getattr(predictor, "head", None),
        "demo_domain": (stored_demo.domain if stored_demo else args.demo_domain or "human")
        if predictor.needs_demonstration else None,
        "demo_file": args.demo,
        "noise": args.noise,
        "scenario": str(args.scenario) if args.scenario else None,
        "appearances": None if args.scenario else args.appearances,
        "state": args.state,
        "first_seed": args.seed,
        "episodes_asked": args.episodes,
        "time_step": args.time_step,
    }
    document = episodes_document("pick-to-bin", command_line("pick-to-bin", argv), settings, results)
    overall = document["summary"][OVERALL]
    low, high = overall["ci95"]
    print(
        f"{args.predictor}: {overall['successes']}/{overall['trials']} succeeded "
        f"({100 * overall['rate']:.0f}%, 95% CI {100 * low:.0f}-{100 * high:.0f}%)"
    )
    if args.json:
        write_document(document, args.json)


def check_outputs(args) -> None:
    """--json, --html and --plot, checked (and their folders made) before any episode runs."""
    for flag, path in (("--json", args.json), ("--html", args.html), ("--plot", args.plot)):
        if path is None:
            continue
        if path.is_dir():
            raise UserError(f"{flag} {path} is a directory; name the file to write")
        path.parent.mkdir(parents=True, exist_ok=True)


def format_result(index: int, count: int, result: EpisodeResult) -> str:
    goal = "none" if result.goal_W is None else "[" + ", ".join(f"{v:.3f}" for v in result.goal_W) + "]"
    outcome = "success" if result.success else f"FAILED ({result.failure_reason})"
    timing = f"plan {result.planning_time_s:.2f} s"
    if result.perception_time_s is not None:
        timing = f"perception {1000 * result.perception_time_s:.0f} ms, " + timing
    if result.object_position_error_cm is not None:
        timing = f"object seen {10 * result.object_position_error_cm:.1f} mm off, " + timing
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
