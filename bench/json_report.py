"""The benchmarks' one output: a results document (`learned.reporting.results`, kind
"bench-<name>") as JSON on stdout, and in --out when given."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from learned.reporting.results import ResultsDocument, Tally, results_document, write_document


def bench_document(name: str, settings: dict, records: list[dict] | None = None,
                   summary: dict[str, Tally] | None = None, metrics: dict | None = None) -> ResultsDocument:
    """The document of benchmark `name`, its command line the Python call that ran it."""
    command = shlex.join([Path(sys.executable).name, *sys.argv])
    return results_document(f"bench-{name}", command, settings, records or [], summary or {}, metrics)


def emit(document: ResultsDocument, out: Path | None) -> None:
    print(json.dumps(document, indent=2))
    if out:
        write_document(document, out)
