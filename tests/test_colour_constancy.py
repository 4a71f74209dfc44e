"""The demo colour corrector: the shipped one on rendered demos, its inverse, its training CLI."""

import json

import numpy as np
import pytest
import torch

from learned.training.checkpoint import CheckpointError
from learned.cli.train_colour_corrector import main as train_colour_corrector
from learned.methods.colour_constancy import channel_quantiles, correct_demo, load_corrector, shipped_corrector, uncast
from learned.data.dataset import open_dataset
from learned.training.evaluation import evaluation_pairs
from learned.methods.mlma_daml import MlmaConfig, MlmaDaml
from learned.data.task_data import to_images


def test_uncast_inverts_a_gain_and_offset_per_channel():
    frames = torch.rand(3, 3, 8, 8) * 0.6 + 0.2
    gain, offset = torch.tensor([0.8, 1.1, 1.2]), torch.tensor([0.05, -0.04, 0.02])
    cast = frames * gain[:, None, None] + offset[:, None, None]
    assert torch.allclose(uncast(cast, gain, offset), frames, atol=1e-6)


def test_the_shipped_corrector_undoes_test2_casts_and_leaves_the_clean_demo_as_it_is(test1_file, test2_file):
    corrector = shipped_corrector()
    with open_dataset(test1_file) as plain:
        clean = to_images(plain.episode(evaluation_pairs(plain)[0][0])["human_frames"], "cpu")
    assert correct_demo(corrector, clean) is clean
    before, after = [], []
    with open_dataset(test2_file) as augmented:
        for support, _ in evaluation_pairs(augmented):
            episode = augmented.episode(support)
            if episode["augmentation"] == "rgb_transform":
                cast = to_images(episode["human_frames"], "cpu")
                before.append(float((cast - clean).abs().mean()))
                after.append(float((correct_demo(corrector, cast) - clean).abs().mean()))
    assert before and np.mean(after) < 0.8 * np.mean(before)


def test_an_mlma_model_reads_a_demo_through_the_corrector_unless_told_not_to():
    torch.manual_seed(0)
    demo = torch.rand(3, 3, 32, 32) * 0.5 + 0.2
    cast = (demo * torch.tensor([1.2, 0.8, 1.0])[:, None, None] + 0.08).clamp(0, 1)
    corrected = MlmaDaml(MlmaConfig(resolution=32, channels=4)).read_demo(cast)
    assert torch.equal(corrected, correct_demo(shipped_corrector(), cast))
    assert MlmaDaml(MlmaConfig(resolution=32, channels=4, colour_corrected_demos=False)).read_demo(cast) is cast


def test_train_colour_corrector_writes_a_loadable_checkpoint_and_reports_errors(train_file, tmp_path, capsys):
    out = tmp_path / "corrector"
    report = tmp_path / "report.json"
    argv = ["--data", str(train_file), "--validation", str(train_file), "--out", str(out), "--iterations", "3",
            "--batch", "2", "--device", "cpu", "--json", str(report)]
    assert train_colour_corrector(argv) == 0
    corrector = load_corrector(out)
    assert set(json.loads(report.read_text())["validation"]) >= {"data", "rgb_transform", "none"}
    frames = torch.rand(2, 3, 3, 48, 48)
    gain, offset = corrector(frames)
    assert gain.shape == offset.shape == (2, 3) and bool((gain > 0).all())
    (out / "manifest.json").unlink()  # a format-1 checkpoint, which carries none
    (out / "config.json").write_text(json.dumps({"format_version": 1, "kind": "mlma-daml++"}))
    with pytest.raises(CheckpointError, match="not a colour corrector"):
        load_corrector(out)
    assert train_colour_corrector(["--data", str(tmp_path / "missing.h5"), "--out", str(out)]) == 2
    assert "train-colour-corrector: error:" in capsys.readouterr().err


def test_channel_quantiles_match_torch_quantile_on_8_bit_images():
    values = torch.randint(0, 256, (2, 3, 500)).float() / 255
    quantiles = torch.tensor([0.0, 0.02, 0.5, 0.77, 1.0])
    expected = torch.quantile(values, quantiles, dim=-1).movedim(0, -1)
    assert torch.allclose(channel_quantiles(values, quantiles), expected, atol=1e-6)


def test_an_interrupted_corrector_run_resumes_exactly(train_file, tmp_path, monkeypatch):
    import learned.training.colour_corrector as cli
    from safetensors.torch import load_file

    argv = ["--data", str(train_file), "--iterations", "4", "--batch", "2", "--save-every", "2", "--device", "cpu"]
    assert train_colour_corrector([*argv, "--out", str(tmp_path / "straight")]) == 0
    real_loss, calls = cli.corrector_loss, []

    def interrupted_after_two_steps(*args):
        calls.append(1)
        if len(calls) > 2:
            raise KeyboardInterrupt
        return real_loss(*args)

    monkeypatch.setattr(cli, "corrector_loss", interrupted_after_two_steps)
    with pytest.raises(KeyboardInterrupt):
        train_colour_corrector([*argv, "--out", str(tmp_path / "pieces")])
    monkeypatch.setattr(cli, "corrector_loss", real_loss)
    assert train_colour_corrector(["--out", str(tmp_path / "pieces"), "--resume", "--device", "cpu"]) == 0
    straight, pieces = (load_file(str(tmp_path / run / "model.safetensors")) for run in ("straight", "pieces"))
    assert all(torch.equal(straight[name], pieces[name]) for name in straight)
    assert train_colour_corrector([*argv, "--out", str(tmp_path / "straight")]) == 2  # will not overwrite a run
