"""Aggregates of pick-to-bin episodes."""

from __future__ import annotations

from learned.reporting.intervals import wilson_interval
from stack.sim.episode import EpisodeResult


def summarize(results: list[EpisodeResult]) -> dict:
    successes = sum(r.success for r in results)
    low, high = wilson_interval(successes, len(results))
    planned = [r.planning_time_s for r in results if r.planning_time_s > 0]
    simulated = [r for r in results if r.simulated_time_s > 0]
    return {
        "episodes": len(results),
        "successes": successes,
        "success_rate": successes / len(results) if results else 0.0,
        "success_rate_95ci": [low, high],
        "mean_planning_time_s": sum(planned) / len(planned) if planned else None,
        "max_planning_time_s": max(planned) if planned else None,
        "real_time_factor": (
            sum(r.simulated_time_s for r in simulated) / sum(r.simulation_wall_time_s for r in simulated)
            if simulated else None
        ),
    }
