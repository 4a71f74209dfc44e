"""DAML (Yu et al. 2018, the paper's main baseline) and its variants, and TaR-MIL.

DAML: a conv trunk, spatial soft-argmax keypoints f, fully connected layers (last hidden h),
an FCL head regressing the place position. No robot state input. The inner loss is learned
(Eq. 2): L_inner = ||L_psi1(f)||^2 + ||L_psi2(h)||^2, each L_psi a temporal adaptation network
over the demo's frames, so a human video (no actions) can adapt the policy. The inner loop
adapts the policy's convolution and linear weights; normalisation and the learned loss are
meta-learned only (as in MIL's code, LayerNorm is not adapted).

Variants: "daml-linear" (the DAML paper's linear loss: a per-frame linear head instead of the
temporal convolutions); "daml-dagger" / "daml-star" (ResNet trunks of 12 / 18 conv layers,
the MLMA paper's ablation).

TaR-MIL (Li et al.): DAML plus a target-recognition module. The paper gives no details; our
design: a 1 x 1 conv on the trunk features of the demo's last frame scores where the target
bin is, trained (outer loss, with theta) against the target bin's grid cell in the demo image;
its softmax pools a descriptor of the first frame's features there, which joins f as an input
of L_psi1, so the inner gradient sees the recognised target.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.methods.layers import (
    ConvNormRelu,
    TemporalAdaptation,
    spatial_soft_argmax,
)
from learned.methods.base import (
    MetaModel,
    PolicyConfig,
    SupportLabels,
    grid_head,
    grid_logits,
    hidden_layers,
    policy_input,
    position_from_features,
    recognition_loss,
)
from perception.errors import UserError

TRUNK_OF_METHOD = {"daml": "plain5", "daml-linear": "plain5", "daml-dagger": "resnet12", "daml-star": "resnet18",
                   "tar-mil": "plain5"}


@dataclasses.dataclass
class DamlConfig(PolicyConfig):
    method: str = "daml"
    fc_hidden: int = 200
    fc_layers: int = 2
    temporal_filters: int = 32
    # MIL's bias transformation as a switch (0: off, DAML as published): a learned vector z of
    # this size joins the keypoints at the fully connected input and is tiled over the
    # features the CL head reads; the inner loop adapts it with the other policy weights, so
    # grad_z L_inner carries a learned summary of the demo to every head.
    bias_transformation: int = 0
    # The demo's target as an auxiliary task of the trunk (0: off, DAML as published): a 1 x 1
    # conv scores the demo's last frame, trained against the target bin's cell there as TaR-MIL's
    # recognition is, but its output does not reach the inner loss (TaR-MIL's does), so it
    # shapes only the features the keypoints are read from.
    demo_recognition: bool = False

    @property
    def trunk(self) -> str:
        return TRUNK_OF_METHOD[self.method]

    @property
    def linear_loss(self) -> bool:
        return self.method == "daml-linear"

    def __post_init__(self):
        super().__post_init__()
        if self.method not in TRUNK_OF_METHOD:
            raise UserError(f"unknown DAML method '{self.method}'")


class ResidualBlock(nn.Module):
    """Two 3 x 3 conv + LayerNorm layers with a skip connection (ResNet's basic block)."""

    def __init__(self, channels: int, stride: int):
        super().__init__()
        self.first = ConvNormRelu(channels, channels, 3, stride)
        self.second = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm = nn.GroupNorm(1, channels)
        self.skip = nn.AvgPool2d(stride) if stride > 1 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.norm(self.second(self.first(x))) + self.skip(x))


def conv_trunk(kind: str, in_channels: int, channels: int) -> nn.Sequential:
    """R x R images -> R/4 x R/4 features. plain5: 5 conv layers, the first two of stride 2
    (MIL's code strides the first three; at 64 px two keep a 16 x 16 map). resnet12 / resnet18:
    a stem conv, 5 / 8 residual blocks and a 1 x 1 conv: 12 / 18 conv layers."""
    if kind == "plain5":
        strides = (2, 2, 1, 1, 1)
        layers = [ConvNormRelu(in_channels if i == 0 else channels, channels, 3, s) for i, s in enumerate(strides)]
        return nn.Sequential(*layers)
    blocks = {"resnet12": 5, "resnet18": 8}[kind]
    layers = [ConvNormRelu(in_channels, channels, 3, 2)]
    layers += [ResidualBlock(channels, 2 if i == 0 else 1) for i in range(blocks)]
    layers.append(ConvNormRelu(channels, channels, 1))
    return nn.Sequential(*layers)


def adaptation_loss(in_features: int, config: DamlConfig) -> nn.Module:
    if config.linear_loss:
        return nn.Conv1d(in_features, config.temporal_filters, 1)
    return TemporalAdaptation(in_features, config.frames, config.temporal_filters)


def is_adapted_policy_weight(name: str) -> bool:
    """Conv and linear weights and biases of the policy: not norms, not the learned loss."""
    return not (".norm" in name or name.startswith(("loss_", "recognition")))


class Daml(MetaModel):
    position_hidden = "hidden"

    def __init__(self, config: DamlConfig):
        super().__init__()
        self.config = config
        self.output_heads = config.output_heads
        c = config.channels
        self.trunk = conv_trunk(config.trunk, config.input_channels, c)
        # The hidden layers feed the F head and DAML's learned loss (L_psi2 reads them).
        z = config.bias_transformation
        if z:
            self.bias_transformation = nn.Parameter(torch.zeros(z))
        self.hidden = hidden_layers(2 * c + z, config.fc_hidden, config.fc_layers)
        if "F" in self.output_heads:
            self.output = nn.Linear(config.fc_hidden, 3)
        if "C" in self.output_heads:
            self.grid = grid_head(c + z)
        self.loss_keypoints = adaptation_loss(self.keypoint_features, config)
        self.loss_hidden = adaptation_loss(config.fc_hidden, config)
        if config.demo_recognition or isinstance(self, TarMil):
            self.recognition = nn.Conv2d(c, 1, 1)

    @property
    def keypoint_features(self) -> int:
        return 2 * self.config.channels

    def adapted_parameter_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.named_parameters() if is_adapted_policy_weight(name))

    def features(self, images: torch.Tensor) -> torch.Tensor:
        return self.trunk(policy_input(images, self.config))

    def inner_loss(self, demo: torch.Tensor, support: SupportLabels | None = None) -> torch.Tensor:
        """Eq. 2 on one demonstration, demo T x 3 x R x R: the squared norm (a sum) of the
        learned loss's outputs on the keypoints and on the hidden layer."""
        features = self.features(demo)
        keypoints = self.keypoint_inputs(features)
        hidden = self.hidden_of(features)
        return (self.loss_keypoints(keypoints.T[None]).pow(2).sum()
                + self.loss_hidden(hidden.T[None]).pow(2).sum())

    def hidden_of(self, features: torch.Tensor) -> torch.Tensor:
        """The last hidden layer h from the keypoints (and the bias transformation, if on)."""
        keypoints = spatial_soft_argmax(features)
        if self.config.bias_transformation:
            keypoints = torch.cat([keypoints, self.bias_transformation.expand(keypoints.shape[0], -1)], dim=1)
        return self.hidden(keypoints)

    def keypoint_inputs(self, features: torch.Tensor) -> torch.Tensor:
        """What L_psi1 reads per frame: the keypoints f (TaR-MIL adds its target descriptor)."""
        return spatial_soft_argmax(features)

    def recognition_logits(self, last_frame_features: torch.Tensor) -> torch.Tensor:
        """1 x C x H x W -> scores over the feature map's cells, H*W."""
        return self.recognition(last_frame_features).flatten()

    def support_loss(self, demo: torch.Tensor, support: SupportLabels) -> torch.Tensor:
        """recognition_loss on the demo's last frame (zero without the recognition conv)."""
        if not hasattr(self, "recognition"):
            return demo.new_zeros(())
        return recognition_loss(self.recognition, self.features(demo[-1:]), support, self.config.grid_size)

    def predict(self, query: torch.Tensor, demo=None) -> dict[str, torch.Tensor]:
        features = self.features(query)
        outputs = {}
        if "F" in self.output_heads:
            outputs["position"] = position_from_features(self.output, self.hidden_of(features))
        if "C" in self.output_heads:
            if self.config.bias_transformation:
                tiled = self.bias_transformation[None, :, None, None].expand(features.shape[0], -1, *features.shape[2:])
                features = torch.cat([features, tiled], dim=1)
            outputs["grid_logits"] = grid_logits(self.grid, features, self.config.grid_size)
        return outputs


class TarMil(Daml):
    """DAML with the recognised target's descriptor in L_psi1's input (Daml builds its
    `recognition` conv and support loss)."""

    @property
    def keypoint_features(self) -> int:
        return 3 * self.config.channels

    def keypoint_inputs(self, features: torch.Tensor) -> torch.Tensor:
        attention = torch.softmax(self.recognition_logits(features[-1:]), dim=0)
        descriptor = (features[0].flatten(1) * attention).sum(dim=1)
        keypoints = spatial_soft_argmax(features)
        return torch.cat([keypoints, descriptor.expand(features.shape[0], -1)], dim=1)
