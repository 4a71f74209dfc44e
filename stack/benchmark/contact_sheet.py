"""A PNG contact sheet of a split: each row is one episode's support frames and its query
frame, with the 8 x 8 grid, the target bin's cell and its centre marked."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.calibration import CameraCalibration
from perception.errors import UserError

_SCALE = 2


def _marked_query(episode: dict, grid_size: int) -> np.ndarray:
    image = np.ascontiguousarray(episode["query_frame"])
    height, width = image.shape[:2]
    image = cv2.resize(image, (width * _SCALE, height * _SCALE), interpolation=cv2.INTER_NEAREST)
    for k in range(1, grid_size):
        x, y = k * width * _SCALE // grid_size, k * height * _SCALE // grid_size
        cv2.line(image, (x, 0), (x, height * _SCALE), (255, 255, 255), 1)
        cv2.line(image, (0, y), (width * _SCALE, y), (255, 255, 255), 1)
    row, column = (int(v) for v in episode["grid_cell"])
    cell_w, cell_h = width * _SCALE // grid_size, height * _SCALE // grid_size
    cv2.rectangle(image, (column * cell_w, row * cell_h), ((column + 1) * cell_w, (row + 1) * cell_h), (255, 0, 0), 2)
    calibration = CameraCalibration(episode["robot_camera_K"], episode["robot_camera_X_WC"], width, height)
    u, v = calibration.world_to_pixel(episode["target_centre_W"]) * _SCALE
    cv2.circle(image, (int(round(u)), int(round(v))), 4, (255, 255, 0), -1)
    return image


def _scaled(frame: np.ndarray) -> np.ndarray:
    height, width = frame.shape[:2]
    return cv2.resize(np.ascontiguousarray(frame), (width * _SCALE, height * _SCALE), interpolation=cv2.INTER_NEAREST)


def draw_contact_sheet(dataset, path: Path, rows: int) -> None:
    grid_size = int(dataset.attrs["grid_size"])
    lines = []
    for index in range(len(dataset)):
        episode = dataset.episode(index)
        demos = [episode[k] for k in ("human_frames", "robot_frames") if k in episode]
        if not demos:
            continue
        tiles = [_scaled(f) for frames in demos for f in frames] + [_marked_query(episode, grid_size)]
        label = f"task {episode['task_id']} scene {episode['scene_index']} {episode['augmentation']}".strip()
        strip = np.hstack(tiles)
        cv2.putText(strip, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        lines.append(strip)
        if len(lines) == rows:
            break
    if not lines:
        raise UserError(f"{dataset.path}: no episode has demonstration frames to show")
    width = max(line.shape[1] for line in lines)
    sheet = np.vstack([np.pad(line, ((0, 4), (0, width - line.shape[1]), (0, 0))) for line in lines])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
