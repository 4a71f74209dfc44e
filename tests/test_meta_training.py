import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from learned.training.checkpoint import CheckpointError, load_weights
from learned.cli.meta_eval import main as eval_main
from learned.cli.meta_train import train_main
from learned.training.runs import load_run
from learned.training.maml import InnerLoopConfig
from learned.methods.mlma_daml import MlmaConfig, MlmaDaml
from learned.data.task_data import MetaBatch, enhance_images
from learned.training.train import meta_loss, selection_score


def _train(data, out, iterations, extra=()):
    argv = ["--data", str(data), "--out", str(out), "--iterations", str(iterations), "--batch", "2",
            "--channels", "8", "--save-every", "2", "--seed", "3", *extra]
    assert train_main(argv) == 0


@pytest.mark.slow
def test_resume_continues_exactly(tiny_train, tmp_path):
    _train(tiny_train, tmp_path / "straight", 4)
    _train(tiny_train, tmp_path / "pieces", 2)
    # A resumed run can be extended past the iterations it was started with.
    assert train_main(["--out", str(tmp_path / "pieces"), "--resume", "--iterations", "4"]) == 0
    assert json.loads((tmp_path / "pieces/config.json").read_text())["train"]["iterations"] == 4
    straight = load_file(str(tmp_path / "straight/model.safetensors"))
    pieces = load_file(str(tmp_path / "pieces/model.safetensors"))
    for name in straight:
        torch.testing.assert_close(straight[name], pieces[name], rtol=0, atol=0)


def test_seeded_runs_are_deterministic_and_checkpoints_round_trip(tiny_train, tmp_path):
    _train(tiny_train, tmp_path / "a", 2)
    _train(tiny_train, tmp_path / "b", 2)
    a, b = (load_file(str(tmp_path / f"{k}/model.safetensors")) for k in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)
    model, _, _ = load_run(tmp_path / "a")
    load_weights(tmp_path / "a", model)
    assert all(torch.equal(v, a[k]) for k, v in model.state_dict().items())
    assert eval_main(["--checkpoint", str(tmp_path / "a"), "--data", str(tiny_train), "--json", str(tmp_path / "e.json")]) == 0
    assert set(json.loads((tmp_path / "e.json").read_text())["summary"]) == {"F", "C", "C-peak"}


def test_corrupt_or_mismatched_checkpoints_are_one_clear_error(tiny_train, tmp_path, capsys):
    _train(tiny_train, tmp_path / "run", 2)
    (tmp_path / "run/model.safetensors").write_bytes(b"garbage")
    model = load_run(tmp_path / "run")[0]
    with pytest.raises(CheckpointError, match="model.safetensors: .* corrupt"):
        load_weights(tmp_path / "run", model)
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train)]) == 2
    assert "model.safetensors: its SHA-256 differs" in capsys.readouterr().err
    other = MlmaDaml(MlmaConfig(resolution=32, channels=16))
    _train(tiny_train, tmp_path / "ok", 2)
    with pytest.raises(CheckpointError, match="shape"):
        load_weights(tmp_path / "ok", other)
    with pytest.raises(CheckpointError, match="not a checkpoint"):
        load_run(tmp_path / "nothing")


@pytest.mark.slow
def test_a_tiny_problem_is_overfitted():
    torch.manual_seed(0)
    config = MlmaConfig(resolution=32, channels=8)
    model = MlmaDaml(config)
    generator = torch.Generator().manual_seed(1)
    batch = MetaBatch(
        support=torch.rand(2, 3, 3, 32, 32, generator=generator),
        query=torch.rand(2, 3, 32, 32, generator=generator),
        place_W=torch.tensor([[0.3, 0.2, 0.14], [0.5, -0.2, 0.14]]),
        cell_index=torch.tensor([9, 50]),
    )
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    inner = InnerLoopConfig(step_size=1.0)
    first = meta_loss(model, batch, inner).item()
    for _ in range(60):
        loss = meta_loss(model, batch, inner)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < first / 10


def test_inner_step_changes_the_prediction():
    torch.manual_seed(0)
    model = MlmaDaml(MlmaConfig(resolution=32, channels=8))
    from learned.training.maml import call
    from learned.training.train import adapt_to_demo

    demo, query = torch.rand(3, 3, 32, 32), torch.rand(1, 3, 32, 32)
    phi, buffers = adapt_to_demo(model, demo, None, InnerLoopConfig(step_size=1.0), training=False)
    before, after = model(query), call(model, phi, buffers, query)
    assert not torch.allclose(before["grid_logits"], after["grid_logits"])
    assert np.isfinite(after["position"].detach().numpy()).all()


def test_checkpoint_serves_as_a_goal_predictor(tiny_train, tmp_path):
    from learned.data.dataset import open_dataset
    from learned.training.evaluation import evaluate_offline, query_for_pair
    from learned.predictors.registry import make_goal_predictor

    _train(tiny_train, tmp_path / "run", 2)
    with open_dataset(tiny_train) as dataset:
        for head in ("C", "F", "C-peak"):
            predictor = make_goal_predictor("mlma-daml++", checkpoint=tmp_path / "run", head=head)
            results = evaluate_offline(predictor, dataset)
            assert len(results) == 6 and all(np.isfinite(r.error_m) for r in results)
            assert predictor.predict(query_for_pair(dataset.episode(0), dataset.episode(1), "human")).head == head
    with pytest.raises(CheckpointError, match="not 'mlma-daml'"):
        make_goal_predictor("mlma-daml", checkpoint=tmp_path / "run")


def test_validation_keeps_the_best_checkpoint(tiny_train, tmp_path):
    _train(tiny_train, tmp_path / "run", 4, extra=("--val", str(tiny_train)))
    best = json.loads((tmp_path / "run/best/config.json").read_text())
    assert set(best["validation"]) == {"F", "C", "C-peak"} and best["step"] in (2, 4)
    # The peak-centroid reading is scored, but never picks the checkpoint.
    assert selection_score({"F": 0.1, "C": 0.5, "C-peak": 0.9}) == 0.5
    assert eval_main(["--checkpoint", str(tmp_path / "run/best"), "--data", str(tiny_train)]) == 0


def test_image_enhancement_corrupts_support_demos_only_and_is_seeded():
    generator = torch.Generator().manual_seed(0)
    batch = MetaBatch(support=torch.rand(40, 3, 3, 16, 16, generator=generator), query=torch.rand(40, 3, 16, 16),
                      place_W=torch.zeros(40, 3), cell_index=torch.zeros(40, dtype=torch.long))
    first = enhance_images(batch, np.random.default_rng(7))
    again = enhance_images(batch, np.random.default_rng(7))
    assert torch.equal(first.support, again.support)
    assert torch.equal(first.query, batch.query)
    assert first.support.min() >= 0 and first.support.max() <= 1
    changed = (first.support - batch.support).abs().flatten(1).amax(1) > 0
    # One of five draws leaves a demo clean; the other four corrupt it.
    assert 0 < int((~changed).sum()) < 20


def test_image_enhancement_fraction_and_kinds():
    generator = torch.Generator().manual_seed(1)
    # Mid-range values, so that no colour cast clips and each stays an exact affine map.
    batch = MetaBatch(support=0.3 + 0.4 * torch.rand(30, 3, 3, 8, 8, generator=generator), query=torch.rand(30, 3, 8, 8),
                      place_W=torch.zeros(30, 3), cell_index=torch.zeros(30, dtype=torch.long))
    untouched = enhance_images(batch, np.random.default_rng(0), fraction=0.0)
    assert torch.equal(untouched.support, batch.support)
    cast = enhance_images(batch, np.random.default_rng(0), fraction=1.0, kinds=("rgb_transform",))
    before, after = batch.support.movedim(2, 1).flatten(2), cast.support.movedim(2, 1).flatten(2)  # 30 x 3 x pixels
    gain = (after[..., 1] - after[..., 0]) / (before[..., 1] - before[..., 0])
    offset = after[..., 0] - gain * before[..., 0]
    assert torch.allclose(after, gain[..., None] * before + offset[..., None], atol=1e-4)
    assert ((gain - 1).abs() > 1e-3).any(dim=1).all()
    with pytest.raises(ValueError, match="unknown enhancement"):
        enhance_images(batch, np.random.default_rng(0), kinds=("blur",))


def test_meta_eval_records_every_pair_and_swaps_demos(tiny_train, tmp_path):
    _train(tiny_train, tmp_path / "run", 2)
    own, swapped = tmp_path / "own.json", tmp_path / "swapped.json"
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--json", str(own)]) == 0
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--swap-demos",
                      "--json", str(swapped)]) == 0
    own, swapped = (json.loads(path.read_text()) for path in (own, swapped))
    assert len(own["records"]) == own["summary"]["C"]["trials"] == 6
    assert own["summary"]["C"]["successes"] == sum(r["success"]["C"] for r in own["records"])
    assert all(r["task_id"] == r["query_task_id"] for r in own["records"])
    assert swapped["settings"]["swap_demos"] is True
    assert all(r["task_id"] != r["query_task_id"] for r in swapped["records"])
    assert [r["query"] for r in swapped["records"]] == [r["query"] for r in own["records"]]


def test_meta_eval_reads_an_eval_config_file_and_options_override_it(tiny_train, tmp_path, capsys):
    _train(tiny_train, tmp_path / "run", 2)
    config = tmp_path / "eval.yaml"
    config.write_text("limit: 4\nstride: 1\n")
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--config", str(config)]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 4
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--config", str(config),
                      "--limit", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 3
    config.write_text("limmit: 4\n")
    assert eval_main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--config", str(config)]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error == [f"meta-eval: error: {config}: limmit: unknown field (known: limit, stride, domain, swap_demos, "
                     "swap_seed, device)"]


def test_a_run_directory_being_trained_is_refused_to_a_second_process(tiny_train, tmp_path, capsys):
    import subprocess
    import sys

    run = tmp_path / "run"
    _train(tiny_train, run, 2)
    # Another process holds the run's lock, as a meta-train still training it would.
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, sys, time; h = open(sys.argv[1], 'a+'); fcntl.flock(h, fcntl.LOCK_EX); "
        "h.truncate(0); h.write('4242\\n'); h.flush(); print('held', flush=True); time.sleep(60)"), str(run / ".lock")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = (run / "training_state.json").read_text()
        capsys.readouterr()
        assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 2
        err = capsys.readouterr().err
        assert "is being trained by another process (pid 4242)" in err and err.count("\n") == 1
        assert (run / "training_state.json").read_text() == before  # nothing written
    finally:
        holder.kill()
        holder.wait()
    # Once it is gone the run resumes.
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 0
    assert json.loads((run / "training_state.json").read_text())["step"] == 4


def test_a_new_run_that_fails_leaves_no_lock_and_can_be_retried(tiny_train, tmp_path, capsys):
    from learned.training.runs import LOCK_FILE, check_new_run_directory

    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_FILE).write_text("")  # rank 0 of a torchrun launch may hold it before the others check
    check_new_run_directory(run)
    # MIL validated on human demos is refused after the lock is taken: nothing stays behind.
    assert train_main(["--method", "mil", "--data", str(tiny_train), "--val", str(tiny_train), "--out", str(run),
                       "--iterations", "2", "--batch", "2", "--channels", "8"]) == 2
    assert "robot demo" in capsys.readouterr().err
    assert not (run / LOCK_FILE).exists()
    _train(tiny_train, run, 2)  # the same directory, a new run


def test_a_split_s_bins_are_labelled_for_attribute_supervision_and_pretraining_reads_them(tiny_train, tmp_path, capsys):
    from learned.data.task_data import TaskData

    data = TaskData.load(tiny_train)
    count = data.bin_attributes.shape[1]
    assert data.bin_cells["query"].shape == data.bin_cells["human"].shape == (len(data.queries), count)
    assert (data.bin_attributes[:, :, 0] >= 0).any(axis=1).all()  # every scene's bins have a known shape
    # The target bin's cell, taken at half the bin's height, is the query's target cell in most scenes.
    agree = [data.cell_index[i] in data.bin_cells["query"][i] for i in range(len(data.queries))]
    assert np.mean(agree) >= 0.5, agree
    # Each bin's centre pixel lies in its cell (attribute_reading "centre" reads it there).
    from perception.grid import cell_of_pixel
    for kind in ("query", "human"):
        for i, j in zip(*np.nonzero(data.bin_cells[kind] >= 0)):
            row, column = cell_of_pixel(data.bin_pixels[kind][i, j], data.resolution, data.resolution, data.grid_size)
            assert row * data.grid_size + column == data.bin_cells[kind][i, j]
        assert (data.bin_pixels[kind][data.bin_cells[kind] < 0] == -1).all()
    _train(tiny_train, tmp_path / "run", 2, ["--model-option", "attribute_supervision=1.0",
                                             "--pretrain-matching-steps", "2", "--pretrain-batch", "2"])
    config = json.loads((tmp_path / "run/config.json").read_text())
    assert config["model"]["attribute_supervision"] == 1.0 and config["train"]["pretrain_matching_steps"] == 2
    assert "attribute_classifier.weight" in load_file(str(tmp_path / "run/model.safetensors"))
    assert train_main(["--data", str(tiny_train), "--out", str(tmp_path / "streamed"), "--iterations", "1",
                       "--model-option", "attribute_supervision=1.0", "--loader-workers", "1"]) == 2
    assert "attribute_supervision reads each bin's labels" in capsys.readouterr().err


def test_the_attribute_readout_follows_a_run_s_reading_of_the_demo(tiny_train, tmp_path, capsys):
    readout = _bench_module("attribute_readout")
    _train(tiny_train, tmp_path / "run", 1, ["--model-option", "attribute_supervision=1.0",
                                             "--model-option", "arrival_supervision=1.0", "--model-option", "stem=full",
                                             "--pretrain-matching-steps", "1", "--pretrain-batch", "2"])
    out = tmp_path / "readout.json"
    assert readout.main(["--checkpoint", str(tmp_path / "run"), "--data", str(tiny_train), "--out", str(out)]) == 0
    (record,) = json.loads(out.read_text())["records"]
    assert record["pairs"] > 0 and record["attribute_supervision"] == 1.0
    for name in ("matching", "hue_matching", "arrival", "attended_matching", "adapted_matching", "head_on_bins", "shape",
                 "pattern", "shape_at_centre", "pattern_at_centre"):
        assert 0.0 <= record[f"{name}_accuracy"] <= 1.0, name
    assert readout.main(["--checkpoint", str(tmp_path / "missing"), "--data", str(tiny_train)]) == 2
    assert "attribute_readout:" in capsys.readouterr().err
    # The frozen-feature probes read the same run: every reading of both attributes.
    probes = _bench_module("probe_frozen_features")
    out = tmp_path / "probes.json"
    assert probes.main(["--checkpoint", str(tmp_path / "run"), "--train", str(tiny_train), "--test", str(tiny_train),
                        "--steps", "5", "--out", str(out)]) == 0
    records = json.loads(out.read_text())["records"]
    assert {(r["attribute"], r["reading"]) for r in records} == {
        (attribute, reading) for attribute in ("shape", "pattern") for reading in probes.READINGS}
    assert all(0.0 <= r["test_accuracy"] <= 1.0 and r["train_bins"] > 0 for r in records)
    assert probes.main(["--checkpoint", str(tmp_path / "missing"), "--train", str(tiny_train), "--test", str(tiny_train)]) == 2
    assert "probe_frozen_features:" in capsys.readouterr().err


def _bench_module(name: str):
    import importlib.util
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "bench"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location(name, bench / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(bench))
    return module


def test_robot_demo_fraction_mixes_robot_demos_into_a_human_trained_method(tiny_train, tmp_path, capsys, monkeypatch):
    from learned.training.train import TrainConfig, batch_domain
    from perception.errors import UserError

    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert batch_domain(TrainConfig.for_method("daml"), rng) == "human"
    assert rng.bit_generator.state == state  # without the option, the batches a run always drew
    assert batch_domain(TrainConfig.for_method("daml", robot_demo_fraction=1.0), rng) == "robot"
    drawn = [batch_domain(TrainConfig.for_method("daml", robot_demo_fraction=0.5), rng) for _ in range(400)]
    assert 150 < drawn.count("robot") < 250
    for bad in (-0.1, 1.5):
        with pytest.raises(UserError, match="robot_demo_fraction"):
            TrainConfig.for_method("daml", robot_demo_fraction=bad)
    with pytest.raises(UserError, match="support_domain is robot already"):
        TrainConfig.for_method("mil", robot_demo_fraction=0.5)
    # A run draws robot batches among its human ones.
    import learned.training.runs as runs
    drawn_domains = []

    def recording(data, rng, batch, domain, device):
        drawn_domains.append(domain)
        return sample_meta_batch(data, rng, batch, domain, device)

    sample_meta_batch = runs.sample_meta_batch
    monkeypatch.setattr(runs, "sample_meta_batch", recording)
    _train(tiny_train, tmp_path / "mixed", 6, ["--method", "daml", "--robot-demo-fraction", "0.5"])
    assert set(drawn_domains) == {"human", "robot"}, drawn_domains
    assert json.loads((tmp_path / "mixed/config.json").read_text())["train"]["robot_demo_fraction"] == 0.5
    assert train_main(["--data", str(tiny_train), "--out", str(tmp_path / "mil"), "--iterations", "1",
                       "--method", "mil", "--robot-demo-fraction", "0.5"]) == 2
    assert "already" in capsys.readouterr().err
    # A config file that sets MIL's support domain to human is refused too, as is streaming.
    config = tmp_path / "mil.yaml"
    config.write_text("method: mil\ntrain:\n  support_domain: human\n  robot_demo_fraction: 0.5\n")
    assert train_main(["--config", str(config), "--data", str(tiny_train), "--out", str(tmp_path / "mil2"),
                       "--iterations", "1"]) == 2
    assert "mil trains on robot demos" in capsys.readouterr().err
    assert train_main(["--data", str(tiny_train), "--out", str(tmp_path / "streamed"), "--iterations", "1",
                       "--method", "daml", "--robot-demo-fraction", "0.5", "--loader-workers", "1"]) == 2
    assert "loader_workers 0" in capsys.readouterr().err
