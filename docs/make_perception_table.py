"""Writes the perceived-versus-privileged table of docs/perception.md from its record.

    python docs/make_perception_table.py [--record results/perception.jsonl] [--out docs/perception.md]

The record holds one `pick-to-bin --json` or `bench/bench_pick_to_bin.py` document a line
(docs/results_schema.md); each row of
the table is one document: its scenes, predictor and state, its success, the object's pose error and
perception's time (median and max over the episodes that perceived), its median planning time
and its failures. The table replaces what stands between the markers in the page.
"""

from __future__ import annotations

import argparse
import collections
import re
import statistics
import sys
from pathlib import Path

from learned.reporting.results import OVERALL, read_documents

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- perception table: begin -->"
END = "<!-- perception table: end -->"


def _spread(values, scale: float, digits: int) -> str:
    values = [v * scale for v in values if v is not None]
    if not values:
        return "-"
    return f"{statistics.median(values):.{digits}f} / {max(values):.{digits}f}"


def table(documents: list[dict]) -> str:
    lines = [
        "| scenes | predictor | state | success (95% CI) | position error, mm (median / max) | yaw error, deg (median / max) "
        "| perception, ms (median / max) | planning, s (median) | failures |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    commands = []
    for document in documents:
        settings, records = document["settings"], document["records"]
        tally = document["summary"][OVERALL]
        low, high = tally["ci95"]
        planning = [r["planning_time_s"] for r in records if r["planning_time_s"] > 0]
        failures = collections.Counter(re.split(r"[:,(]", r["failure_reason"])[0].strip()
                                       for r in records if not r["success"])
        seeds = [r["seed"] for r in records]
        lines.append(
            f"| {min(seeds)}-{max(seeds)} | {settings['predictor']} | {settings['state']} | {tally['successes']}/{tally['trials']} "
            f"({100 * tally['rate']:.0f}%, {100 * low:.0f}-{100 * high:.0f}%) "
            f"| {_spread([r.get('object_position_error_cm') for r in records], 10, 1)} "
            f"| {_spread([r.get('object_yaw_error_deg') for r in records], 1, 1)} "
            f"| {_spread([r.get('perception_time_s') for r in records], 1000, 0)} "
            f"| {statistics.median(planning) if planning else float('nan'):.2f} | "
            + (", ".join(f"{reason} x{count}" for reason, count in sorted(failures.items())) or "none") + " |"
        )
        commands.append(document["command"])
    return "\n".join(lines + ["", "Commands:", ""] + [f"    {command}" for command in commands])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--record", type=Path, default=ROOT / "results" / "perception.jsonl")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "perception.md")
    args = parser.parse_args()
    text = args.out.read_text()
    if BEGIN not in text or END not in text:
        print(f"{args.out}: no table markers ({BEGIN} ... {END})", file=sys.stderr)
        return 2
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    args.out.write_text(f"{head}{BEGIN}\n{table(read_documents(args.record))}\n{END}{tail}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
