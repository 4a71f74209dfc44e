"""The paper's Tables I-III: run records, gathered per row, written as Markdown and as a PNG.

A run record is one JSON object per run (one row label and seed): the method, its model
config, a summary of its training config, the seed, the step its weights are from, and its
evaluations per split (`success` per head). `run_records` reads them from a runs directory
(RUNS/<row>/seed<k>/{config.json,training_state.json,eval_<split>.json}, written by
`table-runs`, and eval_<split>_swapped.json where the run was also scored with another task's
demo, `meta-eval --swap-demos`); `write_records` / `read_records` keep them as a JSON-lines
file (one line per run), so the tables can be rebuilt without the runs. A record of a schema-2
split says so (`schema_version`: 2; absent, schema 1), so the picture draws that schema's floors.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np

from learned.methods.registry import method_entry
from learned.reporting.results import checkpoint_evaluation
from learned.reporting.table_references import FLOORS, PAPER, PAPER_SOURCE
from learned.training.table_runs import TABLE_ROWS
from perception.errors import UserError

TABLE_BEGIN = "<!-- meta-eval --table: begin -->"
TABLE_END = "<!-- meta-eval --table: end -->"
TABLES = (("test1", "Table I: test1 (human demos)"), ("test2", "Table II: test2 (noisy human demos)"),
          ("test3", "Table III: test3 (robot demos)"))
RECORD_VERSION = 1
# The training config fields a record keeps (the rest: checkpoint cadence, the seed, which is
# the record's own field).
TRAIN_FIELDS = ("iterations", "batch", "outer_lr", "support_domain", "robot_demo_fraction", "enhance_images",
                "validation_pairs", "inner")
# tqdm's closing line of a training run, e.g. "1000/1000 [12:34<00:00, 1.3it/s]".
_PROGRESS = re.compile(r"(\d+)/\1 \[(?:(\d+):)?(\d+):(\d+)<")


def _training_seconds(log: Path) -> float | None:
    """The training time a run's log gives (its progress bar's last elapsed time), if any."""
    if not log.is_file():
        return None
    matches = _PROGRESS.findall(log.read_text(errors="replace"))
    if not matches:
        return None
    _, hours, minutes, seconds = matches[-1]
    return 3600 * int(hours or 0) + 60 * int(minutes) + int(seconds)


def run_records(runs: Path) -> list[dict]:
    """One record per run under `runs` that has at least one evaluation (a run still training
    is left out, so a row's seeds are the runs its cells count)."""
    records = []
    for config_path in sorted(runs.glob("*/seed*/config.json")):
        directory = config_path.parent
        evals = {split: directory / f"eval_{split}.json" for split, _ in TABLES}
        evals = {split: path for split, path in evals.items() if path.is_file()}
        if not evals:
            continue
        config = json.loads(config_path.read_text())
        state_path = directory / "training_state.json"
        step = json.loads(state_path.read_text()).get("step") if state_path.is_file() else None
        evaluations = {}
        for split, path in evals.items():
            evaluation = checkpoint_evaluation(json.loads(path.read_text()))
            evaluations[split] = {key: evaluation.get(key) for key in ("checkpoint", "data", "domain", "pairs", "stride")}
            evaluations[split]["success"] = evaluation["success"]
            swapped = directory / f"eval_{split}_swapped.json"
            if swapped.is_file():
                evaluations[split]["swapped_success"] = checkpoint_evaluation(json.loads(swapped.read_text()))["success"]
        record = {"version": RECORD_VERSION, "label": directory.parent.name, "seed": int(directory.name.removeprefix("seed")),
                  "method": config["method"], "model": config["model"], "heads": config.get("heads"),
                  "train": {field: config["train"][field] for field in TRAIN_FIELDS if field in config["train"]},
                  "data": config.get("data"), "val": config.get("val"), "step": step, "eval": evaluations}
        schema = _schema_of(directory)
        if schema != 1:
            record["schema_version"] = schema
        seconds = _training_seconds(directory.parent / f"{directory.name}.log")
        if seconds is not None:
            record["training_seconds"] = seconds
        records.append(record)
    return _sorted(records)


def _schema_of(directory: Path) -> int:
    """The dataset schema a run was scored on: RUN/schema_version (a one-line file) where the
    runs directory names it, else 1."""
    path = directory / "schema_version"
    return int(path.read_text().strip()) if path.is_file() else 1


def _sorted(records: list[dict]) -> list[dict]:
    """Records in the tables' row order (TABLE_ROWS, then other labels by name), then by seed."""
    order = {row.label: index for index, row in enumerate(TABLE_ROWS)}
    return sorted(records, key=lambda r: (order.get(r["label"], len(order)), r["label"], r["seed"]))


def write_records(records: list[dict], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(record) + "\n" for record in records))


def read_records(path: Path) -> list[dict]:
    records = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise UserError(f"{path}:{number}: not a JSON line ({error})") from None
        missing = {"label", "seed", "method", "model", "train", "eval"} - set(record)
        if missing:
            raise UserError(f"{path}:{number}: a run record without {sorted(missing)}")
        records.append(record)
    return _sorted(records)


def load_records(source: Path) -> list[dict]:
    """Records from a record file (.jsonl) or a runs directory."""
    if source.is_dir():
        return run_records(source)
    if source.is_file():
        return read_records(source)
    raise UserError(f"{source} is neither a runs directory nor a record file")


def weights_read(evaluation: dict) -> str:
    return "RUN/best" if Path(evaluation["checkpoint"] or "").name == "best" else "final weights"


def rows_from_records(records: list[dict]) -> dict[str, dict]:
    """label -> {"method", "model", "train", "seeds", "splits": split -> head -> [rates], "swapped": the
    same with another task's demo (where scored), "read_at", "schema_version"}."""
    rows: dict[str, dict] = {}
    for record in _sorted(records):
        row = rows.setdefault(record["label"], {"method": record["method"], "model": record["model"], "train": record["train"],
                                                "seeds": [], "splits": {}, "swapped": {}, "read_at": set(),
                                                "schema_version": record.get("schema_version", 1)})
        row["seeds"].append(record["seed"])
        for split, evaluation in record["eval"].items():
            row["read_at"].add(weights_read(evaluation))
            for head, rate in evaluation["success"].items():
                row["splits"].setdefault(split, {}).setdefault(head, []).append(rate)
            for head, rate in evaluation.get("swapped_success", {}).items():
                row["swapped"].setdefault(split, {}).setdefault(head, []).append(rate)
    return rows


def gather(source: Path) -> dict[str, dict]:
    """The table rows of a runs directory or a record file."""
    return rows_from_records(load_records(source))


def cell(rates: list[float] | None) -> str:
    if not rates:
        return "-"
    values = 100 * np.asarray(rates)
    if len(values) == 1:
        return f"{values[0]:.1f}% (1 seed)"
    return f"{values.mean():.1f} ± {values.std():.1f}% ({len(values)} seeds)"


def row_options(row: dict) -> dict:
    """The row's config fields that differ from its method's defaults, besides n and d (their
    own columns) and the table config's size (the same for every run); with them the training's
    robot_demo_fraction where it is above 0."""
    entry = method_entry(row["method"])
    default = dataclasses.asdict(entry.config_type(method=row["method"]))
    shown = set(default) - {"num_heads", "decay", "channels", "resolution", "method"}
    options = {field: row["model"][field] for field in sorted(shown) if field in row["model"] and row["model"][field] != default[field]}
    if row["train"].get("robot_demo_fraction"):  # a training switch that changes what the row learned from
        options["robot_demo_fraction"] = row["train"]["robot_demo_fraction"]
    return options


def table_markdown(rows: dict[str, dict], source: Path, command: str | None = None) -> str:
    """The tables' Markdown block (with its markers). `command` is the command line that
    regenerates it, named in the block."""
    command = command or f"meta-eval --table {source}"
    lines = [TABLE_BEGIN, "", f"Generated by `{command}`, from its run records",
             "(one per run: its config, seed and evaluations; seeds and config below). Success within 8 cm of the",
             "target bin centre, mean ± std over the seeds recorded (population std, ddof 0); each head of a method is",
             "its own row. MIL has no test1/test2 entry: its inner loss clones a demo's actions, which human videos do",
             "not have.", ""]
    # With swapped-demo scores, each table gains their column and the gap, and opens with the
    # nothing-learned floors of the rows' size and schema.
    swapped = any(row["swapped"] for row in rows.values())
    columns = ["own demo", "another task's demo", "gap"] if swapped else ["success"]
    floors = floors_of(rows) if swapped else []
    for split, title in TABLES:
        lines += [f"### {title}", "", "| " + " | ".join(["method", "n", "d", "head", *columns]) + " |",
                  "|" + "---|" * (4 + len(columns))]
        for floor in (f for f in floors if split in f["values"]):
            own, other = floor["values"][split], floor.get("swapped", {}).get(split)
            shown, gap = ("-", "-") if other is None else (f"{other:.1f}%", f"{own - other:+.1f}")
            lines.append(f"| {floor['name']} (nothing learned) | - | - | - | {own:.1f}% | {shown} | {gap} |")
        for label, row in rows.items():
            n = row["model"].get("num_heads", "-")
            d = row["model"].get("decay", "-")
            name = row["method"] + "".join(f" ({field}={value})" for field, value in row_options(row).items())
            for head, rates in sorted(row["splits"].get(split, {}).items()):
                cells = [cell(rates)]
                if swapped:
                    other = row["swapped"].get(split, {}).get(head)
                    cells += [cell(other), "-" if not other else f"{100 * (np.mean(rates) - np.mean(other)):+.1f}"]
                lines.append(f"| {name} | {n} | {d} | {head} | {' | '.join(cells)} |")
        lines.append("")
    lines += ["Runs (label: method, seeds, iterations x batch, inner step size, input size, channels, the weights read):", ""]
    for label, row in rows.items():
        train, model = row["train"], row["model"]
        lines.append(f"- `{label}`: {row['method']}, seeds {sorted(row['seeds'])}, "
                     f"{train['iterations']} x {train['batch']}, inner step size {train['inner']['step_size']}, "
                     f"{model['resolution']} px, {model['channels']} channels, {' and '.join(sorted(row['read_at']))}")
    lines += ["", TABLE_END]
    return "\n".join(lines)


def floors_of(rows: dict[str, dict]) -> list[dict]:
    """The floors (learned.reporting.table_references.FLOORS) of the rows' input size and dataset
    schema, when every row shares them; none otherwise."""
    kinds = {(row["model"].get("resolution"), row.get("schema_version", 1)) for row in rows.values()}
    return FLOORS.get(kinds.pop(), []) if len(kinds) == 1 else []


_FLOOR_STYLE = {"random bin": ("tab:gray", "--"), "constant": ("tab:orange", ":"), "hue-histogram": ("tab:green", "-.")}


def plot_tables(rows: dict[str, dict], path: Path) -> None:
    """One panel per split: a bar per (row, head) with the seeds' std, vertical lines at the
    floors (learned.reporting.table_references.FLOORS, for the rows' input size and schema) and a marker
    at the paper's figure where the paper reports that row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [(label, head) for label, row in rows.items() for head in sorted({h for s in row["splits"].values() for h in s})]
    floors = floors_of(rows)
    figure, axes = plt.subplots(1, 3, figsize=(16, 0.35 * len(labels) + 2.6), sharey=True)
    positions = np.arange(len(labels))
    handles: dict[str, object] = {}
    for axis, (split, title) in zip(axes, TABLES):
        means = [100 * np.mean(rows[label]["splits"].get(split, {}).get(head, [np.nan])) for label, head in labels]
        stds = [100 * np.std(rows[label]["splits"].get(split, {}).get(head, [np.nan])) for label, head in labels]
        handles["this project: mean ± std over seeds"] = axis.barh(positions, means, xerr=stds, color="tab:blue", alpha=0.8)
        for floor in floors:
            value = floor["values"].get(split)
            if value is None:
                continue
            colour, style = _FLOOR_STYLE.get(floor["name"], ("black", "--"))
            if isinstance(value, (tuple, list)):
                handles[f"{floor['name']} (floor)"] = axis.axvspan(value[0], value[1], color=colour, alpha=0.3)
                text, where = f"{value[0]}-{value[1]}", value[1]
            else:
                handles[f"{floor['name']} (floor)"] = axis.axvline(value, color=colour, linestyle=style, linewidth=1.5)
                text, where = f"{value}", value
            axis.annotate(text, (where, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                          textcoords="offset points", fontsize=7, color=colour, rotation=90, va="top")
        paper = [(position, PAPER[key][split]) for position, key in enumerate(labels) if split in PAPER.get(key, {})]
        if paper:
            handles[PAPER_SOURCE] = axis.scatter([value for _, value in paper], [position for position, _ in paper],
                                                 marker="D", color="tab:red", s=22, zorder=3)
        axis.set_title(title)
        axis.set_xlim(0, 100)
        axis.set_xlabel("success within 8 cm (%)")
        axis.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(positions, [f"{label} ({head})" for label, head in labels])
    axes[0].invert_yaxis()
    figure.legend(list(handles.values()), list(handles), loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    figure.tight_layout(rect=(0, 0.04, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
