"""The meta-gradient of one seeded meta-batch, as meta-training computes it on however many
ranks this runs on (plain python: one; torchrun: several). Rank 0 writes every parameter's
gradient and the loss to OUT.safetensors. Used by tests/test_distributed.py.

    python distributed_gradient.py OUT BATCH METHOD:CORE...
"""

import sys

import torch
from safetensors.torch import save_file

from learned.data.task_data import MetaBatch
from learned.methods.base import SupportLabels
from learned.methods.registry import build_model
from learned.training import distributed
from learned.training.train import TrainConfig

RESOLUTION = 32


def seeded_batch(batch: int) -> MetaBatch:
    generator = torch.Generator().manual_seed(7)
    return MetaBatch(
        support=torch.rand(batch, 3, 3, RESOLUTION, RESOLUTION, generator=generator),
        query=torch.rand(batch, 3, RESOLUTION, RESOLUTION, generator=generator),
        place_W=torch.rand(batch, 3, generator=generator) * 0.3 + 0.3,
        cell_index=torch.randint(0, 64, (batch,), generator=generator),
        support_labels=SupportLabels(torch.full((batch, 3), float("nan")), torch.randint(0, 64, (batch,), generator=generator)),
        query_demo=torch.rand(batch, 3, 3, RESOLUTION, RESOLUTION, generator=generator),
    )


def main(out: str, batch: int, runs: list[str]) -> None:
    torch.set_num_threads(1)
    world = distributed.launched_world()
    distributed.start(world, torch.device("cpu"))
    tensors = {}
    for run in runs:
        method, core = run.split(":")
        torch.manual_seed(0)
        model = build_model(method, resolution=RESOLUTION, channels=8)
        distributed.broadcast_parameters(model, world)
        inner = TrainConfig.for_method(method).inner
        loss = distributed.meta_backward(model, seeded_batch(batch), world.tasks(batch), batch, inner,
                                         "cross_entropy", core, world)
        tensors[f"{run}/loss"] = loss.reshape(1)
        for name, parameter in model.named_parameters():
            tensors[f"{run}/{name}"] = parameter.grad if parameter.grad is not None else torch.zeros_like(parameter)
    if world.is_main:
        save_file({k: v.contiguous() for k, v in tensors.items()}, out)
    distributed.barrier(world)
    distributed.stop(world)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])
