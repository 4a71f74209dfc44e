"""Meta-training on several ranks (learned.training.distributed): the meta-gradient of 2 ranks
x 4 tasks equals 1 rank x 8 tasks; torchrun runs meta-train and its checkpoint resumes; bad
launches are one line, exit 2."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from learned.cli.meta_train import train_main
from learned.training.distributed import DistributedError, World, launched_world

HELPER = Path(__file__).parent / "helpers" / "distributed_gradient.py"
RUNS = ["daml:loop", "daml:vmap", "tar-mil:auto", "tecnets:auto"]


def _environment():
    # One thread a rank; the installed package, not the checkout, on the import path.
    return {**{k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")},
            "OMP_NUM_THREADS": "1", "PYTHONSAFEPATH": "1"}


def _torchrun(ranks: int, *args) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(ranks), *args]


def test_two_ranks_of_four_tasks_give_the_meta_gradient_of_one_rank_of_eight(tmp_path):
    one, two = tmp_path / "one.safetensors", tmp_path / "two.safetensors"
    subprocess.run([sys.executable, str(HELPER), str(one), "8", *RUNS], check=True, env=_environment(), timeout=300)
    subprocess.run(_torchrun(2, str(HELPER), str(two), "8", *RUNS), check=True, env=_environment(), timeout=300,
                   capture_output=True)
    single, split = load_file(str(one)), load_file(str(two))
    assert single.keys() == split.keys()
    for run in RUNS:
        names = [k for k in single if k.startswith(run + "/") and not k.endswith("/loss")]
        flat_single = torch.cat([single[k].flatten() for k in names])
        flat_split = torch.cat([split[k].flatten() for k in names])
        assert flat_single.abs().max() > 0
        # Float tolerance: the ranks sum their halves in another order than one process.
        assert (flat_single - flat_split).abs().max() <= 1e-5 * flat_single.abs().max(), run
        torch.testing.assert_close(single[f"{run}/loss"], split[f"{run}/loss"], rtol=1e-6, atol=1e-7)


@pytest.mark.slow
def test_torchrun_meta_train_finishes_and_resumes_exactly(tiny_train, tmp_path):
    data = tiny_train
    meta_train = [str(Path(sys.executable).with_name("meta-train"))]
    common = ["--method", "daml", "--data", str(data), "--batch", "4", "--channels", "8", "--save-every", "2",
              "--seed", "3"]
    run = lambda *args: subprocess.run(_torchrun(2, *meta_train, *args), check=True, env=_environment(),
                                       timeout=300, capture_output=True)
    run(*common, "--iterations", "4", "--out", str(tmp_path / "straight"))
    run(*common, "--iterations", "2", "--out", str(tmp_path / "pieces"))
    run("--out", str(tmp_path / "pieces"), "--resume", "--iterations", "4")
    straight = load_file(str(tmp_path / "straight/model.safetensors"))
    pieces = load_file(str(tmp_path / "pieces/model.safetensors"))
    for name in straight:
        torch.testing.assert_close(straight[name], pieces[name], rtol=0, atol=0)


def test_the_world_comes_from_torchruns_environment():
    assert launched_world({}) == World(0, 1, 0)
    world = launched_world({"WORLD_SIZE": "2", "RANK": "1", "LOCAL_RANK": "1", "MASTER_ADDR": "h", "MASTER_PORT": "1"})
    assert world == World(1, 2, 1) and world.tasks(8) == slice(4, 8)
    with pytest.raises(DistributedError, match="no rendezvous"):
        launched_world({"WORLD_SIZE": "2", "RANK": "0"})
    with pytest.raises(DistributedError, match="does not split"):
        world.tasks(7)


@pytest.mark.parametrize("environment, message", [
    ({"WORLD_SIZE": "2", "RANK": "0"}, "no rendezvous"),
    ({"WORLD_SIZE": "2", "RANK": "0", "MASTER_ADDR": "localhost", "MASTER_PORT": "1"}, "does not split"),
])
def test_bad_launches_are_one_line_and_exit_2(tmp_path, monkeypatch, capsys, environment, message):
    for name, value in environment.items():
        monkeypatch.setenv(name, value)
    data = tmp_path / "missing.h5"
    code = train_main(["--method", "daml", "--data", str(data), "--out", str(tmp_path / "run"), "--batch", "3"])
    error = capsys.readouterr().err.strip()
    assert code == 2 and message in error and "\n" not in error
    assert not (tmp_path / "run").exists()


def test_a_rank_s_share_of_a_meta_batch_keeps_its_tasks_bin_labels():
    from learned.data.task_data import random_meta_batch
    from learned.training.distributed import batch_part

    batch = random_meta_batch(4, 32, seed=0)
    part = batch_part(batch, slice(2, 4))
    for name in ("query_cells", "query_attributes", "support_cells", "support_attributes", "query_pixels", "support_pixels"):
        assert torch.equal(getattr(part.bins, name), getattr(batch.bins, name)[2:4]), name
