"""MIL (Finn et al. 2017, one-shot visual imitation via meta-learning) for place prediction.

The same MAML loop with a behaviour-cloning inner loss: the policy, run on each frame of a
robot demonstration, regresses the place position that demonstration commanded (its action).
Human videos carry no actions, so MIL adapts only from robot demos and trains on them.
From the MIL paper: a bias transformation (a learned vector concatenated to the fully
connected input, adapted by the inner loop), and the two-head architecture (the inner loss
reads a separate pre-update head; the post-update head makes the prediction). Trunk as
DAML's (5 conv layers, LayerNorm not adapted); inner step 0.005 and gradient clip 30 follow
the MIL real-placing code.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.methods.daml import conv_trunk, is_adapted_policy_weight
from learned.methods.layers import spatial_soft_argmax
from learned.methods.base import (
    POSITION_SCALE,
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


@dataclasses.dataclass
class MilConfig(PolicyConfig):
    method: str = "mil"
    fc_hidden: int = 200
    fc_layers: int = 2
    bias_transformation: int = 10
    # The demo's target as an auxiliary task of the trunk (off: MIL as published), DAML's
    # switch of the same name: a 1 x 1 conv scores the demo's last frame against the target
    # bin's cell there (learned.methods.base.recognition_loss), evaluated with theta; its
    # output reaches neither the inner loss nor the prediction.
    demo_recognition: bool = False

    def __post_init__(self):
        super().__post_init__()
        if self.method != "mil":
            raise UserError(f"unknown MIL method '{self.method}'")


class Mil(MetaModel):
    training_domain = "robot"
    needs_demo_actions = True
    batches_tasks = False  # the inner loss checks the demo's actions in Python
    position_hidden = "hidden"

    def __init__(self, config: MilConfig):
        super().__init__()
        self.config = config
        self.output_heads = config.output_heads
        c = config.channels
        self.trunk = conv_trunk("plain5", config.input_channels, c)
        self.bias_transformation = nn.Parameter(torch.zeros(config.bias_transformation))
        self.hidden = hidden_layers(2 * c + config.bias_transformation, config.fc_hidden, config.fc_layers)
        # The inner loss always clones the demo's actions through the pre-update F head.
        self.pre_update_head = nn.Linear(config.fc_hidden, 3)
        if "F" in self.output_heads:
            self.post_update_head = nn.Linear(config.fc_hidden, 3)
        if "C" in self.output_heads:
            # The bias transformation reaches the grid head as a map tiled over the features.
            self.post_update_grid = grid_head(c + config.bias_transformation)
        if config.demo_recognition:
            self.recognition = nn.Conv2d(c, 1, 1)

    def adapted_parameter_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.named_parameters()
                     if is_adapted_policy_weight(name) and not name.startswith("post_update_"))

    def _hidden(self, features: torch.Tensor) -> torch.Tensor:
        keypoints = spatial_soft_argmax(features)
        bias = self.bias_transformation.expand(keypoints.shape[0], -1)
        return self.hidden(torch.cat([keypoints, bias], dim=1))

    def inner_loss(self, demo: torch.Tensor, support: SupportLabels) -> torch.Tensor:
        """Behaviour cloning on a robot demo: every frame's pre-update output against the
        commanded place position (decimetres squared)."""
        if support is None or not torch.isfinite(support.place_W).all():
            raise UserError("MIL adapts by behaviour cloning and needs a robot demonstration with its actions")
        predicted = position_from_features(self.pre_update_head, self._hidden(self.trunk(policy_input(demo, self.config))))
        return ((predicted - support.place_W) * POSITION_SCALE).pow(2).sum(dim=1).mean()

    def support_loss(self, demo: torch.Tensor, support: SupportLabels) -> torch.Tensor:
        if not self.config.demo_recognition:
            return demo.new_zeros(())
        features = self.trunk(policy_input(demo[-1:], self.config))
        return recognition_loss(self.recognition, features, support, self.config.grid_size)

    def predict(self, query: torch.Tensor, demo=None) -> dict[str, torch.Tensor]:
        features = self.trunk(policy_input(query, self.config))
        outputs = {}
        if "F" in self.output_heads:
            outputs["position"] = position_from_features(self.post_update_head, self._hidden(features))
        if "C" in self.output_heads:
            bias = self.bias_transformation[None, :, None, None].expand(features.shape[0], -1, *features.shape[2:])
            outputs["grid_logits"] = grid_logits(self.post_update_grid, torch.cat([features, bias], dim=1),
                                                 self.config.grid_size)
        return outputs
