"""Renders the simulation diagram (stack/sim/station.py) as docs/images/diagram.png.

    python docs/make_diagram.py [--out docs/images/diagram.png] [--max-depth 1]

The station is built for scene 0 of the sampler with the oracle goal predictor, so the
LearnedGoalSystem is in it; the Graphviz text comes from Drake's GetGraphvizString and is
rendered with `dot` (Debian: apt-get install graphviz).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Render the station's Drake diagram to a PNG with graphviz dot.")
    parser.add_argument("--out", type=Path, default=Path("docs/images/diagram.png"), help="the PNG (default: %(default)s)")
    parser.add_argument("--max-depth", type=int, default=1, help="subsystem nesting shown (default: %(default)s)")
    parser.add_argument("--dot", type=Path, default=None, help="also keep the Graphviz text here (default: not kept)")
    args = parser.parse_args(argv)
    if shutil.which("dot") is None:
        print("make_diagram: error: graphviz's dot is not on PATH (apt-get install graphviz)", file=sys.stderr)
        return 2
    from learned.predictors.registry import make_goal_predictor
    from stack.benchmark.scenario_sampler import sample_scenario
    from stack.sim.station import build_station

    station = build_station(sample_scenario(0), predictor=make_goal_predictor("oracle"))
    graph = station.diagram.GetGraphvizString(max_depth=args.max_depth)
    if args.dot is not None:
        args.dot.parent.mkdir(parents=True, exist_ok=True)
        args.dot.write_text(graph)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["dot", "-Tpng", "-Gdpi=90", "-o", str(args.out)], input=graph.encode(), check=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
