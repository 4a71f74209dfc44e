"""The factorial's cells (method x head x input) train, the faithful MLMA-DAML++ adapts every
weight its inner loss reaches, and combinations that do not exist are refused."""

import itertools

import pytest
import torch

from learned.methods.base import MetaModel, SupportLabels
from learned.methods.registry import build_model, inner_step_size
from learned.training.maml import InnerLoopConfig, module_params
from learned.training.train import adapt_to_demo, meta_loss
from learned.data.task_data import random_meta_batch
from perception.errors import UserError

R = 32
POLICY_METHODS = ("daml", "tar-mil", "mil")
HEADS = ("F", "CL", "F+CL")
# Each method with each head on RGB, and with the hue encoding on its default head (the full
# product is the slow variant).
CELLS = [(m, h, 0) for m in POLICY_METHODS for h in HEADS] + [(m, "CL", 8) for m in POLICY_METHODS]
ALL_CELLS = [(m, h, b) for m, h, b in itertools.product(POLICY_METHODS, HEADS, (0, 8)) if (m, h, b) not in CELLS]


def _batch(tasks=2, seed=0):
    return random_meta_batch(tasks, R, seed, query_demo=False)


def _loss_after_training(model, steps=6):
    batch = _batch()
    inner = InnerLoopConfig(step_size=inner_step_size(model.config.method))
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(steps):
        loss = meta_loss(model, batch, inner, model.config.cl_loss)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    return losses


@pytest.mark.parametrize("method,head,hue_bins", CELLS + [pytest.param(*cell, marks=pytest.mark.slow) for cell in ALL_CELLS])
def test_every_policy_cell_trains_and_its_loss_falls(method, head, hue_bins):
    torch.manual_seed(0)
    model = build_model(method, resolution=R, channels=8, head=head, hue_bins=hue_bins)
    assert model.output_heads == {"F": ("F",), "CL": ("C",), "F+CL": ("F", "C")}[head]
    assert model.trunk[0].conv.in_channels == 3 + hue_bins + 2
    losses = _loss_after_training(model)
    assert losses[-1] < losses[0], losses


@pytest.mark.parametrize("method", ["mlma-daml++-faithful", "tecnets", "contextual"])
def test_the_other_cells_train_and_their_loss_falls(method):
    torch.manual_seed(0)
    losses = _loss_after_training(build_model(method, resolution=R, channels=8))
    assert losses[-1] < losses[0], losses


def test_the_faithful_mlma_daml_pp_adapts_every_weight_its_inner_loss_reaches():
    torch.manual_seed(0)
    model = build_model("mlma-daml++-faithful", resolution=R, channels=8)
    assert inner_step_size("mlma-daml++-faithful") == 1e-4
    assert model.config.cl_loss == "mse" and set(model.output_heads) == {"F", "C"}
    names = model.adapted_parameter_names()
    # Every conv of the trunk and of each attention head, weight and bias; no norm, no learned loss.
    convs = [n for n, _ in model.named_parameters() if n.startswith(("trunk.", "heads.")) and ".conv." in n]
    assert sorted(names) == sorted(convs) and len(names) == 2 * (2 + model.config.num_heads)
    theta, _ = module_params(model)
    phi, _ = adapt_to_demo(model, _batch().support[0], None, InnerLoopConfig(step_size=1e-4), training=False)
    unchanged = [n for n in names if torch.equal(phi[n], theta[n])]
    assert not unchanged, unchanged
    assert all(torch.equal(phi[n], theta[n]) for n in theta if n not in names)


def test_the_faithful_inner_loss_is_eq4s_weighted_sum_of_squares():
    torch.manual_seed(0)
    model = build_model("mlma-daml++-faithful", resolution=R, channels=8)
    demo = _batch().support[0]
    from learned.methods.layers import spatial_soft_argmax

    expected = sum(model.alphas[k] * model.adaptation[k](spatial_soft_argmax(f).T[None]).pow(2).sum()
                   for k, f in enumerate(model.head_features(demo)))
    torch.testing.assert_close(model.inner_loss(demo), expected)


@pytest.mark.parametrize("fields,message", [
    ({"head": "grid"}, "unknown head 'grid'"),
    ({"hue_bins": -1}, "hue_bins must be at least 0"),
    ({"hue_saturation_floor": 1.0}, "hue_saturation_floor"),
])
def test_a_cell_that_does_not_exist_is_refused(fields, message):
    with pytest.raises(UserError, match=message):
        build_model("daml", resolution=R, **fields)


def test_a_switch_on_a_method_that_cannot_use_it_is_refused():
    with pytest.raises(TypeError):  # ContextConfig has no head field
        build_model("tecnets", resolution=R, head="F")


@pytest.mark.parametrize("method,head", [("daml", "CL"), ("tar-mil", "F")])
def test_daml_s_bias_transformation_is_adapted_and_read_by_its_head(method, head):
    torch.manual_seed(0)
    model = build_model(method, resolution=R, channels=8, head=head, bias_transformation=6)
    assert "bias_transformation" in model.adapted_parameter_names()
    batch = _batch()
    theta, buffers = module_params(model)
    phi, _ = adapt_to_demo(model, batch.support[0], batch.support_labels.task(0), InnerLoopConfig(step_size=0.05),
                           training=False)
    assert not torch.equal(phi["bias_transformation"], theta["bias_transformation"])
    from learned.training.maml import call

    only_z = {**theta, "bias_transformation": phi["bias_transformation"]}
    before, after = call(model, theta, buffers, batch.query[:1]), call(model, only_z, buffers, batch.query[:1])
    key = "grid_logits" if head == "CL" else "position"
    assert not torch.allclose(before[key], after[key])
    losses = _loss_after_training(model)
    assert losses[-1] < losses[0], losses


@pytest.mark.parametrize("method, options", [("daml", {"head": "CL"}), ("mil", {"head": "CL"}),
                                             ("mlma-daml", {"colour_corrected_demos": False})])
def test_demo_recognition_trains_the_trunk_but_stays_out_of_the_inner_loss(method, options):
    torch.manual_seed(0)
    model = build_model(method, resolution=R, channels=8, demo_recognition=True, **options)
    demo = _batch().support[0]
    labels = SupportLabels(torch.tensor([0.4, 0.0, 0.14]), torch.tensor(5))
    loss = model.support_loss(demo, labels)
    assert loss > 0
    loss.backward()
    assert model.recognition.weight.grad is not None and model.trunk[0].conv.weight.grad is not None
    model.zero_grad(set_to_none=True)
    assert model.support_loss(demo, SupportLabels(labels.place_W, torch.tensor(-1))) == 0
    assert not any(name.startswith("recognition") for name in model.adapted_parameter_names())
    model.inner_loss(demo, labels).backward()
    assert model.recognition.weight.grad is None
    plain = build_model(method, resolution=R, channels=8, **options)
    assert not hasattr(plain, "recognition") and plain.support_loss(demo, labels) == 0


def test_mlma_daml_s_leaky_fcl_keeps_a_gradient_where_every_relu_unit_is_dead():
    torch.manual_seed(0)
    plain = build_model("mlma-daml", resolution=R, channels=8, colour_corrected_demos=False)
    leaky = build_model("mlma-daml", resolution=R, channels=8, colour_corrected_demos=False, fcl_negative_slope=0.01)
    assert plain.state_dict().keys() == leaky.state_dict().keys()
    leaky.load_state_dict(plain.state_dict())
    for model in (plain, leaky):  # every unit of the first hidden layer negative for any input
        with torch.no_grad():
            model.fcl[0].bias.fill_(-100.0)
    query = _batch().query[:2]
    gradients = {}
    for name, model in (("plain", plain), ("leaky", leaky)):
        model.predict(query)["position"].sum().backward()
        gradients[name] = model.fcl_attention.weight.grad
    assert gradients["plain"] is None or float(gradients["plain"].abs().max()) == 0.0
    assert float(gradients["leaky"].abs().max()) > 0.0
    with pytest.raises(UserError, match="fcl_negative_slope"):
        build_model("mlma-daml", resolution=R, fcl_negative_slope=1.5)


def test_mlma_daml_s_matching_init_starts_the_fcl_attention_on_the_prototype_s_colour():
    from learned.methods.layers import spatial_soft_argmax

    image = torch.full((1, 3, R, R), 0.5)
    image[0, :, : R // 4, : R // 4] = torch.tensor([1.0, 0.0, 0.0])[:, None, None]  # red, top left
    image[0, :, -R // 4:, -R // 4:] = torch.tensor([0.0, 0.0, 1.0])[:, None, None]  # blue, bottom right
    for hue_bins in (32, 0):
        options = dict(resolution=R, channels=8, colour_corrected_demos=False, fcl_temperature=10.0, hue_bins=hue_bins)
        torch.manual_seed(0)
        plain = build_model("mlma-daml", **options)
        torch.manual_seed(0)
        matching = build_model("mlma-daml", **options, fcl_matching_init=True)
        changed = [k for k, v in plain.state_dict().items() if not torch.equal(v, matching.state_dict()[k])]
        assert changed == ["fcl_attention.weight"]  # every other weight starts as it would without it
        with torch.no_grad():
            for k, features in enumerate(matching.head_features(image)):
                matching.prototypes[k].copy_(features[0, :, 0, 0])  # the red cell's descriptor
            fused = sum(matching.alphas[k] * f for k, f in enumerate(matching.adapted_features(image)))
            keypoints = spatial_soft_argmax(10.0 * matching.fcl_attention(fused))[0]
        half = len(keypoints) // 2
        assert float(keypoints[:half].mean()) < -0.75 and float(keypoints[half:].mean()) < -0.75, hue_bins  # top left (random: -0.3 to -0.65)
    with pytest.raises(UserError, match="no FCL head"):
        build_model("mlma-daml++c", resolution=R, fcl_matching_init=True)


def test_mlma_daml_s_fcl_temperature_sharpens_its_softmax_and_keeps_the_weights():
    torch.manual_seed(0)
    plain = build_model("mlma-daml", resolution=R, channels=8, colour_corrected_demos=False)
    sharp = build_model("mlma-daml", resolution=R, channels=8, colour_corrected_demos=False, fcl_temperature=10.0)
    sharp.load_state_dict(plain.state_dict())  # the same parameters: the factor is no weight
    query = _batch().query[:2]
    with torch.no_grad():
        assert not torch.allclose(plain.predict(query)["position"], sharp.predict(query)["position"])
    assert build_model("mlma-daml", resolution=R, channels=8, fcl_temperature=1.0).config.fcl_temperature == 1.0
    with pytest.raises(UserError, match="fcl_temperature must be positive"):
        build_model("mlma-daml", resolution=R, fcl_temperature=0.0)


def test_appearance_matching_pulls_the_demo_s_target_towards_the_query_s_and_trains_the_trunk():
    torch.manual_seed(0)
    options = dict(resolution=R, channels=8, colour_corrected_demos=False)
    model = build_model("mlma-daml++", **options, appearance_matching=1.0)
    batch = _batch(tasks=3)
    assert model.has_pair_loss
    labels = batch.support_labels.task(0)
    loss = model.pair_loss(batch.query[:1], batch.support[0], labels, batch.cell_index[:1])
    assert loss > 0
    loss.backward()
    assert model.trunk[0].conv.weight.grad is not None and model.prototypes[0].grad is None  # theta's trunk, no prototype
    model.zero_grad(set_to_none=True)
    unknown = SupportLabels(labels.place_W, torch.tensor(-1))
    assert model.pair_loss(batch.query[:1], batch.support[0], unknown, batch.cell_index[:1]) == 0
    # In the meta-loss, and it falls with training.
    inner = InnerLoopConfig(step_size=50.0, adapted=model.adapted_parameter_names())
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    pair = [model.pair_loss(batch.query[:1], batch.support[0], labels, batch.cell_index[:1]).item()]
    for _ in range(15):
        optimiser.zero_grad()
        meta_loss(model, batch, inner).backward()
        optimiser.step()
    pair.append(model.pair_loss(batch.query[:1], batch.support[0], labels, batch.cell_index[:1]).item())
    assert pair[-1] < pair[0], pair
    plain = build_model("mlma-daml++", **options)
    assert not plain.has_pair_loss and plain.pair_loss(batch.query[:1], batch.support[0], labels, batch.cell_index[:1]) == 0
    with pytest.raises(UserError, match="loss weight"):
        build_model("mlma-daml++", resolution=R, appearance_matching=-1.0)
    with pytest.raises(TypeError):  # a field of the MLMA methods only
        build_model("daml", resolution=R, appearance_matching=1.0)


def test_matching_reads_hue_adds_the_cells_hue_histograms_to_the_conv_channels_similarity():
    torch.manual_seed(0)
    options = dict(resolution=R, channels=8, colour_corrected_demos=False, appearance_matching=1.0)
    model = build_model("mlma-daml++", **options, matching_reads_hue=True)
    conv_only = build_model("mlma-daml++", **options)
    conv_only.load_state_dict(model.state_dict())
    batch = _batch(tasks=1)
    labels, query, demo = batch.support_labels.task(0), batch.query[:1], batch.support[0]
    target = int(labels.target_cell)
    demo_cells, query_cells = model._cell_features(demo[:1], query)
    demo_hue, query_hue = model._cell_hues(demo[:1], query)
    assert demo_hue.shape == (model.config.hue_bins, 64) and demo_hue.sum() > 0
    normal = torch.nn.functional.normalize
    expected = (normal(demo_cells, dim=0)[:, target] @ normal(query_cells, dim=0)
                + normal(demo_hue, dim=0)[:, target] @ normal(query_hue, dim=0)) / 0.1
    torch.testing.assert_close(model.matching_similarity(demo_cells, query_cells, target, [demo_hue, query_hue]), expected)
    loss = model.pair_loss(query, demo, labels, batch.cell_index[:1])
    torch.testing.assert_close(loss, torch.nn.functional.cross_entropy(expected[None], batch.cell_index[:1]))
    assert not torch.isclose(loss, conv_only.pair_loss(query, demo, labels, batch.cell_index[:1]))
    # The histograms have no weights: the gradient reaches the conv channels only, and the loss falls.
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    seen = []
    for _ in range(15):
        optimiser.zero_grad()
        loss = model.pair_loss(query, demo, labels, batch.cell_index[:1])
        seen.append(loss.item())
        loss.backward()
        optimiser.step()
    assert seen[-1] < seen[0], seen
    with pytest.raises(UserError, match="matching_reads_hue"):
        build_model("mlma-daml++", resolution=R, matching_reads_hue=True)
    with pytest.raises(UserError, match="matching_reads_hue"):
        build_model("mlma-daml++", **{**options, "hue_bins": 0}, matching_reads_hue=True)


def test_attribute_supervision_trains_the_trunk_on_each_bin_s_shape_and_pattern():
    torch.manual_seed(0)
    options = dict(resolution=R, channels=8, colour_corrected_demos=False)
    model = build_model("mlma-daml++", **options, attribute_supervision=1.0)
    batch = _batch(tasks=3)
    assert model.has_attribute_loss and not model.has_pair_loss
    bins = batch.bins.task(0)
    loss = model.attribute_loss(batch.query[:1], bins.query_cells, bins.query_attributes)
    assert loss > 0
    loss.backward()
    assert model.trunk[0].conv.weight.grad is not None and model.prototypes[0].grad is None
    model.zero_grad(set_to_none=True)
    # No bin in view, or no attribute known: nothing to supervise.
    assert model.attribute_loss(batch.query[:1], torch.full((8,), -1), bins.query_attributes) == 0
    assert model.attribute_loss(batch.query[:1], bins.query_cells, torch.full((8, 2), -1)) == 0
    # Its shared-feature sum equals the losses one by one.
    both = build_model("mlma-daml++", **options, attribute_supervision=1.0, appearance_matching=1.0)
    args = (batch.query[:1], batch.support[0], batch.support_labels.task(0), batch.cell_index[:1], bins)
    torch.testing.assert_close(both.auxiliary_loss(*args), MetaModel.auxiliary_loss(both, *args))
    # In the meta-loss (query and demo), and it falls with training.
    inner = InnerLoopConfig(step_size=50.0, adapted=model.adapted_parameter_names())
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    seen = [model.attribute_loss(batch.query[:1], bins.query_cells, bins.query_attributes).item()]
    for _ in range(15):
        optimiser.zero_grad()
        meta_loss(model, batch, inner).backward()
        optimiser.step()
    seen.append(model.attribute_loss(batch.query[:1], bins.query_cells, bins.query_attributes).item())
    assert seen[-1] < seen[0], seen
    plain = build_model("mlma-daml++", **options)
    assert not plain.has_attribute_loss
    assert plain.attribute_loss(batch.query[:1], bins.query_cells, bins.query_attributes) == 0
    assert "attribute_classifier.weight" not in plain.state_dict()  # checkpoints without it load as before
    with pytest.raises(UserError, match="loss weight"):
        build_model("mlma-daml++", resolution=R, attribute_supervision=-1.0)
    with pytest.raises(TypeError):  # a field of the MLMA methods only
        build_model("daml", resolution=R, attribute_supervision=1.0)


def test_the_full_resolution_stem_keeps_f_k_s_side_and_trains():
    torch.manual_seed(0)
    options = dict(resolution=R, channels=8, colour_corrected_demos=False, attribute_supervision=1.0)
    strided, full = (build_model("mlma-daml++", **options, stem=stem) for stem in ("strided", "full"))
    batch = _batch(tasks=2)
    shapes = [[tuple(f.shape) for f in model.head_features(batch.query[:1])] for model in (strided, full)]
    assert shapes[0] == shapes[1] == [(1, 8 + 3 + 32, R // 4, R // 4)] * 3
    # Its first layers see the image at its own side.
    assert full.trunk[0].conv.stride == (1, 1) and strided.trunk[0].conv.stride == (2, 2)
    inner = InnerLoopConfig(step_size=50.0, adapted=full.adapted_parameter_names())
    optimiser = torch.optim.Adam(full.parameters(), 1e-2)
    seen = [meta_loss(full, batch, inner).item()]
    for _ in range(10):
        optimiser.zero_grad()
        meta_loss(full, batch, inner).backward()
        optimiser.step()
    seen.append(meta_loss(full, batch, inner).item())
    assert seen[-1] < seen[0], seen
    with pytest.raises(UserError, match="unknown stem 'wide'"):
        build_model("mlma-daml++", resolution=R, stem="wide")
    with pytest.raises(TypeError):  # a field of the MLMA methods only
        build_model("daml", resolution=R, stem="full")


def test_arrival_supervision_trains_the_attention_the_inner_loss_pools_with():
    torch.manual_seed(0)
    options = dict(resolution=R, channels=8, colour_corrected_demos=False)
    model = build_model("mlma-daml++", **options, arrival_supervision=1.0)
    batch = _batch(tasks=3)
    assert model.has_pair_loss and model.has_arrival_loss and not model.has_attribute_loss
    labels = batch.support_labels.task(0)
    args = (batch.query[:1], batch.support[0], labels, batch.cell_index[:1])
    loss = model.pair_loss(*args)
    assert loss > 0
    loss.backward()
    assert model.change_attention[0].weight.grad is not None and model.trunk[0].conv.weight.grad is not None
    assert model.prototypes[0].grad is None  # theta's attention, no prototype
    model.zero_grad(set_to_none=True)
    assert model.pair_loss(batch.query[:1], batch.support[0], SupportLabels(labels.place_W, torch.tensor(-1)),
                           batch.cell_index[:1]) == 0
    # The attention it trains is the inner loss's: reading only the first and last frames gives
    # the same logits as the inner loss's reading of every frame, on a noisy demo too (whose
    # first frame is denoised from all of them).
    noisy = (batch.support[0] + 0.05 * torch.randn_like(batch.support[0])).clamp(0, 1)
    for demo in (batch.support[0], noisy):
        for (_, ends), (_, every) in zip(model._demo_reading(demo, ends_only=True), model._demo_reading(demo)):
            torch.testing.assert_close(ends, every)
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    seen = [model.arrival_loss(batch.support[0], labels).item()]
    for _ in range(15):
        optimiser.zero_grad()
        model.auxiliary_loss(*args, None).backward()
        optimiser.step()
    seen.append(model.arrival_loss(batch.support[0], labels).item())
    assert seen[-1] < seen[0], seen
    with pytest.raises(UserError, match="loss weight"):
        build_model("mlma-daml++", resolution=R, arrival_supervision=-1.0)


def test_attribute_reading_at_each_location_classifies_every_location_of_a_bin_s_cell():
    torch.manual_seed(0)
    options = dict(channels=8, colour_corrected_demos=False, attribute_supervision=1.0)
    batch = _batch(tasks=1)
    bins = batch.bins.task(0)
    # At 32 px F_k is 8 x 8, one location per grid cell: the two readings are the same loss.
    cell = build_model("mlma-daml++", resolution=R, **options)
    location = build_model("mlma-daml++", resolution=R, **options, attribute_reading="location")
    location.load_state_dict(cell.state_dict())
    args = (batch.query[:1], bins.query_cells, bins.query_attributes)
    torch.testing.assert_close(location.attribute_loss(*args), cell.attribute_loss(*args))
    # At 64 px each cell is 2 x 2 locations: the mean of the four locations' cross-entropies.
    model = build_model("mlma-daml++", resolution=64, **options, attribute_reading="location")
    query = torch.nn.functional.interpolate(batch.query[:1], size=64)
    maps = model._fused_conv(query)[0]  # C x 16 x 16
    seen = int(bins.query_cells[0])
    assert seen >= 0 and (bins.query_attributes[0] >= 0).all()
    shape, pattern = (int(v) for v in bins.query_attributes[0])
    row, col = divmod(seen, 8)
    logits = model.attribute_classifier(maps[:, 2 * row:2 * row + 2, 2 * col:2 * col + 2].flatten(1).T)
    expected = (torch.nn.functional.cross_entropy(logits[:, :5], torch.full((4,), shape))
                + torch.nn.functional.cross_entropy(logits[:, 5:], torch.full((4,), pattern)))
    one_bin = torch.full_like(bins.query_cells, -1)
    one_bin[0] = seen
    torch.testing.assert_close(model.attribute_loss(query, one_bin, bins.query_attributes), expected)
    # Every bin at once, with one out of view and two sharing a cell: each location of a bin's
    # cell is a row with that bin's labels.
    cells, attributes = bins.query_cells.clone(), bins.query_attributes.clone()
    cells[1], cells[2] = -1, cells[3]
    assert cells[3] >= 0 and not torch.equal(attributes[2], attributes[3])
    rows, labels = [], []
    for cell_index, label in zip(cells.tolist(), attributes):
        if cell_index >= 0 and (label >= 0).all():
            row, col = divmod(cell_index, 8)
            rows.append(maps[:, 2 * row:2 * row + 2, 2 * col:2 * col + 2].flatten(1).T)
            labels.append(label.expand(4, 2))
    logits, labels = model.attribute_classifier(torch.cat(rows)), torch.cat(labels)
    expected = (torch.nn.functional.cross_entropy(logits[:, :5], labels[:, 0])
                + torch.nn.functional.cross_entropy(logits[:, 5:], labels[:, 1]))
    torch.testing.assert_close(model.attribute_loss(query, cells, attributes), expected)
    # The auxiliary loss reads the same way (its shared-feature sum equals the losses one by one).
    both = build_model("mlma-daml++", resolution=64, **options, attribute_reading="location", appearance_matching=1.0)
    demo = torch.nn.functional.interpolate(batch.support[0], size=64)
    aux = (query, demo, batch.support_labels.task(0), batch.cell_index[:1], bins)
    torch.testing.assert_close(both.auxiliary_loss(*aux), MetaModel.auxiliary_loss(both, *aux))
    # It falls with training.
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    seen_losses = []
    for _ in range(15):
        optimiser.zero_grad()
        loss = model.attribute_loss(query, bins.query_cells, bins.query_attributes)
        seen_losses.append(loss.item())
        loss.backward()
        optimiser.step()
    assert seen_losses[-1] < seen_losses[0], seen_losses
    with pytest.raises(UserError, match="attribute_reading"):
        build_model("mlma-daml++", resolution=R, attribute_reading="pixel")
    with pytest.raises(UserError, match="attribute_supervision is off"):
        build_model("mlma-daml++", resolution=R, attribute_reading="location")
    with pytest.raises(UserError, match="does not divide"):
        build_model("mlma-daml++", resolution=48, attribute_supervision=1.0, attribute_reading="location")


def test_grid_cell_sums_partition_the_map_whether_or_not_the_grid_divides_it():
    from learned.methods.mlma_daml import grid_cell_sums
    for side in (8, 12, 16):
        values = torch.softmax(torch.randn(side * side), dim=0)
        cells = grid_cell_sums(values, side, 8)
        torch.testing.assert_close(cells.sum(), torch.tensor(1.0))
        if side % 8 == 0:  # where the grid divides the map, each cell sums its own block
            k = side // 8
            blocks = values.reshape(8, k, 8, k).sum((1, 3)).flatten()
            torch.testing.assert_close(cells, blocks)


def test_the_factorial_names_the_stem_and_arrival_switches():
    from learned.reporting.factorial import switches_of
    assert switches_of({"stem": "full", "arrival_supervision": 2.0}) == [
        "arrival supervision 2 (auxiliary)", "full-resolution stem"]
    assert switches_of({"stem": "strided"}) == []
    assert switches_of({"attribute_supervision": 3.0, "attribute_reading": "location"}) == [
        "attribute supervision 3 at each location (auxiliary)"]
    assert switches_of({"attribute_supervision": 3.0, "attribute_reading": "cell"}) == ["attribute supervision 3 (auxiliary)"]
    assert switches_of({"attribute_supervision": 3.0, "attribute_reading": "centre"}) == [
        "attribute supervision 3 at each bin's centre (auxiliary)"]
    assert switches_of({"appearance_matching": 1.0, "matching_reads_hue": True}) == [
        "appearance matching 1 with the hue histograms (auxiliary)"]


def test_attribute_reading_at_the_centre_reads_f_k_at_each_bin_s_centre_pixel():
    from learned.methods.mlma_daml import read_at_pixels
    torch.manual_seed(0)
    # Bilinear reading: at a location's own centre it is that location; halfway, the mean.
    maps = torch.randn(4, 16, 16)
    stride = 4  # 64 px image, F_k 16 x 16
    centre = torch.tensor([[3 * stride + 1.5, 5 * stride + 1.5], [7 * stride + 3.5, 2 * stride + 1.5]])  # (u, v)
    rows = read_at_pixels(maps, centre, 64)
    torch.testing.assert_close(rows[0], maps[:, 5, 3])
    torch.testing.assert_close(rows[1], (maps[:, 2, 7] + maps[:, 2, 8]) / 2)
    options = dict(channels=8, colour_corrected_demos=False, attribute_supervision=1.0, attribute_reading="centre")
    model = build_model("mlma-daml++", resolution=64, **options)
    batch = _batch(tasks=1)
    bins = batch.bins.task(0)
    query = torch.nn.functional.interpolate(batch.query[:1], size=64)
    pixels = bins.query_pixels * 2 + 0.5  # the 32 px batch's centres at 64 px
    maps = model._fused_conv(query)[0]
    seen = (bins.query_cells >= 0) & (bins.query_attributes >= 0).all(-1)
    logits = model.attribute_classifier(read_at_pixels(maps, pixels[seen], 64))
    labels = bins.query_attributes[seen]
    expected = (torch.nn.functional.cross_entropy(logits[:, :5], labels[:, 0])
                + torch.nn.functional.cross_entropy(logits[:, 5:], labels[:, 1]))
    torch.testing.assert_close(model.attribute_loss(query, bins.query_cells, bins.query_attributes, pixels), expected)
    # A reading needs the centres; it falls with training; it needs attribute supervision.
    with pytest.raises(ValueError, match="centre pixels"):
        model.attribute_loss(query, bins.query_cells, bins.query_attributes)
    optimiser = torch.optim.Adam(model.parameters(), 1e-2)
    losses = []
    for _ in range(15):
        optimiser.zero_grad()
        loss = model.attribute_loss(query, bins.query_cells, bins.query_attributes, pixels)
        losses.append(loss.item())
        loss.backward()
        optimiser.step()
    assert losses[-1] < losses[0], losses
    with pytest.raises(UserError, match="attribute_supervision is off"):
        build_model("mlma-daml++", resolution=64, attribute_reading="centre")
