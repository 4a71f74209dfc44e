"""What every meta-learned goal model provides, and the outer loss they share (the methods are
named in `learned.methods.registry`).

A model answers these calls, all through `forward` so that `torch.func.functional_call` can
evaluate any of them with adapted parameters phi:
- mode "inner": the inner loss on one support demonstration (MAML methods only);
- mode "support": an auxiliary loss on the support demonstration, evaluated with theta
  (TaR-MIL's target recognition; zero for the others);
- modes "pair" and "auxiliary": auxiliary losses on a demo and its query (and, for
  "auxiliary", on their bins), evaluated with theta (MLMA's appearance matching and
  attribute supervision);
- mode "predict": the outputs on query images, "position" (the FCL head, metres) and/or
  "grid_logits" (the CL head, B x M x M); methods without an inner loop read the demo here.
"""

from __future__ import annotations

import dataclasses
import torch
from torch import nn

from learned.methods.layers import ConvNormRelu, add_coordinates, hue_histogram
from perception.errors import UserError

# Place positions are regressed relative to the middle of the workspace, in decimetres.
POSITION_OFFSET = (0.42, 0.0, 0.14)
POSITION_SCALE = 10.0


@dataclasses.dataclass
class SupportLabels:
    """What a method may know of the support scene besides its frames, one row per task.
    place_W: the place position the demonstrator commanded (robot demos carry their actions;
    MIL's behaviour-cloning inner loss needs it). target_cell: the target bin's grid cell in
    the demo's last frame (training supervision for TaR-MIL's target recognition; -1 unknown)."""

    place_W: torch.Tensor  # B x 3
    target_cell: torch.Tensor  # B, long

    def task(self, index: int) -> SupportLabels:
        return SupportLabels(self.place_W[index], self.target_cell[index])


@dataclasses.dataclass
class BinLabels:
    """Training supervision on the bins of a task's two scenes, one row per task: each bin's
    grid cell in the query frame and in the support demo's frames (-1 where it is out of view,
    or where a scene has fewer bins), and its shape and floor pattern as indices into
    perception.bin_attributes' SHAPES and PATTERNS (-1 unknown); and, where known, each bin's
    centre pixel (u, v) in the same frames."""

    query_cells: torch.Tensor  # B x N, long
    query_attributes: torch.Tensor  # B x N x 2, long: shape, pattern
    support_cells: torch.Tensor  # B x N, long
    support_attributes: torch.Tensor  # B x N x 2, long
    query_pixels: torch.Tensor | None = None  # B x N x 2, float (-1 where the cell is -1)
    support_pixels: torch.Tensor | None = None

    def tasks(self, tasks: slice | int) -> BinLabels:
        """The rows of `tasks` (a rank's share of the meta-batch), or one task's row."""
        values = (getattr(self, field.name) for field in dataclasses.fields(self))
        return BinLabels(*(None if value is None else value[tasks] for value in values))

    def task(self, index: int) -> BinLabels:
        return self.tasks(index)


@dataclasses.dataclass
class MethodConfig:
    """Fields every method has; each method's config extends it."""

    method: str = ""
    resolution: int = 64
    frames: int = 3
    channels: int = 32  # the papers use 64
    grid_size: int = 8
    cl_loss: str = "cross_entropy"  # or "mse", the paper's ||O_CL - m||^2

    def __post_init__(self):
        if self.resolution % 4 or self.resolution // 4 < self.grid_size:
            raise UserError("resolution must be a multiple of 4 with resolution / 4 >= grid_size")
        if self.cl_loss not in ("cross_entropy", "mse"):
            raise UserError("cl_loss must be 'cross_entropy' or 'mse'")


# The output heads a policy method (DAML, TaR-MIL, MIL) can be built with: the FCL regression
# head (F), the M x M grid head (CL, read as the C head), or both (the outer loss sums them).
POLICY_HEADS = {"F": ("F",), "CL": ("C",), "F+CL": ("F", "C")}


@dataclasses.dataclass
class PolicyConfig(MethodConfig):
    """The config of a policy method (DamlConfig, MilConfig): MethodConfig's fields and the
    switches of the factorial (docs/results.md), its output head and its input encoding."""

    head: str = "F"  # one of POLICY_HEADS
    # The input: RGB (0), or RGB plus a soft hue histogram of this many bins per pixel
    # (layers.hue_histogram), the hue encoding MLMA-DAML++'s heads read.
    hue_bins: int = 0
    hue_saturation_floor: float = 0.4

    def __post_init__(self):
        super().__post_init__()
        if self.head not in POLICY_HEADS:
            raise UserError(f"unknown head '{self.head}' for {self.method}; known: {', '.join(POLICY_HEADS)}")
        if self.hue_bins < 0:
            raise UserError(f"hue_bins must be at least 0, got {self.hue_bins}")
        if not 0.0 <= self.hue_saturation_floor < 1.0:
            raise UserError(f"hue_saturation_floor must lie in [0, 1), got {self.hue_saturation_floor}")

    @property
    def output_heads(self) -> tuple[str, ...]:
        return POLICY_HEADS[self.head]

    @property
    def input_channels(self) -> int:
        """Channels of the trunk's input: the encoding and two coordinate channels."""
        return 3 + self.hue_bins + 2


def grid_head(channels: int) -> nn.Sequential:
    """The CL head of a policy: R/4 features -> one logit per location (pooled to M x M by
    `grid_logits`), as MLMA-DAML++'s CL head decodes its fused map."""
    return nn.Sequential(ConvNormRelu(channels, channels, 3), nn.Conv2d(channels, 1, 1))


def policy_input(images: torch.Tensor, config: PolicyConfig) -> torch.Tensor:
    """B x 3 x R x R images in [0, 1] -> the trunk's input: the encoding the config names
    (RGB, with the hue histogram when hue_bins > 0) and the coordinate channels."""
    if config.hue_bins:
        images = torch.cat([images, hue_histogram(images, config.hue_bins, config.hue_saturation_floor)], dim=-3)
    return add_coordinates(images)


def recognition_loss(recognition: nn.Module, last_frame_features: torch.Tensor, support: SupportLabels | None,
                     grid_size: int) -> torch.Tensor:
    """The demo's target as a recognition task: `recognition` (a 1 x 1 conv to one score per
    cell of the feature map) on the demo's last frame (1 x C x H x W), pooled to the M x M
    grid, against the target bin's cell there by cross-entropy; zero where the cell is unknown."""
    if support is None or int(support.target_cell) < 0:
        return last_frame_features.new_zeros(())
    grid = nn.functional.adaptive_avg_pool2d(recognition(last_frame_features), grid_size)
    return nn.functional.cross_entropy(grid.flatten(1), support.target_cell.reshape(1))


def grid_logits(head: nn.Module, features: torch.Tensor, grid_size: int) -> torch.Tensor:
    """B x C x H x W features -> B x M x M logits of the CL head."""
    return nn.functional.adaptive_avg_pool2d(head(features), grid_size)[:, 0]


class MetaModel(nn.Module):
    """Base of every method's network; subclasses set `output_heads` and implement predict()."""

    output_heads: tuple[str, ...] = ("F",)
    # The support domain the method trains on (MIL's inner loss needs a robot demo's actions).
    training_domain: str = "human"
    needs_demo_actions: bool = False
    # Whether the inner and outer losses can run under torch.func.vmap over tasks (no
    # data-dependent Python control flow): the batched MAML core (learned.training.maml).
    batches_tasks: bool = True
    # The submodule whose first activation is the F head's first hidden layer (diagnostics
    # count its live units); None for a method without fully connected F layers.
    position_hidden: str | None = None

    def adapted_parameter_names(self) -> tuple[str, ...]:
        """Parameters the inner loop adapts; empty for methods without one."""
        return ()

    def read_demo(self, demo: torch.Tensor) -> torch.Tensor:
        """The support demo (T x 3 x R x R) as the inner loop reads it; as it is here. Called
        before the inner loop's transforms, so it may run modules of its own."""
        return demo

    def inner_loss(self, demo: torch.Tensor, support: SupportLabels) -> torch.Tensor:
        raise NotImplementedError(f"{type(self).__name__} has no inner loop")

    def support_loss(self, demo: torch.Tensor, support: SupportLabels) -> torch.Tensor:
        return demo.new_zeros(())

    def pair_loss(self, query: torch.Tensor, demo: torch.Tensor, support: SupportLabels | None,
                  query_cell: torch.Tensor) -> torch.Tensor:
        """An auxiliary loss on one task's demo and query together, with theta (training
        supervision: the demo's and the query's target cells); zero here."""
        return query.new_zeros(())

    @property
    def has_pair_loss(self) -> bool:
        return False

    def attribute_loss(self, images: torch.Tensor, cells: torch.Tensor, attributes: torch.Tensor,
                       pixels: torch.Tensor | None = None) -> torch.Tensor:
        """An auxiliary loss on what the network holds at each bin's cell of `images` (1 x 3 x
        R x R; cells N, attributes N x 2, pixels N x 2 of BinLabels), with theta; zero here."""
        return images.new_zeros(())

    @property
    def has_attribute_loss(self) -> bool:
        return False

    def auxiliary_loss(self, query: torch.Tensor, demo: torch.Tensor, support: SupportLabels | None,
                       query_cell: torch.Tensor, bins: BinLabels | None) -> torch.Tensor:
        """pair_loss plus attribute_loss on the query frame and on the demo's first frame (as
        read_demo reads it), with theta; a method may compute them from shared features."""
        loss = self.pair_loss(query, demo, support, query_cell)
        if self.has_attribute_loss and bins is not None:
            first = self.read_demo(demo)[:1]
            loss = (loss + self.attribute_loss(query, bins.query_cells, bins.query_attributes, bins.query_pixels)
                    + self.attribute_loss(first, bins.support_cells, bins.support_attributes, bins.support_pixels))
        return loss

    def predict(self, query: torch.Tensor, demo: torch.Tensor | None) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def batch_loss(self, support: torch.Tensor, query_demo: torch.Tensor | None) -> torch.Tensor:
        """A loss across the meta-batch's tasks, with theta (TecNets' hinge loss); zero here."""
        return support.new_zeros(())

    def forward(self, images: torch.Tensor, mode: str = "predict", demo=None, support=None, query_cell=None,
                bins=None):
        if mode == "inner":
            return self.inner_loss(images, support)
        if mode == "support":
            return self.support_loss(images, support)
        if mode == "pair":
            return self.pair_loss(images, demo, support, query_cell)
        if mode == "auxiliary":
            return self.auxiliary_loss(images, demo, support, query_cell, bins)
        return self.predict(images, demo)


def outer_loss(outputs: dict, place_W: torch.Tensor, cell_index: torch.Tensor, cl_loss: str = "cross_entropy") -> torch.Tensor:
    """L_FCL + L_CL (the paper's Eq. 8), each term only where the model has that head.
    cl_loss "mse" is the paper's ||O_CL - m||^2; "cross_entropy" is the default (Ravens'
    place loss), about 5 points higher on human demos at 64 px (docs/results_64px.md, the
    cl_loss=mse row); level at 128 px, the table config (docs/results.md)."""
    loss = place_W.new_zeros(())
    if "position" in outputs:
        loss = loss + ((outputs["position"] - place_W) * POSITION_SCALE).pow(2).sum(dim=1).mean()
    if "grid_logits" in outputs:
        logits = outputs["grid_logits"].flatten(1)
        if cl_loss == "cross_entropy":
            loss = loss + nn.functional.cross_entropy(logits, cell_index)
        else:
            target = nn.functional.one_hot(cell_index, logits.shape[1]).to(logits.dtype)
            loss = loss + (logits - target).pow(2).sum(dim=1).mean()
    return loss


def position_from_features(fcl: nn.Module, features: torch.Tensor) -> torch.Tensor:
    """The FCL head's output in metres."""
    offset = torch.tensor(POSITION_OFFSET, dtype=features.dtype, device=features.device)
    return fcl(features) / POSITION_SCALE + offset


def hidden_layers(in_features: int, hidden: int, layers: int, negative_slope: float = 0.0) -> nn.Sequential:
    """`layers` x (Linear to `hidden`, ReLU): the policies' fully connected layers; leaky
    ReLUs of that slope for negative inputs when `negative_slope` > 0 (the activations hold no
    weights, so the parameters' names are the same either way)."""
    modules = []
    for index in range(layers):
        activation = nn.LeakyReLU(negative_slope) if negative_slope else nn.ReLU()
        modules += [nn.Linear(in_features if index == 0 else hidden, hidden), activation]
    return nn.Sequential(*modules)


def fully_connected(in_features: int, hidden: int, layers: int, out_features: int = 3,
                    negative_slope: float = 0.0) -> nn.Sequential:
    """hidden_layers, then a linear output."""
    return nn.Sequential(*hidden_layers(in_features, hidden, layers, negative_slope),
                         nn.Linear(hidden if layers else in_features, out_features))
