import pytest
import torch

from learned.training.maml import InnerLoopConfig, adapt, attention_factors


@pytest.mark.parametrize(
    "n, d, expected",
    [(3, 0.5, [2.0, 1.0, 0.5]), (3, 1.0, [1.0, 1.0, 1.0]), (5, 2.0, [0.25, 0.5, 1.0, 2.0, 4.0])],
)
def test_attention_factors_match_the_papers_examples(n, d, expected):
    assert attention_factors(n, d) == pytest.approx(expected)


def _problem():
    torch.manual_seed(0)
    theta = {"w": torch.randn(3, 4, dtype=torch.float64), "b": torch.randn(3, dtype=torch.float64)}
    support = torch.randn(5, 4, dtype=torch.float64)
    query, target = torch.randn(2, 4, dtype=torch.float64), torch.randn(2, 3, dtype=torch.float64)

    def inner_loss(params, buffers, x):  # a squared "adaptation output", like DAML's ||O||^2
        return (torch.tanh(x @ params["w"].T + params["b"]) ** 2).sum()

    def outer_loss(params):
        return ((query @ params["w"].T + params["b"] - target) ** 2).sum()

    return theta, support, inner_loss, outer_loss


def _meta_gradient(config):
    theta, support, inner_loss, outer_loss = _problem()
    theta = {k: v.requires_grad_() for k, v in theta.items()}
    loss = outer_loss(adapt(inner_loss, theta, {}, support, config))
    return torch.autograd.grad(loss, list(theta.values())), theta, support, inner_loss, outer_loss


def test_second_order_meta_gradient_matches_finite_differences():
    config = InnerLoopConfig(steps=2, step_size=0.1, grad_clip=None)
    gradients, theta, support, inner_loss, outer_loss = _meta_gradient(config)
    epsilon = 1e-6
    for (name, value), analytic in zip(theta.items(), gradients):
        numeric = torch.zeros_like(value)
        for index in range(value.numel()):
            shifted = {k: v.detach().clone() for k, v in theta.items()}
            shifted[name].view(-1)[index] += epsilon
            up = outer_loss(adapt(inner_loss, shifted, {}, support, config))
            shifted[name].view(-1)[index] -= 2 * epsilon
            down = outer_loss(adapt(inner_loss, shifted, {}, support, config))
            numeric.view(-1)[index] = (up - down) / (2 * epsilon)
        torch.testing.assert_close(analytic, numeric, atol=1e-6, rtol=1e-5)


def test_first_order_drops_the_second_derivative_term():
    second, *_ = _meta_gradient(InnerLoopConfig(step_size=0.1, grad_clip=None))
    first, theta, support, inner_loss, outer_loss = _meta_gradient(
        InnerLoopConfig(step_size=0.1, grad_clip=None, first_order=True)
    )
    assert not torch.allclose(second[0], first[0])
    # First order: the outer gradient at phi, passed straight back to theta.
    phi = adapt(inner_loss, {k: v.detach() for k, v in theta.items()}, {}, support,
                InnerLoopConfig(step_size=0.1, grad_clip=None))
    phi = {k: v.requires_grad_() for k, v in phi.items()}
    expected = torch.autograd.grad(outer_loss(phi), list(phi.values()))
    for a, b in zip(first, expected):
        torch.testing.assert_close(a, b)


def test_inner_gradient_is_clipped_per_tensor_and_only_adapted_params_move():
    theta, support, inner_loss, _ = _problem()
    phi = adapt(inner_loss, theta, {}, support * 100, InnerLoopConfig(step_size=1.0, grad_clip=0.01, adapted=("b",)))
    torch.testing.assert_close(phi["w"], theta["w"])
    assert (phi["b"] - theta["b"]).abs().max() <= 0.01 + 1e-12
    with pytest.raises(KeyError, match="unknown"):
        adapt(inner_loss, theta, {}, support, InnerLoopConfig(adapted=("nope",)))


def test_the_batched_core_adapts_every_task_as_the_loop_does():
    from learned.training.maml import adapt_tasks

    theta, support, inner_loss, outer_loss = _problem()
    supports = torch.stack([support, support * 2, -support])
    for config in (InnerLoopConfig(steps=2, step_size=0.1, grad_clip=0.5), InnerLoopConfig(step_size=0.1, adapted=("w",))):
        batched = adapt_tasks(inner_loss, theta, {}, supports, config)
        for task in range(3):
            one = adapt(inner_loss, theta, {}, supports[task], config)
            for name in one:
                value = batched[name][task] if batched[name].dim() > theta[name].dim() else batched[name]
                torch.testing.assert_close(value, one[name])


@pytest.mark.parametrize("method", ["daml", "tar-mil", "tecnets"])
def test_both_cores_give_the_same_meta_gradient(method):
    from learned.data.task_data import MetaBatch
    from learned.methods.base import SupportLabels
    from learned.methods.registry import build_model
    from learned.training.train import TrainConfig, meta_loss

    generator = torch.Generator().manual_seed(1)
    batch = MetaBatch(torch.rand(3, 3, 3, 32, 32, generator=generator), torch.rand(3, 3, 32, 32, generator=generator),
                      torch.rand(3, 3, generator=generator), torch.randint(0, 64, (3,), generator=generator),
                      SupportLabels(torch.full((3, 3), float("nan")), torch.tensor([5, -1, 9])),
                      torch.rand(3, 3, 3, 32, 32, generator=generator))
    torch.manual_seed(0)
    model = build_model(method, resolution=32, channels=8)
    inner = TrainConfig.for_method(method).inner
    gradients = {}
    for core in ("loop", "vmap"):
        model.zero_grad()
        meta_loss(model, batch, inner, core=core).backward()
        gradients[core] = torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])
    scale = gradients["loop"].abs().max()
    assert scale > 0 and (gradients["vmap"] - gradients["loop"]).abs().max() <= 1e-5 * scale


def test_auto_picks_the_core_by_device_and_size_and_never_batches_a_branching_method():
    from learned.methods.registry import build_model
    from learned.training.maml import resolve_core

    from learned.training.maml import auto_core

    daml, mlma = build_model("daml", resolution=32, channels=8), build_model("mlma-daml++", resolution=32, channels=8)
    assert auto_core("cpu", 64) == "vmap" and auto_core("cpu", 128) == "loop" and auto_core("cuda", 128) == "vmap"
    assert resolve_core("auto", "cpu", 64, daml) == "vmap"
    assert resolve_core("auto", "cuda", 256, daml) == "vmap" and resolve_core("auto", "cuda", 64, mlma) == "loop"
    with pytest.raises(ValueError, match="cannot be batched"):
        resolve_core("vmap", "cpu", 64, mlma)
    with pytest.raises(ValueError, match="unknown MAML core"):
        resolve_core("fast", "cpu", 64, daml)


def test_the_evaluation_inner_loop_gives_first_order_phi_and_leaves_theta_untouched():
    """adapt_to_demo outside training runs on plain autograd (maml.adapt_values), not a function
    transform: it must give the transform's first-order phi, for every method with an inner
    loop, and leave the model's parameters and their requires_grad as they were."""
    import dataclasses

    from learned.data.task_data import random_meta_batch
    from learned.methods.registry import build_model, method_names
    from learned.training.maml import module_params
    from learned.training.train import TrainConfig, _inner_loss, adapt_to_demo

    batch = random_meta_batch(1, 32, seed=1)
    demo, labels = batch.support[0], batch.support_labels.task(0)
    checked = 0
    for method in method_names():
        torch.manual_seed(0)
        model = build_model(method, resolution=32, channels=8).eval()
        names = model.adapted_parameter_names()
        if not names:
            continue
        inner = TrainConfig.for_method(method).inner
        params, buffers = module_params(model)
        theta = {name: value.detach().clone() for name, value in params.items()}
        reference = adapt(_inner_loss(model), {k: v.detach() for k, v in params.items()}, buffers,
                          (model.read_demo(demo), labels), dataclasses.replace(inner, adapted=names, first_order=True))
        phi, _ = adapt_to_demo(model, demo, labels, inner, training=False)
        step = max(float((reference[name] - theta[name]).abs().max()) for name in names)
        assert step > 0, f"{method}: the inner step moved nothing"
        for name in names:
            assert (phi[name] - reference[name]).abs().max() <= 1e-4 * step, f"{method}: {name}"
        assert all(torch.equal(value, theta[name]) and value.requires_grad for name, value in model.named_parameters())
        checked += 1
    assert checked >= 8


def test_the_hue_histogram_in_place_equals_its_formula():
    from learned.methods.layers import HUE_EXPONENT_FLOOR, hue_histogram, hue_saturation_value

    images = torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    fast = hue_histogram(images, 32, 0.4)
    traced = hue_histogram(images.clone().requires_grad_(), 32, 0.4)
    hue, saturation, value = hue_saturation_value(images)
    distance = (hue.unsqueeze(-3) - torch.arange(32)[:, None, None] / 32).abs()
    distance = torch.minimum(distance, 1 - distance)
    formula = ((saturation - 0.4).clamp(min=0) / 0.6 * value).unsqueeze(-3) * torch.exp(
        (-0.5 * (distance / (0.5 / 32)) ** 2).clamp(min=HUE_EXPONENT_FLOOR))
    assert torch.equal(fast, formula) and torch.equal(traced.detach(), formula) and traced.requires_grad
    # under vmap, as the batched MAML core runs a hue-input policy
    batched = torch.func.vmap(lambda image: hue_histogram(image, 32, 0.4))(images)
    torch.testing.assert_close(batched, formula)
