"""Undoing a colour cast on a demonstration before it is read.

Test Set 2 casts some demos with a per-channel gain and offset (one for all frames). The
target bin's hue then moves as far as the near-colour negatives'. On the noisy validation
split the shipped model's C head scored 58% on such demos, and 88% when it read the colours of
each demo's clean twin. A single demo cannot be undone by
a fixed rule: its table, background and lighting vary too. But some of the scene is known: the
object is yellow, tables and backgrounds are greyish, bins are saturated. So a small CNN,
trained on the training split's demos with random casts at the paper's enhancement levels,
estimates the gain and offset, and the demo is read through their inverse. Pixel noise and
repainted tables are in its training too, as no cast. A cast estimated as close to identity is
left alone, so a clean demo is read bit for bit as before.

The corrector has its own weights and training (`train-colour-corrector`); the meta-learned
models do not learn through it.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import torch
from torch import nn

from learned.training.checkpoint import SHIPPED_CHECKPOINTS, CheckpointError, load_config, load_weights, save_checkpoint
from learned.methods.layers import ConvNormRelu, add_coordinates

SHIPPED_CORRECTOR = SHIPPED_CHECKPOINTS / "colour_corrector"
QUANTILES = (0.02, 0.1, 0.25, 0.5, 0.75, 0.9, 0.98)


@dataclasses.dataclass
class ColourCorrectorConfig:
    frames: int = 3
    channels: int = 32
    hidden: int = 128
    # A cast that would move the demo's pixels by less than this on average (0-1 units) is
    # taken for none: clean demos stay exactly as they are.
    identity_tolerance: float = 12.0 / 255


class DemoColourCorrector(nn.Module):
    """Frames (B x T x 3 x R x R in [0, 1]) -> the cast's gain and offset (B x 3 each),
    from a conv net's pooled features and each channel's quantiles over the demo."""

    def __init__(self, config: ColourCorrectorConfig):
        super().__init__()
        self.config = config
        c = config.channels
        self.convs = nn.Sequential(
            ConvNormRelu(3 * config.frames + 2, c, 3, 2),
            ConvNormRelu(c, c, 3, 2),
            ConvNormRelu(c, 2 * c, 3, 2),
            ConvNormRelu(2 * c, 2 * c, 3, 2),
        )
        self.register_buffer("quantiles", torch.tensor(QUANTILES))
        inputs = 4 * c + 3 * len(QUANTILES)
        self.regressor = nn.Sequential(nn.Linear(inputs, config.hidden), nn.ReLU(), nn.Linear(config.hidden, 6))

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch = frames.shape[0]
        features = self.convs(add_coordinates(frames.flatten(1, 2)))
        pooled = torch.cat([features.mean((-2, -1)), features.amax((-2, -1))], dim=1)
        per_channel = frames.transpose(1, 2).reshape(batch, 3, -1)
        quantiles = channel_quantiles(per_channel, self.quantiles).transpose(1, 2).flatten(1)  # quantile-major
        log_gain, offset = self.regressor(torch.cat([pooled, quantiles], dim=1)).split(3, dim=1)
        return log_gain.exp(), offset * 0.1


def channel_quantiles(values: torch.Tensor, quantiles: torch.Tensor) -> torch.Tensor:
    """torch.quantile's (linear) quantiles of each row of `values` (... x N in [0, 1]), read off
    a histogram of 256 levels: exact for 8-bit images, to 1/255 otherwise, and without sorting
    every pixel (about 10 times faster at 64 px). ... x N -> ... x len(quantiles)."""
    levels = (values * 255).round().clamp(0, 255).long()
    cumulative = values.new_zeros((*values.shape[:-1], 256)).scatter_add_(-1, levels, torch.ones_like(values)).cumsum(-1)
    position = quantiles * (values.shape[-1] - 1)
    below, above = position.floor(), position.ceil()

    def order_statistic(rank):
        return torch.searchsorted(cumulative, rank.expand(*values.shape[:-1], -1).contiguous(), right=True).to(values.dtype) / 255

    fraction = position - below
    return order_statistic(below) * (1 - fraction) + order_statistic(above) * fraction


def uncast(frames: torch.Tensor, gain: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """The inverse of frames * gain + offset per channel: ... x 3 x H x W, gain/offset 3."""
    return ((frames - offset[:, None, None]) / gain[:, None, None]).clamp(0.0, 1.0)


def correct_demo(corrector: DemoColourCorrector, frames: torch.Tensor) -> torch.Tensor:
    """A demo (T x 3 x R x R) with its estimated cast undone; the same tensor when the cast is
    estimated to move its pixels by less than the corrector's identity tolerance."""
    with torch.no_grad():
        gain, offset = corrector(frames[None])
        corrected = uncast(frames, gain[0], offset[0])
        if (corrected - frames).abs().mean() < corrector.config.identity_tolerance:
            return frames
    return corrected


@functools.lru_cache(maxsize=4)
def shipped_corrector(device: str = "cpu") -> DemoColourCorrector:
    """The committed corrector (learned/checkpoints/colour_corrector), loaded once a device."""
    return load_corrector(SHIPPED_CORRECTOR).to(device).eval()


def load_corrector(directory: Path) -> DemoColourCorrector:
    config = load_config(directory)
    if config.get("kind") != "colour-corrector":
        raise CheckpointError(f"{directory}: not a colour corrector checkpoint")
    try:
        # The initial weights are overwritten: drawing them must not move the global torch RNG
        # (a run that loads the corrector on its first step would draw differently on resume).
        with torch.random.fork_rng(devices=[]):
            corrector = DemoColourCorrector(ColourCorrectorConfig(**config["model"]))
    except TypeError as error:
        raise CheckpointError(f"{directory}: config.json does not describe a colour corrector ({error})") from None
    load_weights(directory, corrector)
    return corrector


def save_corrector(directory: Path, corrector: DemoColourCorrector, report: dict, optimizer=None, step: int = 0,
                   numpy_rng=None) -> None:
    """config.json (kind, model config, `report`) and model.safetensors; with an optimizer,
    the training state too, for an exact resume."""
    save_checkpoint(directory, {"kind": "colour-corrector", "model": dataclasses.asdict(corrector.config), **report},
                    corrector, optimizer, step, numpy_rng)
