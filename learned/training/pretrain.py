"""Pretraining a method's network on its auxiliary losses alone before meta-training: the
pair loss (MetaModel.pair_loss: MLMA's appearance matching) and the attribute loss
(MetaModel.attribute_loss: MLMA's attribute supervision), whichever the method has on. Many
demo-query pairs a step and no inner loop, so the trunk learns to tell bins apart by how they
look at a fraction of a meta-iteration's cost. The labels are the training scenes' own (the
demo's and the query's target cells; each bin's cell, shape and pattern)."""

from __future__ import annotations

import numpy as np
import torch

from learned.data.task_data import TaskData, batch_from_pairs, draw_pairs
from learned.methods.base import MetaModel
from learned.training.train import TrainingDiverged
from perception.errors import UserError


def check_pretrainable(model: MetaModel, steps: int) -> None:
    if steps and not (model.has_pair_loss or model.has_attribute_loss):
        raise UserError(f"pretrain_matching_steps needs an auxiliary loss to pretrain on: {model.config.method} has "
                        "none on (an MLMA method with appearance_matching, attribute_supervision or "
                        "arrival_supervision > 0 has one)")


def pretrain_pairs(data: TaskData, rng: np.random.Generator, count: int, domain: str) -> list[tuple[int, int]]:
    """`count` (support, query) pairs of different scenes of one task, tasks drawn at random."""
    return draw_pairs(data.scenes_by_task(domain), data.has_demo[domain], rng, count)


def pretrain_matching(model: MetaModel, data: TaskData, steps: int, batch: int, lr: float, seed: int, domain: str,
                      device, writer=None, progress=None) -> float:
    """`steps` Adam steps (learning rate `lr`, an optimiser of its own) on the mean auxiliary
    loss (pair loss plus attribute loss) of `batch` pairs; the last step's loss. Seeded by
    `seed` apart from meta-training's batches."""
    check_pretrainable(model, steps)
    rng = np.random.default_rng([seed, 1])
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    loss = torch.zeros(())
    for step in range(1, steps + 1):
        pairs = batch_from_pairs(data, pretrain_pairs(data, rng, batch, domain), domain, device)
        labels = pairs.support_labels
        if model.has_attribute_loss and pairs.bins is None:
            raise UserError("attribute_supervision needs each bin's cell, shape and pattern: this split has none")
        loss = sum(model.auxiliary_loss(pairs.query[t : t + 1], pairs.support[t], labels.task(t),
                                        pairs.cell_index[t : t + 1], pairs.bins.task(t) if pairs.bins is not None else None)
                   for t in range(batch)) / batch
        if not torch.isfinite(loss):
            raise TrainingDiverged(f"pretraining stopped at step {step}: the pair loss is {loss.item()}")
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if writer is not None:
            writer.add_scalar("loss/pretrain_matching", loss.item(), step)  # the pretraining loss, whatever its parts
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{loss.item():.3f}")
    return float(loss.detach())

