"""bfloat16 mixed precision for meta-training (learned.training.precision): the meta-gradient
stays close to float32's, the weights stay float32, and float16 is refused in one line."""

import json

import pytest
import torch
from learned.data.task_data import random_meta_batch
from safetensors.torch import load_file

from learned.cli.meta_train import train_main
from learned.methods.registry import build_model
from learned.training.precision import autocast, check_precision, gradient_agreement
from learned.training.train import TrainConfig, task_losses
from perception.errors import UserError


@pytest.mark.parametrize("method", ["daml", "mlma-daml++"])
def test_the_bf16_meta_gradient_points_where_float32s_does(method):
    torch.manual_seed(0)
    model = build_model(method, resolution=32, channels=8)
    inner = TrainConfig.for_method(method).inner
    batch = random_meta_batch(2, 32, query_demo=False)

    def loss():
        return task_losses(model, batch, inner, core="loop").mean()

    same = gradient_agreement(model, loss, "fp32", "cpu")
    assert same["gradient_cosine"] == pytest.approx(1.0, abs=1e-5) and same["gradient_relative_error"] == 0.0
    mixed = gradient_agreement(model, loss, "bf16", "cpu")
    assert mixed["gradient_cosine"] > 0.95, mixed
    assert mixed["loss"] == pytest.approx(mixed["loss_fp32"], rel=0.02)
    assert all(p.dtype == torch.float32 and p.grad is None for p in model.parameters())


def test_float16_and_unknown_precisions_are_refused():
    with pytest.raises(UserError, match="use bf16"):
        check_precision("fp16")
    with pytest.raises(UserError, match="fp32, bf16"):
        TrainConfig(precision="double")
    with autocast("fp32", "cpu"):
        assert not torch.is_autocast_enabled("cpu")
    with autocast("bf16", "cpu"):
        assert torch.is_autocast_enabled("cpu")


def test_a_bf16_run_trains_float32_weights(tiny_train, tmp_path, capsys):
    out = tmp_path / "bf16"
    assert train_main(["--method", "daml", "--data", str(tiny_train), "--batch", "2", "--channels", "8",
                       "--iterations", "2", "--save-every", "2", "--precision", "bf16", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["train"]["precision"] == "bf16"
    weights = load_file(str(out / "model.safetensors"))
    assert all(w.dtype == torch.float32 and bool(torch.isfinite(w).all()) for w in weights.values())
    capsys.readouterr()
    assert train_main(["--method", "daml", "--data", str(tiny_train), "--precision", "fp16",
                       "--out", str(tmp_path / "fp16")]) == 2
    message = capsys.readouterr().err.strip().splitlines()
    assert len(message) == 1 and "fp16" in message[0]
    assert not (tmp_path / "fp16").exists()
