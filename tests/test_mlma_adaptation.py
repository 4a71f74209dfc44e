"""MLMA-DAML's colour pathway: one inner step carries the demonstrated bin's hue into the
target prototypes, and the adapted query features then single out a bin of that hue; the
same pathway without learning (the hue-histogram baseline) picks that bin too."""

import colorsys

import numpy as np
import torch

from learned.predictors.interface import Demonstration, GoalQuery
from learned.predictors.registry import make_goal_predictor
from learned.methods.layers import bilateral_filter, colour_appeared, demo_noise_sigma, descriptor_frames, hue_histogram, median_filter
from learned.training.maml import InnerLoopConfig
from learned.methods.mlma_daml import MlmaConfig, MlmaDaml
from learned.training.train import adapt_to_demo

R = 64
TARGET_HUE, OTHER_HUE, OBJECT_HUE = 0.60, 0.30, 0.14


def _paint(image, hue, rows, columns):
    image[:, rows, columns] = torch.tensor(colorsys.hsv_to_rgb(hue, 0.8, 0.8))[:, None, None]


def _scene(with_object: bool, target_hue=TARGET_HUE, other_hue=OTHER_HUE) -> torch.Tensor:
    """A grey table with a bin of target_hue (top left) and one of other_hue (bottom right);
    with the object, a yellow block lies in the target bin."""
    image = torch.full((3, R, R), 0.5)
    _paint(image, target_hue, slice(8, 24), slice(8, 24))
    _paint(image, other_hue, slice(40, 56), slice(40, 56))
    if with_object:
        _paint(image, OBJECT_HUE, slice(13, 19), slice(13, 19))
    return image


def _uint8(image: torch.Tensor) -> np.ndarray:
    return (image.movedim(-3, -1) * 255).round().to(torch.uint8).numpy()


def test_hue_histogram_peaks_at_the_hue_on_the_circle_and_ignores_grey():
    image = torch.zeros(3, 2, 2)
    image[:, 0, 0] = torch.tensor(colorsys.hsv_to_rgb(0.25, 1.0, 1.0))
    image[:, 0, 1] = torch.tensor(colorsys.hsv_to_rgb(0.995, 1.0, 1.0))  # next to bin 0 across the seam
    image[:, 1, 0] = 0.5  # grey: no hue
    histogram = hue_histogram(image, 32)
    assert histogram.shape == (32, 2, 2)
    assert int(histogram[:, 0, 0].argmax()) == 8
    assert int(histogram[:, 0, 1].argmax()) == 0
    assert histogram[:, 1, 0].max() < 1e-3


def test_saturation_floor_keeps_noise_on_grey_out_of_the_hue_histogram():
    generator = torch.Generator().manual_seed(0)
    grey = (0.5 + 0.08 * torch.randn(3, 16, 16, generator=generator)).clamp(0, 1)  # about sigma 20 / 255
    grey[:, 0, 0] = torch.tensor(colorsys.hsv_to_rgb(0.6, 0.8, 0.8))
    plain, floored = hue_histogram(grey, 32), hue_histogram(grey, 32, saturation_floor=0.4)
    assert plain[:, 1:, :].sum() > 5.0  # the noise alone spreads mass over the hue bins
    assert floored[:, 1:, :].sum() < 0.05 * plain[:, 1:, :].sum()
    # A saturated pixel keeps its bin, scaled by (s - floor) / (1 - floor).
    assert int(floored[:, 0, 0].argmax()) == int(plain[:, 0, 0].argmax()) == 19
    assert torch.isclose(floored[:, 0, 0].max(), plain[:, 0, 0].max() * (0.8 - 0.4) / 0.6 / 0.8, rtol=1e-3)


def test_one_inner_step_carries_the_demonstrated_bins_hue_to_the_query():
    torch.manual_seed(0)
    model = MlmaDaml(MlmaConfig(method="mlma-daml++", resolution=R, channels=8))
    demo = torch.stack([_scene(False), _scene(False), _scene(True)])
    phi, buffers = adapt_to_demo(model, demo, None, InnerLoopConfig(step_size=50.0), training=False)

    n = model.compared
    for k in range(model.config.num_heads):
        before, after = model.prototypes[k].detach(), phi[f"prototypes.{k}"]
        assert torch.equal(before, torch.zeros_like(before))
        hue_part = after[n:]
        assert int(hue_part.argmax()) == round(TARGET_HUE * model.config.hue_bins)

    # The hue-overlap channel of the adapted query features is high on the target bin only.
    query = _scene(False).flip(-1, -2)[None]  # the bins moved: target bottom right
    with torch.no_grad():
        for name, value in phi.items():
            if name.startswith("prototypes."):
                model.get_parameter(name).copy_(value)
        overlap = model.adapted_features(query)[0][0, -1]  # R/4 x R/4
    target_cell, other_cell = overlap[11, 11], overlap[3, 3]
    assert target_cell > 5 * other_cell.clamp(min=1e-6)


def test_hue_histogram_baseline_picks_the_demonstrated_hue_and_readapts_to_each_new_demo():
    # A camera 1 m above the table looking straight down.
    K = np.array([[R, 0.0, R / 2], [0.0, R, R / 2], [0.0, 0.0, 1.0]])
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_WC[:3, 3] = [0.5, 0.0, 1.0]
    query_rgb = _uint8(_scene(False).flip(-1, -2))  # target hue now bottom right

    def goal_for(target_hue, other_hue, predictor):
        demo = torch.stack([_scene(False, target_hue, other_hue)] * 2 + [_scene(True, target_hue, other_hue)])
        demonstration = Demonstration(_uint8(demo), "human")
        query = GoalQuery(query_rgb, np.zeros((R, R), np.float32), K, X_WC, demonstration=demonstration)
        return predictor.predict(query).position_W

    predictor = make_goal_predictor("hue-histogram")
    first = goal_for(TARGET_HUE, OTHER_HUE, predictor)
    # A new demo, the first one freed: the predictor must adapt again, not reuse the old hue.
    second = goal_for(OTHER_HUE, TARGET_HUE, predictor)
    assert first[0] > 0.5 and first[1] < 0.0  # the image's bottom right: +x, -y in the world
    np.testing.assert_allclose(second, goal_for(OTHER_HUE, TARGET_HUE, make_goal_predictor("hue-histogram")))
    assert np.linalg.norm(first[:2] - second[:2]) > 0.2
    # Read at the overlap's peak centroid, the goal stays on the same bin.
    peak = goal_for(TARGET_HUE, OTHER_HUE, make_goal_predictor("hue-histogram", head="C-peak"))
    assert peak[0] > 0.5 and peak[1] < 0.0


def _noisy(frames: torch.Tensor, sigma: float, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return (frames + sigma * torch.randn(frames.shape, generator=generator)).clamp(0, 1)


def _yellowish_table_demo() -> torch.Tensor:
    """A table of a yellowish grey (where pixel noise passes the object's hue test), the target
    bin, and in the last frame a 2 x 2 px object in it: the 64 px human demos' hard case."""
    frames = torch.empty(3, 3, R, R)
    frames[:] = torch.tensor(colorsys.hsv_to_rgb(OBJECT_HUE, 0.3, 0.75))[:, None, None]
    for frame in frames:
        _paint(frame, TARGET_HUE, slice(8, 24), slice(8, 24))
    _paint(frames[-1], OBJECT_HUE, slice(14, 16), slice(14, 16))
    return frames


def test_demo_noise_is_measured_from_the_demo_and_is_zero_when_clean():
    clean = _yellowish_table_demo()
    assert demo_noise_sigma(clean[0], clean[-1]) == 0.0
    noisy = _noisy(clean, 20 / 255)
    assert abs(demo_noise_sigma(noisy[0], noisy[-1]) * 255 - 20) < 2
    # A clean demo is read exactly as before.
    assert descriptor_frames(clean, 0.0) is clean
    assert torch.equal(colour_appeared(clean[0], clean[-1], OBJECT_HUE, 4, 0.0), colour_appeared(clean[0], clean[-1], OBJECT_HUE, 4))


def test_the_noise_aware_prior_finds_the_object_where_the_plain_one_also_marks_noise():
    noisy = _noisy(_yellowish_table_demo(), 25 / 255)
    sigma = demo_noise_sigma(noisy[0], noisy[-1])
    plain = colour_appeared(noisy[0], noisy[-1], OBJECT_HUE, 4)
    aware = colour_appeared(noisy[0], noisy[-1], OBJECT_HUE, 4, sigma)
    assert plain[3, 3] == 1 and aware[3, 3] == 1  # the object's cell (pixels 14-15)
    assert plain.sum() >= 5  # pixel noise on the yellowish table passes the hue test
    assert aware.sum() <= 2


def test_the_bilateral_filter_averages_noise_within_a_region_but_not_across_its_edge():
    image = torch.full((3, 16, 16), 0.3)
    image[:, :, 8:] = 0.8
    noisy = _noisy(image, 0.05)
    smoothed = bilateral_filter(noisy, sigma_range=3 * 0.05 * 3**0.5)
    assert (smoothed - image).std() < 0.6 * (noisy - image).std()
    # The columns next to the edge keep their side's level: no blur across it.
    assert (smoothed[:, :, 7] - 0.3).abs().mean() < 0.03 and (smoothed[:, :, 8] - 0.8).abs().mean() < 0.03


def test_a_noisy_descriptor_frame_averages_the_frames_that_saw_the_same_surface_and_not_the_object():
    clean = _yellowish_table_demo()
    noisy = _noisy(clean, 20 / 255)
    sigma = demo_noise_sigma(noisy[0], noisy[-1])
    first = descriptor_frames(noisy, sigma)[0]
    spatial_only = bilateral_filter(noisy[0], 3.0 * sigma * 3**0.5)
    inside_bin = (slice(None), slice(9, 23), slice(9, 23))
    error, spatial_error = ((image - clean[0])[inside_bin].abs().mean() for image in (first, spatial_only))
    assert error < 0.8 * spatial_error  # three frames of the bin floor, not one
    # The object came only in the last frame: its pixels are read from the frames before it.
    object_pixels = (slice(None), slice(14, 16), slice(14, 16))
    assert (first[object_pixels] - clean[0][object_pixels]).abs().max() < 0.15
    assert descriptor_frames(noisy, sigma)[1:].equal(noisy[1:])


def test_a_lone_noisy_pixel_of_the_objects_hue_in_the_first_frame_does_not_veto_its_cell():
    noisy = _noisy(_yellowish_table_demo(), 20 / 255)
    noisy[0, :, 12, 13] = torch.tensor(colorsys.hsv_to_rgb(OBJECT_HUE, 0.9, 0.9))  # cell (3, 3), before the object came
    sigma = demo_noise_sigma(noisy[0], noisy[-1])
    assert colour_appeared(noisy[0], noisy[-1], OBJECT_HUE, 4, 0.0)[3, 3] == 0  # read as it is, the pixel vetoes
    assert colour_appeared(noisy[0], noisy[-1], OBJECT_HUE, 4, sigma)[3, 3] == 1


def test_the_median_filter_is_each_pixels_3_by_3_median():
    image = torch.rand(3, 9, 11, generator=torch.Generator().manual_seed(3))
    padded = torch.nn.functional.pad(image[None], (1, 1, 1, 1), mode="replicate")[0]
    expected = padded.unfold(1, 3, 1).unfold(2, 3, 1).reshape(3, 9, 11, 9).median(-1).values
    assert torch.equal(median_filter(image), expected)
