"""What a goal predictor reads on the conjunction track: of the bin it chose (the bin whose
centre is nearest its goal, when within the success radius), which attributes (colour, shape,
floor pattern) equal the target's. Every scene holds the 2 x 2 x 2 cube of two values per
attribute, so a predictor blind to an attribute shares it with the target in half the pairs
it lands on a bin, and one that reads it in all of them."""

from __future__ import annotations

import numpy as np

from learned.data.dataset import DemoDataset
from learned.training.evaluation import SUCCESS_RADIUS

ATTRIBUTES = ("colour", "shape", "pattern")


def _appearance(episode: dict, index: int) -> tuple:
    return (tuple(np.round(episode["bins_rgba"][index][:3], 4)), str(episode["bins_shape"][index]),
            str(episode["bins_pattern"][index]))


def chosen_bin_attributes(records: list[dict], dataset: DemoDataset) -> dict | None:
    """For the records of an offline evaluation (each with `query_id` and `predicted_W`):
    "on_a_bin", the share of pairs whose goal lies within the success radius of some bin's
    centre, and per attribute the share of those whose chosen bin has the target's value.
    None unless the split is of the conjunction track."""
    if dataset.attrs.get("track") != "conjunction" or not records:
        return None
    index_of = {int(name): i for i, name in enumerate(dataset.episode_names)}
    on_bin, same = 0, dict.fromkeys(ATTRIBUTES, 0)
    for record in records:
        query = dataset.episode(index_of[int(record["query_id"])])
        centres = query["bins_pose"][:, :2]
        predicted = np.asarray(record["predicted_W"][:2], dtype=float)
        if not np.all(np.isfinite(predicted)):
            continue
        distance = np.linalg.norm(centres - predicted, axis=1)
        chosen = int(np.argmin(distance))
        if distance[chosen] > SUCCESS_RADIUS:
            continue
        on_bin += 1
        target = int(np.argmin(np.linalg.norm(centres - np.asarray(query["target_centre_W"][:2]), axis=1)))
        for name, a, b in zip(ATTRIBUTES, _appearance(query, chosen), _appearance(query, target)):
            same[name] += a == b
    shares = {name: (count / on_bin if on_bin else None) for name, count in same.items()}
    return {"pairs": len(records), "on_a_bin": on_bin / len(records), "same_as_target": shares}


def attributes_line(summary: dict) -> str:
    shares = summary["same_as_target"]
    parts = ", ".join(f"{name} {100 * shares[name]:.0f}%" for name in ATTRIBUTES if shares[name] is not None)
    return (f"chosen bin (goal within {100 * SUCCESS_RADIUS:.0f} cm of a bin centre in {100 * summary['on_a_bin']:.0f}% "
            f"of pairs) shares the target's {parts or '-'} (blind to an attribute: 50%)")
