"""The MAML core every method plugs into, on torch.func.

A method supplies `inner_loss(params, buffers, support)` and the outer loss; the core turns
parameters theta into adapted parameters phi = theta - eta * clip(grad L_inner(theta)) with
a configurable number of steps and step size. Second order by default: the outer gradient
flows through the inner gradient. First order (`first_order=True`) treats the inner gradient
as a constant, as first-order MAML does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import torch
from torch.func import functional_call, grad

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
    names = list(params) if config.adapted is None else [n for n in params if n in config.adapted]
    missing = set(config.adapted or ()) - set(params)
    if missing:
        raise KeyError(f"inner loop asked to adapt unknown parameters: {sorted(missing)}")
    phi = dict(params)

    def loss_of_adapted(adapted: Params, frozen: Params) -> torch.Tensor:
        return inner_loss({**frozen, **adapted}, buffers, support)

    for _ in range(config.steps):
        adapted = {n: phi[n] for n in names}
        frozen = {n: v for n, v in phi.items() if n not in adapted}
        gradients = grad(loss_of_adapted)(adapted, frozen)
        for name in names:
            g = gradients[name]
            if config.first_order:
                g = g.detach()
            if config.grad_clip is not None:
                g = g.clamp(-config.grad_clip, config.grad_clip)
            eta = config.step_size if step_sizes is None else step_sizes[name]
            phi[name] = phi[name] - eta * g
    return phi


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
