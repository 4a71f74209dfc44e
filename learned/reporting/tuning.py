"""The tuning sweep's record, choice, table and plot (`tune --record`): one factorial record
per scored cell (learned.reporting.factorial.run_record) with its axis, value and outer
learning rate; each method's choice is read on validation by the factorial's criterion (choose)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from learned.methods.registry import method_entry
from learned.reporting.factorial import READS_DEMO_MARGIN, mcnemar_exact, rate, run_record
from learned.training.runs import read_validation
from learned.training.train import TrainConfig
from learned.training.tuning import EVALUATIONS, INNER_LR, TuningPlan

MARKERS = ("<!-- tuning sweep: begin -->", "<!-- tuning sweep: end -->")


def cell_records(plan: TuningPlan, methods: list[str] | None = None) -> list[dict]:
    """The record of each scored cell (own and swapped bits on its validation split), with the
    cell's axis, value and outer learning rate and its validation curve; cells not yet scored
    are left out."""
    records = []
    for cell in plan.grid.cells(methods):
        directory = plan.directory(cell)
        documents = [directory / name for name, _ in EVALUATIONS]
        if not all(path.is_file() for path in documents):
            continue
        try:
            own, swapped = (json.loads(path.read_text()) for path in documents)
        except ValueError:
            continue  # an evaluation being written: not scored yet
        record = run_record(directory, own, swapped, label=f"tune/{cell.grid.method}/{cell.name}")
        record["tuning"] = {"axis": cell.grid.axis, "value": cell.value, "outer_lr": cell.outer_lr}
        head = record["main_head"]
        record["curve"] = [[row["step"], row["success"].get(head)] for row in read_validation(directory)]
        records.append(record)
    return records


def default_cell(method: str, axis: str) -> tuple[float, float]:
    """The (value, outer learning rate) the factorial's cells train with: the method's own
    inner step size or config field default, and configs/factorial.yaml's Adam 1e-3."""
    train = TrainConfig.for_method(method)
    if axis == INNER_LR:
        return train.inner.step_size, 1e-3
    fields = {f.name: f.default for f in dataclasses.fields(method_entry(method).config_type)}
    return float(fields[axis]), 1e-3


def choose(records: list[dict]) -> dict[str, dict]:
    """Each method's chosen cell, by the factorial's criterion read on validation: the best
    own-demo success among the cells whose own - swapped gap is at least READS_DEMO_MARGIN
    points (a tie: the larger gap); when no cell has such a gap, the largest gap (a tie: the
    better own score). A cell that scores as well with another task's demo has learned the
    training scenes, not the demo. Cells still tied: the smallest value, then the smallest
    outer learning rate."""
    chosen: dict[str, tuple] = {}
    for record in sorted(records, key=lambda r: (r["tuning"]["value"], r["tuning"]["outer_lr"])):
        own, gap = rate(record["own"]), rate(record["own"]) - rate(record["swapped"])
        reads = gap >= READS_DEMO_MARGIN
        key = (reads, own, gap) if reads else (reads, gap, own)
        if record["method"] not in chosen or key > chosen[record["method"]][0]:
            chosen[record["method"]] = (key, record)
    return {method: record for method, (_, record) in chosen.items()}


def _same_cell(record: dict, value: float, outer_lr: float) -> bool:
    tuning = record["tuning"]
    return abs(tuning["value"] - value) <= 1e-9 * value and abs(tuning["outer_lr"] - outer_lr) <= 1e-12


def tuning_markdown(records: list[dict]) -> str:
    """One table row per method: every cell's own / swapped success on validation, the chosen
    cell and the factorial's cell, and McNemar's test of the two on the same pairs."""
    methods = list(dict.fromkeys(r["method"] for r in records))
    chosen = choose(records)
    lines = [MARKERS[0], "",
             "Own demo / swapped demo, % success of the main head on the method's validation split "
             "(final weights of a short run). **Bold**: the method's choice (the best own-demo score among "
             f"the cells whose own - swapped gap is at least {READS_DEMO_MARGIN:g} points; without one, the largest gap); "
             "*italic*: the cell the factorial trains with. p: McNemar's exact test of the two "
             "cells' own-demo successes on the same pairs, descriptive only: the choice is the best of the "
             "method's cells on these pairs, so the p-value is optimistic.", ""]
    for method in methods:
        rows = [r for r in records if r["method"] == method]
        axis = rows[0]["tuning"]["axis"]
        values = sorted({r["tuning"]["value"] for r in rows})
        rates = sorted({r["tuning"]["outer_lr"] for r in rows})
        default = default_cell(method, axis)
        factorial = next((r for r in rows if _same_cell(r, *default)), None)
        best = chosen[method]
        pairs = len(best["own"])
        title = "inner step" if axis == INNER_LR else axis
        parts = rows[0].get("designed", []) + rows[0].get("switches", [])
        lines += [f"**{method}** ({rows[0]['head']}, {'RGB + hue' if rows[0]['hue_bins'] else 'RGB'}"
                  f"{', ' + ', '.join(parts) if parts else ''}; "
                  f"{rows[0]['iterations']} iterations, seed {rows[0]['seed']}, {pairs} pairs of "
                  f"{Path(str(rows[0]['data'])).name})", "",
                  "| " + title + " | " + " | ".join(f"Adam {lr:g}" for lr in rates) + " |",
                  "|---|" + "---|" * len(rates)]
        for value in values:
            cells = []
            for lr in rates:
                record = next((r for r in rows if _same_cell(r, value, lr)), None)
                if record is None:
                    cells.append("not run")
                    continue
                text = f"{rate(record['own']):.1f} / {rate(record['swapped']):.1f}"
                if record is best:
                    text = f"**{text}**"
                if record is factorial:
                    text = f"*{text}*"
                cells.append(text)
            lines.append(f"| {value:g} | " + " | ".join(cells) + " |")
        if factorial is not None and factorial is not best:
            only_best, only_factorial, p = mcnemar_exact(best["own"], factorial["own"])
            verdict = (f"chosen {title} {best['tuning']['value']:g}, Adam {best['tuning']['outer_lr']:g}; "
                       f"against the factorial's cell {only_best} / {only_factorial} pairs, p = {p:.2g}")
        elif factorial is best:
            verdict = "the factorial's cell is the choice"
        else:
            verdict = f"chosen {title} {best['tuning']['value']:g}, Adam {best['tuning']['outer_lr']:g}"
        lines += ["", f"Choice: {verdict}.", ""]
    lines.append(MARKERS[1])
    return "\n".join(lines)


def plot_tuning(records: list[dict], path: Path) -> None:
    """One heat map per method: own-demo success over (value, outer learning rate), the
    swapped-demo score beside each, the choice outlined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = list(dict.fromkeys(r["method"] for r in records))
    chosen = choose(records)
    columns = min(4, len(methods))
    rows_of_panels = -(-len(methods) // columns)
    figure, axes = plt.subplots(rows_of_panels, columns, figsize=(3.2 * columns, 3.0 * rows_of_panels), squeeze=False)
    for axis in axes.flat[len(methods):]:
        axis.axis("off")
    for axis, method in zip(axes.flat, methods):
        rows = [r for r in records if r["method"] == method]
        values = sorted({r["tuning"]["value"] for r in rows})
        rates = sorted({r["tuning"]["outer_lr"] for r in rows})
        grid = np.full((len(values), len(rates)), np.nan)
        for r in rows:
            i, j = values.index(r["tuning"]["value"]), rates.index(r["tuning"]["outer_lr"])
            grid[i, j] = rate(r["own"])
            axis.annotate(f"{rate(r['own']):.0f}/{rate(r['swapped']):.0f}", (j, i), ha="center", va="center", fontsize=8)
            if r is chosen[method]:
                axis.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, linewidth=2, edgecolor="black"))
        axis.imshow(grid, cmap="viridis", vmin=0, vmax=100, aspect="auto")
        axis.set_xticks(range(len(rates)), [f"{lr:g}" for lr in rates], fontsize=7)
        axis.set_yticks(range(len(values)), [f"{v:g}" for v in values], fontsize=7)
        axis.set_xlabel("outer learning rate", fontsize=7)
        axis.set_ylabel("inner step" if rows[0]["tuning"]["axis"] == INNER_LR else rows[0]["tuning"]["axis"], fontsize=7)
        axis.set_title(method, fontsize=9)
    figure.suptitle("Tuning sweep: validation success, own / swapped demo (%); box: the choice", fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
