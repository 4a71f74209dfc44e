"""Meta-batches streamed from HDF5 through a DataLoader (learned.data.streaming): the same
frames and labels as the split held in memory, a rank's share is its slice of the batch,
and a streamed run resumes exactly."""

import json

import pytest
import torch
from safetensors.torch import load_file

from learned.cli.meta_train import train_main
from learned.data.streaming import EpisodeIndex, StreamedBatches, StreamSettings, batch_loader, step_pairs, to_device
from learned.data.task_data import TaskData, batch_from_pairs, random_meta_batch


@pytest.fixture
def train_split(tiny_train):
    return tiny_train


def _same(a, b):
    for name in ("support", "query", "place_W", "cell_index", "query_demo"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert torch.equal(a.support_labels.target_cell, b.support_labels.target_cell)
    torch.testing.assert_close(a.support_labels.place_W, b.support_labels.place_W, equal_nan=True)


def test_a_streamed_batch_is_the_in_memory_batch_of_its_pairs(train_split):
    index, memory = EpisodeIndex.load_all([train_split]), TaskData.load(train_split)
    assert index.task_ids.tolist() == memory.task_ids.tolist()
    assert index.cell_index.tolist() == memory.cell_index.tolist()
    assert index.demo_cell["human"].tolist() == memory.demo_cell["human"].tolist()
    settings = StreamSettings(batch=4, domain="human", seed=5, tasks=slice(None))
    streamed = StreamedBatches(index, settings)
    for step in (0, 7):
        pairs = step_pairs(index, settings, step)
        _same(streamed[step], batch_from_pairs(memory, pairs, "human", "cpu"))
        # A rank's share: its slice of the same batch.
        share = StreamedBatches(index, StreamSettings(4, "human", 5, slice(2, 4)))[step]
        _same(share, batch_from_pairs(memory, pairs[2:], "human", "cpu"))


def test_moving_a_batch_to_a_device_moves_every_tensor_in_it():
    import dataclasses

    def tensors(value):
        if torch.is_tensor(value):
            return [value]
        if dataclasses.is_dataclass(value):
            return [t for f in dataclasses.fields(value) for t in tensors(getattr(value, f.name))]
        return []

    batch = random_meta_batch(2, 16)
    moved = to_device(batch, "meta")
    assert len(tensors(moved)) == len(tensors(batch)) == 13  # 5 of the batch, 2 of its labels, 6 of its bins (cells, attributes, pixels)
    assert all(t.device.type == "meta" for t in tensors(moved))
    assert [t.shape for t in tensors(moved)] == [t.shape for t in tensors(batch)]
    assert to_device(random_meta_batch(2, 16, labels=False), "meta").bins is None


def test_workers_read_the_same_batches_as_the_main_process(train_split):
    index = EpisodeIndex.load_all([train_split])
    settings = StreamSettings(4, "human", 1, slice(None), enhance_fraction=1.0, enhance_kinds=("gaussian_noise",))
    main = [StreamedBatches(index, settings)[step] for step in range(3, 6)]
    for one, other in zip(main, batch_loader(index, settings, 3, 6, workers=2)):
        _same(one, other)


def test_a_streamed_run_resumes_exactly(train_split, tmp_path):
    common = ["--method", "daml", "--data", str(train_split), "--batch", "2", "--channels", "8", "--save-every", "2",
              "--seed", "3", "--loader-workers", "1"]
    assert train_main([*common, "--iterations", "4", "--out", str(tmp_path / "straight")]) == 0
    assert train_main([*common, "--iterations", "2", "--out", str(tmp_path / "pieces")]) == 0
    assert train_main(["--out", str(tmp_path / "pieces"), "--resume", "--iterations", "4"]) == 0
    assert json.loads((tmp_path / "pieces/config.json").read_text())["train"]["loader_workers"] == 1
    straight = load_file(str(tmp_path / "straight/model.safetensors"))
    pieces = load_file(str(tmp_path / "pieces/model.safetensors"))
    for name in straight:
        torch.testing.assert_close(straight[name], pieces[name], rtol=0, atol=0)


@pytest.mark.slow
def test_the_prepared_paper_run_trains_at_tiny_sizes_on_cpu_and_resumes(tiny_train, tmp_path, monkeypatch, capsys):
    import importlib
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "bench"))
    run = importlib.import_module("run_paper_config").main
    tiny = ["--set", "model.resolution=32", "--set", "model.channels=8", "--set", "model.num_heads=3",
            "--set", "train.batch=2", "--set", "train.loader_workers=1", "--device", "cpu"]
    assert run(["--data", str(tiny_train), "--out", str(tmp_path / "run"), "--iterations", "2", *tiny]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["metrics"]["iterations_run"] == 2 and first["metrics"]["tasks_per_second"] > 0
    assert run(["--data", str(tiny_train), "--out", str(tmp_path / "run"), "--iterations", "1", "--device", "cpu"]) == 0
    assert json.loads(capsys.readouterr().out)["settings"]["resumed_from_step"] == 2
