"""The one shape of every `--json` result (pick-to-bin, eval-offline, meta-eval, the benchmarks).

A results document is a JSON object:

    {"schema": "mlma-pick-to-bin/results", "schema_version": 1,
     "kind": "pick-to-bin" | "eval-offline" | "meta-eval" | "bench-...",
     "created": ISO 8601 time (UTC), "package_version": str | None, "git_commit": str | None,
     "command": the command line, "settings": {...}, "records": [one object per episode or pair],
     "summary": {group: {"trials", "successes", "rate", "ci95": [low, high], ...}},
     "metrics": {name: number or object}}

`summary` holds success tallies (95% Wilson intervals), keyed by head or "overall"; `metrics`
holds measurements that are not tallies (timings, throughput). docs/results_schema.md
describes the fields.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Iterable, TypedDict

from learned.reporting.intervals import wilson_interval
from perception.errors import UserError

SCHEMA = "mlma-pick-to-bin/results"
SCHEMA_VERSION = 1
DISTRIBUTION = "mlma-pick-to-bin"
OVERALL = "overall"


class Tally(TypedDict):
    trials: int
    successes: int
    rate: float
    ci95: list[float]


class ResultsDocument(TypedDict):
    schema: str
    schema_version: int
    kind: str
    created: str | None
    package_version: str | None
    git_commit: str | None
    command: str
    settings: dict
    records: list[dict]
    summary: dict[str, Tally]
    metrics: dict


def tally(successes: int, trials: int) -> Tally:
    """Successes out of trials, their rate and its 95% Wilson interval."""
    low, high = wilson_interval(successes, trials)
    return {"trials": int(trials), "successes": int(successes),
            "rate": successes / trials if trials else 0.0, "ci95": [low, high]}


def tally_records(records: Iterable[dict], key: str = "success") -> Tally:
    """The tally of records whose `key` field is true or false."""
    outcomes = [bool(record[key]) for record in records]
    return tally(sum(outcomes), len(outcomes))


def package_version() -> str | None:
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_commit() -> str | None:
    """The commit of the git checkout this package runs from (an editable install), or None
    when it runs from elsewhere (an installed copy, even one inside a checkout's .venv)."""
    root = Path(__file__).resolve().parents[2]
    try:
        completed = subprocess.run(["git", "rev-parse", "--show-toplevel", "HEAD"], cwd=root,
                                   capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    lines = completed.stdout.split()
    if completed.returncode != 0 or len(lines) != 2 or Path(lines[0]).resolve() != root:
        return None
    return lines[1]


def command_line(program: str, argv: list[str] | None = None) -> str:
    """`program` and its arguments (sys.argv's when `argv` is None), quoted for a shell."""
    arguments = sys.argv[1:] if argv is None else [str(a) for a in argv]
    return shlex.join([program, *arguments])


def results_document(kind: str, command: str, settings: dict, records: list[dict],
                     summary: dict[str, Tally], metrics: dict | None = None) -> ResultsDocument:
    """A document of this run: `kind`, its command line, settings, records and summary, stamped
    with the time, the package version and the git commit."""
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "kind": kind,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "package_version": package_version(),
        "git_commit": git_commit(),
        "command": command,
        "settings": settings,
        "records": records,
        "summary": summary,
        "metrics": metrics or {},
    }


def check_document(document, source: str = "document") -> ResultsDocument:
    """`document` if it is a results document of this schema; ValueError naming what is wrong."""
    if not isinstance(document, dict) or document.get("schema") != SCHEMA:
        raise UserError(f"{source}: not a results document (no \"schema\": \"{SCHEMA}\")")
    if document.get("schema_version") != SCHEMA_VERSION:
        raise UserError(f"{source}: schema_version {document.get('schema_version')!r}, expected {SCHEMA_VERSION}")
    missing = [field for field in ResultsDocument.__annotations__ if field not in document]
    if missing:
        raise UserError(f"{source}: missing {', '.join(missing)}")
    return document


def write_document(document: ResultsDocument, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=2) + "\n")


def read_documents(path: Path) -> list[ResultsDocument]:
    """The documents of a .json file (one document) or a .jsonl file (one document a line)."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file of JSON documents") from None
    try:
        if path.suffix == ".jsonl":
            documents = [json.loads(line) for line in text.splitlines() if line.strip()]
        else:
            documents = [json.loads(text)]
    except json.JSONDecodeError as error:
        raise UserError(f"{path}: not JSON ({error})") from None
    return [check_document(d, f"{path} (document {index + 1})") for index, d in enumerate(documents)]


# meta-eval: evaluate_checkpoint's summary (success rate per head over "pairs" pairs) as a
# document, and back; the tables (learned.reporting.meta_tables) read either shape.
EVALUATION_SETTINGS = ("checkpoint", "data", "split", "method", "domain", "stride")
SWAP_SETTINGS = ("swap_demos", "swap_seed")  # present when the evaluation names them


def evaluation_document(evaluation: dict, command: str, limit: int | None = None) -> ResultsDocument:
    """`evaluate_checkpoint`'s summary as a meta-eval document, one tally per head."""
    pairs = int(evaluation["pairs"])
    settings = {key: evaluation.get(key) for key in EVALUATION_SETTINGS} | {"limit": limit}
    settings |= {key: evaluation[key] for key in SWAP_SETTINGS if key in evaluation}
    records = evaluation.get("records") or []
    if records:
        summary = {head: tally(sum(bool(r["success"][head]) for r in records), len(records))
                   for head in evaluation["success"]}
    else:
        summary = {head: tally(round(rate * pairs), pairs) for head, rate in evaluation["success"].items()}
    return results_document("meta-eval", command, settings, records, summary)


def checkpoint_evaluation(document: dict) -> dict:
    """A meta-eval document (or a flat evaluate_checkpoint summary, returned as it is) as
    {"checkpoint", "data", "split", "method", "domain", "stride", "pairs", "success": head -> rate}."""
    if "schema" not in document:
        return document
    document = check_document(document)
    if document["kind"] != "meta-eval":
        raise UserError(f"a {document['kind']} document, not a meta-eval one")
    summary = document["summary"]
    pairs = max((entry["trials"] for entry in summary.values()), default=0)
    settings = document["settings"]
    return {**{key: settings.get(key) for key in EVALUATION_SETTINGS},
            **{key: settings[key] for key in SWAP_SETTINGS if key in settings}, "pairs": pairs,
            "success": {head: entry["rate"] for head, entry in summary.items()}}
