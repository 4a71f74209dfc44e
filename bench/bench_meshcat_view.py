"""Benchmark of what a user sees in a saved recording: `pick-to-bin --episodes 1 --seed S --html`
on the defaults (MLMA-DAML++, whose heatmap is drawn) and with `--predictor oracle` (no
heatmap), each screenshotted in headless Chromium at the recording's end. It measures the
hue retention (of the saturated pixels of the scene without a heatmap, the fraction the default
run's picture keeps within 0.05 in hue; stack/reporting/browser_view.py) against the oracle's
picture and against the default recording with its heatmap layer unticked, and clicks every
layer's scene-tree checkbox in the saved page. Prints a results document
(docs/results_schema.md).

    .venv/bin/python bench/bench_meshcat_view.py --out results/bench/meshcat_view.json \\
        --picture docs/images/meshcat_episode_seed0.png
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from json_report import bench_document, emit

from learned.config import HelpFormatter
from stack.cli.pick_to_bin import main as pick_to_bin
from stack.reporting.browser_view import (
    BrowserError,
    changed_fraction,
    hue_retention,
    layer_switch_report,
    saturated_mask,
    read_hsv,
    screenshot,
)
from stack.sim.meshcat_view import HEATMAP_PATH, LAYERS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="scene seed")
    parser.add_argument("--work", type=Path, default=Path("out/bench_meshcat_view"),
                        help="folder for the recordings and screenshots")
    parser.add_argument("--picture", type=Path, help="copy the default run's screenshot here (default: none)")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args(argv)
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    runs = {"default": [], "oracle": ["--predictor", "oracle"]}
    for name, extra in runs.items():
        argv_run = ["--episodes", "1", "--seed", str(args.seed), "--no-meshcat", "--html", str(work / f"{name}.html"),
                    "--json", str(work / f"{name}.json"), *extra]
        if pick_to_bin(argv_run) != 0:
            print(f"bench_meshcat_view: pick-to-bin {' '.join(argv_run)} failed", file=sys.stderr)
            return 1
    try:
        default = screenshot(work / "default.html", work / "default.png")
        oracle = screenshot(work / "oracle.html", work / "oracle.png")
        unticked = screenshot(work / "default.html", work / "default_without_heatmap.png", hide_layers=[HEATMAP_PATH])
        layers = layer_switch_report(work / "default.html", LAYERS)
    except BrowserError as error:
        print(f"bench_meshcat_view: {error}", file=sys.stderr)
        return 1
    metrics = {
        "hue_retention_vs_oracle": hue_retention(oracle, default),
        "hue_retention_vs_heatmap_unticked": hue_retention(unticked, default),
        "heatmap_pixel_fraction": changed_fraction(unticked, default),
        "saturated_pixels_oracle": int(saturated_mask(read_hsv(oracle)).sum()),
        "saturated_pixels_default": int(saturated_mask(read_hsv(default)).sum()),
        "layers_switched_off": sorted(k for k, v in layers.items() if v and v["shown_before"] and not v["shown_after"]),
        "wall_time_s": time.perf_counter() - start,
    }
    if args.picture:
        args.picture.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(default, args.picture)
    settings = {"seed": args.seed, "predictors": {"default": "mlma-daml++", "no_heatmap": "oracle"},
                "layers": list(LAYERS)}
    emit(bench_document("meshcat-view", settings, [{"layer": k, **(v or {})} for k, v in layers.items()],
                        metrics=metrics), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
