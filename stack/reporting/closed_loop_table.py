"""The closed-loop table: `pick-to-bin --json` results (`learned.reporting.results` documents)
gathered into docs/results.md and a PNG, one row per predictor (and head), one column per demo
kind, each cell with its command. results/closed_loop.jsonl keeps the committed cells, one
document a line.

    pick-to-bin --predictor color-match --episodes 100 --seed 2000 --no-meshcat \
        --demo-domain human --json out/closed_loop/color-match_human.json
    closed-loop-table results/closed_loop.jsonl out/closed_loop/*.json --markdown docs/results.md \
        --png docs/images/closed_loop.png
"""

from __future__ import annotations

from pathlib import Path

from learned.reporting.results import OVERALL, read_documents
from perception.errors import UserError


BEGIN = "<!-- closed-loop table: begin -->"
END = "<!-- closed-loop table: end -->"


def markers(section: str | None = None) -> tuple[str, str]:
    """The page's markers of the table: the default table's, or those of a named section
    (a second table in the same page, for example one of other scenes)."""
    if not section:
        return BEGIN, END
    return f"<!-- closed-loop table {section}: begin -->", f"<!-- closed-loop table {section}: end -->"
COLUMNS = (("human", "human demo"), ("noisy", "noisy human demo"), ("robot", "robot demo"), ("none", "no demo"))


def column_of(settings: dict) -> str:
    domain = settings.get("demo_domain")
    if domain is None:
        return "none"
    return "noisy" if domain == "human" and settings.get("noise") else domain


def gather(paths: list[Path]) -> dict[str, dict[str, dict]]:
    """row label -> column -> {"summary": the overall tally, "command"}, from .json documents and
    .jsonl files of them; a later document for the same cell wins."""
    rows: dict[str, dict[str, dict]] = {}
    for path in paths:
        try:
            documents = read_documents(path)
        except OSError as error:
            raise UserError(f"{path}: {error}") from None
        for document in documents:
            if document["kind"] != "pick-to-bin":
                raise UserError(f"{path}: a {document['kind']} document, not a pick-to-bin one")
            settings = document["settings"]
            label = settings["predictor"] + (f" ({settings['head']})" if settings.get("head") else "")
            rows.setdefault(label, {})[column_of(settings)] = {"summary": document["summary"][OVERALL],
                                                               "command": document["command"]}
    return rows


def format_cell(entry: dict | None) -> str:
    if entry is None:
        return "-"
    s = entry["summary"]
    low, high = s["ci95"]
    return f"{s['successes']}/{s['trials']} ({100 * s['rate']:.0f}%, CI {100 * low:.0f}-{100 * high:.0f})"


def markdown(rows: dict[str, dict[str, dict]], section: str | None = None) -> str:
    begin, end = markers(section)
    lines = [begin, "", "| predictor | " + " | ".join(title for _, title in COLUMNS) + " |",
             "|---|" + "---|" * len(COLUMNS)]
    for label, cells in rows.items():
        lines.append(f"| {label} | " + " | ".join(format_cell(cells.get(key)) for key, _ in COLUMNS) + " |")
    lines += ["", "Commands (one per cell):", ""]
    for label, cells in rows.items():
        for key, _ in COLUMNS:
            if key in cells:
                lines.append(f"- {label}, {key}: `{cells[key]['command']}`")
    lines += ["", end]
    return "\n".join(lines)


def plot(rows: dict[str, dict[str, dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = list(rows)
    figure, axis = plt.subplots(figsize=(10, 0.5 * len(labels) + 1.5))
    width = 0.8 / len(COLUMNS)
    for index, (key, title) in enumerate(COLUMNS):
        rates, errors = [], [[], []]
        for label in labels:
            entry = rows[label].get(key)
            rate = entry["summary"]["rate"] if entry else np.nan
            low, high = entry["summary"]["ci95"] if entry else (np.nan, np.nan)
            rates.append(100 * rate)
            # Wilson bounds can sit a rounding error inside the rate at 0% and 100%.
            errors[0].append(max(0.0, 100 * (rate - low)) if entry else np.nan)
            errors[1].append(max(0.0, 100 * (high - rate)) if entry else np.nan)
        axis.barh(np.arange(len(labels)) + index * width, rates, width, xerr=errors, label=title, capsize=2)
    axis.set_yticks(np.arange(len(labels)) + width * (len(COLUMNS) - 1) / 2, labels)
    axis.invert_yaxis()
    axis.set_xlim(0, 100)
    axis.set_xlabel("closed-loop success (%), 95% Wilson interval")
    axis.legend(loc="lower right")
    axis.grid(axis="x", alpha=0.3)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
