"""A saved Meshcat recording as a browser shows it: a screenshot by headless Chromium once the
scene has loaded and the recording stands at its end, optionally with some layers switched
off through their scene-tree checkboxes (clicked, as a user would); and the pixel measures that
say whether the bins can still be seen.

Chromium is driven in real time through the DevTools protocol on a pipe
(`--remote-debugging-pipe`: the browser reads commands on its file descriptor 3 and answers on
4, each message JSON ended by a NUL byte). A script added to a copy of the page counts the
recording's commands as the viewer handles them; once all are in, it pauses the animation at
its last frame (what a user sees when the playback has ended, or after dragging the time slider
to its end), unticks the layers asked for and, after the viewer has drawn, says it is ready.
(Chromium's `--virtual-time-budget` would instead play the recording frame by frame in virtual
time, which for this scene takes minutes of real time on two cores.)

Chromium is Debian's `chromium` package (`apt-get install -y chromium`); `find_chromium` says
whether it is there."""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

WINDOW_SIZE = (1280, 960)
# After the last command of the recording is handled, the page waits this long (ms, real time)
# for the loaders that finish asynchronously, then for two drawn frames.
SETTLE_MS = 1000
# "Saturated" pixels (bins, objects, markers; not the table, the floor or the robot):
# HSV saturation and value at least these.
SATURATED = 0.5
BRIGHT = 0.2
HUE_TOLERANCE = 0.05
_CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars", "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows", "--remote-debugging-pipe",
)
# The recording's commands, as Drake's static Meshcat page embeds them.
_COMMAND_MARKER = 'fetch("data:application/octet-binary;base64,'


class BrowserError(RuntimeError):
    pass


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def settle_script(commands: int, hide_layers=()) -> str:
    """JavaScript, placed after the page's own scripts, that counts the `commands` recording
    commands as the viewer handles them; after the last it pauses the animation at its end,
    clicks the scene-tree checkbox of each layer in `hide_layers` (/drake/<layer>) that is
    ticked, and sets window.pickToBinReady once the viewer has drawn that (or
    window.pickToBinError if something failed)."""
    names = json.dumps([str(layer) for layer in hide_layers])
    return f"""<script>(() => {{
  const expected = {int(commands)}; let handled = 0;
  const fail = (error) => {{ window.pickToBinError = String(error && error.stack || error); }};
  const settle = () => {{
    try {{
      const animator = viewer.animator;
      animator.pause(); animator.seek(animator.duration);
      for (const layer of {names}) {{
        const node = viewer.scene_tree.find(['drake', layer]);
        const box = node.vis_controller.domElement.querySelector('input');
        if (box.checked) box.click();
      }}
      viewer.set_dirty();
      requestAnimationFrame(() => requestAnimationFrame(() => {{ window.pickToBinReady = true; }}));
    }} catch (error) {{ fail(error); }}
  }};
  try {{
    const handle = viewer.handle_command_bytearray.bind(viewer);
    viewer.handle_command_bytearray = (bytes) => {{
      try {{ handle(bytes); }} catch (error) {{ fail(error); }}
      handled += 1;
      if (handled === expected) setTimeout(settle, {SETTLE_MS});
    }};
    if (expected === 0) setTimeout(settle, {SETTLE_MS});
  }} catch (error) {{ fail(error); }}
}})();</script>"""


# The layer report: per layer of `layers`, whether it was shown before its checkbox was clicked
# and after, and how many objects it holds; null where the scene tree has no such layer.
_LAYER_SWITCH_EXPRESSION = """(() => {
  const report = {}; const drake = viewer.scene_tree.children['drake'];
  for (const layer of LAYERS) {
    const node = drake && drake.children[layer];
    if (!node) { report[layer] = null; continue; }
    const box = node.vis_controller.domElement.querySelector('input');
    const before = box.checked && node.object.visible; box.click();
    report[layer] = {shown_before: before, shown_after: node.object.visible && box.checked,
                     objects: node.object.children.length};
  }
  return JSON.stringify(report);
})()"""


def layer_switch_report(html: Path, layers, timeout_s: float = 120.0) -> dict:
    """Opens the recording `html` in Chromium, clicks each layer's scene-tree checkbox and
    returns the report: {layer: {"shown_before", "shown_after", "objects"} or None when the
    scene tree has no such layer}."""
    expression = _LAYER_SWITCH_EXPRESSION.replace("LAYERS", json.dumps([str(layer) for layer in layers]))
    with _settled_page(Path(html).resolve(), (), WINDOW_SIZE, timeout_s) as page:
        return json.loads(page.evaluate(expression))


def screenshot(html: Path, png: Path, hide_layers=(), window=WINDOW_SIZE, timeout_s: float = 120.0) -> Path:
    """Screenshots the recording `html` at its end into `png` (window[0] x window[1] pixels);
    the layers in `hide_layers` are unticked in the scene tree first."""
    html, png = Path(html).resolve(), Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    png.unlink(missing_ok=True)
    with _settled_page(html, hide_layers, window, timeout_s) as page:
        data = page.command("Page.captureScreenshot", {"format": "png"})["data"]
    png.write_bytes(base64.b64decode(data))
    return png


class _Page:
    """One page of a headless Chromium driven over the DevTools pipe."""

    def __init__(self, process: subprocess.Popen, to_browser: int, from_browser: int, deadline: float, html: Path):
        self.process, self.to_browser, self.from_browser = process, to_browser, from_browser
        self.deadline, self.html = deadline, html
        self.session: str | None = None
        self._next_id = 0
        self._buffer = b""

    def command(self, method: str, params: dict | None = None, session: bool = True) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session and self.session is not None:
            message["sessionId"] = self.session
        os.write(self.to_browser, json.dumps(message).encode() + b"\0")
        while True:
            reply = self._read()
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"Chromium refused {method} on {self.html}: {reply['error'].get('message')}")
                return reply.get("result", {})

    def evaluate(self, expression: str):
        result = self.command("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        if "exceptionDetails" in result:
            raise BrowserError(f"the page of {self.html} raised: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def _read(self) -> dict:
        while b"\0" not in self._buffer:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            ready, _, _ = select.select([self.from_browser], [], [], left)
            if not ready:
                raise TimeoutError
            chunk = os.read(self.from_browser, 1 << 20)
            if not chunk:
                raise BrowserError(f"Chromium closed its pipe on {self.html} (exit {self.process.poll()})")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)


class _settled_page:
    """A context manager: Chromium started on a copy of `html` with the settle script, the
    page loaded and settled (or BrowserError after `timeout_s`); Chromium is stopped on exit."""

    def __init__(self, html: Path, hide_layers, window, timeout_s: float):
        self.html, self.hide_layers, self.window, self.timeout_s = html, tuple(hide_layers), window, timeout_s

    def __enter__(self) -> _Page:
        chromium = find_chromium()
        if chromium is None:
            raise BrowserError("no Chromium found (apt-get install -y chromium)")
        self._scratch = tempfile.TemporaryDirectory(prefix="pick_to_bin_chromium_")
        scratch = Path(self._scratch.name)
        try:
            text = self.html.read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise BrowserError(f"cannot read {self.html}: {error}") from None
        if "</body>" not in text:
            raise BrowserError(f"{self.html} is not a saved Meshcat recording (no </body>)")
        closing = text.rindex("</body>")
        page_file = scratch / self.html.name
        page_file.write_text(text[:closing] + settle_script(text.count(_COMMAND_MARKER), self.hide_layers)
                             + text[closing:])
        # Pipes for the browser's descriptors 3 (commands in) and 4 (replies out), first moved
        # above 10 so that placing them on 3 and 4 in the child cannot overwrite one another.
        commands_read, commands_write = os.pipe()
        replies_read, replies_write = os.pipe()
        child_in = fcntl.fcntl(commands_read, fcntl.F_DUPFD, 10)
        child_out = fcntl.fcntl(replies_write, fcntl.F_DUPFD, 10)
        os.close(commands_read)
        os.close(replies_write)

        def place_pipes():
            os.dup2(child_in, 3)
            os.dup2(child_out, 4)

        command = [chromium, *_CHROMIUM_FLAGS, f"--user-data-dir={scratch / 'profile'}",
                   f"--window-size={self.window[0]},{self.window[1]}", "about:blank"]
        try:
            process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL, pass_fds=(3, 4), preexec_fn=place_pipes)
        finally:
            os.close(child_in)
            os.close(child_out)
        self._page = _Page(process, commands_write, replies_read, time.monotonic() + self.timeout_s, self.html)
        try:
            self._load(page_file)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self._page

    def _load(self, page_file: Path) -> None:
        page = self._page
        try:
            target = page.command("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
            page.session = page.command("Target.attachToTarget", {"targetId": target, "flatten": True},
                                        session=False)["sessionId"]
            page.command("Emulation.setDeviceMetricsOverride",
                         {"width": self.window[0], "height": self.window[1], "deviceScaleFactor": 1, "mobile": False})
            page.command("Page.navigate", {"url": page_file.as_uri()})
            while True:
                state = page.evaluate("JSON.stringify([window.pickToBinReady === true, window.pickToBinError || null])")
                ready, error = json.loads(state)
                if error:
                    raise BrowserError(f"the page of {self.html} failed to settle: {error.splitlines()[0]}")
                if ready:
                    return
                time.sleep(0.2)
                if time.monotonic() > page.deadline:
                    raise TimeoutError
        except TimeoutError:
            raise BrowserError(f"Chromium did not settle {self.html} within {self.timeout_s:.0f} s") from None

    def __exit__(self, *exc) -> None:
        page = self._page
        try:
            os.write(page.to_browser, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
        except OSError:
            pass
        try:
            page.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            page.process.kill()
            page.process.wait()
        os.close(page.to_browser)
        os.close(page.from_browser)
        self._scratch.cleanup()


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
