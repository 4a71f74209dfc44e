"""A random meta-batch for the method tests (`from helpers.batches import random_meta_batch`):
frames in [0, 1], places on the table, random cells and demo labels."""

import torch

from learned.data.task_data import MetaBatch
from learned.methods.base import SupportLabels


def random_meta_batch(tasks: int, resolution: int, seed: int = 0, query_demo: bool = True) -> MetaBatch:
    """`tasks` tasks of 3-frame support demos and one query each at `resolution` px. With
    `query_demo`, each query also has a demo of its own task (TecNets' hinge loss reads it)."""
    g = torch.Generator().manual_seed(seed)
    return MetaBatch(
        support=torch.rand(tasks, 3, 3, resolution, resolution, generator=g),
        query=torch.rand(tasks, 3, resolution, resolution, generator=g),
        place_W=torch.rand(tasks, 3, generator=g) * 0.3 + 0.3,
        cell_index=torch.randint(0, 64, (tasks,), generator=g),
        support_labels=SupportLabels(torch.rand(tasks, 3, generator=g) * 0.3 + 0.3,
                                     torch.randint(0, 64, (tasks,), generator=g)),
        query_demo=torch.rand(tasks, 3, 3, resolution, resolution, generator=g) if query_demo else None,
    )
