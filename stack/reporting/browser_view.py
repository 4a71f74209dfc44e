"""A saved Meshcat recording as a browser shows it: a screenshot by headless Chromium after the
scene has loaded and the recording has played to its end, optionally with some layers
switched off through their scene-tree checkboxes (clicked, as a user would); and the pixel
measures that say whether the bins can still be seen.

Chromium is Debian's `chromium` package (`apt-get install -y chromium`); `find_chromium` says
whether it is there."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

# Chromium's virtual time runs the page this long (ms) before the screenshot: the scene loads
# and the recording (about 9 s) plays to its end, where it stays.
VIRTUAL_TIME_BUDGET_MS = 20000
WINDOW_SIZE = (1280, 960)
# "Saturated" pixels (bins, objects, markers; not the table, the floor or the robot):
# HSV saturation and value at least these.
SATURATED = 0.5
BRIGHT = 0.2
HUE_TOLERANCE = 0.05
_CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars", "--run-all-compositor-stages-before-draw",
)


class BrowserError(RuntimeError):
    pass


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def untick_layers_script(layers) -> str:
    """JavaScript that, once the page has loaded, clicks the scene-tree checkbox of each layer
    (/drake/<layer>) that is ticked: what a user does to switch a layer off."""
    names = ", ".join(f'"{layer}"' for layer in layers)
    return (
        "<script>window.addEventListener('load', () => setTimeout(() => {"
        f"for (const layer of [{names}]) {{"
        "const node = viewer.scene_tree.find(['drake', layer]);"
        "const box = node.vis_controller.domElement.querySelector('input');"
        "if (box.checked) box.click();"
        "}}, 500));</script>"
    )


def layer_switch_script(layers) -> str:
    """JavaScript that, once the scene has loaded, clicks the scene-tree checkbox of each layer
    and writes what happened into the page as JSON (in <pre id="layer-report">): per layer,
    whether it was shown before the click and after it, and how many objects it holds."""
    names = ", ".join(f'"{layer}"' for layer in layers)
    return (
        "<script>window.addEventListener('load', () => setTimeout(() => {"
        "const report = {}; const drake = viewer.scene_tree.children['drake'];"
        f"for (const layer of [{names}]) {{"
        "const node = drake && drake.children[layer];"
        "if (!node) { report[layer] = null; continue; }"
        "const box = node.vis_controller.domElement.querySelector('input');"
        "const before = box.checked && node.object.visible; box.click();"
        "report[layer] = {shown_before: before, shown_after: node.object.visible && box.checked,"
        " objects: node.object.children.length};"
        "}"
        "const pre = document.createElement('pre'); pre.id = 'layer-report';"
        "pre.textContent = JSON.stringify(report); document.body.appendChild(pre);"
        "}, 3000));</script>"
    )


def layer_switch_report(html: Path, layers, timeout_s: float = 240.0) -> dict:
    """Opens the recording `html` in Chromium, clicks each layer's scene-tree checkbox
    (layer_switch_script) and returns the report: {layer: {"shown_before", "shown_after",
    "objects"} or None when the scene tree has no such layer}."""
    import html as html_text
    import json
    import re

    html = Path(html).resolve()
    with tempfile.TemporaryDirectory(prefix="pick_to_bin_chromium_") as scratch:
        page = _with_script(html, layer_switch_script(layers), Path(scratch))
        output = _run_chromium(["--dump-dom", "--virtual-time-budget=8000"], page, Path(scratch), timeout_s, html)
    match = re.search(r'<pre id="layer-report">(.*?)</pre>', output, re.S)
    if match is None:
        raise BrowserError(f"the page of {html} wrote no layer report")
    return json.loads(html_text.unescape(match.group(1)))


CHROMIUM_ATTEMPTS = 2


def _with_script(html: Path, script: str, folder: Path) -> Path:
    page = folder / html.name
    text = html.read_text()
    closing = text.rindex("</body>")
    page.write_text(text[:closing] + script + text[closing:])
    return page


def _run_chromium(arguments: list[str], page: Path, scratch: Path, timeout_s: float, html: Path) -> str:
    chromium = find_chromium()
    if chromium is None:
        raise BrowserError("no Chromium found (apt-get install -y chromium)")
    # Headless Chromium with a virtual-time budget now and then never exits on a page it has
    # finished: a run that times out is tried once more, in a fresh profile.
    for attempt in range(CHROMIUM_ATTEMPTS):
        profile = scratch / f"profile{attempt}"
        profile.mkdir(exist_ok=True)
        command = [chromium, *_CHROMIUM_FLAGS, f"--user-data-dir={profile}", *arguments, page.as_uri()]
        try:
            completed = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
            break
        except subprocess.TimeoutExpired as error:
            if attempt + 1 == CHROMIUM_ATTEMPTS:
                raise BrowserError(f"Chromium took over {timeout_s:.0f} s on {html}, {CHROMIUM_ATTEMPTS} times") from error
    if completed.returncode != 0:
        tail = (completed.stderr or "").strip().splitlines()[-3:]
        raise BrowserError(f"Chromium failed on {html} (exit {completed.returncode}): {' | '.join(tail)}")
    return completed.stdout


def screenshot(html: Path, png: Path, hide_layers=(), window=WINDOW_SIZE, timeout_s: float = 240.0) -> Path:
    """Screenshots the recording `html` into `png`; the layers in `hide_layers` are unticked
    in the scene tree first (in a copy of the page)."""
    html, png = Path(html).resolve(), Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    png.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="pick_to_bin_chromium_") as scratch:
        page = _with_script(html, untick_layers_script(hide_layers), Path(scratch)) if hide_layers else html
        arguments = [f"--window-size={window[0]},{window[1]}", f"--virtual-time-budget={VIRTUAL_TIME_BUDGET_MS}",
                     f"--screenshot={png}"]
        _run_chromium(arguments, page, Path(scratch), timeout_s, html)
    if not png.exists():
        raise BrowserError(f"Chromium made no screenshot of {html}")
    return png


def read_hsv(png: Path) -> np.ndarray:
    """H x W x 3 HSV, each in [0, 1]."""
    import cv2

    image = cv2.imread(str(png), cv2.IMREAD_COLOR)
    if image is None:
        raise BrowserError(f"cannot read {png}")
    hsv = cv2.cvtColor(image[:, :, ::-1].astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV)
    hsv[:, :, 0] /= 360.0
    return hsv


def saturated_mask(hsv: np.ndarray) -> np.ndarray:
    return (hsv[:, :, 1] >= SATURATED) & (hsv[:, :, 2] >= BRIGHT)


def hue_retention(reference_png: Path, shown_png: Path) -> float:
    """Of the saturated pixels of `reference_png`, the fraction that `shown_png` (the same
    view) keeps coloured (saturation at least half SATURATED) with a hue within HUE_TOLERANCE."""
    reference, shown = read_hsv(reference_png), read_hsv(shown_png)
    if reference.shape != shown.shape:
        raise ValueError(f"the screenshots differ in size: {reference.shape} and {shown.shape}")
    mask = saturated_mask(reference)
    if not mask.any():
        raise ValueError(f"{reference_png} has no saturated pixels")
    difference = np.abs(reference[:, :, 0] - shown[:, :, 0])
    difference = np.minimum(difference, 1.0 - difference)
    kept = mask & (difference <= HUE_TOLERANCE) & (shown[:, :, 1] >= SATURATED / 2)
    return float(kept.sum() / mask.sum())


def changed_fraction(png_a: Path, png_b: Path, threshold: float = 0.08) -> float:
    """The fraction of pixels whose colour differs by more than `threshold` (max over RGB, in
    [0, 1]) between two screenshots of the same view."""
    import cv2

    a, b = cv2.imread(str(png_a)), cv2.imread(str(png_b))
    if a is None or b is None or a.shape != b.shape:
        raise ValueError(f"cannot compare {png_a} and {png_b}")
    difference = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2) / 255.0
    return float((difference > threshold).mean())
