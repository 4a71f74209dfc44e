"""Meta-batches streamed from the HDF5 split files through a torch DataLoader, for splits too
big to hold in memory (the paper's train split at 256 px is about 13 GB of frames).

The main process keeps only an index of the episodes (task, which demos, labels: a few
numbers each, `EpisodeIndex`). Meta-batch number `step` is drawn from its own generator,
seeded by (seed, step), so the batches do not depend on how far the DataLoader's workers
read ahead, and a resumed run draws the same batches from its step on. Each worker opens
its own h5py handle of each file, lazily, in the worker, and reads only the frames of the
batch's episodes (and, with several ranks, of its rank's tasks). The in-memory path
(`learned.data.task_data.TaskData`, TrainConfig.loader_workers = 0) draws its batches from
one generator and gives another stream of batches from the same seed.
"""

from __future__ import annotations

import dataclasses
import types

import h5py
import numpy as np
import torch

from learned.data.dataset import open_dataset
from perception.errors import UserError
from learned.data.task_data import (
    MetaBatch,
    _demo_cell,
    batch_from_pairs,
    draw_pairs,
    enhance_demo,
    scenes_by_task,
)

DOMAINS = ("human", "robot")
# What the index reads of each episode (its frames are left on disk).
_INDEX_FIELDS = ("target_centre_W", "place_W", "grid_cell", "human_camera_K", "human_camera_X_WC",
                 "robot_camera_K", "robot_camera_X_WC")


@dataclasses.dataclass
class EpisodeIndex:
    """What drawing a meta-batch needs of a split, without its frames: episode e is episode
    local[e] (in name order) of paths[file[e]]."""

    split: str
    resolution: int
    grid_size: int
    paths: list[str]
    file: np.ndarray  # E
    local: np.ndarray  # E
    names: list[list[str]]  # per file, the episode group names in order
    task_ids: np.ndarray  # E (kept apart across files, as TaskData.load_all does)
    has_demo: dict[str, np.ndarray]  # domain -> E bool
    demo_cell: dict[str, np.ndarray]  # domain -> E
    place_W: np.ndarray  # E x 3
    cell_index: np.ndarray  # E

    @staticmethod
    def load_all(paths) -> EpisodeIndex:
        parts = []
        for number, path in enumerate(paths):
            with open_dataset(path) as dataset:
                resolution, grid = int(dataset.attrs["resolution"]), int(dataset.attrs["grid_size"])
                count = len(dataset)
                has = {d: dataset.has_field(f"{d}_frames") for d in DOMAINS}
                rows = [dataset.fields(i, _INDEX_FIELDS) for i in range(count)]
                task_ids = np.array(dataset.attribute("task_id"))
                parts.append(dict(split=dataset.attrs["split"], resolution=resolution, grid=grid, has=has, rows=rows,
                                  task_ids=task_ids, names=list(dataset.episode_names), count=count, number=number))
        first = parts[0]
        for path, part in zip(paths, parts):
            if (part["split"], part["resolution"], part["grid"]) != (first["split"], first["resolution"], first["grid"]):
                raise UserError(f"{path} is a {part['resolution']} px {part['split']} split; {paths[0]} is a "
                                 f"{first['resolution']} px {first['split']} split")
        resolution, grid = first["resolution"], first["grid"]
        task_offsets = np.cumsum([0] + [int(p["task_ids"].max()) + 1 for p in parts[:-1]])
        rows = [row for p in parts for row in p["rows"]]
        return EpisodeIndex(
            split=first["split"], resolution=resolution, grid_size=grid, paths=[str(p) for p in paths],
            file=np.concatenate([np.full(p["count"], p["number"]) for p in parts]),
            local=np.concatenate([np.arange(p["count"]) for p in parts]),
            names=[p["names"] for p in parts],
            task_ids=np.concatenate([p["task_ids"] + t for p, t in zip(parts, task_offsets)]),
            has_demo={d: np.concatenate([p["has"][d] for p in parts]) for d in DOMAINS},
            demo_cell={d: np.array([_demo_cell(row, d, resolution, grid) for row in rows]) for d in DOMAINS},
            place_W=np.stack([row["place_W"] for row in rows]),
            cell_index=np.array([row["grid_cell"][0] * grid + row["grid_cell"][1] for row in rows]),
        )

    def scenes_by_task(self, domain: str) -> dict[int, np.ndarray]:
        return scenes_by_task(self.task_ids, self.has_demo[domain])


@dataclasses.dataclass(frozen=True)
class StreamSettings:
    batch: int
    domain: str
    seed: int
    tasks: slice  # the tasks of each meta-batch this process loads (its rank's share, or all)
    enhance_fraction: float | None = None  # None: no enhancement
    enhance_kinds: tuple[str, ...] = ()


def step_pairs(index: EpisodeIndex, settings: StreamSettings, step: int) -> list[tuple[int, int]]:
    """The (support, query) episodes of meta-batch `step`, all B tasks."""
    rng = np.random.default_rng([settings.seed, step])
    return draw_pairs(index.scenes_by_task(settings.domain), index.has_demo[settings.domain], rng, settings.batch)


class StreamedBatches(torch.utils.data.Dataset):
    """Item `step`: meta-batch `step` (its tasks `settings.tasks`), read from the HDF5 files,
    on CPU. The h5py handles open on first use in the process that reads (each worker its
    own) and are never pickled."""

    def __init__(self, index: EpisodeIndex, settings: StreamSettings):
        self.index = index
        self.settings = settings
        self._scenes = index.scenes_by_task(settings.domain)
        self._files: dict[int, h5py.File] = {}

    def __getstate__(self):
        return {**self.__dict__, "_files": {}}

    def __len__(self) -> int:
        return 2**62

    def _group(self, episode: int) -> h5py.Group:
        number = int(self.index.file[episode])
        if number not in self._files:
            self._files[number] = h5py.File(self.index.paths[number], "r")
        name = self.index.names[number][int(self.index.local[episode])]
        return self._files[number]["episodes"][name]

    def __getitem__(self, step: int) -> MetaBatch:
        settings, index = self.settings, self.index
        rng = np.random.default_rng([settings.seed, step])
        pairs = draw_pairs(self._scenes, index.has_demo[settings.domain], rng, settings.batch)
        task_numbers = list(range(settings.batch))[settings.tasks]
        chosen = [pairs[t] for t in task_numbers]
        episodes = sorted({e for pair in chosen for e in pair})
        position = {e: i for i, e in enumerate(episodes)}
        key = f"{settings.domain}_frames"
        count, r = len(episodes), index.resolution
        demos = np.zeros((count, 3, r, r, 3), np.uint8)
        queries = np.zeros((count, r, r, 3), np.uint8)
        for e in episodes:
            group = self._group(e)
            queries[position[e]] = group["query_frame"][()]
            if key in group:
                demos[position[e]] = group[key][()]
        local = types.SimpleNamespace(
            demos={settings.domain: demos}, queries=queries,
            has_demo={settings.domain: index.has_demo[settings.domain][episodes]},
            demo_cell={settings.domain: index.demo_cell[settings.domain][episodes]},
            place_W=index.place_W[episodes], cell_index=index.cell_index[episodes],
            bin_cells={}, bin_attributes=None)  # no bin labels: attribute_supervision does not stream
        batch = batch_from_pairs(local, [(position[s], position[q]) for s, q in chosen], settings.domain, "cpu")
        if settings.enhance_fraction is not None:
            support = batch.support.clone()
            for row, task in enumerate(task_numbers):  # one generator per task: the same on any rank
                task_rng = np.random.default_rng([settings.seed, step, 1, task])
                if task_rng.uniform() < settings.enhance_fraction:
                    kind = settings.enhance_kinds[task_rng.integers(len(settings.enhance_kinds))]
                    support[row] = enhance_demo(support[row], kind, task_rng)
            batch = dataclasses.replace(batch, support=support)
        return batch


def batch_loader(index: EpisodeIndex, settings: StreamSettings, first_step: int, last_step: int, workers: int):
    """A DataLoader of meta-batches first_step .. last_step - 1, read by `workers` processes."""
    return torch.utils.data.DataLoader(StreamedBatches(index, settings), batch_size=None,
                                       sampler=range(first_step, last_step), num_workers=workers,
                                       prefetch_factor=2 if workers else None, persistent_workers=False)


def to_device(batch: MetaBatch, device) -> MetaBatch:
    """The batch with every tensor in it, its labels' included, on `device`."""
    def move(value):
        if torch.is_tensor(value):
            return value.to(device)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return dataclasses.replace(value, **{f.name: move(getattr(value, f.name)) for f in dataclasses.fields(value)})
        return value

    return move(batch)
