"""Offline evaluation as in the paper (Sec. IV-B): a prediction succeeds when its place
position lies within 8 cm (in the table plane) of the target bin's centre."""

from __future__ import annotations

import dataclasses

import numpy as np

from learned.config import option
from learned.data.dataset import DemoDataset
from learned.predictors.interface import Demonstration, GoalPredictor, GoalQuery, make_goal_query
from perception.errors import UserError

SUCCESS_RADIUS = 0.08
SUPPORT_DOMAIN = {"train": "human", "test1": "human", "test2": "human", "test3": "robot", "test4": "human"}


@dataclasses.dataclass
class EvalConfig:
    """How a checkpoint is scored on a split (meta-eval; also a --config file)."""

    limit: int | None = option(None, "score only the first N pairs (none: all)")
    stride: int = option(1, "score every k-th pair of each task, the start rotating over tasks (test2: every "
                            "corruption kind, fewer copies)")
    domain: str | None = option(None, "the demos the model adapts from, human or robot (none: the split's own)")
    swap_demos: bool = option(False, "the swapped-demo control: each query adapts to the demo of another task")
    swap_seed: int = option(0, "seed of the swapped-demo draw")
    device: str = option("auto", "torch device: auto (CUDA when present, else CPU), cpu or cuda")

    def __post_init__(self):
        if self.limit is not None and self.limit < 1:
            raise UserError("limit must be at least 1")
        if self.stride < 1:
            raise UserError("stride must be at least 1")
        if self.domain not in (None, "human", "robot"):
            raise UserError(f"domain must be human or robot, got {self.domain!r}")


def evaluation_pairs(dataset: DemoDataset) -> list[tuple[int, int]]:
    """(support episode, query episode) index pairs: in a test split every scene-0 episode
    (each augmented copy in test2) with its task's scene 1; in train, scene k with k + 1."""
    by_task: dict[int, dict[int, list[int]]] = {}
    for index, (task, scene) in enumerate(zip(dataset.attribute("task_id"), dataset.attribute("scene_index"))):
        by_task.setdefault(int(task), {}).setdefault(int(scene), []).append(index)
    pairs = []
    for task in sorted(by_task):
        scenes = by_task[task]
        if dataset.attrs["split"] == "train":
            order = sorted(scenes)
            for k, scene in enumerate(order):
                pairs.append((scenes[scene][0], scenes[order[(k + 1) % len(order)]][0]))
        elif 0 in scenes and 1 in scenes:
            pairs += [(support, scenes[1][0]) for support in scenes[0]]
    return pairs


def check_limit(limit: int | None) -> None:
    """A --limit of pairs (None: all) that scores at least one; UserError otherwise."""
    if limit is not None and limit < 1:
        raise UserError(f"--limit must be at least 1, got {limit}")


def spread_pairs(pairs: list[tuple[int, int]], task_ids: np.ndarray, stride: int) -> list[tuple[int, int]]:
    """Every `stride`-th pair of each task, the first one moving on by one from task to task.
    A plain pairs[::stride] would not do: test2's 20 copies of a demo cycle through its 6
    corruption kinds, and every 4th copy holds only 3 of them. Rotating the start scores each
    copy, and so each kind, as often as the full split does (exactly, when the number of tasks
    is a multiple of `stride`)."""
    rank: dict[int, int] = {}
    position: dict[int, int] = {}
    chosen = []
    for support, query in pairs:
        task = int(task_ids[support])
        rank.setdefault(task, len(rank))
        if (position.get(task, 0) + rank[task]) % stride == 0:
            chosen.append((support, query))
        position[task] = position.get(task, 0) + 1
    return chosen


def swapped_pairs(pairs: list[tuple[int, int]], task_ids, seed: int = 0) -> list[tuple[int, int]]:
    """The swapped-demo control: each pair's support demo replaced by the support demo of a pair
    of another task (drawn uniformly, seeded), the query kept. A predictor that reads the demo
    falls towards its demo-free floor; one that ignores it scores as before.
    `task_ids[i]` is episode i's task."""
    if len({int(task_ids[s]) for s, _ in pairs}) < 2:
        raise UserError("the swapped-demo control needs pairs of at least two tasks")
    rng = np.random.default_rng(seed)
    supports = np.array([s for s, _ in pairs])
    support_tasks = np.array([int(task_ids[s]) for s in supports])
    swapped = []
    for support, query in pairs:
        others = supports[support_tasks != int(task_ids[query])]
        swapped.append((int(others[rng.integers(len(others))]), query))
    return swapped


@dataclasses.dataclass
class PairResult:
    task_id: int
    support_id: int
    query_id: int
    augmentation: str
    predicted_W: list[float]
    target_W: list[float]
    error_m: float
    success: bool
    query_task_id: int = -1  # the support's task unless the demos are swapped


def query_for_pair(support: dict, query: dict, domain: str, predictor: GoalPredictor | None = None) -> GoalQuery:
    """The query of one pair, with the scene truth only for a predictor that declares it."""
    frames = support[f"{domain}_frames"]
    return make_goal_query(
        predictor,
        privileged={
            "privileged_target_W": query["target_centre_W"],
            "privileged_bin_centres_W": np.column_stack([query["bins_pose"][:, :2], query["bins_size"][:, 2]]),
        },
        rgb=query["query_frame"],
        depth=np.zeros(query["query_frame"].shape[:2], np.float32),
        K=query["robot_camera_K"],
        X_WC=query["robot_camera_X_WC"],
        demonstration=Demonstration(
            frames, domain, support.get(f"{domain}_camera_K"), support.get(f"{domain}_camera_X_WC"),
            place_W=support["place_W"] if domain == "robot" else None,
        ),
    )


def evaluate_offline(predictor: GoalPredictor, dataset: DemoDataset, limit: int | None = None,
                     domain: str | None = None, swap_demos: bool = False, swap_seed: int = 0) -> list[PairResult]:
    """Every evaluation pair of the split; the support demo of the split's domain unless
    `domain` names another the split stores (the train split has both). With `swap_demos`,
    each query is shown another task's demo (`swapped_pairs`)."""
    domain = domain or SUPPORT_DOMAIN[dataset.attrs["split"]]
    pairs = evaluation_pairs(dataset)[:limit]
    if swap_demos:
        pairs = swapped_pairs(pairs, dataset.attribute("task_id"), swap_seed)
    results = []
    for support_index, query_index in pairs:
        support, query = dataset.episode(support_index), dataset.episode(query_index)
        prediction = predictor.predict(query_for_pair(support, query, domain, predictor))
        predicted = np.asarray(prediction.position_W, dtype=float)
        error = float(np.linalg.norm(predicted[:2] - query["target_centre_W"][:2])) if np.all(np.isfinite(predicted)) else float("inf")
        results.append(
            PairResult(
                support["task_id"], support["id"], query["id"], support["augmentation"],
                predicted.tolist(), query["target_centre_W"].tolist(), error, error <= SUCCESS_RADIUS,
                int(query["task_id"]),
            )
        )
    return results
