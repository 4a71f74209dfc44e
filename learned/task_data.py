"""A split held in memory as tensors, and meta-batches drawn from it: for each task, the
support demonstration of one scene and the query frame and labels of another scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from learned.dataset import open_dataset
from learned.evaluation import evaluation_pairs


@dataclasses.dataclass
class TaskData:
    split: str
    resolution: int
    grid_size: int
    demos: dict[str, np.ndarray]  # domain -> E x T x R x R x 3 uint8 (zeros where absent)
    has_demo: dict[str, np.ndarray]  # domain -> E bool
    queries: np.ndarray  # E x R x R x 3 uint8
    place_W: np.ndarray  # E x 3
    target_centre_W: np.ndarray  # E x 3
    cell_index: np.ndarray  # E
    task_ids: np.ndarray  # E
    robot_K: np.ndarray  # E x 3 x 3
    robot_X_WC: np.ndarray  # E x 4 x 4
    pairs: list[tuple[int, int]]  # evaluation pairs (support, query)

    @staticmethod
    def load(path) -> "TaskData":
        with open_dataset(path) as dataset:
            resolution, grid = int(dataset.attrs["resolution"]), int(dataset.attrs["grid_size"])
            episodes = [dataset.episode(i) for i in range(len(dataset))]
            pairs = evaluation_pairs(dataset)
            split = dataset.attrs["split"]
        count = len(episodes)
        demos, has_demo = {}, {}
        for domain in ("human", "robot"):
            key = f"{domain}_frames"
            has_demo[domain] = np.array([key in e for e in episodes])
            if has_demo[domain].any():
                frames = np.zeros((count, 3, resolution, resolution, 3), np.uint8)
                for i, e in enumerate(episodes):
                    if key in e:
                        frames[i] = e[key]
                demos[domain] = frames
        return TaskData(
            split=split, resolution=resolution, grid_size=grid, demos=demos, has_demo=has_demo,
            queries=np.stack([e["query_frame"] for e in episodes]),
            place_W=np.stack([e["place_W"] for e in episodes]),
            target_centre_W=np.stack([e["target_centre_W"] for e in episodes]),
            cell_index=np.array([e["grid_cell"][0] * grid + e["grid_cell"][1] for e in episodes]),
            task_ids=np.array([e["task_id"] for e in episodes]),
            robot_K=np.stack([e["robot_camera_K"] for e in episodes]),
            robot_X_WC=np.stack([e["robot_camera_X_WC"] for e in episodes]),
            pairs=pairs,
        )

    def scenes_by_task(self, domain: str) -> dict[int, np.ndarray]:
        scenes = {}
        for task in np.unique(self.task_ids):
            members = np.flatnonzero(self.task_ids == task)
            if len(members) >= 2 and self.has_demo[domain][members].any():
                scenes[int(task)] = members
        return scenes


def to_images(frames: np.ndarray, device) -> torch.Tensor:
    """uint8 ... x R x R x 3 -> float ... x 3 x R x R in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    return tensor.movedim(-1, -3).float() / 255.0


@dataclasses.dataclass
class MetaBatch:
    support: torch.Tensor  # B x T x 3 x R x R
    query: torch.Tensor  # B x 3 x R x R
    place_W: torch.Tensor  # B x 3
    cell_index: torch.Tensor  # B


def sample_meta_batch(data: TaskData, rng: np.random.Generator, batch: int, domain: str, device) -> MetaBatch:
    scenes = data.scenes_by_task(domain)
    tasks = rng.choice(sorted(scenes), size=batch, replace=len(scenes) < batch)
    support_ids, query_ids = [], []
    for task in tasks:
        members = scenes[int(task)]
        with_demo = members[data.has_demo[domain][members]]
        support = int(rng.choice(with_demo))
        query = int(rng.choice(members[members != support]))
        support_ids.append(support)
        query_ids.append(query)
    return batch_from_pairs(data, list(zip(support_ids, query_ids)), domain, device)


def batch_from_pairs(data: TaskData, pairs: list[tuple[int, int]], domain: str, device) -> MetaBatch:
    support_ids = [s for s, _ in pairs]
    query_ids = [q for _, q in pairs]
    return MetaBatch(
        support=to_images(data.demos[domain][support_ids], device),
        query=to_images(data.queries[query_ids], device),
        place_W=torch.tensor(data.place_W[query_ids], dtype=torch.float32, device=device),
        cell_index=torch.tensor(data.cell_index[query_ids], dtype=torch.long, device=device),
    )
