"""A split held in memory as tensors, and meta-batches drawn from it: for each task, the
support demonstration of one scene and the query frame and labels of another scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from learned.data.dataset import open_dataset
from learned.training.evaluation import evaluation_pairs
from learned.methods.base import BinLabels, SupportLabels
from perception.calibration import CameraCalibration
from perception.corruption_levels import (
    GAUSSIAN_SIGMA,
    RGB_GAIN,
    RGB_OFFSET,
    SALT_AND_PEPPER_FRACTION,
    UNIFORM_HALF_WIDTH,
)
from perception.grid import cell_index, cell_of_pixel, world_to_cell
from perception.errors import UserError
from perception.bin_attributes import PATTERNS, SHAPES


@dataclasses.dataclass
class TaskData:
    split: str
    resolution: int
    grid_size: int
    demos: dict[str, np.ndarray]  # domain -> E x T x R x R x 3 uint8 (zeros where absent)
    has_demo: dict[str, np.ndarray]  # domain -> E bool
    demo_cell: dict[str, np.ndarray]  # domain -> E: target bin's grid cell in the demo's last frame, -1 unknown
    queries: np.ndarray  # E x R x R x 3 uint8
    place_W: np.ndarray  # E x 3
    target_centre_W: np.ndarray  # E x 3
    cell_index: np.ndarray  # E
    task_ids: np.ndarray  # E
    robot_K: np.ndarray  # E x 3 x 3
    robot_X_WC: np.ndarray  # E x 4 x 4
    pairs: list[tuple[int, int]]  # evaluation pairs (support, query)
    # Each bin's grid cell per frame kind ("query"; "human", "robot": the demo cameras), E x N,
    # -1 out of view or past a scene's bins; and its shape and pattern indices, E x N x 2.
    bin_cells: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    bin_attributes: np.ndarray | None = None
    # Each bin's centre (at half its height) as a pixel (u, v) of the same frame kinds, E x N x 2;
    # -1 wherever its cell is -1.
    bin_pixels: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @staticmethod
    def load(path) -> TaskData:
        with open_dataset(path) as dataset:
            resolution, grid = int(dataset.attrs["resolution"]), int(dataset.attrs["grid_size"])
            episodes = [dataset.episode(i) for i in range(len(dataset))]
            pairs = evaluation_pairs(dataset)
            split = dataset.attrs["split"]
        count = len(episodes)
        demos, has_demo, demo_cell = {}, {}, {}
        for domain in ("human", "robot"):
            key = f"{domain}_frames"
            has_demo[domain] = np.array([key in e for e in episodes])
            demo_cell[domain] = np.array([_demo_cell(e, domain, resolution, grid) for e in episodes])
            if has_demo[domain].any():
                frames = np.zeros((count, 3, resolution, resolution, 3), np.uint8)
                for i, e in enumerate(episodes):
                    if key in e:
                        frames[i] = e[key]
                demos[domain] = frames
        cells, pixels = _bin_positions(episodes, resolution, grid)
        return TaskData(
            split=split, resolution=resolution, grid_size=grid, demos=demos, has_demo=has_demo, demo_cell=demo_cell,
            queries=np.stack([e["query_frame"] for e in episodes]),
            place_W=np.stack([e["place_W"] for e in episodes]),
            target_centre_W=np.stack([e["target_centre_W"] for e in episodes]),
            cell_index=np.array([e["grid_cell"][0] * grid + e["grid_cell"][1] for e in episodes]),
            task_ids=np.array([e["task_id"] for e in episodes]),
            robot_K=np.stack([e["robot_camera_K"] for e in episodes]),
            robot_X_WC=np.stack([e["robot_camera_X_WC"] for e in episodes]),
            pairs=pairs,
            bin_cells=cells,
            bin_attributes=_bin_attributes(episodes),
            bin_pixels=pixels,
        )

    @staticmethod
    def load_all(paths) -> TaskData:
        """Several files of one split and resolution as one (task ids kept apart)."""
        parts = [TaskData.load(path) for path in paths]
        first = parts[0]
        for path, part in zip(paths, parts):
            if (part.split, part.resolution, part.grid_size) != (first.split, first.resolution, first.grid_size):
                raise UserError(f"{path} is a {part.resolution} px {part.split} split; {paths[0]} is a "
                                 f"{first.resolution} px {first.split} split")
        if len(parts) == 1:
            return first
        offsets = np.cumsum([0] + [len(p.queries) for p in parts[:-1]])
        task_offsets = np.cumsum([0] + [int(p.task_ids.max()) + 1 for p in parts[:-1]])
        domains = set().union(*(p.demos for p in parts))

        def frames(domain, part):
            shape = (len(part.queries), 3, part.resolution, part.resolution, 3)
            return part.demos.get(domain, np.zeros(shape, np.uint8))

        return TaskData(
            split=first.split, resolution=first.resolution, grid_size=first.grid_size,
            demos={d: np.concatenate([frames(d, p) for p in parts]) for d in domains},
            has_demo={d: np.concatenate([p.has_demo[d] for p in parts]) for d in first.has_demo},
            demo_cell={d: np.concatenate([p.demo_cell[d] for p in parts]) for d in first.demo_cell},
            queries=np.concatenate([p.queries for p in parts]),
            place_W=np.concatenate([p.place_W for p in parts]),
            target_centre_W=np.concatenate([p.target_centre_W for p in parts]),
            cell_index=np.concatenate([p.cell_index for p in parts]),
            task_ids=np.concatenate([p.task_ids + t for p, t in zip(parts, task_offsets)]),
            robot_K=np.concatenate([p.robot_K for p in parts]),
            robot_X_WC=np.concatenate([p.robot_X_WC for p in parts]),
            pairs=[(s + o, q + o) for p, o in zip(parts, offsets) for s, q in p.pairs],
            bin_cells={kind: _padded([p.bin_cells[kind] for p in parts]) for kind in first.bin_cells},
            bin_attributes=_padded([p.bin_attributes for p in parts]),
            bin_pixels={kind: _padded([p.bin_pixels[kind] for p in parts]) for kind in first.bin_pixels},
        )

    def scenes_by_task(self, domain: str) -> dict[int, np.ndarray]:
        return scenes_by_task(self.task_ids, self.has_demo[domain])


def to_images(frames: np.ndarray, device) -> torch.Tensor:
    """uint8 ... x R x R x 3 -> float ... x 3 x R x R in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    return tensor.movedim(-1, -3).float() / 255.0


def _demo_cell(episode: dict, domain: str, resolution: int, grid_size: int) -> int:
    if f"{domain}_camera_K" not in episode:
        return -1
    calibration = CameraCalibration(episode[f"{domain}_camera_K"], episode[f"{domain}_camera_X_WC"], resolution, resolution)
    try:
        return cell_index(world_to_cell(episode["target_centre_W"], calibration, grid_size), grid_size)
    except ValueError:  # the target bin is outside this camera's view
        return -1


def _bin_positions(episodes: list[dict], resolution: int, grid_size: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Each bin's grid cell and centre pixel, its centre taken at half its height, in each
    camera's frame: E x N cells (-1 out of view) and E x N x 2 pixels (-1 where the cell is)."""
    count = max(len(e["bins_pose"]) for e in episodes)
    cells, pixels = {}, {}
    for camera in ("robot", "human"):
        table = np.full((len(episodes), count), -1, np.int64)
        uv = np.full((len(episodes), count, 2), -1.0)
        for i, e in enumerate(episodes):
            if f"{camera}_camera_K" not in e:
                continue
            calibration = CameraCalibration(e[f"{camera}_camera_K"], e[f"{camera}_camera_X_WC"], resolution, resolution)
            for b, (pose, size) in enumerate(zip(e["bins_pose"], e["bins_size"])):
                pixel = calibration.world_to_pixel(np.array([pose[0], pose[1], size[2] / 2]))
                try:
                    table[i, b] = cell_index(cell_of_pixel(pixel, resolution, resolution, grid_size), grid_size)
                    uv[i, b] = pixel
                except ValueError:  # out of this camera's view
                    pass
        cells[camera], pixels[camera] = table, uv
    # The query is the robot camera's frame; a demo's bins only where the episode has that demo.
    cells["query"], pixels["query"] = cells["robot"].copy(), pixels["robot"].copy()
    for domain in ("robot", "human"):
        has_demo = np.array([f"{domain}_frames" in e for e in episodes])
        cells[domain][~has_demo] = -1
        pixels[domain][~has_demo] = -1.0
    return cells, pixels


def _bin_attributes(episodes: list[dict]) -> np.ndarray:
    count = max(len(e["bins_pose"]) for e in episodes)
    table = np.full((len(episodes), count, 2), -1, np.int64)
    for i, e in enumerate(episodes):
        for b, (shape, pattern) in enumerate(zip(e["bins_shape"], e["bins_pattern"])):
            table[i, b] = (SHAPES.index(str(shape)) if str(shape) in SHAPES else -1,
                           PATTERNS.index(str(pattern)) if str(pattern) in PATTERNS else -1)
    return table


def _padded(tables: list[np.ndarray]) -> np.ndarray:
    """Tables of E_i x N_i (x ...) rows stacked, shorter rows padded with -1."""
    count = max(t.shape[1] for t in tables)
    return np.concatenate([np.pad(t, [(0, 0), (0, count - t.shape[1])] + [(0, 0)] * (t.ndim - 2), constant_values=-1)
                           for t in tables])


@dataclasses.dataclass
class MetaBatch:
    support: torch.Tensor  # B x T x 3 x R x R
    query: torch.Tensor  # B x 3 x R x R
    place_W: torch.Tensor  # B x 3
    cell_index: torch.Tensor  # B
    support_labels: SupportLabels | None = None
    # A demo of each query's own scene, where the split has one (TecNets' hinge loss).
    query_demo: torch.Tensor | None = None
    bins: BinLabels | None = None


def random_meta_batch(tasks: int, resolution: int, seed: int = 0, query_demo: bool = True,
                      labels: bool = True) -> MetaBatch:
    """A meta-batch of random frames for benchmarks and tests: `tasks` tasks of 3-frame support
    demos and one query each, places on the table, random cells. With `labels`, the demos carry
    random places and target cells (else none: NaN and -1, as a human demo's are); with
    `query_demo`, each query also has a demo of its own (TecNets' hinge loss reads it)."""
    g = torch.Generator().manual_seed(seed)
    batch = MetaBatch(
        support=torch.rand(tasks, 3, 3, resolution, resolution, generator=g),
        query=torch.rand(tasks, 3, resolution, resolution, generator=g),
        place_W=torch.rand(tasks, 3, generator=g) * 0.3 + 0.3,
        cell_index=torch.randint(0, 64, (tasks,), generator=g),
    )
    if labels:
        batch.support_labels = SupportLabels(torch.rand(tasks, 3, generator=g) * 0.3 + 0.3,
                                             torch.randint(0, 64, (tasks,), generator=g))
        # Eight bins a scene at random cells and of random attributes; the last out of view.
        cells = [torch.randint(0, 64, (tasks, 8), generator=g) for _ in range(2)]
        for table in cells:
            table[:, -1] = -1
        attributes = [torch.stack([torch.randint(0, len(SHAPES), (tasks, 8), generator=g),
                                   torch.randint(0, len(PATTERNS), (tasks, 8), generator=g)], dim=-1) for _ in range(2)]
        # Their centres at their cells' centres (no draw, so the batch is the one it always was).
        side = resolution / 8
        pixels = [torch.where((table >= 0)[..., None], torch.stack([table % 8, table // 8], dim=-1) * side + side / 2 - 0.5,
                              torch.tensor(-1.0)).float() for table in cells]
        batch.bins = BinLabels(cells[0], attributes[0], cells[1], attributes[1], pixels[0], pixels[1])
    else:
        batch.support_labels = SupportLabels(torch.full((tasks, 3), float("nan")), torch.full((tasks,), -1))
    if query_demo:
        batch.query_demo = torch.rand(tasks, 3, 3, resolution, resolution, generator=g)
    return batch


def sample_meta_batch(data: TaskData, rng: np.random.Generator, batch: int, domain: str, device) -> MetaBatch:
    pairs = draw_pairs(data.scenes_by_task(domain), data.has_demo[domain], rng, batch)
    return batch_from_pairs(data, pairs, domain, device)


def scenes_by_task(task_ids: np.ndarray, has_demo: np.ndarray) -> dict[int, np.ndarray]:
    """task -> its episodes, for tasks of at least two scenes with a demo in one of them."""
    scenes = {}
    for task in np.unique(task_ids):
        members = np.flatnonzero(task_ids == task)
        if len(members) >= 2 and has_demo[members].any():
            scenes[int(task)] = members
    return scenes


def draw_pairs(scenes: dict[int, np.ndarray], has_demo: np.ndarray, rng: np.random.Generator,
               batch: int) -> list[tuple[int, int]]:
    """A meta-batch's (support, query) episodes: `batch` tasks, each a support scene with a
    demo and another scene of the task as the query."""
    tasks = rng.choice(sorted(scenes), size=batch, replace=len(scenes) < batch)
    pairs = []
    for task in tasks:
        members = scenes[int(task)]
        with_demo = members[has_demo[members]]
        support = int(rng.choice(with_demo))
        query = int(rng.choice(members[members != support]))
        pairs.append((support, query))
    return pairs


# The paper's enhancements (Sec. IV-A), at the levels of Test Set 2.
ENHANCEMENTS = ("gaussian_noise", "uniform_noise", "salt_and_pepper", "rgb_transform")


def check_enhancements(fraction: float, kinds: tuple[str, ...]) -> None:
    unknown = sorted(set(kinds) - set(ENHANCEMENTS))
    if unknown or not kinds:
        raise UserError(f"unknown enhancement(s) {unknown or list(kinds)}; known: {', '.join(ENHANCEMENTS)}")
    if not 0.0 <= fraction <= 1.0:
        raise UserError(f"the enhanced fraction must lie in [0, 1], got {fraction}")


def enhance_images(batch: MetaBatch, rng: np.random.Generator, fraction: float = 0.8,
                   kinds: tuple[str, ...] = ENHANCEMENTS) -> MetaBatch:
    """The paper's training-time image enhancement (Sec. IV-A: Gaussian, salt-and-pepper and
    random noise, random RGB colour transformation), at the levels of its Test Set 2, on the
    support demos: each demo is corrupted with probability `fraction`, by one of `kinds` drawn
    uniformly, with one colour transformation for all its frames and fresh noise per pixel.
    Queries stay clean, as the robot camera's are at test time."""
    check_enhancements(fraction, kinds)
    support = batch.support.clone()
    for index in range(support.shape[0]):
        if rng.uniform() < fraction:
            support[index] = enhance_demo(support[index], kinds[rng.integers(len(kinds))], rng)
    return dataclasses.replace(batch, support=support)


def enhance_demo(frames: torch.Tensor, kind: str, rng: np.random.Generator) -> torch.Tensor:
    """frames: T x 3 x H x W in [0, 1]; the levels are Test Set 2's, over 255."""
    if kind == "salt_and_pepper":  # black or white pixels
        pixels = torch.from_numpy(rng.uniform(size=(frames.shape[0], 1, *frames.shape[2:])) < rng.uniform(*SALT_AND_PEPPER_FRACTION))
        salt = torch.from_numpy(rng.uniform(size=pixels.shape) < 0.5).to(frames)
        return torch.where(pixels.to(frames.device), salt.expand_as(frames), frames)
    if kind == "rgb_transform":  # gain and offset per channel
        gain, offset = (torch.tensor(values, dtype=frames.dtype, device=frames.device)[:, None, None]
                        for values in (rng.uniform(*RGB_GAIN, 3), rng.uniform(*RGB_OFFSET, 3) / 255))
        return (frames * gain + offset).clamp(0.0, 1.0)
    if kind == "gaussian_noise":
        noise = rng.normal(0.0, rng.uniform(*GAUSSIAN_SIGMA) / 255, frames.shape)
    else:
        half_width = rng.uniform(*UNIFORM_HALF_WIDTH) / 255
        noise = rng.uniform(-half_width, half_width, frames.shape)
    return (frames + torch.from_numpy(noise).to(frames)).clamp(0.0, 1.0)


def batch_from_pairs(data: TaskData, pairs: list[tuple[int, int]], domain: str, device) -> MetaBatch:
    support_ids = [s for s, _ in pairs]
    query_ids = [q for _, q in pairs]
    # Only a robot demo carries the commanded place position (its action).
    support_place = data.place_W[support_ids] if domain == "robot" else np.full((len(pairs), 3), np.nan)
    query_demo = None
    if data.has_demo[domain][query_ids].all():
        query_demo = to_images(data.demos[domain][query_ids], device)
    return MetaBatch(
        support=to_images(data.demos[domain][support_ids], device),
        query=to_images(data.queries[query_ids], device),
        place_W=torch.tensor(data.place_W[query_ids], dtype=torch.float32, device=device),
        cell_index=torch.tensor(data.cell_index[query_ids], dtype=torch.long, device=device),
        support_labels=SupportLabels(
            place_W=torch.tensor(support_place, dtype=torch.float32, device=device),
            target_cell=torch.tensor(data.demo_cell[domain][support_ids], dtype=torch.long, device=device),
        ),
        query_demo=query_demo,
        bins=_bin_labels(data, support_ids, query_ids, domain, device),
    )


def _bin_labels(data: TaskData, support_ids: list[int], query_ids: list[int], domain: str, device) -> BinLabels | None:
    if data.bin_attributes is None or domain not in data.bin_cells:
        return None

    def tensor(array):
        return torch.tensor(array, dtype=torch.long, device=device)

    def pixels(kind, ids):
        return torch.tensor(data.bin_pixels[kind][ids], dtype=torch.float32, device=device) if data.bin_pixels else None

    return BinLabels(query_cells=tensor(data.bin_cells["query"][query_ids]),
                     query_attributes=tensor(data.bin_attributes[query_ids]),
                     support_cells=tensor(data.bin_cells[domain][support_ids]),
                     support_attributes=tensor(data.bin_attributes[support_ids]),
                     query_pixels=pixels("query", query_ids), support_pixels=pixels(domain, support_ids))
