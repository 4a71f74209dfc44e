"""MLMA-DAML and MLMA-DAML++ (the paper's Eq. 4-10), with the adaptation path designed so
that its gradient can carry the demonstrated bin's appearance.

Structure (paper, Fig. 2): a shallow conv trunk; n attention heads, head k a "Conv Head" of
kernel 2k+1 (all 3 for the dagger ablation) giving F_k; each head's domain-adaptive module
(DAML's temporal network) gives AO_k = W_k f_k + b_k on the support demo and
L_inner = sum_k alpha_k ||AO_k||^2 (Eq. 4, alpha_k of Eq. 5). The FCL head regresses the
place position from the query; MLMA-DAML++ adds the CL head on F_fused = sum_k alpha_k F_k
(Eq. 9), an M x M map trained against the one-hot target cell (Eq. 10), L = L_FCL + L_CL.

Our choices where the paper is silent (plain DAML keypoints stay at chance; a descriptor
pooled where the demo ended and compared with the query learns), measured in
docs/design.md:
- F_k carries, besides the head's conv channels, the image's RGB and a soft hue histogram
  (`hue_bins`), average-pooled to F_k's resolution.
- Where the demo ended: a learned attention over F_k(last) - F_k(first) plus a fixed prior,
  the cells where the object's colour (the robot knows what it holds) appeared. The
  descriptor d_k is F_k of the first frame pooled there: the bin before the hand covered it.
- f_k = [h_k; d_k - p_k], h_k the temporal network's output on the keypoints of each frame
  and p_k a target prototype. W_k has two blocks. Its block on h_k reaches the conv and RGB
  channels: a demo-dependent shift of where their prototype lands. Its block on d_k - p_k is
  diagonal.
- A demo is first read through a separately trained colour corrector that undoes an
  estimated RGB cast (learned.methods.colour_constancy). A noisy demo (its pixel noise measured from
  the demo itself) is read with a stricter prior and a denoised first frame for the colour
  channels. A clean, uncast demo is read as it is.
- The inner loop adapts only the prototypes p_k: one step moves each towards d_k, so phi
  holds the demonstrated bin's appearance.
- The adapted F_k of a query are F_k's conv and RGB channels, their squared discrepancy
  from p_k, and the overlap of the location's hue histogram with p_k's. These are
  comparisons rather than learned projections, so they carry over to hues held out of
  training.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.methods.colour_constancy import correct_demo, shipped_corrector
from learned.methods.layers import (
    ConvNormRelu,
    TemporalAdaptation,
    add_coordinates,
    colour_appeared,
    demo_noise_sigma,
    descriptor_frames,
    hue_histogram,
    spatial_soft_argmax,
)
from learned.training.maml import attention_factors
from learned.methods.base import (
    BinLabels,
    MetaModel,
    MethodConfig,
    SupportLabels,
    fully_connected,
    position_from_features,
    recognition_loss,
)
from perception.errors import UserError
from perception.bin_attributes import PATTERNS, SHAPES

MLMA_METHODS = ("mlma-daml", "mlma-daml-dagger", "mlma-daml++", "mlma-daml++c")
FEATURE_STRIDE = 4  # F_k is R / 4 x R / 4: the trunk's two stride-2 convolutions
MATCHING_TEMPERATURE = 0.1  # appearance_matching's cosine similarities are divided by it
STEMS = ("strided", "full")  # MlmaConfig.stem
ATTRIBUTE_READINGS = ("cell", "location", "centre")  # MlmaConfig.attribute_reading


@dataclasses.dataclass
class MlmaConfig(MethodConfig):
    method: str = "mlma-daml++"  # one of MLMA_METHODS
    num_heads: int = 3  # n
    decay: float = 0.5  # d
    fc_hidden: int = 100
    temporal_filters: int = 32
    # The robot knows the object it moves: a yellow block (hue 0.14 of the colour circle).
    object_hue: float = 0.14
    # Append a soft hue histogram of this many bins to every F_k besides RGB (0: RGB only).
    # Hue barely changes between the human and the robot camera, and a histogram pooled over a
    # region keeps the bin's hue apart from the table's instead of averaging them.
    hue_bins: int = 32
    # Pixels below this saturation leave the hue histogram: on grey surfaces under pixel noise
    # hue is random (docs/design.md: 0.4 chosen on the validation splits).
    hue_saturation_floor: float = 0.4
    # Read a noisy demo (pixel noise measured in the demo itself) with the prior's noise test
    # and a denoised descriptor frame (layers.colour_appeared, layers.descriptor_frames); a
    # clean demo is read as before either way. It has no weights, so a trained model takes it
    # without retraining.
    noise_aware_demos: bool = True
    # Read every demo through the shipped colour corrector (learned.methods.colour_constancy), which
    # undoes an estimated RGB cast and leaves a demo it finds uncast exactly as it is. It is
    # trained on its own, so a trained model takes it without retraining.
    colour_corrected_demos: bool = True
    # The FCL head's spatial softmax reads its attention logits times this factor (1: as
    # published). Its input channels are comparisons in [0, 1]-like ranges, so a softmax over
    # the R/4 x R/4 cells starts nearly uniform and its expected position at the map's centre;
    # Adam moves each 1 x 1 weight by about the learning rate a step, so sharpening it from
    # there takes thousands of steps. A factor > 1 starts it sharper (Levine et al. 2016 learn
    # such a temperature; here it is fixed, so checkpoints keep their weights).
    fcl_temperature: float = 1.0
    # The FCL head's hidden layers as leaky ReLUs of this negative slope (0: ReLU, as
    # published). Where every unit of the first hidden layer has gone negative for every query
    # (measured: 0 of 100 alive in the F-only runs that stay at the constant), the head's output
    # is its last bias, no gradient reaches anything before it, and training cannot recover; a
    # leaky unit keeps a gradient (measured: that alone does not take those runs off the
    # constant, docs/design.md).
    fcl_negative_slope: float = 0.0
    # A designed start for the FCL head's attention (off: as published, random): each of its
    # 1 x 1 attention channels also gets weight +1 on the hue-overlap channel of the adapted
    # features (without hue bins, -1 on each RGB discrepancy from the prototype), so its
    # softmax starts on the cells that look like the adapted prototype, i.e. like the demo's
    # target, instead of near-uniform over the image. The weights are learned from there; the
    # other weights start as they would without it, so a run with the switch differs from one
    # without in these weights only.
    fcl_matching_init: bool = False
    # The demo's target as an auxiliary task (off: as published), DAML's and MIL's switch: a
    # 1 x 1 conv scores the fused F_k of the demo's last frame against the target bin's cell
    # there (learned.methods.base.recognition_loss), evaluated with theta; its output reaches
    # neither the inner loss nor the prediction.
    demo_recognition: bool = False
    # Appearance matching as an auxiliary task (0: off, as published; else its weight in the
    # outer loss): the fused conv channels of F_k (no RGB, no hue bins) of the demo's first
    # frame, pooled over the demo's target cell, against those of every cell of the query, by
    # cosine similarity over MATCHING_TEMPERATURE, cross-entropy to the query's target cell
    # (learned.methods.base.MetaModel.pair_loss). It trains the trunk and heads to tell bins
    # apart by how they look, shape and floor pattern included, with the labels the outer loss
    # already has; its output reaches neither the inner loss nor the prediction.
    appearance_matching: float = 0.0
    # Appearance matching also reads the colour (off: the conv channels alone): each cell's
    # similarity to the demo's target cell gains the cosine similarity of the two cells' hue
    # histograms (pooled like F_k's hue bins, no weights) over the same temperature, so cells
    # of another colour are told apart by the histograms and the loss trains the conv channels
    # on what tells apart the bins of the demo's colour: their outline and floor. Needs
    # appearance_matching and hue_bins.
    matching_reads_hue: bool = False
    # Attribute supervision as an auxiliary task (0: off; else its weight): a linear layer
    # reads the fused conv channels of F_k (no RGB, no hue bins), pooled over each bin's grid
    # cell, and classifies the bin's shape and its floor pattern (cross-entropy, the two
    # summed, averaged over the bins in view), in the query frame and in the demo's first
    # frame. The labels are the training scenes' own (BinLabels); the layer's output reaches
    # neither the inner loss nor the prediction. It makes the channels that appearance
    # matching and the prototype compare hold the outline and the floor, not only the colour.
    attribute_supervision: float = 0.0
    # Where attribute supervision reads a bin (ATTRIBUTE_READINGS): "cell", the fused conv
    # channels averaged over the bin's grid cell, one classification per bin; "location",
    # every F_k location of that cell classified on its own (the cross-entropy averaged over
    # them), so that each location in a bin's footprint holds the bin's outline and floor
    # rather than only their average over the cell, wherever in the cell the bin's centre
    # falls. The classifier is the same linear layer, so a "location" run's readout (the
    # average over the cell) reads as a "cell" run's does. It needs grid cells of whole
    # locations: the grid side divides F_k's side R/4. "centre": F_k read at the bin's centre
    # pixel itself (bilinear between locations), so the label always meets the same point of
    # a bin's footprint wherever the grid cuts it.
    attribute_reading: str = "cell"
    # The trunk's first layers (STEMS): "strided", two stride-2 3 x 3 convolutions, each head
    # seeing the image at a quarter of its side from the first layer on; "full", two 3 x 3
    # convolutions at the image's own resolution, then a 2 x 2 max-pool, a 3 x 3 convolution
    # and another max-pool (F_k keeps its R/4 side). At 64 px a bin is about 10 pixels across
    # and its floor's stripes, checks and dots one or two: a stride-2 first layer samples them
    # away, where a supervised probe with full-resolution first layers reads the pattern of
    # 98% of test1's query bins (bench/probe_conjunction_legibility.py). About three times F_k's
    # arithmetic (trunk and heads) at 64 px.
    stem: str = "strided"
    # Arrival supervision as an auxiliary task (0: off; else its weight): each head's attention
    # over the demo, the one the inner loss pools the target's descriptor with, is trained
    # towards the demo's target cell (MlmaDaml.arrival_loss; the label the appearance matching
    # already reads). Unlike demo_recognition, which trains a separate layer, it trains the
    # attention the adaptation uses.
    arrival_supervision: float = 0.0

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
            raise UserError(f"unknown MLMA method '{self.method}'")
        if not self.fcl_temperature > 0.0:
            raise UserError(f"fcl_temperature must be positive, got {self.fcl_temperature}")
        if not 0.0 <= self.fcl_negative_slope < 1.0:
            raise UserError(f"fcl_negative_slope must lie in [0, 1), got {self.fcl_negative_slope}")
        if not self.attribute_supervision >= 0.0:
            raise UserError(f"attribute_supervision is a loss weight, at least 0; got {self.attribute_supervision}")
        if not self.arrival_supervision >= 0.0:
            raise UserError(f"arrival_supervision is a loss weight, at least 0; got {self.arrival_supervision}")
        if not self.appearance_matching >= 0.0:
            raise UserError(f"appearance_matching is a loss weight, at least 0; got {self.appearance_matching}")
        if self.attribute_reading not in ATTRIBUTE_READINGS:
            raise UserError(f"unknown attribute_reading '{self.attribute_reading}'; known: {', '.join(ATTRIBUTE_READINGS)}")
        if self.attribute_reading != "cell" and not self.attribute_supervision:
            raise UserError(f"attribute_reading '{self.attribute_reading}' says where attribute supervision reads a "
                            "bin; attribute_supervision is off")
        if self.attribute_reading == "location":
            if (self.resolution // FEATURE_STRIDE) % self.grid_size:
                raise UserError(f"attribute_reading 'location' needs grid cells of whole F_k locations: grid_size "
                                f"{self.grid_size} does not divide F_k's side {self.resolution // FEATURE_STRIDE}")
        if self.matching_reads_hue and not (self.appearance_matching > 0.0 and self.hue_bins):
            raise UserError("matching_reads_hue adds the hue histograms to appearance matching; it needs "
                            "appearance_matching above 0 and hue_bins above 0")
        if self.stem not in STEMS:
            raise UserError(f"unknown stem '{self.stem}'; known: {', '.join(STEMS)}")
        if self.fcl_matching_init and not self.use_fcl:
            raise UserError(f"fcl_matching_init starts the FCL head's attention; {self.method} has no FCL head")


def location_cells(side: int, grid_size: int, device=None) -> torch.Tensor:
    """The M x M grid cell of each location of a side x side map (flattened, side^2), the
    cells an exact partition of the map whether or not M divides its side."""
    rows = torch.arange(side, device=device) * grid_size // side
    return (rows[:, None] * grid_size + rows[None, :]).flatten()


def read_at_pixels(maps: torch.Tensor, pixels: torch.Tensor, resolution: int) -> torch.Tensor:
    """maps C x S x S covering an R x R image, read bilinearly at image pixels (N x 2, u
    column and v row, pixel centres at integers): N x C. Location j is taken to cover pixels
    R/S j to R/S (j + 1) - 1, as the full stem's max-pools make it (and as the grid cells'
    pooling assumes); the strided stem's stride-2 convolutions centre it 1.5 px earlier."""
    grid = (pixels + 0.5) / resolution * 2.0 - 1.0  # grid_sample's [-1, 1] spans the image's edges
    sampled = nn.functional.grid_sample(maps[None], grid[None, None].to(maps.dtype), mode="bilinear",
                                        padding_mode="border", align_corners=False)
    return sampled[0, :, 0].T


def grid_cell_sums(values: torch.Tensor, side: int, grid_size: int) -> torch.Tensor:
    """The sum of a side x side map's values (flattened, side^2) over each cell of the M x M
    grid (location_cells): M^2."""
    cells = location_cells(side, grid_size, values.device)
    return values.new_zeros(grid_size * grid_size).index_add(0, cells, values)


def trunk(stem: str, channels: int) -> nn.Sequential:
    """The shallow conv trunk (MlmaConfig.stem): RGB and coordinates, B x 5 x R x R ->
    B x C x R/4 x R/4."""
    c = channels
    if stem == "strided":
        return nn.Sequential(ConvNormRelu(3 + 2, c, 3, 2), ConvNormRelu(c, c, 3, 2))
    return nn.Sequential(ConvNormRelu(3 + 2, c, 3), ConvNormRelu(c, c, 3), nn.MaxPool2d(2), ConvNormRelu(c, c, 3),
                         nn.MaxPool2d(2))


class MlmaDaml(MetaModel):
    batches_tasks = False  # the inner loss reads the demo's noise level and colours in Python
    position_hidden = "fcl"

    def __init__(self, config: MlmaConfig):
        super().__init__()
        self.config = config
        self.output_heads = (("F",) if config.use_fcl else ()) + (("C",) if config.use_cl else ())
        c = config.channels
        self.register_buffer("alphas", torch.tensor(attention_factors(config.num_heads, config.decay)))
        self.trunk = trunk(config.stem, c)
        kernels = [3 if config.fixed_kernel else 2 * k + 1 for k in range(1, config.num_heads + 1)]
        self.heads = nn.ModuleList(ConvNormRelu(c, c, kernel) for kernel in kernels)
        # Each F_k also carries the image's colour at its resolution (RGB and, unless
        # hue_bins = 0, the hue histogram), so a pooled descriptor holds the bin's colour from
        # the first step.
        width = c + 3 + config.hue_bins
        self.compared = c + 3  # F_k's channels compared channel by channel; the hue bins, as one histogram
        self.change_attention = nn.ModuleList(nn.Conv2d(width, 1, 1) for _ in kernels)
        self.change_prior = nn.Parameter(torch.tensor(10.0))
        # The adapted parameters: head k's target prototype p_k, where the demo's target sits
        # in F_k's space (theta holds where it sits before any demo).
        self.prototypes = nn.ParameterList(nn.Parameter(torch.zeros(width)) for _ in kernels)
        self.adaptation = nn.ModuleList(TemporalAdaptation(2 * width, config.frames, config.temporal_filters) for _ in kernels)
        # AO_k = W_k [h_k; d_k - p_k] + b_k (f_k: the temporal network's output h_k per frame
        # and the target's discrepancy). W_k's block on h_k (with b_k) reaches the conv and RGB
        # channels only: a demo-dependent shift of where their prototype lands. Its block on
        # the discrepancy is diagonal, so one step moves each channel of p_k straight towards
        # d_k, with one scale for all hue bins: a held-out hue's bins never see a training
        # target, so they must be treated like every other bin.
        self.temporal_weights = nn.ModuleList(nn.Linear(config.temporal_filters, self.compared) for _ in kernels)
        self.discrepancy_scales = nn.ParameterList(nn.Parameter(torch.ones(self.compared + 1)) for _ in kernels)
        adapted_width = 2 * self.compared + (1 if config.hue_bins else 0)
        if config.use_fcl:
            self.fcl_attention = nn.Conv2d(adapted_width, adapted_width, 1)
            self.fcl = fully_connected(2 * adapted_width, config.fc_hidden, 2, negative_slope=config.fcl_negative_slope)
        if config.use_cl:
            self.cl = nn.Sequential(ConvNormRelu(adapted_width, c, 3), nn.Conv2d(c, 1, 1))
        if config.demo_recognition:
            self.recognition = nn.Conv2d(width, 1, 1)
        if config.attribute_supervision:
            self.attribute_classifier = nn.Linear(c, len(SHAPES) + len(PATTERNS))
        if config.use_fcl and config.fcl_matching_init:
            self._start_attention_on_matches()

    def _start_attention_on_matches(self) -> None:
        """fcl_matching_init: adapted features are [F_k, (F_k - p_k)^2, hue overlap]; the
        attention's logits gain the overlap (or minus the RGB discrepancies)."""
        n = self.compared
        with torch.no_grad():
            weight = self.fcl_attention.weight[:, :, 0, 0]
            if self.config.hue_bins:
                weight[:, 2 * n] += 1.0
            else:
                weight[:, 2 * n - 3:2 * n] -= 1.0

    def adapted_parameter_names(self) -> tuple[str, ...]:
        return tuple(f"prototypes.{k}" for k in range(len(self.prototypes)))

    def head_features(self, images: torch.Tensor, colour_images: torch.Tensor | None = None) -> list[torch.Tensor]:
        """images: B x 3 x R x R in [0, 1] -> F_k, each B x C x R/4 x R/4; the colour channels
        from `colour_images` when given (a noisy demo's denoised frames)."""
        shallow = self.trunk(add_coordinates(images))
        colour = self._colour_maps(images if colour_images is None else colour_images)
        return [torch.cat([head(shallow), colour], dim=1) for head in self.heads]

    def _colour_maps(self, images: torch.Tensor) -> torch.Tensor:
        """The colour channels every F_k carries (RGB, then the hue bins) at F_k's resolution:
        B x (3 + hue_bins) x R/4 x R/4."""
        return nn.functional.avg_pool2d(self.colour_channels(images), FEATURE_STRIDE)

    def colour_channels(self, images: torch.Tensor) -> torch.Tensor:
        if not self.config.hue_bins:
            return images
        return torch.cat([images, hue_histogram(images, self.config.hue_bins, self.config.hue_saturation_floor)], dim=-3)

    def read_demo(self, demo: torch.Tensor) -> torch.Tensor:
        if not self.config.colour_corrected_demos:
            return demo
        return correct_demo(shipped_corrector(str(demo.device)), demo)

    def inner_loss(self, demo: torch.Tensor, support=None) -> torch.Tensor:
        """Eq. 4 on one demonstration: demo T x 3 x R x R."""
        total = demo.new_zeros(())
        for k, (features, logits) in enumerate(self._demo_reading(demo)):
            attention = torch.softmax(logits, dim=0)
            # Pooled from the first frame, where the demo ends: the bin as it looked before the
            # object and the hand covered it.
            pooled = (features[0].flatten(1) * attention).sum(dim=1)
            keypoints = spatial_soft_argmax(features).T[None]  # 1 x 2C x T
            # The inner step then gives p_k + (2 eta alpha_k / |AO_k|) s_k (W h_k + b_k + s_k (d_k - p_k)).
            n = self.compared
            scales = self.discrepancy_scales[k]
            discrepancy = torch.cat([scales[:n], scales[n:].expand(len(pooled) - n)]) * (pooled - self.prototypes[k])
            shift = self.temporal_weights[k](self.adaptation[k](keypoints)[0].T)  # T x n
            output = torch.cat([shift + discrepancy[:n], discrepancy[n:].expand(len(shift), -1)], dim=1)
            total = total + self.alphas[k] * output.pow(2).mean()
        return total

    def _demo_reading(self, demo: torch.Tensor, ends_only: bool = False) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Each head's F_k of the demo's frames (T x C' x R/4 x R/4; with `ends_only`, of the
        first and the last frame only, all the attention reads) and its attention logits over
        F_k's cells, where the demo ended: a learned 1 x 1 conv of F_k(last) - F_k(first) plus
        a prior of learned weight (change_prior), the cells where the object's colour appeared."""
        noise = demo_noise_sigma(demo[0], demo[-1]) if self.config.noise_aware_demos else 0.0
        appeared = colour_appeared(demo[0], demo[-1], self.config.object_hue, FEATURE_STRIDE, noise).flatten()
        colour = descriptor_frames(demo, noise)
        if ends_only:
            demo, colour = demo[[0, -1]], colour[[0, -1]]
        readings = []
        for k, features in enumerate(self.head_features(demo, colour)):
            change = features[-1] - features[0]
            readings.append((features, self.change_attention[k](change[None]).flatten() + self.change_prior * appeared))
        return readings

    def arrival_loss(self, demo: torch.Tensor, support: SupportLabels | None, read: torch.Tensor | None = None) -> torch.Tensor:
        """arrival_supervision: does each head's attention over the demo (the one its inner
        loss pools the target's descriptor with) put its mass on the demo's target cell? The
        attention's probability summed over each M x M grid cell, minus the log of the target
        cell's, weighted by alpha_k; zero where the cell is unknown. `read`: the demo as
        read_demo reads it, when the caller has it."""
        if not self.has_arrival_loss or support is None or int(support.target_cell) < 0:
            return demo.new_zeros(())
        if read is None:
            read = self._read(demo)
        m, total = self.config.grid_size, demo.new_zeros(())
        for k, (features, logits) in enumerate(self._demo_reading(read, ends_only=True)):
            cells = grid_cell_sums(torch.softmax(logits, dim=0), features.shape[-1], m)
            total = total - self.alphas[k] * torch.log(cells[int(support.target_cell)] + 1e-6)
        return self.config.arrival_supervision * total

    @property
    def has_arrival_loss(self) -> bool:
        return self.config.arrival_supervision > 0.0

    def support_loss(self, demo: torch.Tensor, support: SupportLabels | None = None) -> torch.Tensor:
        if not self.config.demo_recognition:
            return demo.new_zeros(())
        fused = sum(self.alphas[k] * f for k, f in enumerate(self.head_features(demo[-1:])))
        return recognition_loss(self.recognition, fused, support, self.config.grid_size)

    @property
    def has_pair_loss(self) -> bool:
        return self.config.appearance_matching > 0.0 or self.has_arrival_loss

    def pair_loss(self, query: torch.Tensor, demo: torch.Tensor, support: SupportLabels | None,
                  query_cell: torch.Tensor) -> torch.Tensor:
        """appearance_matching: does the demo's target bin, as F_k's conv channels describe it
        in the demo's first frame, look most like the query's target cell? Plus arrival_loss:
        auxiliary_loss without bins, from one reading of the demo."""
        return self.auxiliary_loss(query, demo, support, query_cell, None)

    def auxiliary_loss(self, query: torch.Tensor, demo: torch.Tensor, support: SupportLabels | None,
                       query_cell: torch.Tensor, bins: BinLabels | None) -> torch.Tensor:
        """pair_loss (arrival and matching) plus the attribute losses of the query and the
        demo's first frame, the last two from one pass of F_k over each."""
        matching = self.config.appearance_matching > 0.0 and support is not None and int(support.target_cell) >= 0
        attributes = self.has_attribute_loss and bins is not None
        read = self._read(demo) if (matching or attributes or self.has_arrival_loss) else demo
        loss = self.arrival_loss(demo, support, read)
        if not (matching or attributes):
            return loss
        demo_maps, query_maps = self._fused_conv(read[:1], query)
        demo_cells, query_cells = (self._pooled(x) for x in (demo_maps, query_maps))
        if matching:
            hues = self._cell_hues(read[:1], query) if self.config.matching_reads_hue else None
            loss = loss + self._matching_loss(demo_cells, query_cells, support, query_cell, hues)
        if attributes:
            loss = (loss + self._classified_attributes(query_maps, bins.query_cells, bins.query_attributes, bins.query_pixels)
                    + self._classified_attributes(demo_maps, bins.support_cells, bins.support_attributes,
                                                  bins.support_pixels))
        return loss

    def _first_frame(self, demo: torch.Tensor) -> torch.Tensor:
        return self._read(demo)[:1]

    def _read(self, demo: torch.Tensor) -> torch.Tensor:
        """The demo as read_demo reads it, as data: no gradient reaches the colour corrector."""
        with torch.no_grad():
            return self.read_demo(demo)

    def _cell_features(self, *frames: torch.Tensor) -> list[torch.Tensor]:
        """F_k's fused conv channels of each 1 x 3 x R x R frame, pooled per grid cell: C x M^2."""
        return [self._pooled(maps) for maps in self._fused_conv(*frames)]

    def _fused_conv(self, *frames: torch.Tensor) -> list[torch.Tensor]:
        """F_k's conv channels (no RGB, no hue bins) of each 1 x 3 x R x R frame, fused with
        alpha_k: C x R/4 x R/4."""
        c = self.config.channels
        return [sum(self.alphas[k] * f[0, :c] for k, f in enumerate(self.head_features(images))) for images in frames]

    def _pooled(self, maps: torch.Tensor) -> torch.Tensor:
        """C x S x S -> the average over each M x M grid cell, C x M^2."""
        return nn.functional.adaptive_avg_pool2d(maps, self.config.grid_size).flatten(1)

    def _cell_hues(self, *frames: torch.Tensor) -> list[torch.Tensor]:
        """F_k's hue bins of each 1 x 3 x R x R frame averaged over each grid cell: hue_bins x M^2."""
        return [self._pooled(self._colour_maps(images)[0, 3:]) for images in frames]

    def matching_similarity(self, demo_cells: torch.Tensor, query_cells: torch.Tensor, target_cell: int,
                            hues: list[torch.Tensor] | None = None) -> torch.Tensor:
        """The demo's target cell against every query cell, as appearance matching scores them:
        the cosine similarity of the fused conv channels (C x M^2 each), plus with `hues` (the
        demo's and the query's _cell_hues) that of the hue histograms, over
        MATCHING_TEMPERATURE: M^2."""
        demo_cells, query_cells = (nn.functional.normalize(x, dim=0) for x in (demo_cells, query_cells))
        similarity = demo_cells[:, target_cell] @ query_cells
        if hues is not None:
            demo_hue, query_hue = (nn.functional.normalize(x, dim=0) for x in hues)
            similarity = similarity + demo_hue[:, target_cell] @ query_hue
        return similarity / MATCHING_TEMPERATURE

    def _matching_loss(self, demo_cells, query_cells, support: SupportLabels, query_cell: torch.Tensor,
                       hues: list[torch.Tensor] | None = None) -> torch.Tensor:
        similarity = self.matching_similarity(demo_cells, query_cells, int(support.target_cell), hues)
        return self.config.appearance_matching * nn.functional.cross_entropy(similarity[None], query_cell.reshape(1))

    @property
    def has_attribute_loss(self) -> bool:
        return self.config.attribute_supervision > 0.0

    def attribute_loss(self, images: torch.Tensor, cells: torch.Tensor, attributes: torch.Tensor,
                       pixels: torch.Tensor | None = None) -> torch.Tensor:
        """attribute_supervision: can a linear layer tell each bin's shape and pattern from F_k's
        fused conv channels at the bin's cell of `images` (1 x 3 x R x R)? `pixels` (N x 2, the
        bins' centres): where attribute_reading "centre" reads them."""
        if not self.has_attribute_loss:
            return images.new_zeros(())
        return self._classified_attributes(self._fused_conv(images)[0], cells, attributes, pixels)

    def _classified_attributes(self, maps: torch.Tensor, cells: torch.Tensor, attributes: torch.Tensor,
                               pixels: torch.Tensor | None = None) -> torch.Tensor:
        """maps: a frame's fused conv channels, C x S x S, each bin read as attribute_reading
        says: at its cell's average, at each location of its cell, or at its centre pixel."""
        seen = (cells >= 0) & (attributes >= 0).all(dim=-1)
        if not bool(seen.any()):
            return maps.new_zeros(())
        cells, labels = cells[seen], attributes[seen]
        if self.config.attribute_reading == "centre":
            if pixels is None:
                raise ValueError("attribute_reading 'centre' needs the bins' centre pixels (BinLabels' pixels)")
            rows = read_at_pixels(maps, pixels[seen], self.config.resolution)
        elif self.config.attribute_reading == "location":  # every location of each bin's cell, one row each
            side = maps.shape[-1]
            bin_index, location = (location_cells(side, self.config.grid_size, maps.device)[None] == cells[:, None]).nonzero(as_tuple=True)
            rows, labels = maps.flatten(1)[:, location].T, labels[bin_index]
        else:
            rows = self._pooled(maps)[:, cells].T
        logits = self.attribute_classifier(rows)  # rows x (shapes + patterns)
        shapes, patterns = logits[:, :len(SHAPES)], logits[:, len(SHAPES):]
        loss = (nn.functional.cross_entropy(shapes, labels[:, 0])
                + nn.functional.cross_entropy(patterns, labels[:, 1]))
        return self.config.attribute_supervision * loss

    def predict(self, query: torch.Tensor, demo=None) -> dict[str, torch.Tensor]:
        """query: B x 3 x R x R -> "position" (B x 3, metres) and/or "grid_logits" (B x M x M)."""
        fused = sum(self.alphas[k] * f for k, f in enumerate(self.adapted_features(query)))
        outputs = {}
        if self.config.use_fcl:
            keypoints = spatial_soft_argmax(self.config.fcl_temperature * self.fcl_attention(fused))
            outputs["position"] = position_from_features(self.fcl, keypoints)
        if self.config.use_cl:
            m = self.config.grid_size
            outputs["grid_logits"] = nn.functional.adaptive_avg_pool2d(self.cl(fused), m)[:, 0]
        return outputs

    def adapted_features(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Head k's output after adaptation: F_k's conv and RGB channels with their squared
        discrepancy from the adapted prototype p_k, and the overlap of each location's hue
        histogram with p_k's. Comparisons, not learned projections, so that a bin of a hue
        never seen in training still matches a demo of that hue."""
        adapted = []
        for f, p in zip(self.head_features(images), self.prototypes):
            n = self.compared
            parts = [f[:, :n], (f[:, :n] - p[None, :n, None, None]).pow(2)]
            if self.config.hue_bins:
                hue = p[n:] / (p[n:].norm() + 1e-6)
                parts.append((f[:, n:] * hue[None, :, None, None]).sum(1, keepdim=True))
            adapted.append(torch.cat(parts, dim=1))
        return adapted
