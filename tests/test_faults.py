"""Mistakes a user can make, and faults: one line, exit 2 (130 when interrupted), before any work
where the input shows it, and nothing already finished is lost."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from learned.cli.meta_eval import main as meta_eval
from learned.cli.meta_train import train_main
from learned.training.checkpoint import write_manifest
from stack.cli.make_demos import main as make_demos


def _error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("option, value, says", [("--tasks", "0", "--tasks must be at least 1"),
                                                  ("--scenes-per-task", "1", "--scenes-per-task must be at least 2"),
                                                  ("--chunk", "0", "--chunk must be at least 1"),
                                                  ("--seed", "-1", "--seed must lie in")])
def test_make_demos_refuses_out_of_range_counts_before_any_work(tmp_path, capsys, option, value, says):
    out = tmp_path / "t.h5"
    assert make_demos(["--split", "test1", "--tasks", "1", "--resolution", "32", "--out", str(out),
                       option, value]) == 2
    assert says in _error_line(capsys)
    assert not out.exists() and not (tmp_path / "t.h5.parts").exists()


def test_a_checkpoint_with_non_finite_weights_is_refused(train_file, tmp_path, capsys):
    run = tmp_path / "run"
    assert train_main(["--method", "daml", "--data", str(train_file), "--out", str(run), "--iterations", "1",
                       "--batch", "1", "--channels", "8", "--save-every", "1"]) == 0
    weights = load_file(str(run / "model.safetensors"))
    name = next(k for k, v in weights.items() if v.is_floating_point())
    weights[name] = torch.full_like(weights[name], float("nan"))
    save_file(weights, str(run / "model.safetensors"))
    write_manifest(run, 1)  # a broken model saved as a whole, not a corrupt file
    capsys.readouterr()
    assert meta_eval(["--checkpoint", str(run), "--data", str(train_file)]) == 2
    assert "non-finite" in _error_line(capsys)


def test_pick_to_bin_checks_its_outputs_before_the_first_episode(tmp_path, capsys, monkeypatch):
    import stack.cli.pick_to_bin as cli

    monkeypatch.setattr(cli, "run_episode", lambda *a, **k: pytest.fail("an episode ran"))
    assert cli.main(["--predictor", "oracle", "--no-meshcat", "--json", str(tmp_path)]) == 2
    assert "is a directory" in _error_line(capsys)


def test_an_interrupted_batch_keeps_its_finished_episodes(tmp_path, capsys, monkeypatch):
    import stack.cli.pick_to_bin as cli

    real = cli.run_episode
    calls = []

    def interrupted_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cli, "run_episode", interrupted_second)
    out = tmp_path / "sub" / "r.json"
    assert cli.main(["--predictor", "oracle", "--no-meshcat", "--episodes", "3", "--json", str(out)]) == 130
    assert "interrupted after 1 of 3 episodes" in capsys.readouterr().err
    document = json.loads(out.read_text())
    assert len(document["records"]) == 1 and document["settings"]["episodes_asked"] == 3


def test_one_option_mistakes_are_one_line(tmp_path, capsys, train_file, test1_file):
    from stack.cli.pick_to_bin import main as pick_to_bin

    assert train_main(["--data", str(train_file), "--out", str(tmp_path / "r"), "--model-option", "num_heads=abc"]) == 2
    assert _error_line(capsys).endswith("num_heads is an int")
    listed = tmp_path / "listed"
    listed.mkdir()
    (listed / "config.json").write_text("[1, 2]")
    assert meta_eval(["--checkpoint", str(listed), "--data", str(test1_file)]) == 2
    assert "expected a JSON object" in _error_line(capsys)
    empty = tmp_path / "empty.yaml"
    empty.write_text("\n")
    assert pick_to_bin(["--scenario", str(empty), "--no-meshcat"]) == 2
    assert _error_line(capsys).endswith("the scenario file is empty")
    run = tmp_path / "daml"
    assert train_main(["--method", "daml", "--data", str(train_file), "--out", str(run), "--iterations", "1",
                       "--batch", "1", "--channels", "8", "--save-every", "1"]) == 0
    capsys.readouterr()
    assert meta_eval(["--checkpoint", str(run), "--data", str(test1_file), "--domain", "robot"]) == 2
    assert "holds no robot demos" in _error_line(capsys)


@pytest.mark.parametrize("corrupt, says", [
    (lambda f, e: f["episodes"][e]["target_centre_W"].__setitem__(0, float("nan")), "'target_centre_W' holds non-finite"),
    (lambda f, e: f["episodes"][e].attrs.__setitem__("target_index", 99), "'target_index' is 99"),
    (lambda f, e: f["episodes"][e]["grid_cell"].__setitem__(slice(None), [99, -5]), "'grid_cell' is [99, -5]"),
    (lambda f, e: f.attrs.__setitem__("resolution", 20000), "'resolution' is 20000 px"),
])
def test_dataset_values_are_checked(test1_file, tmp_path, capsys, corrupt, says):
    import shutil

    import h5py

    from learned.data.dataset import DatasetError, open_dataset
    from stack.cli.eval_offline import main as eval_offline

    broken = tmp_path / "broken.h5"
    shutil.copy(test1_file, broken)
    with h5py.File(broken, "a") as file:
        corrupt(file, sorted(file["episodes"])[0])
    with pytest.raises(DatasetError, match=r"broken\.h5"):
        with open_dataset(broken) as dataset:
            [dataset.episode(i) for i in range(len(dataset))]
    assert eval_offline(["--predictor", "oracle", "--data", str(broken)]) == 2
    assert says in _error_line(capsys)


def _make_demos_command(out, tasks):
    import sys
    from pathlib import Path

    return [str(Path(sys.executable).with_name("make-demos")), "--split", "train", "--tasks", str(tasks),
            "--scenes-per-task", "2", "--resolution", "32", "--out", str(out), "--workers", "2", "--chunk", "1"]


def test_make_demos_workers_do_not_import_from_the_working_directory(tmp_path):
    """A `multiprocessing/` package in the working directory would shadow the standard library
    in every spawned worker; the workers never look there."""
    import subprocess

    shadow = tmp_path / "multiprocessing"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("raise SystemExit('the working directory was imported')\n")
    result = subprocess.run(_make_demos_command(tmp_path / "train.h5", 2), cwd=tmp_path, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "train.h5").is_file()


def test_a_dead_make_demos_worker_ends_the_run_and_the_parts_stay(tmp_path):
    """One worker is killed mid-run: the run ends with one line and exit 1 instead of hanging,
    and the parts already written stay for the rerun."""
    import os
    import signal
    import subprocess
    import time
    from pathlib import Path

    out = tmp_path / "train.h5"
    process = subprocess.Popen(_make_demos_command(out, 6), cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    parts = out.with_name(out.name + ".parts")
    for _ in range(600):  # poll until the first part is on disk (at most 600 polls 0.2 s apart)
        if parts.is_dir() and list(parts.glob("part_*.h5")):
            break
        assert process.poll() is None, process.communicate()
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True, text=True).stdout.split()
    workers = [int(pid) for pid in children
               if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")]
    assert workers, "no worker process found"
    os.kill(workers[0], signal.SIGKILL)
    try:
        _, err = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail("make-demos hung after a worker died")
    if process.returncode == 0:
        pytest.skip("the run finished before the worker was killed")
    assert process.returncode == 1
    assert "a worker process died" in err and "Traceback" not in err
    assert list(parts.glob("part_*.h5"))  # kept for the rerun
