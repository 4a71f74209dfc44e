"""Building blocks shared by the methods: conv + LayerNorm + ReLU, spatial soft-argmax,
coordinate channels, and DAML's temporal adaptation network."""

from __future__ import annotations

import torch
from torch import nn

from perception import demo_change


class ConvNormRelu(nn.Module):
    """Conv, then LayerNorm over (C, H, W) with per-channel affine (GroupNorm with one
    group), then ReLU: the DAML/MIL convolution block."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding=kernel_size // 2)
        self.norm = nn.GroupNorm(1, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.norm(self.conv(x)))


def add_coordinates(images: torch.Tensor) -> torch.Tensor:
    """Appends x and y coordinate channels in [-1, 1]: lets convolutions read position."""
    batch, _, height, width = images.shape
    ys = torch.linspace(-1.0, 1.0, height, device=images.device, dtype=images.dtype)
    xs = torch.linspace(-1.0, 1.0, width, device=images.device, dtype=images.dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    coordinates = torch.stack([grid_x, grid_y]).expand(batch, 2, height, width)
    return torch.cat([images, coordinates], dim=1)


def spatial_soft_argmax(features: torch.Tensor) -> torch.Tensor:
    """Expected (x, y) in [-1, 1] of each channel's spatial softmax: B x C x H x W -> B x 2C."""
    batch, channels, height, width = features.shape
    attention = torch.softmax(features.reshape(batch, channels, -1), dim=-1).reshape(batch, channels, height, width)
    xs = torch.linspace(-1.0, 1.0, width, device=features.device, dtype=features.dtype)
    ys = torch.linspace(-1.0, 1.0, height, device=features.device, dtype=features.dtype)
    expected_x = (attention.sum(dim=2) * xs).sum(dim=-1)
    expected_y = (attention.sum(dim=3) * ys).sum(dim=-1)
    return torch.cat([expected_x, expected_y], dim=1)


class TemporalAdaptation(nn.Module):
    """DAML's learned adaptation objective over a demonstration's frames: two 1-D
    convolutions over time (32 filters, LayerNorm, ReLU) and a final 1 x 1 convolution whose
    output O gives L = ||O||^2. The final layer is (W, b) of the paper's Eq. 4. The time
    kernel is min(10, T): the paper's 10 x 1 kernel on videos of T frames."""

    def __init__(self, in_features: int, frames: int, filters: int = 32):
        super().__init__()
        kernel = min(10, frames)
        self.conv1 = nn.Conv1d(in_features, filters, kernel, padding="same")
        self.norm1 = nn.GroupNorm(1, filters)
        self.conv2 = nn.Conv1d(filters, filters, kernel, padding="same")
        self.norm2 = nn.GroupNorm(1, filters)
        self.output = nn.Conv1d(filters, filters, 1)

    def forward(self, sequence: torch.Tensor) -> torch.Tensor:
        """B x features x T -> adaptation output O, B x filters x T."""
        hidden = torch.relu(self.norm1(self.conv1(sequence)))
        hidden = torch.relu(self.norm2(self.conv2(hidden)))
        return self.output(hidden)


def hue_saturation_value(images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """HSV of RGB images (... x 3 x H x W in [0, 1]); hue in [0, 1)."""
    red, green, blue = images.unbind(-3)
    brightest = images.amax(-3)
    darkest = images.amin(-3)
    spread = brightest - darkest + 1e-6
    hue = torch.where(
        brightest == red,
        ((green - blue) / spread) % 6,
        torch.where(brightest == green, (blue - red) / spread + 2, (red - green) / spread + 4),
    ) / 6
    return hue, spread / (brightest + 1e-6), brightest


def hue_histogram(images: torch.Tensor, bins: int, saturation_floor: float = 0.0) -> torch.Tensor:
    """A soft histogram of hue per pixel: bin j holds w(s) v exp(-d(h, j / bins)^2 / 2 sigma^2)
    with d the distance on the hue circle, sigma half a bin and w(s) = max(s - floor, 0) /
    (1 - floor). The floor keeps pixel noise on grey surfaces (random hue, low saturation) out
    of the histogram. ... x 3 x H x W -> ... x bins x H x W."""
    hue, saturation, value = hue_saturation_value(images)
    centres = torch.arange(bins, device=images.device, dtype=images.dtype) / bins
    sigma = 0.5 / bins
    weight = (saturation - saturation_floor).clamp(min=0.0) / (1.0 - saturation_floor) * value
    distance = hue.unsqueeze(-3) - centres[:, None, None]
    # The exponent is floored at HUE_EXPONENT_FLOOR: far bins would otherwise give subnormal
    # floats (below 1e-38), which the CPU computes many times slower; the floor changes a
    # value by less than 1e-26.
    if images.requires_grad:
        distance = torch.minimum(distance.abs(), 1 - distance.abs())
        return weight.unsqueeze(-3) * torch.exp((-0.5 * (distance / sigma) ** 2).clamp(min=HUE_EXPONENT_FLOOR))
    # The same values computed in place where it is allowed: the histogram is `bins` times the
    # image, and each fresh tensor of that size costs the allocator more than the arithmetic on
    # it. Only in-place operations vmap has a batching rule for (the batched MAML core runs this
    # under vmap): abs_, mul_ (x * x for the square), exp_; minimum and clamp out of place.
    distance = distance.abs_()
    distance = torch.minimum(distance, 1 - distance)
    exponent = distance.mul_(distance).mul_(-0.5 / sigma**2).clamp(min=HUE_EXPONENT_FLOOR)
    return exponent.exp_().mul_(weight.unsqueeze(-3))


HUE_EXPONENT_FLOOR = -60.0


# A demo whose estimated pixel noise is below this (in [0, 1] units, 2 of 255) is clean:
# rendered frames agree exactly wherever nothing moved, so its estimate is 0.
CLEAN_DEMO_NOISE = 2.0 / 255


def demo_noise_sigma(first: torch.Tensor, last: torch.Tensor) -> float:
    """A demo's pixel noise per channel, from two of its frames (3 x H x W): their noise is
    independent and most pixels do not move between them, so the median absolute difference
    over 0.6745 sqrt 2 estimates it. 0 for a clean, rendered demo."""
    return float((last - first).abs().median()) / (0.6745 * 2**0.5)


# A sorting network for the median of 9 (Paeth's): 19 compare-exchanges, each an elementwise
# min and max of whole images, several times faster than sorting every pixel's neighbourhood.
_MEDIAN_OF_9 = ((1, 2), (4, 5), (7, 8), (0, 1), (3, 4), (6, 7), (1, 2), (4, 5), (7, 8), (0, 3), (5, 8),
                (4, 7), (3, 6), (1, 4), (2, 5), (4, 7), (4, 2), (6, 4), (4, 2))


def median_filter(image: torch.Tensor) -> torch.Tensor:
    """Per-channel median over 3 x 3 neighbourhoods (edges replicated): C x H x W -> C x H x W."""
    height, width = image.shape[-2:]
    padded = nn.functional.pad(image[None], (1,) * 4, mode="replicate")[0]
    values = [padded[:, dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    for a, b in _MEDIAN_OF_9:
        values[a], values[b] = torch.minimum(values[a], values[b]), torch.maximum(values[a], values[b])
    return values[4]


def bilateral_filter(image: torch.Tensor, sigma_range: float, sigma_space: float = 1.5, radius: int = 2) -> torch.Tensor:
    """Edge-preserving smoothing: each pixel becomes the mean of its neighbours weighted by
    distance and by colour likeness, so a bin's pixels average with each other and not with
    the table around it. C x H x W -> C x H x W; all (2 radius + 1)^2 neighbours at once."""
    channels, height, width = image.shape
    size = 2 * radius + 1
    padded = nn.functional.pad(image[None], (radius,) * 4, mode="replicate")
    neighbours = nn.functional.unfold(padded, size).view(channels, size * size, height, width)
    offsets = torch.arange(-radius, radius + 1, dtype=image.dtype, device=image.device)
    spatial = ((offsets[:, None] ** 2 + offsets[None, :] ** 2) / (2 * sigma_space**2)).flatten()
    likeness = (neighbours - image[:, None]).pow(2).sum(0) / (2 * sigma_range**2)
    weight = torch.exp(-(likeness + spatial[:, None, None]))  # neighbours x H x W
    return (neighbours * weight).sum(1) / weight.sum(0)


def descriptor_frames(frames: torch.Tensor, noise_sigma: float) -> torch.Tensor:
    """A demo's frames (T x 3 x H x W) as their colour is read: the same tensor when the demo
    is clean, else a copy whose first frame, the one the target's descriptor is pooled from, is
    denoised. The descriptor pools only a cell or two of a shaded bin floor, where pixel noise
    scrambles the hue. First, each pixel is averaged over
    the frames that agree with the first within 3 noise sigmas (over the 3 channels): those saw
    the same surface, and the noise of their mean falls with the square root of their count.
    Then a bilateral filter with a colour scale of 3 of the remaining sigmas."""
    if noise_sigma <= CLEAN_DEMO_NOISE:
        return frames
    first = frames[0]
    agree = ((frames - first).pow(2).sum(-3, keepdim=True) < 3 * (3.0 * noise_sigma) ** 2).to(frames.dtype)
    averaged = (frames * agree).sum(0) / agree.sum(0)
    remaining_sigma = noise_sigma / float(agree.sum(0).mean()) ** 0.5
    return torch.cat([bilateral_filter(averaged, 3.0 * remaining_sigma * 3**0.5)[None], frames[1:]])


def colour_appeared(first: torch.Tensor, last: torch.Tensor, hue: float, pool: int, noise_sigma: float = 0.0) -> torch.Tensor:
    """Cells (max-pooled by `pool`) where a saturated colour of `hue` is in the last frame and
    was not in the first: where the demonstrated object came to rest. On a noisy demo
    (`noise_sigma` above CLEAN_DEMO_NOISE) a pixel counts only if it also differs from the
    median-filtered first frame by more than 4 noise sigmas: noise alone seldom moves a pixel
    that far, and the object is not in the first frame, so the filter loses nothing of it. The
    test that the colour was not there before reads the median-filtered first frame too, so a
    lone noisy pixel of the object's hue cannot veto the cell. When no object of `hue` is in
    view, the cell where any saturated object arrived.
    3 x H x W -> H/p x W/p."""

    def of_hue(image):
        h, s, v = hue_saturation_value(image)
        distance = torch.minimum((h - hue).abs(), 1 - (h - hue).abs())
        return ((distance < 0.04) & (s > 0.5) & (v > 0.35)).to(image.dtype)

    def pooled(mask):
        return nn.functional.max_pool2d(mask[None, None], pool)[0, 0]

    arrived, before = of_hue(last), first
    if noise_sigma > CLEAN_DEMO_NOISE:
        before = median_filter(first)
        arrived = arrived * ((last - before).norm(dim=0) > 4.0 * noise_sigma).to(last.dtype)
    cells = pooled(arrived) * (1 - pooled(of_hue(before)))
    return torch.where(cells.max() > 0, cells, arrival_cells(first, last, pool))


# What counts as an arrival: perception.demo_change's thresholds (0-255) in 0-1 units, so the
# two readings of a demo's arrival share one rule.
_ARRIVAL_CHANGE = demo_change.CHANGE_THRESHOLD / 255
_ARRIVAL_SATURATION = demo_change.MIN_SATURATION / 255
_ARRIVAL_VALUE = demo_change.MIN_VALUE / 255


def arrival_cells(first: torch.Tensor, last: torch.Tensor, pool: int) -> torch.Tensor:
    """For an object of unknown colour: the one cell (pooled by `pool`) where a saturated object
    arrived between the frames, taken in the lowest row of cells that holds arrivals (the
    object ends on the table; the demonstrator's arm reaches in from the top of the view), or
    no cell. Written without data-dependent branches, so it runs under torch.func transforms.
    3 x H x W -> H/p x W/p."""
    _, saturation, value = hue_saturation_value(last)
    changed = (last - first).abs().amax(dim=0) > _ARRIVAL_CHANGE
    mask = (changed & (saturation > _ARRIVAL_SATURATION) & (value > _ARRIVAL_VALUE)).to(last.dtype)
    counts = nn.functional.avg_pool2d(mask[None, None], pool)[0, 0] * pool * pool
    enough = counts >= 2
    rows = torch.arange(counts.shape[0], device=counts.device)
    lowest = torch.where(enough.any(dim=1), rows, -1).max()
    row = torch.index_select(counts * enough, 0, lowest.clamp(min=0)[None])[0]
    column = row.argmax()
    columns = torch.arange(counts.shape[1], device=counts.device)
    hit = (rows[:, None] == lowest) & (columns[None, :] == column) & enough.any()
    return hit.to(last.dtype)
