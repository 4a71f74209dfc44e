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
