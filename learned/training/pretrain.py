"""Pretraining a method's network on its pair loss alone (MetaModel.pair_loss: MLMA's
appearance matching), before meta-training: many demo-query pairs a step and no inner loop,
so the trunk learns to tell bins apart by how they look at a fraction of a meta-iteration's
cost. The labels are the ones meta-training reads (the demo's and the query's target cells)."""

from __future__ import annotations

import numpy as np
import torch

from learned.data.task_data import TaskData, batch_from_pairs, draw_pairs
from learned.methods.base import MetaModel
from learned.training.train import TrainingDiverged
from perception.errors import UserError


def check_pretrainable(model: MetaModel, steps: int) -> None:
    if steps and not model.has_pair_loss:
        raise UserError(f"pretrain_matching_steps needs a pair loss to pretrain on: {model.config.method} has none "
                        "(an MLMA method with appearance_matching > 0 has one)")


def pretrain_pairs(data: TaskData, rng: np.random.Generator, count: int, domain: str) -> list[tuple[int, int]]:
    """`count` (support, query) pairs of different scenes of one task, tasks drawn at random."""
    return draw_pairs(data.scenes_by_task(domain), data.has_demo[domain], rng, count)


def pretrain_matching(model: MetaModel, data: TaskData, steps: int, batch: int, lr: float, seed: int, domain: str,
                      device, writer=None, progress=None) -> float:
    """`steps` Adam steps (learning rate `lr`, an optimiser of its own) on the mean pair loss of
    `batch` pairs; the last step's loss. Seeded by `seed` apart from meta-training's batches."""
    check_pretrainable(model, steps)
    rng = np.random.default_rng([seed, 1])
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    loss = torch.zeros(())
    for step in range(1, steps + 1):
        pairs = batch_from_pairs(data, pretrain_pairs(data, rng, batch, domain), domain, device)
        labels = pairs.support_labels
        loss = sum(model.pair_loss(pairs.query[t : t + 1], pairs.support[t], labels.task(t), pairs.cell_index[t : t + 1])
                   for t in range(batch)) / batch
        if not torch.isfinite(loss):
            raise TrainingDiverged(f"pretraining stopped at step {step}: the pair loss is {loss.item()}")
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if writer is not None:
            writer.add_scalar("loss/pretrain_matching", loss.item(), step)
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{loss.item():.3f}")
    return float(loss)
