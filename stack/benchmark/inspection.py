"""Checks of a split that say what its scenes give away without a demo.

- The targetness check: how well "is this appearance a target" can be told from the scenes
  alone. Target rates per appearance key (hue bucket, shape, pattern, and their combinations)
  are fitted on the scenes of half the tasks; the reader best on those scenes picks a bin in
  each scene of the other half, and its success there (with a 95% interval) is reported beside
  chance (1 / number of bins). A split
  where appearances are targets and decoys about equally often scores at chance.
- The structure reader: picks the bin that shares the most attributes with the scene's other
  bins, from the stored geometry. A scene built around its target (the target at the centre
  of its decoys) gives the target away to it.
- Hue separation between two splits: the smallest hue distance between any bin of one and any
  bin of the other.
"""

from __future__ import annotations

import collections
import colorsys
import itertools

import numpy as np

from perception.errors import UserError

from stack.benchmark.tasks import hue_distance

HUE_BUCKETS = 20
_KEYS = ("hue", "shape", "pattern")
# Hues this close count as alike for the structure reader: the paper track's near-colour decoy
# (3.5-7% of the circle away) is alike; the conjunction track's two colours (12%+ apart) are not.
SAME_HUE = 0.08


def scene_bins(dataset) -> list[tuple[int, int, list[dict]]]:
    """(task id, target index, bins) of every scene of a split (test2's corrupted copies
    share test1's scenes and count once); a bin is a dict of hue, shape and pattern."""
    task_ids = dataset.attribute("task_id")
    targets = dataset.attribute("target_index")
    augmentations = dataset.attribute("augmentation")
    scenes = []
    for index in range(len(dataset)):
        if augmentations[index]:
            continue
        fields = dataset.fields_of(index, ("bins_rgba", "bins_shape", "bins_pattern"))
        rgba, shapes = fields["bins_rgba"], fields["bins_shape"]
        patterns = fields.get("bins_pattern", ["plain"] * len(shapes))
        bins = [
            {"hue": colorsys.rgb_to_hsv(*colour[:3])[0], "shape": shape, "pattern": pattern}
            for colour, shape, pattern in zip(rgba, shapes, patterns)
        ]
        scenes.append((int(task_ids[index]), int(targets[index]), bins))
    return scenes


def _key(bin_: dict, features: tuple[str, ...]) -> tuple:
    return tuple(int(bin_["hue"] * HUE_BUCKETS) % HUE_BUCKETS if f == "hue" else bin_[f] for f in features)


def _pick_accuracy(scenes, score) -> float:
    """Expected success of picking the highest-scoring bin of each scene, ties broken at random."""
    total = 0.0
    for _, target, bins in scenes:
        scores = np.array([score(b) for b in bins], dtype=float)
        best = np.flatnonzero(scores == scores.max())
        total += (target in best) / len(best)
    return total / len(scenes)


def targetness_check(dataset) -> dict:
    """Fits each reader's target rates on the scenes of the even tasks, chooses the reader that
    does best on those same scenes, and scores it on the scenes of the odd tasks, with a 95%
    Wilson interval: the check is at chance when chance lies inside it."""
    from learned.reporting.intervals import wilson_interval

    scenes = scene_bins(dataset)
    if not scenes:
        raise UserError(f"{dataset.path}: no scenes to check")
    fit = [s for s in scenes if s[0] % 2 == 0]
    held = [s for s in scenes if s[0] % 2 == 1] or fit
    chance = float(np.mean([1.0 / len(bins) for _, _, bins in held]))
    fitted, scored = {}, {}
    for size in range(1, len(_KEYS) + 1):
        for features in itertools.combinations(_KEYS, size):
            targets, seen = collections.Counter(), collections.Counter()
            for _, target, bins in fit:
                for index, bin_ in enumerate(bins):
                    key = _key(bin_, features)
                    seen[key] += 1
                    targets[key] += index == target
            # An appearance never seen in the fitted half scores the overall target rate.
            prior = sum(targets.values()) / max(sum(seen.values()), 1)

            def score(bin_, targets=targets, seen=seen, features=features):
                key = _key(bin_, features)
                return (targets[key] + prior) / (seen[key] + 1)

            name = "+".join(features)
            fitted[name] = _pick_accuracy(fit, score)
            scored[name] = _pick_accuracy(held, score)
    best = max(fitted, key=fitted.get)
    low, high = wilson_interval(round(scored[best] * len(held)), len(held))
    return {
        "scenes_fitted": len(fit),
        "scenes_scored": len(held),
        "chance": chance,
        "best_reader": best,
        "best_accuracy": scored[best],
        "best_accuracy_ci95": [low, high],
        "at_chance": bool(low <= chance <= high),
        "readers": scored,
        "structure_reader_accuracy": structure_reader(held),
    }


def structure_reader(scenes) -> float:
    """Success of picking the bin that shares the most attributes with the other bins."""

    def shared(a: dict, b: dict) -> int:
        return int(hue_distance(a["hue"], b["hue"]) < SAME_HUE) + int(a["shape"] == b["shape"]) + int(a["pattern"] == b["pattern"])

    total = 0.0
    for _, target, bins in scenes:
        scores = np.array([sum(shared(a, b) for b in bins if b is not a) for a in bins])
        best = np.flatnonzero(scores == scores.max())
        total += (target in best) / len(best)
    return total / len(scenes)


def bin_hues(dataset) -> np.ndarray:
    return np.array([b["hue"] for _, _, bins in scene_bins(dataset) for b in bins])


def hue_separation(dataset, other) -> float:
    """The smallest hue distance between a bin of `dataset` and a bin of `other`."""
    a, b = np.unique(np.round(bin_hues(dataset), 6)), np.unique(np.round(bin_hues(other), 6))
    difference = np.abs(a[:, None] - b[None, :]) % 1.0
    return float(np.minimum(difference, 1.0 - difference).min())
