"""Meta-training over several processes, launched by torchrun (one process a rank).

Every rank draws the same global meta-batch from the same seeded generator, computes the
losses of its own share of the tasks (rank r of W: tasks r*B/W .. (r+1)*B/W - 1) and their
second-order meta-gradient, and one all-reduce sums the gradients of all ranks; each rank's
loss is its tasks' loss over the GLOBAL task count B, so the sum is the gradient of the mean
over all B tasks, the same as one process computes (to float rounding). The model starts
from the same seed on every rank and rank 0's parameters are broadcast once, so the ranks
step the same Adam on the same gradients and stay equal.

This is DistributedDataParallel's arithmetic written out: DDP hooks the module's own
parameters, while the MAML core evaluates the network functionally with adapted parameters
phi (torch.func.functional_call), so the all-reduce is one explicit call on a flat buffer of
every parameter's gradient (plus the loss, for logging), after backward and before the
optimizer's step.

Backends: gloo on CPU, NCCL on CUDA (each rank on cuda:LOCAL_RANK). Rank 0 alone writes
checkpoints, TensorBoard and the progress bar, and validates. torchrun sets RANK,
WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and MASTER_PORT; docs/distributed.md shows single- and
multi-node launches.
"""

from __future__ import annotations

import dataclasses
import datetime
import os

import torch

from perception.errors import UserError

# Environment variables a rank needs for the env:// rendezvous torchrun provides.
RENDEZVOUS_VARIABLES = ("MASTER_ADDR", "MASTER_PORT")


class DistributedError(UserError):
    """A launch that cannot train: the message names the variable or setting at fault."""


@dataclasses.dataclass(frozen=True)
class World:
    """This process's place among the ranks of a run (one process: rank 0 of 1)."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def tasks(self, batch: int) -> slice:
        """The tasks of a meta-batch of `batch` this rank computes."""
        check_divides(batch, self.size)
        share = batch // self.size
        return slice(self.rank * share, (self.rank + 1) * share)


def check_divides(batch: int, world_size: int) -> None:
    if batch % world_size:
        raise DistributedError(f"--batch {batch} does not split over a world size of {world_size} ranks: "
                               f"give a meta-batch that is a multiple of {world_size}")


def launched_world(environ=None) -> World:
    """The world torchrun describes in the environment (RANK, WORLD_SIZE, LOCAL_RANK); one
    process when WORLD_SIZE is unset or 1. A world of several ranks without a rendezvous
    address (MASTER_ADDR, MASTER_PORT) is a DistributedError."""
    environ = os.environ if environ is None else environ
    try:
        size = int(environ.get("WORLD_SIZE", "1"))
        rank = int(environ.get("RANK", "0"))
        local_rank = int(environ.get("LOCAL_RANK", str(rank)))
    except ValueError:
        raise DistributedError("WORLD_SIZE, RANK and LOCAL_RANK must be integers (launch with torchrun)") from None
    if size < 1 or not 0 <= rank < size:
        raise DistributedError(f"RANK {rank} is not a rank of WORLD_SIZE {size} (launch with torchrun)")
    if size > 1:
        missing = [name for name in RENDEZVOUS_VARIABLES if not environ.get(name)]
        if missing:
            raise DistributedError(f"WORLD_SIZE is {size} but there is no rendezvous ({', '.join(missing)} unset): "
                                   "launch with torchrun (docs/distributed.md)")
    return World(rank, size, local_rank)


def device_of(device: torch.device, world: World) -> torch.device:
    """A rank's device: on CUDA, cuda:LOCAL_RANK unless an index was given."""
    if device.type == "cuda" and device.index is None and world.size > 1:
        device = torch.device("cuda", world.local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    return device


def start(world: World, device: torch.device, timeout_minutes: float = 30.0) -> None:
    """Joins the process group of a world of several ranks (no-op for one process)."""
    if world.size == 1 or torch.distributed.is_initialized():
        return
    backend = "nccl" if device.type == "cuda" else "gloo"
    torch.distributed.init_process_group(backend, rank=world.rank, world_size=world.size,
                                         timeout=datetime.timedelta(minutes=timeout_minutes))


def stop(world: World) -> None:
    if world.size > 1 and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


def broadcast_parameters(model: torch.nn.Module, world: World) -> None:
    """Rank 0's parameters and buffers on every rank."""
    if world.size == 1:
        return
    with torch.no_grad():
        for tensor in [*model.parameters(), *model.buffers()]:
            torch.distributed.broadcast(tensor, src=0)


def all_reduce_gradients(parameters, loss: torch.Tensor, world: World) -> torch.Tensor:
    """Sums every rank's gradients (in place, one all-reduce of one flat buffer) and
    returns the sum of every rank's `loss`. A parameter without a gradient counts as zero."""
    parameters = list(parameters)
    if world.size == 1:
        return loss.detach()
    flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in parameters]
                     + [loss.detach().reshape(1).to(parameters[0].dtype)])
    torch.distributed.all_reduce(flat, op=torch.distributed.ReduceOp.SUM)
    offset = 0
    for p in parameters:
        count = p.numel()
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        p.grad.copy_(flat[offset : offset + count].view_as(p))
        offset += count
    return flat[-1]


def barrier(world: World) -> None:
    if world.size > 1:
        torch.distributed.barrier()


def meta_backward(model, batch, tasks: slice, total: int, inner, cl_loss: str, core: str,
                  world: World, precision: str = "fp32") -> torch.Tensor:
    """Fills model's .grad with the meta-gradient of a global meta-batch of `total` tasks and
    returns the global meta-loss. `batch` holds the tasks this rank computes at `tasks`, or
    the whole meta-batch (a method with a loss across it needs that on rank 0).
    One process: meta_loss on the whole batch. Several: this rank's task losses over the
    global task count (plus, on rank 0, the method's loss across the whole batch), backward,
    then one all-reduce of the gradients. The losses are computed in `precision`
    (learned.training.precision), the backward pass outside its autocast."""
    from learned.methods.base import MetaModel
    from learned.training.precision import autocast
    from learned.training.train import meta_loss, task_losses

    if world.size == 1:
        with autocast(precision, batch.query.device):
            loss = meta_loss(model, batch, inner, cl_loss, core)
        loss.backward()
        return loss.detach()
    with autocast(precision, batch.query.device):
        local = task_losses(model, batch_part(batch, tasks), inner, cl_loss, core).sum() / total
        if world.is_main and type(model).batch_loss is not MetaModel.batch_loss:
            if batch.query.shape[0] != total:
                raise ValueError("a method with a loss across the meta-batch needs the whole batch on rank 0")
            local = local + model.batch_loss(batch.support, batch.query_demo)
    local.backward()
    return all_reduce_gradients(model.parameters(), local, world)


def batch_part(batch, tasks: slice):
    """The tasks `tasks` of a meta-batch (the batch itself when that is all of them)."""
    from learned.data.task_data import MetaBatch
    from learned.methods.base import SupportLabels

    if range(len(batch.query))[tasks] == range(len(batch.query)):
        return batch
    labels = batch.support_labels
    return MetaBatch(support=batch.support[tasks], query=batch.query[tasks], place_W=batch.place_W[tasks],
                     cell_index=batch.cell_index[tasks],
                     support_labels=None if labels is None else SupportLabels(labels.place_W[tasks], labels.target_cell[tasks]),
                     query_demo=None if batch.query_demo is None else batch.query_demo[tasks],
                     bins=None if batch.bins is None else batch.bins.tasks(tasks))
