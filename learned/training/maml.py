"""The MAML core every method plugs into, on torch.func.

A method supplies `inner_loss(params, buffers, support)` and the outer loss; the core turns
parameters theta into adapted parameters phi = theta - eta * clip(grad L_inner(theta)) with
a configurable number of steps and step size. Second order by default: the outer gradient
flows through the inner gradient. First order (`first_order=True`) treats the inner gradient
as a constant, as first-order MAML does.

Two cores give the same phi (MAML_CORES): "loop" adapts one task at a time (`adapt`);
"vmap" adapts every task of a meta-batch at once (`adapt_tasks`, torch.func.vmap over
tasks: the first inner step runs at the shared theta as one batched convolution over all
tasks' frames, later steps and the query as grouped ones). "auto" picks per device type
(AUTO_CORE), from bench/bench_maml_core.py's measurements.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Mapping

import torch
from torch.func import functional_call, grad, vmap

from learned.config import option
from learned.methods.registry import DEFAULT_METHOD, inner_step_size
from perception.errors import UserError

Params = dict[str, torch.Tensor]


@dataclasses.dataclass
class InnerLoopConfig:
    """The inner loop. The step size's default is the default method's; each method has its
    own (learned.methods.registry.inner_step_size, which TrainConfig.for_method applies)."""

    steps: int = option(1, "inner gradient steps per demonstration", flags=("--inner-steps",))
    step_size: float = option(inner_step_size(DEFAULT_METHOD), "inner step size eta", flags=("--inner-lr",))
    first_order: bool = option(False, "first-order MAML: the outer gradient treats the inner gradient as a constant",
                               flags=("--first-order",))
    # Per-tensor clip of the inner gradient's values (MIL's real-placing code clips at 30).
    grad_clip: float | None = option(30.0, "per-tensor clip of the inner gradient's values (none: no clip)",
                                     flags=("--inner-grad-clip",))
    # Names of the parameters the inner loop adapts (all when None); the method sets them.
    adapted: tuple[str, ...] | None = option(None, "parameters the inner loop adapts (null: all)", cli=False)

    def __post_init__(self):
        if self.steps < 0:
            raise UserError("inner steps must be >= 0")
        if not self.step_size >= 0:
            raise UserError("inner step size must be >= 0")


def adapt(
    inner_loss: Callable[[Params, Mapping[str, torch.Tensor], object], torch.Tensor],
    params: Params,
    buffers: Mapping[str, torch.Tensor],
    support,
    config: InnerLoopConfig,
    step_sizes: Params | None = None,
) -> Params:
    """phi after config.steps inner steps from params on `support`.

    `step_sizes` (optional, one tensor per adapted parameter) replaces the scalar step size,
    for methods that learn it (Meta-SGD style); they multiply the gradient element-wise.
    """
    names = _adapted_names(params, config)
    phi = dict(params)

    def loss_of_adapted(adapted: Params, frozen: Params) -> torch.Tensor:
        return inner_loss({**frozen, **adapted}, buffers, support)

    for _ in range(config.steps):
        adapted = {n: phi[n] for n in names}
        frozen = {n: v for n, v in phi.items() if n not in adapted}
        gradients = grad(loss_of_adapted)(adapted, frozen)
        for name in names:
            phi[name] = phi[name] - _step(name, gradients[name], config, step_sizes)
    return phi


def adapt_values(
    inner_loss: Callable[[Params], torch.Tensor],
    adapted: Params,
    config: InnerLoopConfig,
) -> Params:
    """The adapted parameters' values after config.steps first-order inner steps, for
    evaluation: the same phi as `adapt` with first_order, on plain autograd. Only `adapted`
    (detached copies, made leaves here) carry a gradient; `inner_loss(adapted)` evaluates the
    module with them (a functional call that swaps only them), so every operation that does not
    read them runs once, untraced, and nothing passes through a function transform, whose
    per-operation overhead exceeds the small operations' cost. The module's own parameters must
    not require grad (`parameters_frozen`)."""
    phi = {name: value.detach() for name, value in adapted.items()}
    for _ in range(config.steps):
        leaves = {name: value.clone().requires_grad_() for name, value in phi.items()}
        with torch.enable_grad():
            loss = inner_loss(leaves)
        gradients = torch.autograd.grad(loss, list(leaves.values()), allow_unused=True)
        phi = {name: (value - _step(name, torch.zeros_like(value) if g is None else g, config, None)).detach()
               for (name, value), g in zip(leaves.items(), gradients)}
    return phi


@contextlib.contextmanager
def parameters_frozen(module: torch.nn.Module):
    """Inside the block none of the module's parameters requires grad, so autograd traces
    only what reads the tensors made leaves there (`adapt_values`); their flags are restored
    after."""
    flags = [(parameter, parameter.requires_grad) for parameter in module.parameters()]
    for parameter, _ in flags:
        parameter.requires_grad_(False)
    try:
        yield
    finally:
        for parameter, flag in flags:
            parameter.requires_grad_(flag)


def adapt_tasks(
    inner_loss: Callable[[Params, Mapping[str, torch.Tensor], object], torch.Tensor],
    params: Params,
    buffers: Mapping[str, torch.Tensor],
    supports,
    config: InnerLoopConfig,
    step_sizes: Params | None = None,
) -> Params:
    """`adapt` for B tasks at once: `supports` is a pytree (tensors, tuples) whose tensors have
    the task as their first dimension. Returns phi of every task: the adapted parameters with
    a leading task dimension B, the others as they are (shared). The inner loss must be
    vmap-able: no data-dependent Python control flow, no .item()."""
    names = _adapted_names(params, config)
    if not names or config.steps == 0:
        return dict(params)
    frozen = {n: v for n, v in params.items() if n not in names}

    def one_task(adapted: Params, support) -> Params:
        phi = dict(adapted)
        for _ in range(config.steps):
            gradients = grad(lambda a: inner_loss({**frozen, **a}, buffers, support))(phi)
            phi = {name: phi[name] - _step(name, gradients[name], config, step_sizes) for name in names}
        return phi

    # theta enters unbatched (in_dims None): the first step's forward is one batched call.
    batched = vmap(one_task, in_dims=(None, 0))({n: params[n] for n in names}, supports)
    return {**frozen, **batched}


def _adapted_names(params: Params, config: InnerLoopConfig) -> list[str]:
    missing = set(config.adapted or ()) - set(params)
    if missing:
        raise KeyError(f"inner loop asked to adapt unknown parameters: {sorted(missing)}")
    return list(params) if config.adapted is None else [n for n in params if n in config.adapted]


def _step(name: str, g: torch.Tensor, config: InnerLoopConfig, step_sizes: Params | None) -> torch.Tensor:
    if config.first_order:
        g = g.detach()
    if config.grad_clip is not None:
        g = g.clamp(-config.grad_clip, config.grad_clip)
    return (config.step_size if step_sizes is None else step_sizes[name]) * g


# The cores (learned.training.train.task_losses): "loop" (one task at a time), "vmap" (all
# tasks at once), "auto" (auto_core: by device type and image size).
MAML_CORES = ("auto", "loop", "vmap")
# "auto" on CPU batches tasks up to this image side, whatever the thread count: measured with
# bench/bench_maml_core.py on the idle 2-core machine (results/bench/maml_core.json; DAML, 64
# channels, batch 8), vmap is 1.17x the loop's speed at 64 px with one thread and 1.29x with
# two (its fewer, larger operations lose less to threads that wait for each other), and
# 0.87x / 0.93x at 128 px, where the grouped convolutions of the query pass cost more than the
# per-task calls they replace. On CUDA it batches always (not yet measured on a GPU).
CPU_VMAP_MAX_RESOLUTION = 64


def auto_core(device: torch.device | str, resolution: int) -> str:
    if torch.device(device).type == "cpu":
        return "vmap" if resolution <= CPU_VMAP_MAX_RESOLUTION else "loop"
    return "vmap"


def resolve_core(core: str, device: torch.device | str, resolution: int, model=None) -> str:
    """The core `core` names for images of side `resolution` on `device`; "auto" takes
    "loop" for a model whose inner loss cannot be batched (`model.batches_tasks` false)."""
    if core not in MAML_CORES:
        raise ValueError(f"unknown MAML core '{core}' (known: {', '.join(MAML_CORES)})")
    batches = getattr(model, "batches_tasks", True)
    if core == "auto":
        return auto_core(device, resolution) if batches else "loop"
    if core == "vmap" and not batches:
        raise ValueError(f"{type(model).__name__}'s inner loss branches on its data and cannot be batched over "
                         "tasks: use the loop MAML core (--maml-core loop or auto)")
    return core


def module_params(module: torch.nn.Module) -> tuple[Params, dict[str, torch.Tensor]]:
    """The module's parameters and buffers as dicts, for functional calls."""
    return dict(module.named_parameters()), dict(module.named_buffers())


def call(module: torch.nn.Module, params: Params, buffers: Mapping[str, torch.Tensor], *args, **kwargs):
    return functional_call(module, {**params, **buffers}, args, kwargs)


def attention_factors(n: int, d: float) -> list[float]:
    """alpha_k of the paper's Eq. 5 for k = 1..n: (1/d)^(floor(n/2) - k + 1) for
    k <= floor(n/2), d^floor(k - n/2) otherwise."""
    if n < 1 or not d > 0:
        raise UserError("attention factors need n >= 1 and d > 0")
    half = n // 2
    return [(1.0 / d) ** (half - k + 1) if k <= half else d ** int((k - n / 2) // 1) for k in range(1, n + 1)]
