"""What the robot was shown, as one PNG strip: the demonstration's frames, the robot camera's
query frame, and the query with the goal heatmap over it (its peak cell outlined, the
predicted goal and, when the scene knows it, the true target marked)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from stack.sim.meshcat_view import heatmap_cell_rgba, heatmap_cells  # noqa: E402


def shown_frames_path(html: Path) -> Path:
    """Where the strip of a recording saved as `html` goes: beside it, F.html -> F_shown.png."""
    return html.with_name(f"{html.stem}_shown.png")


def save_shown_frames(
    path: Path,
    query_rgb: np.ndarray,
    demonstration=None,
    heatmap: np.ndarray | None = None,
    goal_uv: np.ndarray | None = None,
    target_uv: np.ndarray | None = None,
    title: str = "",
) -> None:
    """`query_rgb` H x W x 3; `demonstration` a Demonstration (frames T x H x W x 3) or None;
    `heatmap` M x M or None; `goal_uv` and `target_uv` pixels of the query frame or None."""
    panels = []
    if demonstration is not None:
        count = len(demonstration.frames)
        for k, frame in enumerate(demonstration.frames):
            panels.append((frame, f"demo ({demonstration.domain}) {k + 1}/{count}"))
    panels.append((query_rgb, "query (robot camera)"))
    overlay = heatmap is not None and np.any(heatmap)
    marks = "x goal" + (", o true target" if target_uv is not None else "")
    panels.append((query_rgb, ("heatmap, " if overlay else "") + marks))
    figure, axes = plt.subplots(1, len(panels), figsize=(2.4 * len(panels), 2.8))
    for axis, (image, label) in zip(np.atleast_1d(axes), panels):
        axis.imshow(image, interpolation="nearest")
        axis.set_title(label, fontsize=9)
        axis.set_xticks([])
        axis.set_yticks([])
    last = np.atleast_1d(axes)[-1]
    height, width = query_rgb.shape[:2]
    if overlay:
        _draw_heatmap(last, np.asarray(heatmap, dtype=float), width, height)
    if target_uv is not None:
        last.plot(*target_uv, marker="o", markersize=11, markerfacecolor="none", markeredgecolor="lime",
                  markeredgewidth=2)
    if goal_uv is not None:
        last.plot(*goal_uv, marker="x", markersize=9, color="red", markeredgewidth=2.5)
    last.set_xlim(-0.5, width - 0.5)
    last.set_ylim(height - 0.5, -0.5)
    if title:
        figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _draw_heatmap(axis, heatmap: np.ndarray, width: int, height: int) -> None:
    """The cells Meshcat colours (heatmap_cells), in Meshcat's colours, the rest left clear."""
    m = heatmap.shape[0]
    cells = heatmap_cells(heatmap)
    if not cells:
        return
    overlay = np.zeros((m, m, 4))
    for row, column, score in cells:
        overlay[row, column] = heatmap_cell_rgba(score)
    extent = (-0.5, width - 0.5, height - 0.5, -0.5)
    axis.imshow(overlay, extent=extent, interpolation="nearest")
    row, column, _ = cells[0]
    cell_w, cell_h = width / m, height / m
    axis.add_patch(Rectangle((column * cell_w - 0.5, row * cell_h - 0.5), cell_w, cell_h,
                             fill=False, edgecolor="white", linewidth=1.5))
