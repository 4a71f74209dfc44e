"""make-demos --shard K/N and --merge: shards of a split merged equal the unsharded file (the
same episodes, attributes and dataset bytes); bad shards are one line, exit 2, nothing written."""

import h5py
import numpy as np
import pytest

from stack.benchmark.generate import parse_shard, shard_jobs
from stack.cli.make_demos import main as make_demos

SPLIT = ["--split", "train", "--tasks", "1", "--scenes-per-task", "3", "--resolution", "32", "--workers", "1",
         "--chunk", "1"]


def content(path) -> dict:
    """Every attribute and every dataset's dtype, shape and bytes, by HDF5 path."""
    with h5py.File(path, "r") as file:
        found = {"/": dict(path_attrs(file))}

        def visit(name, item):
            if isinstance(item, h5py.Dataset):
                found[name] = (item.dtype.str, item.shape, item[()].tobytes(), dict(path_attrs(item)))
            else:
                found[name] = dict(path_attrs(item))
        file.visititems(visit)
    return found


def path_attrs(item):
    for key, value in item.attrs.items():
        yield key, value.tobytes() if isinstance(value, np.ndarray) else value


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shards")
    assert make_demos([*SPLIT, "--out", str(folder / "whole.h5")]) == 0
    for k in (0, 1):
        assert make_demos([*SPLIT, "--shard", f"{k}/2", "--out", str(folder / f"shard{k}.h5")]) == 0
    return folder


def test_merged_shards_equal_the_unsharded_split(shards):
    # Given in any order.
    assert make_demos(["--merge", str(shards / "shard1.h5"), str(shards / "shard0.h5"), "--out",
                       str(shards / "merged.h5")]) == 0
    whole, merged = content(shards / "whole.h5"), content(shards / "merged.h5")
    assert whole.keys() == merged.keys() and whole == merged
    with h5py.File(shards / "shard0.h5") as first, h5py.File(shards / "shard1.h5") as second:
        assert first.attrs["shard"] == "0/2" and len(first["episodes"]) + len(second["episodes"]) == 3


def test_shards_cover_the_split_once_in_order():
    jobs = list(range(10))
    for count in (1, 3, 4, 10, 12):
        assert [j for k in range(count) for j in shard_jobs(jobs, k, count)] == jobs
    assert parse_shard("2/5") == (2, 5)


@pytest.mark.parametrize("argv, message", [
    (["--shard", "2/2"], "must lie in 0..N-1"),
    (["--shard", "x"], "expected K/N"),
])
def test_a_bad_shard_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    assert make_demos([*SPLIT, *argv, "--out", str(tmp_path / "s.h5")]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and "\n" not in error
    assert not list(tmp_path.iterdir())


def test_merging_bad_shards_is_one_line_and_exit_2(shards, tmp_path, capsys):
    other = tmp_path / "other.h5"
    with h5py.File(shards / "shard1.h5") as source, h5py.File(other, "w") as copy:
        for key, value in source.attrs.items():
            copy.attrs[key] = value
        copy.attrs["seed"] = 9
    cases = [([shards / "shard0.h5", other], "different settings (seed)"),
             ([shards / "shard0.h5"], "shards 1/2 are missing"),
             ([shards / "shard0.h5", shards / "shard0.h5"], "given twice"),
             ([shards / "whole.h5"], "not a shard")]
    for files, message in cases:
        assert make_demos(["--merge", *map(str, files), "--out", str(tmp_path / "m.h5")]) == 2
        error = capsys.readouterr().err.strip()
        assert message in error and "\n" not in error, error
        assert not (tmp_path / "m.h5").exists()
