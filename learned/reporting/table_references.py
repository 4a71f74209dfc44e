"""Reference figures drawn on the Tables I-III picture: the floors a learned row must beat, and
the paper's reported success rates. Percent, per split; each figure names its source.

Floors (measured in this project, offline, within 8 cm of the target bin's centre), keyed by
(input size, dataset schema):
- random bin: `eval-offline --predictor random` (told the bin centres; reads no image, so the
  figure holds at every input size).
- constant: the training scenes' mean target for every query, the floor of a regression head
  that cannot tell the bins apart (`learned/predictors/floors.py`).
- hue-histogram: MLMA-DAML++'s colour pathway with fixed weights, nothing learned, read by
  Eq. 11 (`eval-offline --predictor hue-histogram`); test2 on the tables' 800-pair subset.

Paper: Tables I-III of "Learning from Demonstrations via Multi-Level and Multi-Attention
Domain-Adaptive Meta-Learning" (real UR5), keyed by this project's table row label and head.
Only rows whose label in the paper's text is unambiguous are listed (its CL-only rows are
not: their head superscript is lost in the text).
"""

from __future__ import annotations

SPLITS = ("test1", "test2", "test3")

FLOORS: dict[tuple[int, int], list[dict]] = {
    (128, 1): [
        {"name": "random bin", "values": {"test1": 31.9, "test2": 26.8, "test3": 23.8},
         "source": "results/offline_128px.jsonl (eval-offline --predictor random; test2 on the tables' 800 pairs)"},
        {"name": "constant", "values": {"test1": 3.1, "test2": 3.1, "test3": 2.5},
         "source": "results/offline_128px.jsonl (eval-offline --predictor constant --predictor-option "
                   "data=TRAIN.h5: the training scenes' mean target; test2 on the tables' 800 pairs)"},
        {"name": "hue-histogram", "values": {"test1": 95.6, "test2": 89.2, "test3": 91.9},
         "source": "results/offline_128px.jsonl (eval-offline --predictor hue-histogram; test2 on the tables' 800 pairs)"},
    ],
    (64, 1): [
        {"name": "random bin", "values": {"test1": 29.4, "test2": 27.0, "test3": 21.9},
         "source": "results/offline_64px.jsonl (eval-offline --predictor random; test2 on the tables' 800 pairs)"},
        {"name": "constant", "values": {"test1": 4.4, "test2": 4.4, "test3": 2.5},
         "source": "results/offline_64px.jsonl (eval-offline --predictor constant --predictor-option "
                   "data=TRAIN.h5; test2 on the tables' 800 pairs)"},
        {"name": "hue-histogram", "values": {"test1": 91.2, "test2": 81.0, "test3": 90.0},
         "source": "results/offline_64px.jsonl (eval-offline --predictor hue-histogram; test2 on the tables' 800 pairs)"},
    ],
    # The schema-2 paper track at 64 px (results/factorial_floors_64px.jsonl, floor-battery; test2
    # on all 3200 pairs, the tables score 160 of them). "swapped": with another task's demo.
    (64, 2): [
        {"name": "random bin", "values": {"test1": 20.6, "test2": 25.3, "test3": 29.4},
         "swapped": {"test1": 20.6, "test2": 25.3, "test3": 29.4},
         "source": "results/factorial_floors_64px.jsonl (floor-battery: random)"},
        {"name": "constant", "values": {"test1": 5.0, "test2": 5.0, "test3": 7.5},
         "swapped": {"test1": 5.0, "test2": 5.0, "test3": 7.5},
         "source": "results/factorial_floors_64px.jsonl (floor-battery: constant, the training split's mean place position)"},
        {"name": "hue-histogram", "values": {"test1": 56.2, "test2": 41.8, "test3": 67.5},
         "swapped": {"test1": 13.8, "test2": 17.0, "test3": 16.2},
         "source": "results/factorial_floors_64px.jsonl (floor-battery: hue-histogram)"},
    ],
}

PAPER_SOURCE = "the MLMA-DAML++ paper, Tables I-III (real UR5)"

# (row label, head) -> split -> success (%).
PAPER: dict[tuple[str, str], dict[str, float]] = {
    ("daml", "F"): {"test1": 90.42, "test2": 85.99, "test3": 64.17},
    ("tar-mil", "F"): {"test1": 80.42, "test2": 73.59, "test3": 54.38},
    ("daml-dagger", "F"): {"test1": 84.17},
    ("daml-star", "F"): {"test1": 82.70},
    ("mlma-daml_n3_d0.1", "F"): {"test1": 91.67},
    ("mlma-daml_n3_d0.5", "F"): {"test1": 93.33, "test2": 88.58, "test3": 68.34},
    ("mlma-daml_n3_d10", "F"): {"test1": 90.00},
    ("mlma-daml_n5_d0.5", "F"): {"test1": 92.29, "test2": 91.67, "test3": 69.17},
    ("mlma-daml-dagger_n3_d0.5", "F"): {"test1": 87.46},
    ("mlma-daml++_n3_d0.5", "F"): {"test1": 90.42},
    ("mlma-daml++_n3_d0.5", "C"): {"test1": 93.96},
    ("mlma-daml++_n5_d0.5", "F"): {"test1": 90.83, "test2": 87.79, "test3": 63.13},
    ("mlma-daml++_n5_d0.5", "C"): {"test1": 95.00, "test2": 92.16, "test3": 67.92},
    ("mlma-daml++_n7_d0.5", "F"): {"test1": 92.08, "test2": 88.69, "test3": 63.34},
    ("mlma-daml++_n7_d0.5", "C"): {"test1": 96.46, "test2": 93.32, "test3": 69.59},
}
