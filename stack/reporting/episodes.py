"""Pick-to-bin episodes as a results document (`learned.reporting.results`): one record per
episode, their success tally and their timings."""

from __future__ import annotations

import dataclasses
import statistics

from learned.reporting.results import OVERALL, ResultsDocument, Tally, results_document, tally_records
from stack.sim.episode import EpisodeResult


def episode_summary(results: list[EpisodeResult]) -> dict[str, Tally]:
    return {OVERALL: tally_records(dataclasses.asdict(r) for r in results)}


def episode_metrics(results: list[EpisodeResult]) -> dict:
    """Planning time (episodes that planned), the real-time factor (episodes that simulated),
    and in the perceived state the object's pose error and perception's time (median, max)."""
    planned = [r.planning_time_s for r in results if r.planning_time_s > 0]
    simulated = [r for r in results if r.simulated_time_s > 0]
    perception = {}
    for name, values in (
        ("object_position_error_cm", [r.object_position_error_cm for r in results]),
        ("object_yaw_error_deg", [r.object_yaw_error_deg for r in results]),
        ("perception_time_s", [r.perception_time_s for r in results]),
    ):
        values = [v for v in values if v is not None]
        if values:
            perception[f"median_{name}"] = float(statistics.median(values))
            perception[f"max_{name}"] = float(max(values))
    return {
        "mean_planning_time_s": sum(planned) / len(planned) if planned else None,
        "max_planning_time_s": max(planned) if planned else None,
        "real_time_factor": (
            sum(r.simulated_time_s for r in simulated) / sum(r.simulation_wall_time_s for r in simulated)
            if simulated else None
        ),
        **perception,
    }


def episodes_document(kind: str, command: str, settings: dict, results: list[EpisodeResult],
                      metrics: dict | None = None) -> ResultsDocument:
    """`results` as a document of `kind`; `metrics` adds to the episodes' own."""
    return results_document(kind, command, settings, [dataclasses.asdict(r) for r in results],
                            episode_summary(results), {**episode_metrics(results), **(metrics or {})})
