"""MLMA-DAML and MLMA-DAML++ (the paper's Eq. 4-10), with the adaptation path designed so
that its gradient can carry the demonstrated bin's appearance.

Structure (paper, Fig. 2): a shallow conv trunk; n attention heads, head k a "Conv Head" of
kernel 2k+1 (all 3 for the dagger ablation) giving F_k; each head's domain-adaptive module
(DAML's temporal network) gives AO_k = W_k f_k + b_k on the support demo and
L_inner = sum_k alpha_k ||AO_k||^2 (Eq. 4, alpha_k of Eq. 5). The FCL head regresses the
place position from the query; MLMA-DAML++ adds the CL head on F_fused = sum_k alpha_k F_k
(Eq. 9), an M x M map trained against the one-hot target cell (Eq. 10), L = L_FCL + L_CL.

Our choices where the paper is silent (SPEC 4: plain DAML keypoints stay at chance):
- f_k, the input of head k's last layer, holds the per-frame soft-argmax keypoints of F_k and
  a descriptor of the first frame's F_k pooled where the object came to rest: a learned
  attention over F_k(last) - F_k(first) plus a fixed prior, the cells where the object's
  colour (the robot knows what it holds) appeared between the first and the last frame; the
  descriptor is standardised across channels and multiplied channel-wise by a gain g_k.
- The inner loop adapts only the gains g_k (initialised to 1). d L_inner / d g_k is the
  pooled descriptor times a learned per-channel factor, so phi's gains carry the target
  bin's appearance; the query's F_k are scaled by the adapted gains before fusion, and the CL
  head adds an explicit correlation of the gains' departure from 1 with the query's
  standardised features at every location (SPEC 4: per-channel gains alone stayed at chance;
  a descriptor correlated with query features learned).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.layers import (
    ConvNormRelu,
    TemporalAdaptation,
    add_coordinates,
    colour_appeared,
    hue_saturation_value,
    spatial_soft_argmax,
)
from learned.maml import attention_factors
from learned.meta_method import (
    MetaModel,
    MethodConfig,
    fully_connected,
    position_from_features,
    register_method,
)

MLMA_METHODS = ("mlma-daml", "mlma-daml-dagger", "mlma-daml++", "mlma-daml++c")


@dataclasses.dataclass
class MlmaConfig(MethodConfig):
    method: str = "mlma-daml++"  # one of MLMA_METHODS
    num_heads: int = 3  # n
    decay: float = 0.5  # d
    fc_hidden: int = 100
    temporal_filters: int = 32
    # The robot knows the object it moves: a yellow block (hue 0.14 of the colour circle).
    object_hue: float = 0.14
    # Append the hue as (s cos 2 pi h, s sin 2 pi h) to every F_k besides RGB: a colour code
    # that changes less than RGB between the human and the robot camera's lighting.
    hue_channels: bool = True

    @property
    def fixed_kernel(self) -> bool:
        """MLMA-DAML-dagger (the paper's ablation): every head's kernel is 3."""
        return self.method == "mlma-daml-dagger"

    @property
    def use_fcl(self) -> bool:
        return self.method != "mlma-daml++c"

    @property
    def use_cl(self) -> bool:
        return self.method in ("mlma-daml++", "mlma-daml++c")

    def __post_init__(self):
        super().__post_init__()
        if self.method not in MLMA_METHODS:
            raise ValueError(f"unknown MLMA method '{self.method}'")


@register_method("mlma-daml++c", MlmaConfig, "MLMA-DAML++ with the CL head only (the paper's ablation)")
@register_method("mlma-daml++", MlmaConfig, "MLMA-DAML++: attention heads, FCL and CL heads (Eq. 4-11)")
@register_method("mlma-daml-dagger", MlmaConfig, "MLMA-DAML with every head's kernel 3 (the paper's ablation)")
@register_method("mlma-daml", MlmaConfig, "MLMA-DAML: n attention heads, weighted inner loss (Eq. 4-6), FCL head")
class MlmaDaml(MetaModel):
    def __init__(self, config: MlmaConfig):
        super().__init__()
        self.config = config
        self.output_heads = (("F",) if config.use_fcl else ()) + (("C",) if config.use_cl else ())
        c = config.channels
        self.register_buffer("alphas", torch.tensor(attention_factors(config.num_heads, config.decay)))
        self.trunk = nn.Sequential(ConvNormRelu(3 + 2, c, 3, 2), ConvNormRelu(c, c, 3, 2))
        kernels = [3 if config.fixed_kernel else 2 * k + 1 for k in range(1, config.num_heads + 1)]
        self.heads = nn.ModuleList(ConvNormRelu(c, c, kernel) for kernel in kernels)
        # Each F_k also carries the image's colour at its resolution (RGB, and hue when
        # configured), so that a pooled descriptor holds the bin's colour from the first step.
        width = c + 3 + (2 if config.hue_channels else 0)
        self.change_attention = nn.ModuleList(nn.Conv2d(width, 1, 1) for _ in kernels)
        self.change_prior = nn.Parameter(torch.tensor(10.0))
        self.gains = nn.ParameterList(nn.Parameter(torch.ones(width)) for _ in kernels)
        self.adaptation = nn.ModuleList(
            TemporalAdaptation(2 * width + width, config.frames, config.temporal_filters) for _ in kernels
        )
        if config.use_fcl:
            self.fcl = fully_connected(2 * width, config.fc_hidden, 2)
        if config.use_cl:
            self.cl = nn.Sequential(ConvNormRelu(width, c, 3), nn.Conv2d(c, 1, 1))
            self.correlation_scale = nn.Parameter(torch.tensor(1.0))

    def adapted_parameter_names(self) -> tuple[str, ...]:
        return tuple(f"gains.{k}" for k in range(len(self.gains)))

    def head_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """images: B x 3 x R x R in [0, 1] -> F_k, each B x C x R/4 x R/4."""
        shallow = self.trunk(add_coordinates(images))
        colour = nn.functional.avg_pool2d(self.colour_channels(images), 4)
        return [torch.cat([head(shallow), colour], dim=1) for head in self.heads]

    def colour_channels(self, images: torch.Tensor) -> torch.Tensor:
        if not self.config.hue_channels:
            return images
        hue, saturation, _ = hue_saturation_value(images)
        angle = 2 * torch.pi * hue
        return torch.cat([images, torch.stack([saturation * angle.cos(), saturation * angle.sin()], dim=-3)], dim=-3)

    def inner_loss(self, demo: torch.Tensor, support=None) -> torch.Tensor:
        """Eq. 4 on one demonstration: demo T x 3 x R x R."""
        frames = demo.shape[0]
        total = demo.new_zeros(())
        appeared = colour_appeared(demo[0], demo[-1], self.config.object_hue, 4).flatten()
        for k, features in enumerate(self.head_features(demo)):
            change = features[-1] - features[0]
            # A prior on top of the learned attention: where the object came to rest.
            logits = self.change_attention[k](change[None]).flatten() + self.change_prior * appeared
            attention = torch.softmax(logits, dim=0)
            # Pooled from the first frame, where the demo ends: the bin as it looked before the
            # object and the hand covered it (SPEC 4's measured relational recipe).
            pooled = (features[0].flatten(1) * attention).sum(dim=1)
            # Standardised across channels, so the inner gradient carries what makes this
            # demo's target differ from any other, not the mean response all demos share.
            descriptor = (pooled - pooled.mean()) / (pooled.std() + 1e-5) * self.gains[k]
            keypoints = spatial_soft_argmax(features)  # T x 2C
            sequence = torch.cat([keypoints, descriptor.expand(frames, -1)], dim=1).T[None]
            output = self.adaptation[k](sequence)
            total = total + self.alphas[k] * output.pow(2).mean()
        return total

    def predict(self, query: torch.Tensor, demo=None) -> dict[str, torch.Tensor]:
        """query: B x 3 x R x R -> "position" (B x 3, metres) and/or "grid_logits" (B x M x M)."""
        features = self.head_features(query)
        fused = sum(self.alphas[k] * f * self.gains[k][None, :, None, None] for k, f in enumerate(features))
        outputs = {}
        if self.config.use_fcl:
            outputs["position"] = position_from_features(self.fcl, spatial_soft_argmax(fused))
        if self.config.use_cl:
            logits = self.cl(fused) + self.correlation_scale * self._gain_correlation(features)
            m = self.config.grid_size
            outputs["grid_logits"] = nn.functional.adaptive_avg_pool2d(logits, m)[:, 0]
        return outputs

    def _gain_correlation(self, features: list[torch.Tensor]) -> torch.Tensor:
        """sum_k alpha_k <g_k - 1, F_k(x)>: the gains' departure from 1, which after the inner
        step is the demo's descriptor times learned factors, correlated with the query's
        per-location standardised features. B x 1 x H x W."""
        total = 0.0
        for k, f in enumerate(features):
            standardised = (f - f.mean(dim=1, keepdim=True)) / (f.std(dim=1, keepdim=True) + 1e-5)
            total = total + self.alphas[k] * (standardised * (self.gains[k] - 1.0)[None, :, None, None]).sum(1, keepdim=True)
        return total
