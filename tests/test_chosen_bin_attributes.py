"""eval-offline's conjunction diagnostic: which attributes the chosen bin shares with the target."""

import numpy as np

from learned.reporting.attributes import attributes_line, chosen_bin_attributes

RED, BLUE = [1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]


class _Split:
    """Two queries of four bins: (red, round, plain) is the target, at x = 0.3."""

    attrs = {"track": "conjunction"}
    episode_names = ["000007", "000009"]

    def episode(self, index):
        return {
            "bins_pose": np.array([[0.3, 0.0, 0.0], [0.5, 0.0, 0.0], [0.3, 0.3, 0.0], [0.5, 0.3, 0.0]]),
            "bins_rgba": np.array([RED, RED, BLUE, RED]),
            "bins_shape": np.array(["round", "square", "round", "round"]),
            "bins_pattern": np.array(["plain", "plain", "plain", "dots"]),
            "target_centre_W": np.array([0.3, 0.0, 0.08]),
        }


def test_the_chosen_bin_s_attributes_are_compared_with_the_target_s():
    records = [
        {"query_id": 7, "predicted_W": [0.51, 0.01, 0.1]},  # the square decoy: colour and pattern right
        {"query_id": 9, "predicted_W": [0.31, 0.29, 0.1]},  # the blue decoy: shape and pattern right
        {"query_id": 9, "predicted_W": [0.8, 0.8, 0.1]},  # on no bin
        {"query_id": 7, "predicted_W": [float("nan")] * 3},
    ]
    summary = chosen_bin_attributes(records, _Split())
    assert summary["pairs"] == 4 and summary["on_a_bin"] == 0.5
    assert summary["same_as_target"] == {"colour": 0.5, "shape": 0.5, "pattern": 1.0}
    assert "pattern 100%" in attributes_line(summary)


def test_no_diagnostic_off_the_conjunction_track():
    paper = _Split()
    paper.attrs = {"track": "paper"}
    assert chosen_bin_attributes([{"query_id": 7, "predicted_W": [0.3, 0.0, 0.1]}], paper) is None
