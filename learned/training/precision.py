"""The arithmetic meta-training computes in: float32, or bfloat16 mixed precision.

With "bf16" the query's forward pass and the outer loss run under torch.autocast: convolutions
and matrix products compute in bfloat16, while normalisations, softmaxes and losses stay in
float32 (autocast's own lists), and the weights, their gradients and Adam's state stay
float32. The inner loop (the demo's forward pass, the inner gradient and phi) stays float32
(`full_precision`): its rounding reaches the meta-gradient through the second-order term, and
in bfloat16 it was the larger error (DAML, 64 px, 4 tasks: relative error 9-13% with the
inner loop in bfloat16, 0.6-1% without). The backward pass runs outside autocast, in the
dtypes the forward chose.

bfloat16 keeps float32's exponent range, so the inner gradient, which no loss scaler reaches
(a scaler multiplies the outer loss only), cannot underflow or overflow. float16 would need
that scaling inside the inner loop and is not offered.

How far the mixed-precision meta-gradient is from float32's is measured, not assumed:
`gradient_agreement` computes both on one meta-batch (`meta-train --check-config` reports it
for the config's model on a random task).
"""

from __future__ import annotations

import contextlib

import torch

from perception.errors import UserError

PRECISIONS = ("fp32", "bf16")
_DTYPE = {"bf16": torch.bfloat16}


def check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        hint = " (float16 is not offered: its range underflows the unscaled inner gradient; use bf16)" \
            if precision in ("fp16", "float16", "half") else ""
        raise UserError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}{hint}")


def autocast(precision: str, device: torch.device | str):
    """The context the meta-loss is computed in: nothing for fp32, torch.autocast for bf16."""
    check_precision(precision)
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=_DTYPE[precision])


def full_precision(device: torch.device | str):
    """A region computed in float32 inside an autocast one (the inner loop)."""
    return torch.autocast(device_type=torch.device(device).type, enabled=False)


def gradient_agreement(model: torch.nn.Module, loss_of, precision: str, device: torch.device | str) -> dict:
    """The meta-gradient `loss_of()` gives under `precision` against float32's, on the same
    weights and data: their cosine, the relative error ||g - g32|| / ||g32||, and each loss.
    `loss_of` computes the scalar loss from `model` (it is called twice). The model's .grad
    is left cleared."""

    def gradient(chosen: str) -> tuple[torch.Tensor, float]:
        model.zero_grad(set_to_none=True)
        with autocast(chosen, device):
            loss = loss_of()
        loss.backward()
        grads = [p.grad.flatten().float() for p in model.parameters() if p.grad is not None]
        return torch.cat(grads), float(loss.detach())

    reference, reference_loss = gradient("fp32")
    mixed, mixed_loss = gradient(precision)
    model.zero_grad(set_to_none=True)
    norm = float(reference.norm())
    return {"precision": precision, "loss_fp32": reference_loss, "loss": mixed_loss,
            "gradient_cosine": float(torch.nn.functional.cosine_similarity(mixed, reference, dim=0)),
            "gradient_relative_error": float((mixed - reference).norm()) / norm if norm > 0 else 0.0}
