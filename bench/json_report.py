"""The benchmarks' one output: a results document (`learned.reporting.results`, kind
"bench-<name>") as JSON on stdout, and in --out when given."""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import time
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


def machine_settings(load: "OtherLoad", note: str, **more) -> dict:
    """A record's settings.machine: the cores, Python, what `more` adds (torch, the GPU), the
    cores other processes kept busy since `load` was made, and the --note (None when empty)."""
    return {"cpus": os.cpu_count(), "python": platform.python_version(), **more,
            "other_processes_cores": load.cores(), "note": note or None}


class OtherLoad:
    """How busy the machine was with other work while a benchmark ran: the CPU time of every
    process but this one (and its children), in cores, averaged over the wall time between
    `OtherLoad()` and `.cores()`, from /proc/stat. None where /proc/stat is not there. Timings
    taken beside other work are slower and move from run to run; a record says how much there
    was."""

    def __init__(self):
        self._start = self._snapshot()

    @staticmethod
    def _snapshot():
        try:
            fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
            user, nice, system, _idle, _iowait, irq, softirq, steal = (int(f) for f in fields[:8])
        except (OSError, IndexError, ValueError):
            return None
        ticks = os.sysconf("SC_CLK_TCK")
        busy = (user + nice + system + irq + softirq + steal) / ticks
        own = os.times()
        return time.monotonic(), busy, own.user + own.system + own.children_user + own.children_system

    def cores(self) -> float | None:
        end = self._snapshot()
        if self._start is None or end is None or end[0] <= self._start[0]:
            return None
        other = (end[1] - self._start[1]) - (end[2] - self._start[2])
        # Both clocks tick in hundredths of a second: over a short run the difference can stray
        # past the machine's cores or below zero.
        return round(min(max(other / (end[0] - self._start[0]), 0.0), float(os.cpu_count() or 1)), 3)
