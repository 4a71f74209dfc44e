"""The fault-injection suite: mistakes a user can make, and faults, one or more tests for each
of the thirteen groups of issue 26 (its group number is in each test's docstring). A user's
mistake is one line and exit 2 (130 when interrupted), before any work where the input shows
it; a fault (a NaN loss, a dead worker) is one line and exit 1; nothing already finished is
lost. bench/fault_battery.py runs the same kinds of cases as separate processes and counts them."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from learned.cli.meta_eval import main as meta_eval
from learned.cli.meta_train import train_main
from learned.training.checkpoint import write_manifest
from stack.cli.make_demos import main as make_demos

TINY_RUN = ["--method", "daml", "--batch", "1", "--channels", "8", "--save-every", "1"]


def _error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _last_error_line(capsys) -> str:
    """The one error line after a training run's progress bar."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.strip().splitlines() if ": error: " in line]
    assert len(lines) == 1 and err.strip().endswith(lines[0]), err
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


def _kill_a_worker_once_a_part_is_written(process, out) -> float:
    """Waits until make-demos (`process`, writing `out`) has a part file on disk, kills one of
    its worker processes with SIGKILL and returns when it did (time.monotonic())."""
    import os
    import signal
    import subprocess
    import time
    from pathlib import Path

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
    killed = time.monotonic()
    os.kill(workers[0], signal.SIGKILL)
    return killed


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
    import subprocess

    out = tmp_path / "train.h5"
    process = subprocess.Popen(_make_demos_command(out, 6), cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    _kill_a_worker_once_a_part_is_written(process, out)
    parts = out.with_name(out.name + ".parts")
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


def _daml_run(train_file, run, iterations=1, extra=()):
    assert train_main([*TINY_RUN, "--data", str(train_file), "--out", str(run), "--iterations", str(iterations),
                       *extra]) == 0


def _flip_a_bit(path, offset=-64):
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))


# Group 1: a broken model does not drive the robot; a flipped bit is found.

def test_pick_to_bin_refuses_an_all_nan_checkpoint_naming_it(train_file, tmp_path, capsys, monkeypatch):
    """Group 1."""
    import stack.cli.pick_to_bin as cli

    run = tmp_path / "nan_run"
    assert train_main(["--data", str(train_file), "--out", str(run), "--iterations", "1", "--batch", "1",
                       "--channels", "8"]) == 0
    weights = load_file(str(run / "model.safetensors"))
    save_file({k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in weights.items()},
              str(run / "model.safetensors"))
    write_manifest(run, 1)
    capsys.readouterr()
    monkeypatch.setattr(cli, "run_episode", lambda *a, **k: pytest.fail("an episode ran"))
    assert cli.main(["--checkpoint", str(run), "--no-meshcat"]) == 2
    line = _error_line(capsys)
    assert str(run / "model.safetensors") in line and "non-finite" in line


@pytest.mark.parametrize("name", ["model.safetensors", "training_state.safetensors", "config.json"])
def test_a_flipped_bit_in_any_checkpoint_file_is_found_and_named(train_file, tmp_path, capsys, name):
    """Group 1: every file is checked against manifest.json's SHA-256 on load and on resume."""
    run = tmp_path / "run"
    _daml_run(train_file, run)
    _flip_a_bit(run / name, offset=-3)
    capsys.readouterr()
    assert train_main(["--out", str(run), "--resume", "--iterations", "2"]) == 2
    line = _last_error_line(capsys)
    assert f"{run / name}: its SHA-256 differs" in line


def test_the_shipped_checkpoints_carry_manifests_that_match():
    """Group 1: the shipped weights are the ones their manifests name."""
    from learned.training.checkpoint import SHIPPED_CHECKPOINTS, verify_checkpoint

    for directory in sorted(SHIPPED_CHECKPOINTS.iterdir()):
        manifest = verify_checkpoint(directory)
        assert manifest is not None and "model.safetensors" in manifest["files"], directory


# Group 2: zero and negative counts are refused, not read as the default.

@pytest.mark.parametrize("option, value", [("--iterations", "0"), ("--iterations", "-5"), ("--save-every", "0"),
                                           ("--batch", "0"), ("--validation-pairs", "0"), ("--lr", "0")])
def test_meta_train_refuses_out_of_range_counts(train_file, tmp_path, capsys, option, value):
    """Groups 2 and 7."""
    out = tmp_path / "r"
    assert train_main(["--data", str(train_file), "--out", str(out), option, value]) == 2
    assert "must be" in _error_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize("option", ["--batch", "--iterations", "--save-every"])
def test_train_colour_corrector_refuses_a_zero_count(train_file, tmp_path, capsys, option):
    """Groups 2 and 7."""
    from learned.cli.train_colour_corrector import main as train_corrector

    assert train_corrector(["--data", str(train_file), "--out", str(tmp_path / "c"), option, "0"]) == 2
    assert "must be" in _error_line(capsys)


# Group 3: a dead make-demos worker ends the run (the test of a real kill is below, with group 10).

def test_a_broken_worker_pool_names_the_unfinished_chunks(tmp_path):
    """Group 3, in-process: the pool breaking ends the run with WorkerDied naming the chunks."""
    import concurrent.futures
    import concurrent.futures.process

    from stack.benchmark.generate import WorkerDied, render_in_workers

    class BrokenPool:
        def __init__(self, **_):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *_):
            return False

        def submit(self, *_):
            future = concurrent.futures.Future()
            future.set_exception(concurrent.futures.process.BrokenProcessPool("a child died"))
            return future

    todo = [([], tmp_path / f"part_{k:06d}.h5", {}) for k in range(3)]
    with pytest.raises(WorkerDied, match=r"chunks not finished: part_000000\.h5, part_000001\.h5, part_000002\.h5"):
        render_in_workers(todo, 2, lambda n: None, executor_type=BrokenPool)


# Group 5: scenario files have upper bounds.

def _scenario_text(**changes):
    """three_bins.yaml with top-level fields replaced or extended."""
    import yaml

    from stack.sim.scenario import scenario_to_yaml_text
    from stack.benchmark.scenario_sampler import sample_scenario

    scenario = yaml.safe_load(scenario_to_yaml_text(sample_scenario(0)))
    for key, change in changes.items():
        scenario[key] = change(scenario[key]) if callable(change) else change
    return yaml.safe_dump(scenario)


def _with(mapping, **fields):
    return {**mapping, **fields}


@pytest.mark.parametrize("changes, says", [
    ({"camera": lambda c: _with(c, width=100000, height=100000)}, "'camera.width' is 100000 pixels; at most 1024"),
    ({"distractors": lambda d: d + [dict(d[0] if d else {}, x=0.3 + 0.001 * i) for i in range(2320)]},
     "'distractors' holds"),
    ({"object": lambda o: _with(o, mass=1e6)}, "'object.mass' is 1e+06 kg; at most 5"),
    ({"table_size": [0.2, 0.2]}, "'table_size[0]' is 0.2 m; it must lie in [0.5, 3]"),
    ({"table_size": [0.6, 0.6]}, "does not lie on the table"),
    ({"bins": lambda b: [_with(b[0], x=2.5)] + b[1:]}, "'bins[0]' does not lie on the table"),
    ({"bins": lambda b: [_with(b[0], x=0.0, y=0.0)] + b[1:]}, "'bins[0]' lies on the robot base"),
    ({"ur5_initial_positions": [0.0, -2.0, 4.0, -1.47, -1.5708, 0.0]},
     "'ur5_initial_positions[2]' (elbow_joint) is 4 rad; the URDF allows [-3.14159, 3.14159]"),
    ({"camera": lambda c: _with(c, eye=[0.4, 0.0, 1.4], target=[0.4, 0.0, 0.0])}, "straight below or above"),
])
def test_scenario_upper_bounds_are_one_line(tmp_path, capsys, changes, says):
    """Group 5: each bound names its field and the allowed range, before anything is built."""
    from stack.cli.pick_to_bin import main as pick_to_bin

    path = tmp_path / "s.yaml"
    path.write_text(_scenario_text(**changes))
    assert pick_to_bin(["--scenario", str(path), "--predictor", "oracle", "--no-meshcat"]) == 2
    assert says in _error_line(capsys)


def test_the_shipped_scenario_and_sampled_scenes_lie_within_the_bounds(scenario_seed0):
    """Group 5: the bounds leave the scenes the project uses alone."""
    from importlib.resources import files

    from stack.sim.scenario import load_scenario, validate_scenario

    validate_scenario(scenario_seed0)
    load_scenario(files("stack") / "scenarios" / "three_bins.yaml")


# Group 7: tracebacks on one-option mistakes; failed checkpoint writes.

def test_a_training_state_without_step_is_one_line(train_file, tmp_path, capsys):
    """Group 7: a hand-edited training_state.json (manifest rewritten to match) is refused."""
    run = tmp_path / "run"
    _daml_run(train_file, run)
    state = json.loads((run / "training_state.json").read_text())
    del state["step"]
    (run / "training_state.json").write_text(json.dumps(state))
    write_manifest(run, 1)
    capsys.readouterr()
    assert train_main(["--out", str(run), "--resume", "--iterations", "2"]) == 2
    assert _last_error_line(capsys).endswith("the training state does not fit this run (lacks 'step')")


def test_a_failed_checkpoint_write_is_one_line_and_keeps_the_last_checkpoint(train_file, tmp_path, capsys,
                                                                             monkeypatch):
    """Group 7: the disk fills up while the step-2 checkpoint is written; step 1's stays and resumes."""
    import errno

    import learned.training.checkpoint as checkpoint

    run = tmp_path / "run"
    _daml_run(train_file, run)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    real_save = checkpoint.save_file

    def disk_full(tensors, path):
        if path.endswith("training_state.safetensors.tmp"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real_save(tensors, path)

    monkeypatch.setattr(checkpoint, "save_file", disk_full)
    capsys.readouterr()
    assert train_main(["--out", str(run), "--resume", "--iterations", "2"]) == 2
    line = _last_error_line(capsys)
    assert "cannot write the checkpoint of step 2 (No space left on device)" in line and "unchanged" in line
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    monkeypatch.setattr(checkpoint, "save_file", real_save)
    assert train_main(["--out", str(run), "--resume", "--iterations", "2"]) == 0
    assert json.loads((run / "manifest.json").read_text())["step"] == 2


def test_a_save_cut_short_after_its_commit_is_completed_on_load(train_file, tmp_path):
    """Group 7: killed between the renames, the next load finishes the save it committed."""
    import os

    from learned.training.checkpoint import PENDING_MANIFEST_FILE, verify_checkpoint

    run = tmp_path / "run"
    _daml_run(train_file, run, 2)
    manifest = json.loads((run / "manifest.json").read_text())
    # As the save would leave it: the pending manifest and one file not yet renamed.
    os.replace(run / "manifest.json", run / PENDING_MANIFEST_FILE)
    os.replace(run / "model.safetensors", run / "model.safetensors.tmp")
    assert verify_checkpoint(run) == manifest
    assert (run / "model.safetensors").is_file() and not (run / PENDING_MANIFEST_FILE).exists()


def test_an_internal_bug_keeps_its_traceback(train_file, tmp_path, monkeypatch):
    """Only UserError is a one-line exit 2: a ValueError from a fault of the code propagates."""
    import learned.training.train as train

    def bug(*_, **__):
        raise ValueError("an internal bug")

    monkeypatch.setattr(train, "meta_loss", bug)
    with pytest.raises(ValueError, match="an internal bug"):
        train_main([*TINY_RUN, "--data", str(train_file), "--out", str(tmp_path / "r"), "--iterations", "1"])


# Group 8: a resume cannot mix steps; it is bit-identical to a run never interrupted.

def test_a_resume_refuses_weights_and_state_of_different_steps(train_file, tmp_path, capsys):
    """Group 8: step-3 weights beside step-1 training state."""
    import shutil

    run = tmp_path / "run"
    _daml_run(train_file, run, 1)
    kept = {name: (run / name).read_bytes() for name in ("training_state.json", "training_state.safetensors")}
    assert train_main(["--out", str(run), "--resume", "--iterations", "3"]) == 0
    for name, data in kept.items():
        (run / name).write_bytes(data)
    capsys.readouterr()
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 2
    line = _last_error_line(capsys)
    assert "training_state" in line and "SHA-256 differs" in line and "step 3" in line
    shutil.rmtree(run)


@pytest.mark.slow
def test_a_resumed_run_is_bit_identical_to_one_never_interrupted(train_file, tmp_path):
    """Group 8: weights, optimizer state and both RNG states; the default method loads the
    shipped colour corrector on its first step, which once moved the torch RNG."""
    common = ["--data", str(train_file), "--val", str(train_file), "--batch", "1", "--channels", "8",
              "--save-every", "2", "--validation-pairs", "1", "--enhance-images"]
    assert train_main([*common, "--out", str(tmp_path / "straight"), "--iterations", "4"]) == 0
    assert train_main([*common, "--out", str(tmp_path / "pieces"), "--iterations", "2"]) == 0
    assert train_main(["--out", str(tmp_path / "pieces"), "--resume", "--iterations", "4"]) == 0
    for name in ("model.safetensors", "training_state.safetensors"):
        straight, pieces = (load_file(str(tmp_path / run / name)) for run in ("straight", "pieces"))
        assert straight.keys() == pieces.keys()
        assert [k for k in straight if not torch.equal(straight[k], pieces[k])] == [], name
    straight, pieces = (json.loads((tmp_path / run / "training_state.json").read_text())
                        for run in ("straight", "pieces"))
    assert straight == pieces


@pytest.mark.slow
def test_tensorboard_holds_each_step_once_after_a_replay(train_file, tmp_path):
    """Group 8: a run killed after logging steps 3-4 but before their checkpoint replays them."""
    import shutil

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    _daml_run(train_file, run, 2)
    saved = tmp_path / "step2"
    saved.mkdir()
    for path in run.iterdir():
        if path.is_file():
            shutil.copy(path, saved / path.name)
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 0
    for path in saved.iterdir():  # back to the step-2 checkpoint, steps 3-4 logged
        shutil.copy(path, run / path.name)
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 0
    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    assert [event.step for event in events.Scalars("loss/outer")] == [1, 2, 3, 4]


def test_a_nan_loss_stops_training_naming_its_step_and_keeps_the_last_checkpoint(train_file, tmp_path, capsys,
                                                                                monkeypatch):
    """Group 8 (integrity): the loss of step 3 is NaN; exit 1, and step 2's checkpoint still resumes."""
    import learned.training.train as train

    run = tmp_path / "run"
    _daml_run(train_file, run, 2)
    before = (run / "model.safetensors").read_bytes()
    real_loss, calls = train.meta_loss, []

    def nan_on_first_call(*args, **kwargs):
        calls.append(1)
        loss = real_loss(*args, **kwargs)
        return loss * float("nan") if len(calls) == 1 else loss

    monkeypatch.setattr(train, "meta_loss", nan_on_first_call)
    capsys.readouterr()
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 1
    line = _last_error_line(capsys)
    assert "the loss is nan at step 3: training stopped" in line and "keeps the checkpoint of step 2" in line
    assert (run / "model.safetensors").read_bytes() == before
    assert train_main(["--out", str(run), "--resume", "--iterations", "4"]) == 0


# Group 10: the lock on --out, and corrupt parts.

def _make_demos_args(out, tasks=1):
    return ["--split", "train", "--tasks", str(tasks), "--scenes-per-task", "2", "--resolution", "32",
            "--out", str(out), "--workers", "1", "--chunk", "1"]


def test_a_second_make_demos_on_the_same_out_is_refused_in_one_line(tmp_path, capsys):
    """Group 10: the lock is held (by this process, as another make-demos would hold it)."""
    import os

    from stack.benchmark.generate import output_lock

    out = tmp_path / "t.h5"
    with output_lock(out):
        assert make_demos(_make_demos_args(out)) == 2
        line = _error_line(capsys)
    assert f"is being written by another make-demos (pid {os.getpid()}" in line
    assert not out.exists() and not (tmp_path / "t.h5.parts").exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    """Group 10: the lock file of a process that died (kill -9) holds no lock."""
    out = tmp_path / "t.h5"
    (tmp_path / "t.h5.lock").write_text("999999\n")
    assert make_demos(_make_demos_args(out)) == 0
    assert out.is_file() and not (tmp_path / "t.h5.lock").exists()


@pytest.mark.slow
def test_a_corrupt_part_is_named_and_rendered_again(tmp_path, capsys, monkeypatch):
    """Groups 10 and 12: a run stopped before its merge leaves parts; one gets a flipped bit;
    the rerun names it, renders it again, and ends with the file a clean run writes."""
    import stack.benchmark.generate as generate

    clean = tmp_path / "clean" / "t.h5"
    assert make_demos(_make_demos_args(clean)) == 0
    out = tmp_path / "t.h5"

    def stop(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(generate, "merge_files", stop)
    assert make_demos(_make_demos_args(out)) == 130
    monkeypatch.undo()
    part = tmp_path / "t.h5.parts" / "part_000001.h5"
    _flip_a_bit(part, offset=len(part.read_bytes()) // 2)
    capsys.readouterr()
    assert make_demos(_make_demos_args(out)) == 0
    assert f"{part} is corrupt" in capsys.readouterr().out
    assert out.read_bytes() == clean.read_bytes()


@pytest.mark.slow
def test_a_killed_worker_ends_make_demos_within_30_s_and_the_rerun_equals_a_clean_run(tmp_path):
    """Groups 3 and 10 (the issue's done-when): kill -9 of one worker."""
    import subprocess
    import time

    clean = tmp_path / "clean" / "train.h5"
    clean.parent.mkdir()
    subprocess.run(_make_demos_command(clean, 6), cwd=tmp_path, check=True, capture_output=True, timeout=600)
    out = tmp_path / "train.h5"
    process = subprocess.Popen(_make_demos_command(out, 6), cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    killed = _kill_a_worker_once_a_part_is_written(process, out)
    _, err = process.communicate(timeout=120)
    took = time.monotonic() - killed
    if process.returncode == 0:
        pytest.skip("the run finished before the worker was killed")
    assert process.returncode == 1 and took < 30, (process.returncode, took)
    assert "chunks not finished: part_" in err and "Traceback" not in err
    subprocess.run(_make_demos_command(out, 6), cwd=tmp_path, check=True, capture_output=True, timeout=600)
    assert out.read_bytes() == clean.read_bytes()


# Group 11: --predictor module:Class is checked before it is called.

@pytest.mark.parametrize("name, says", [("os:abort", "not a GoalPredictor subclass"),
                                        ("learned.predictors.interface:GoalPredictor", "abstract")])
def test_an_outside_predictor_is_checked_before_it_is_called(capsys, name, says):
    """Group 11."""
    from stack.cli.pick_to_bin import main as pick_to_bin

    assert pick_to_bin(["--predictor", name, "--no-meshcat"]) == 2
    assert says in _error_line(capsys)


# Group 12: vague messages.

def test_a_checkpoint_with_a_resolution_of_the_wrong_type_is_one_line(train_file, tmp_path, capsys):
    """Group 12."""
    run = tmp_path / "run"
    _daml_run(train_file, run)
    config = json.loads((run / "config.json").read_text())
    config["model"]["resolution"] = "sixty-four"
    (run / "config.json").write_text(json.dumps(config))
    write_manifest(run, 1)
    capsys.readouterr()
    assert meta_eval(["--checkpoint", str(run), "--data", str(train_file)]) == 2
    line = _error_line(capsys)
    assert str(run) in line and "resolution" in line


# Group 13: Ctrl+C.

def test_a_second_ctrl_c_while_the_finished_episodes_are_written_stops_at_once(capsys, monkeypatch):
    """Group 13: a real SIGINT during the second episode; while the first is reported, SIGINT is
    the system's default (a second Ctrl+C ends the process at once); the caller's handler is
    back when pick-to-bin returns."""
    import os
    import signal
    import types

    import stack.cli.pick_to_bin as cli

    finished = types.SimpleNamespace(success=True, failure_reason=None, goal_W=None, target_bin=0, seed=0,
                                     planning_time_s=0.0, simulated_time_s=0.0, state="privileged",
                                     object_position_error_cm=None, object_yaw_error_deg=None,
                                     perception_time_s=None, files={})
    calls, seen = [], []

    def episode(*_, **__):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return finished

    monkeypatch.setattr(cli, "run_episode", episode)
    monkeypatch.setattr(cli, "_report", lambda *a, **k: seen.append(signal.getsignal(signal.SIGINT)))
    before = signal.getsignal(signal.SIGINT)
    assert cli.main(["--predictor", "oracle", "--no-meshcat", "--episodes", "3"]) == 130
    assert seen == [signal.SIG_DFL]
    assert "interrupted after 1 of 3 episodes (Ctrl+C again stops at once)" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is before
