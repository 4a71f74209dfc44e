"""A saved recording as a user sees it: pick-to-bin's default run (MLMA-DAML++, heatmap drawn)
and the oracle's (no heatmap) saved as HTML, opened in headless Chromium and screenshotted at
the recording's end, and each layer's scene-tree checkbox clicked in the saved page.

Needs Chromium (Debian's `chromium`; .ci/run installs it). Without it the test skips, unless
PICK_TO_BIN_REQUIRE_CHROMIUM=1 (as .ci/run sets when it has Chromium), when it fails."""

import json
import os

import pytest

from stack.cli.pick_to_bin import main as pick_to_bin
from stack.reporting.browser_view import (
    BrowserError,
    changed_fraction,
    find_chromium,
    hue_retention,
    layer_switch_report,
    read_hsv,
    saturated_mask,
    screenshot,
)
from stack.sim.meshcat_view import HEATMAP_PATH, LAYERS

pytestmark = pytest.mark.slow

# The bar: of the saturated pixels of the scene without a heatmap, at least 60% keep
# their hue in the default run's picture.
MIN_HUE_RETENTION = 0.6


@pytest.fixture(scope="module")
def chromium():
    path = find_chromium()
    if path is None:
        if os.environ.get("PICK_TO_BIN_REQUIRE_CHROMIUM") == "1":
            pytest.fail("PICK_TO_BIN_REQUIRE_CHROMIUM=1 but no Chromium found")
        pytest.skip("no Chromium (apt-get install -y chromium)")
    return path


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recordings")
    for name, extra in (("default", []), ("oracle", ["--predictor", "oracle"])):
        assert pick_to_bin(["--episodes", "1", "--seed", "0", "--no-meshcat", "--html", str(folder / f"{name}.html"),
                            "--json", str(folder / f"{name}.json"), *extra]) == 0
    return folder


def test_the_default_recording_shows_the_bins_and_the_heatmap(chromium, recordings):
    default = screenshot(recordings / "default.html", recordings / "default.png")
    oracle = screenshot(recordings / "oracle.html", recordings / "oracle.png")
    unticked = screenshot(recordings / "default.html", recordings / "unticked.png", hide_layers=[HEATMAP_PATH])
    # The scene is drawn at all: bins and objects give thousands of saturated pixels.
    assert saturated_mask(read_hsv(oracle)).sum() > 10_000
    retention = hue_retention(oracle, default)
    assert retention >= MIN_HUE_RETENTION, f"the default run's picture keeps {retention:.0%} of the bins' hues"
    assert hue_retention(unticked, default) >= MIN_HUE_RETENTION
    # The heatmap is drawn: unticking its layer changes the picture, and only a little of it.
    assert 0.001 < changed_fraction(unticked, default) < 0.2
    record = json.loads((recordings / "default.json").read_text())["records"][0]
    assert record["files"]["shown_frames"].endswith("default_shown.png")


def test_each_layer_switches_off_in_the_saved_page(chromium, recordings):
    report = layer_switch_report(recordings / "default.html", LAYERS)
    for layer in LAYERS:
        assert report[layer] is not None, f"the saved scene tree has no {layer}"
        assert report[layer]["objects"] >= 1 and report[layer]["shown_before"], layer
        assert not report[layer]["shown_after"], f"{layer} still shown after its checkbox was clicked"


def test_a_hidden_layer_starts_unticked(chromium, tmp_path):
    html = tmp_path / "hidden.html"
    assert pick_to_bin(["--episodes", "1", "--seed", "0", "--predictor", "oracle", "--no-meshcat",
                        "--html", str(html), "--hide-layer", "planned_path"]) == 0
    report = layer_switch_report(html, ["planned_path", "goal"])
    assert report["planned_path"]["shown_before"] is False and report["goal"]["shown_before"] is True


def test_a_page_that_is_not_a_recording_fails_in_one_line(chromium, tmp_path):
    page = tmp_path / "plain.html"
    page.write_text("<html><body><p>no viewer here</p></body></html>")
    with pytest.raises(BrowserError, match="failed to settle: ReferenceError: viewer is not defined"):
        screenshot(page, tmp_path / "plain.png", timeout_s=60)
    with pytest.raises(BrowserError, match="is not a saved Meshcat recording"):
        (tmp_path / "empty.html").write_text("")
        screenshot(tmp_path / "empty.html", tmp_path / "empty.png")
