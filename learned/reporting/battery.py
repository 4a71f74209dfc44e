"""The nothing-learned battery: every predictor that learns nothing, scored on a split with
its own demos and with another task's (the swapped-demo control), as one compact record per
(track, split, seed, predictor), and the table that heads docs/results.md.

A learned row means something only above these floors: the constant (the training split's mean
place position, the floor of a regression head), the bin centroid, a random bin (told where the
bins are), a random cell, the OpenCV colour matcher, the hue-histogram reader, the OpenCV
shape-and-pattern matcher, and the oracle (the ceiling of the success radius). The conjunction
track's pre-registered ceiling: on test1 no nothing-learned predictor exceeds random bin + 20
points.
"""

from __future__ import annotations

import json
from pathlib import Path

from learned.data.dataset import open_dataset
from learned.predictors.registry import make_goal_predictor
from learned.reporting.intervals import wilson_interval
from learned.training.evaluation import evaluate_offline

BATTERY = ("constant", "bin-centroid", "random", "random-cell", "color-match", "hue-histogram", "shape-pattern", "oracle")
# Readers of the demo (the rest ignore it or are told the answer).
DEMO_READERS = ("color-match", "hue-histogram", "shape-pattern")
CEILING_POINTS = 20.0


def score_battery(data: Path, train: Path | None, predictors=BATTERY, limit: int | None = None,
                  progress=None) -> list[dict]:
    """One record per predictor on split file `data`: own-demo and swapped-demo successes."""
    records = []
    with open_dataset(data) as dataset:
        attrs = dataset.attrs
        for name in predictors:
            if name == "constant":
                if train is None:
                    continue
                options = {"data": str(train)}
            else:
                options = {}
            counts = {}
            for swap in (False, True):
                predictor = make_goal_predictor(name, **options)
                results = evaluate_offline(predictor, dataset, limit, swap_demos=swap)
                key = "swapped" if swap else "own"
                counts[key] = [sum(r.success for r in results), len(results)]
                # Per pair, in the split's pair order: for paired tests against learned rows.
                counts[key + "_bits"] = "".join("1" if r.success else "0" for r in results)
            records.append({
                "track": attrs["track"], "split": attrs["split"], "seed": int(attrs["seed"]),
                "resolution": int(attrs["resolution"]), "tasks": int(attrs["num_tasks"]), "predictor": name,
                "own": counts["own"], "swapped": counts["swapped"], "own_bits": counts["own_bits"],
                "swapped_bits": counts["swapped_bits"], "data": str(data),
                "train": str(train) if name == "constant" else None,
            })
            if progress:
                progress(records[-1])
    return records


def read_records(path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def write_records(path: Path, records: list[dict]) -> None:
    """Replaces the records of the same (track, split, seed, resolution, predictor), keeps others."""
    path = Path(path)
    old = read_records(path) if path.is_file() else []
    key = lambda r: (r["track"], r["split"], r["seed"], r["resolution"], r["predictor"])  # noqa: E731
    new_keys = {key(r) for r in records}
    kept = [r for r in old if key(r) not in new_keys]
    merged = sorted(kept + records, key=lambda r: (r["track"], r["resolution"], r["seed"], r["split"], BATTERY.index(r["predictor"]) if r["predictor"] in BATTERY else 99))
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text("".join(json.dumps(r) + "\n" for r in merged))
    temporary.replace(path)


def _percent(pair) -> float:
    successes, trials = pair
    return 100.0 * successes / trials if trials else float("nan")


def ceiling_check(records: list[dict]) -> list[dict]:
    """Per conjunction test1 file (seed, resolution): random bin + 20 points against the best
    nothing-learned demo reader."""
    checks = []
    groups = {}
    for r in records:
        if r["track"] == "conjunction" and r["split"] == "test1":
            groups.setdefault((r["seed"], r["resolution"]), {})[r["predictor"]] = r
    for (seed, resolution), rows in sorted(groups.items()):
        if "random" not in rows:
            continue
        ceiling = _percent(rows["random"]["own"]) + CEILING_POINTS
        readers = {n: _percent(rows[n]["own"]) for n in BATTERY if n in rows and n not in ("random", "oracle")}
        best = max(readers, key=readers.get)
        checks.append({"seed": seed, "resolution": resolution, "ceiling": ceiling, "best": best,
                       "best_percent": readers[best], "holds": readers[best] <= ceiling})
    return checks


def battery_markdown(records: list[dict]) -> str:
    """Tables (one per track and resolution, seed 0 splits) of own / swapped / gap, then the
    conjunction ceiling check over every seed."""
    lines = []
    for track in ("paper", "conjunction"):
        for resolution in sorted({r["resolution"] for r in records if r["track"] == track}):
            rows = [r for r in records if r["track"] == track and r["resolution"] == resolution and r["seed"] == 0]
            if not rows:
                continue
            splits = [s for s in ("test1", "test2", "test3", "test4") if any(r["split"] == s for r in rows)]
            pairs = {s: next(r["own"][1] for r in rows if r["split"] == s) for s in splits}
            lines.append(f"**{track} track, {resolution} px, seed 0** (pairs: "
                         + ", ".join(f"{s} {pairs[s]}" for s in splits) + "). Own demo / swapped demo (gap), % success.")
            lines.append("")
            lines.append("| predictor | " + " | ".join(splits) + " |")
            lines.append("|---|" + "---|" * len(splits))
            for name in BATTERY:
                cells = []
                for split in splits:
                    match = [r for r in rows if r["predictor"] == name and r["split"] == split]
                    if not match:
                        cells.append("")
                        continue
                    own, swapped = _percent(match[0]["own"]), _percent(match[0]["swapped"])
                    low, high = wilson_interval(*match[0]["own"])
                    cells.append(f"{own:.1f} [{100 * low:.0f}-{100 * high:.0f}] / {swapped:.1f} ({own - swapped:+.1f})")
                if any(cells):
                    lines.append(f"| {name} | " + " | ".join(cells) + " |")
            lines.append("")
    checks = ceiling_check(records)
    if checks:
        lines.append("Pre-registered ceiling, conjunction test1: every nothing-learned predictor at most random bin + 20 points.")
        lines.append("")
        lines.append("| seed | px | random bin + 20 | best nothing-learned reader | holds |")
        lines.append("|---|---|---|---|---|")
        for c in checks:
            lines.append(f"| {c['seed']} | {c['resolution']} | {c['ceiling']:.1f} | {c['best']} {c['best_percent']:.1f} | "
                         f"{'yes' if c['holds'] else 'NO'} |")
        lines.append("")
    return "\n".join(lines)
