"""MLMA-DAML++ as the paper writes it (Eq. 4-10), with none of the designed parts.

Registered as "mlma-daml++-faithful", beside the prototype variant "mlma-daml++"
(learned.methods.mlma_daml), whose inner loop adapts only target prototypes and whose heads
read designed colour comparisons. Here:
- a shallow conv trunk on RGB (and coordinate channels) only; n attention heads, head k a
  conv of kernel 2k + 1 giving F_k (Fig. 2);
- head k's domain-adaptive module is DAML's temporal network over the spatial soft-argmax
  keypoints of F_k on the support demo's frames; its last layer gives AO_k = W_k f_k + b_k,
  and L_inner = sum_k alpha_k ||AO_k||^2 (Eq. 4, a sum of squares; alpha_k of Eq. 5);
- phi = theta - eta grad L_inner (Eq. 6) over every weight the inner loss reaches: the trunk's
  and the attention heads' convolutions (the FCL and CL heads read only the query, so their
  inner gradient is zero); the learned loss's weights and the normalisation are meta-learned
  only, as in DAML; eta 1e-4, the paper's default (learned.methods.registry);
- F_fused = sum_k alpha_k F_k (Eq. 9); the FCL head regresses the place position from
  F_fused's keypoints, the CL head maps F_fused to M x M, and L = L_FCL + L_CL (Eq. 8) with
  Eq. 10's squared error against the one-hot map m (cl_loss "mse").
No hue encoding, no object-hue prior, no colour corrector, no denoiser.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.methods.base import (
    MetaModel,
    MethodConfig,
    fully_connected,
    grid_head,
    grid_logits,
    position_from_features,
)
from learned.methods.layers import ConvNormRelu, TemporalAdaptation, add_coordinates, spatial_soft_argmax
from learned.training.maml import attention_factors
from perception.errors import UserError


@dataclasses.dataclass
class MlmaFaithfulConfig(MethodConfig):
    method: str = "mlma-daml++-faithful"
    num_heads: int = 3  # n
    decay: float = 0.5  # d
    fc_hidden: int = 100
    temporal_filters: int = 32
    cl_loss: str = "mse"  # Eq. 10

    def __post_init__(self):
        super().__post_init__()
        if self.method != "mlma-daml++-faithful":
            raise UserError(f"unknown faithful MLMA method '{self.method}'")
        if self.num_heads < 1:
            raise UserError(f"num_heads must be at least 1, got {self.num_heads}")


def is_faithful_inner_weight(name: str) -> bool:
    """The trunk's and the attention heads' conv weights and biases: everything the inner loss
    reaches except the normalisation and the learned loss."""
    return name.startswith(("trunk.", "heads.")) and ".norm" not in name


class MlmaDamlFaithful(MetaModel):
    position_hidden = "fcl"

    output_heads = ("F", "C")

    def __init__(self, config: MlmaFaithfulConfig):
        super().__init__()
        self.config = config
        c = config.channels
        self.register_buffer("alphas", torch.tensor(attention_factors(config.num_heads, config.decay)))
        self.trunk = nn.Sequential(ConvNormRelu(3 + 2, c, 3, 2), ConvNormRelu(c, c, 3, 2))
        self.heads = nn.ModuleList(ConvNormRelu(c, c, 2 * k + 1) for k in range(1, config.num_heads + 1))
        self.adaptation = nn.ModuleList(TemporalAdaptation(2 * c, config.frames, config.temporal_filters)
                                        for _ in range(config.num_heads))
        self.fcl = fully_connected(2 * c, config.fc_hidden, 2)
        self.cl = grid_head(c)

    def adapted_parameter_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.named_parameters() if is_faithful_inner_weight(name))

    def head_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """B x 3 x R x R in [0, 1] -> F_k, each B x C x R/4 x R/4."""
        shallow = self.trunk(add_coordinates(images))
        return [head(shallow) for head in self.heads]

    def inner_loss(self, demo: torch.Tensor, support=None) -> torch.Tensor:
        """Eq. 4 on one demonstration, demo T x 3 x R x R."""
        total = demo.new_zeros(())
        for k, features in enumerate(self.head_features(demo)):
            keypoints = spatial_soft_argmax(features).T[None]  # 1 x 2C x T
            total = total + self.alphas[k] * self.adaptation[k](keypoints).pow(2).sum()
        return total

    def predict(self, query: torch.Tensor, demo=None) -> dict[str, torch.Tensor]:
        fused = sum(self.alphas[k] * f for k, f in enumerate(self.head_features(query)))  # Eq. 9
        return {"position": position_from_features(self.fcl, spatial_soft_argmax(fused)),
                "grid_logits": grid_logits(self.cl, fused, self.config.grid_size)}
