"""Generating a split of the demonstration benchmark, resumably.

Work is cut into chunks of scenes; each worker process renders a chunk and writes it as its
own part file (temporary file, then rename), so an interrupted run resumes from the parts
already on disk and never leaves a half-written one. Each part has its SHA-256 beside it
(`part_NNNNNN.h5.sha256`, written before the part is renamed into place); a rerun checks every
part against it and renders a corrupt one again. The parts are merged at the end.

A lock on `OUT.lock` (an advisory lock, released by the system when its process ends, however
it ends) keeps a second make-demos from writing the same `--out`.
"""

from __future__ import annotations

import collections
import colorsys
import concurrent.futures
import concurrent.futures.process
import dataclasses
import hashlib
import json
import multiprocessing
import os
import shutil
from pathlib import Path

import numpy as np

from learned.data.dataset import SCHEMA_VERSION, merge_files, open_dataset, write_episodes
from perception.grid import GRID_SIZE
from stack.benchmark.demo_dataset import jobs_for, render_job, split_spec
from stack.benchmark.tasks import hue_distance
from perception.errors import UserError
from perception.file_lock import held_lock

MANIFEST = "manifest.json"


def generate_split(split_name: str, out: Path, tasks: int | None = None, scenes_per_task: int | None = None,
                   resolution: int = 128, seed: int = 0, workers: int = 1, chunk: int = 8,
                   track: str = "paper", shard: tuple[int, int] | None = None) -> Path:
    """Renders a split of a track into `out` (HDF5), resumably; returns `out`. An `out`
    already complete with the same settings is left as it is. With `shard` (K, N), only shard
    K of N of the split's scenes (shard_jobs), for merge_shards to join."""
    split = split_spec(track, split_name)
    split = dataclasses.replace(
        split,
        num_tasks=split.num_tasks if tasks is None else tasks,
        scenes_per_task=split.scenes_per_task if scenes_per_task is None else scenes_per_task,
    )
    if split.num_tasks < 1:
        raise UserError(f"--tasks must be at least 1, got {split.num_tasks}")
    least = 1 if split.support_domain is None else 2
    if split.scenes_per_task < least:
        raise UserError(f"--scenes-per-task must be at least {least} in a {split.name} split, got {split.scenes_per_task}")
    if not 32 <= resolution <= 512:
        raise UserError(f"--resolution must lie in [32, 512] px, got {resolution}")
    if not 0 <= seed < 2**32:
        raise UserError(f"--seed must lie in [0, 2**32), got {seed}")
    if workers < 1 or chunk < 1:
        raise UserError(f"--workers and --chunk must be at least 1, got {workers} and {chunk}")
    out = Path(out)
    if out.is_dir():
        raise UserError(f"--out {out} is a directory; name the .h5 file to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        return _generate_locked(split, out, resolution, seed, workers, chunk, shard)


def _generate_locked(split, out: Path, resolution: int, seed: int, workers: int, chunk: int,
                     shard: tuple[int, int] | None) -> Path:
    from tqdm import tqdm

    file_attrs = {
        "schema_version": SCHEMA_VERSION,
        "track": split.track,
        "split": split.name,
        "resolution": resolution,
        "grid_size": GRID_SIZE,
        "seed": seed,
        "num_tasks": split.num_tasks,
        "scenes_per_task": split.scenes_per_task,
    }
    if shard is not None:
        check_shard(*shard)
        file_attrs[SHARD_ATTR] = f"{shard[0]}/{shard[1]}"
    if out.is_file():
        with open_dataset(out) as existing:
            if existing.attrs == file_attrs:
                print(f"{out} is already complete ({len(existing)} episodes)")
                return out
        raise UserError(f"{out} exists with other settings; remove it or choose another --out")
    parts_dir = out.with_name(out.name + ".parts")
    parts_dir.mkdir(parents=True, exist_ok=True)
    manifest = parts_dir / MANIFEST
    if manifest.is_file() and _read_json(manifest) != file_attrs:
        raise UserError(f"{parts_dir} holds parts made with other settings; remove it to start over")
    manifest.write_text(json.dumps(file_attrs))

    jobs = jobs_for(split, seed, resolution)
    if shard is not None:
        jobs = shard_jobs(jobs, *shard)
    chunks = [jobs[i : i + chunk] for i in range(0, len(jobs), chunk)]
    part_paths = [parts_dir / f"part_{k:06d}.h5" for k in range(len(chunks))]
    for path in part_paths:
        if path.is_file() and not part_is_intact(path):
            print(f"{path} is corrupt (its SHA-256 differs from {path.name}.sha256, or that is missing); "
                  f"rendering it again")
            path.unlink()
    todo = [(chunk, path, file_attrs) for chunk, path in zip(chunks, part_paths) if not path.is_file()]
    done_scenes = len(jobs) - sum(len(chunk) for chunk, _, _ in todo)
    if done_scenes:
        print(f"resuming: {done_scenes} of {len(jobs)} scenes already on disk")
    with tqdm(total=len(jobs), initial=done_scenes, desc=f"{split.track} {split.name} scenes", unit="scene") as progress:
        if workers > 1 and len(todo) > 1:
            render_in_workers(todo, workers, progress.update)
        else:
            for item in todo:
                progress.update(_render_chunk(item))
    merge_files(part_paths, out, file_attrs)
    shutil.rmtree(parts_dir)
    with open_dataset(out) as dataset:
        print(f"wrote {out}: {len(dataset)} episodes, {split.num_tasks} tasks")
    return out


# The file attribute of a shard: "K/N". A merged file has none, as one machine's output.
SHARD_ATTR = "shard"


def check_shard(index: int, count: int) -> None:
    if count < 1 or not 0 <= index < count:
        raise UserError(f"--shard {index}/{count}: the shard index K of K/N must lie in 0..N-1 (N at least 1)")


def parse_shard(text: str) -> tuple[int, int]:
    """ "K/N" -> (K, N), checked."""
    index, separator, count = text.partition("/")
    try:
        shard = int(index), int(count)
    except ValueError:
        raise UserError(f"--shard {text!r}: expected K/N, e.g. 0/4") from None
    if not separator:
        raise UserError(f"--shard {text!r}: expected K/N, e.g. 0/4")
    check_shard(*shard)
    return shard


def shard_jobs(jobs: list, index: int, count: int) -> list:
    """Shard `index` of `count`: a contiguous run of the split's scenes, the runs of all
    shards in order being the whole split (sizes differ by at most one)."""
    check_shard(index, count)
    return jobs[index * len(jobs) // count : (index + 1) * len(jobs) // count]


def merge_shards(shards: list[Path], out: Path) -> Path:
    """Joins the shard files 0/N .. N-1/N of one split's settings, given in any order, into
    `out`: the same episodes, with the same bytes, as one machine's `generate_split` writes.
    Shards of other settings, a missing or repeated shard, or an existing `out` are a
    ValueError before anything is written."""
    import h5py

    out = Path(out)
    if out.exists():
        raise UserError(f"--merge {out} exists; remove it or name another file")
    settings, numbers = None, {}
    for path in map(Path, shards):
        if not path.is_file():
            raise UserError(f"{path}: no such shard file")
        try:
            with h5py.File(path, "r") as file:
                attrs = {key: _plain_attr(value) for key, value in file.attrs.items()}
        except OSError as error:
            raise UserError(f"{path}: not a readable HDF5 file ({error})") from None
        if SHARD_ATTR not in attrs:
            raise UserError(f"{path} is not a shard (no '{SHARD_ATTR}' attribute): make it with make-demos --shard K/N")
        index, count = parse_shard(attrs.pop(SHARD_ATTR))
        if settings is None:
            settings, first, total = attrs, path, count
        elif attrs != settings or count != total:
            differing = sorted(k for k in set(attrs) | set(settings) if attrs.get(k) != settings.get(k))
            raise UserError(f"{path} and {first} are shards of different settings "
                             f"({', '.join(differing) or f'{count} against {total} shards'})")
        if index in numbers:
            raise UserError(f"shard {index}/{count} given twice: {numbers[index]} and {path}")
        numbers[index] = path
    if settings is None:
        raise UserError("--merge needs the shard files to join")
    missing = sorted(set(range(total)) - set(numbers))
    if missing:
        raise UserError(f"shards {', '.join(f'{k}/{total}' for k in missing)} are missing")
    merge_files([numbers[k] for k in range(total)], out, settings)
    with open_dataset(out) as dataset:
        print(f"wrote {out}: {len(dataset)} episodes from {total} shards")
    return out


def _plain_attr(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


class WorkerDied(RuntimeError):
    """A worker process ended without finishing its chunk (killed, or out of memory)."""


def render_in_workers(todo: list, workers: int, done, executor_type=None) -> None:
    """Renders the chunks of `todo` in `workers` spawned processes, calling done(scenes) as each
    finishes. A worker that dies ends the run with WorkerDied instead of a hang; the parts
    already written stay, so the same command resumes. The workers do not put the working
    directory on their import path (PYTHONSAFEPATH), so a folder there cannot shadow a module."""
    executor_type = executor_type or concurrent.futures.ProcessPoolExecutor
    safe_path = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"  # read by the workers as they start
    try:
        _render_all(todo, workers, done, executor_type)
    finally:
        if safe_path is None:
            os.environ.pop("PYTHONSAFEPATH", None)
        else:
            os.environ["PYTHONSAFEPATH"] = safe_path


def _render_all(todo: list, workers: int, done, executor_type) -> None:
    with executor_type(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_render_chunk, item): item for item in todo}
        finished = set()
        try:
            for future in concurrent.futures.as_completed(futures):
                done(future.result())
                finished.add(future)
        except concurrent.futures.process.BrokenProcessPool:
            for future in futures:
                future.cancel()
            unfinished = [futures[f][1].name for f in futures if f not in finished]
            listed = ", ".join(unfinished[:4]) + (f" and {len(unfinished) - 4} more" if len(unfinished) > 4 else "")
            raise WorkerDied(f"a worker process died (killed, or out of memory) while rendering; chunks not "
                             f"finished: {listed}; the parts finished so far are kept: run the same command "
                             f"again to resume") from None


def _render_chunk(item) -> int:
    """Renders a chunk into its part: the file under a staging name, its SHA-256 beside it,
    then the rename that makes the part count as done."""
    chunk, path, file_attrs = item
    # Mesa's software renderer draws in the calling thread: its worker threads only contend
    # with the other rendering processes for the cores (same pixels, about 10% less time at
    # 128 px). Read when the process first renders.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    episodes = [episode for job in chunk for episode in render_job(job)]
    staged = path.with_name(path.name + ".staged")
    write_episodes(staged, episodes, file_attrs)
    digest_path = _digest_path(path)
    digest_path.with_name(digest_path.name + ".tmp").write_text(_sha256(staged) + "\n")
    os.replace(digest_path.with_name(digest_path.name + ".tmp"), digest_path)
    os.replace(staged, path)
    return len(chunk)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{path}: corrupt JSON ({error}); remove {path.parent} to start over") from None


def part_is_intact(path: Path) -> bool:
    """Whether a part file matches the SHA-256 written beside it."""
    digest_path = _digest_path(path)
    return digest_path.is_file() and digest_path.read_text().strip() == _sha256(path)


def _digest_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def output_lock(out: Path):
    """Holds `OUT.lock` for the block, or raises UserError naming the process holding it
    (perception.file_lock: one left by a process that died is free again)."""
    lock_path = out.with_name(out.name + ".lock")
    return held_lock(lock_path, lambda holder: f"--out {out} is being written by another make-demos "
                                               f"(pid {holder}, lock {lock_path}); wait for it to finish")


def nearest_hue_margin(episode: dict) -> float:
    """How far the scene's bin of nearest hue to the task's is ahead of the next (fractions of
    the hue circle), when it is the target; 0 when another bin's hue is nearer or as near.
    A scene with a positive margin is solved by reading the demo's hue alone."""
    hue = episode["task_appearance"]["hue"]
    distances = np.array([hue_distance(hue, colorsys.rgb_to_hsv(*rgba[:3])[0]) for rgba in episode["bins_rgba"]])
    order = np.argsort(distances)
    if order[0] != episode["target_index"] or len(order) < 2:
        return 0.0
    return float(distances[order[1]] - distances[order[0]])


def summarize_split(dataset) -> dict:
    """Counts of a split's episodes: domains, target shapes and hues, corruptions, and how
    many scenes the nearest hue alone solves (test2's corrupted copies share test1's scenes
    and count once)."""
    domains = collections.Counter()
    shapes = collections.Counter()
    patterns = collections.Counter()
    hues = []
    augmentations = collections.Counter()
    tasks = set()
    margins = []
    for index in range(len(dataset)):
        episode = dataset.episode(index)
        tasks.add(episode["task_id"])
        for domain in ("human", "robot"):
            if f"{domain}_frames" in episode:
                domains[domain] += 1
        appearance = episode["task_appearance"]
        shapes[appearance["shape"]] += 1
        patterns[appearance.get("pattern", "plain")] += 1
        hues.append(appearance["hue"])
        if episode["augmentation"]:
            augmentations[episode["augmentation"]] += 1
        else:
            margins.append(nearest_hue_margin(episode))
    histogram, _ = np.histogram(hues, bins=12, range=(0.0, 1.0))
    solved = [m for m in margins if m > 0]
    return {
        "file": str(dataset.path),
        **dataset.attrs,
        "episodes": len(dataset),
        "tasks": len(tasks),
        "demos_by_domain": dict(domains),
        "target_shapes": dict(shapes),
        "target_patterns": dict(patterns),
        "target_hue_histogram_12_bins": histogram.tolist(),
        "augmentations": dict(augmentations),
        "scenes": len(margins),
        "scenes_solved_by_nearest_hue": len(solved),
        "nearest_hue_margin_min": float(min(solved)) if solved else None,
        "nearest_hue_margin_median": float(np.median(solved)) if solved else None,
    }
