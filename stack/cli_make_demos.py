"""`make-demos`: generate a split of the demonstration benchmark, or inspect one.

Work is cut into chunks of scenes; each worker process renders a chunk and writes it as its
own part file (temporary file, then rename), so an interrupted run resumes from the parts
already on disk and never leaves a half-written one. The parts are merged at the end.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import multiprocessing
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from learned.dataset import SCHEMA_VERSION, DatasetError, merge_files, open_dataset, write_episodes
from perception.grid import GRID_SIZE

MANIFEST = "manifest.json"


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="make-demos", description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=("train", "test1", "test2", "test3"))
    parser.add_argument("--tasks", type=int, help="number of tasks (default: the paper's size)")
    parser.add_argument("--scenes-per-task", type=int, help="default: 5 for train, 2 for tests")
    parser.add_argument("--resolution", type=int, default=128, help="square image side, pixels")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--chunk", type=int, default=8, help="scenes per part file")
    parser.add_argument("--inspect", type=Path, metavar="FILE.h5", help="summarise a split and draw a contact sheet")
    parser.add_argument("--sheet", type=Path, help="contact sheet path (default: FILE_sheet.png)")
    parser.add_argument("--rows", type=int, default=6, help="episodes on the contact sheet")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.inspect:
            return inspect(args)
        if not args.split or not args.out:
            raise ValueError("--split and --out are required (or --inspect FILE.h5)")
        return generate(args)
    except (DatasetError, ValueError, OSError) as error:
        print(f"make-demos: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("make-demos: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


def generate(args) -> int:
    from tqdm import tqdm

    from stack.demo_dataset import DEFAULT_SPLITS, jobs_for

    split = DEFAULT_SPLITS[args.split]
    split = dataclasses.replace(
        split,
        num_tasks=args.tasks or split.num_tasks,
        scenes_per_task=args.scenes_per_task or split.scenes_per_task,
    )
    if split.num_tasks < 1 or split.scenes_per_task < (1 if split.support_domain is None else 2):
        raise ValueError("need at least one task, and two scenes per task in a test split")
    if not 32 <= args.resolution <= 512:
        raise ValueError("--resolution must lie in [32, 512]")
    file_attrs = {
        "schema_version": SCHEMA_VERSION,
        "split": split.name,
        "resolution": args.resolution,
        "grid_size": GRID_SIZE,
        "seed": args.seed,
        "num_tasks": split.num_tasks,
        "scenes_per_task": split.scenes_per_task,
    }
    out = Path(args.out)
    if out.is_file():
        with open_dataset(out) as existing:
            if existing.attrs == file_attrs:
                print(f"{out} is already complete ({len(existing)} episodes)")
                return 0
        raise ValueError(f"{out} exists with other settings; remove it or choose another --out")
    parts_dir = out.with_name(out.name + ".parts")
    parts_dir.mkdir(parents=True, exist_ok=True)
    manifest = parts_dir / MANIFEST
    if manifest.is_file() and json.loads(manifest.read_text()) != file_attrs:
        raise ValueError(f"{parts_dir} holds parts made with other settings; remove it to start over")
    manifest.write_text(json.dumps(file_attrs))

    jobs = jobs_for(split, args.seed, args.resolution)
    chunks = [jobs[i : i + args.chunk] for i in range(0, len(jobs), args.chunk)]
    part_paths = [parts_dir / f"part_{k:06d}.h5" for k in range(len(chunks))]
    todo = [(chunk, path, file_attrs) for chunk, path in zip(chunks, part_paths) if not path.is_file()]
    done_scenes = len(jobs) - sum(len(chunk) for chunk, _, _ in todo)
    if done_scenes:
        print(f"resuming: {done_scenes} of {len(jobs)} scenes already on disk")
    with tqdm(total=len(jobs), initial=done_scenes, desc=f"{split.name} scenes", unit="scene") as progress:
        if args.workers > 1 and len(todo) > 1:
            context = multiprocessing.get_context("spawn")
            with context.Pool(args.workers) as pool:
                for count in pool.imap_unordered(_render_chunk, todo):
                    progress.update(count)
        else:
            for item in todo:
                progress.update(_render_chunk(item))
    merge_files(part_paths, out, file_attrs)
    shutil.rmtree(parts_dir)
    with open_dataset(out) as dataset:
        print(f"wrote {out}: {len(dataset)} episodes, {split.num_tasks} tasks")
    return 0


def _render_chunk(item) -> int:
    from stack.demo_dataset import render_job

    chunk, path, file_attrs = item
    episodes = [episode for job in chunk for episode in render_job(job)]
    write_episodes(path, episodes, file_attrs)
    return len(chunk)


def summarize(dataset) -> dict:
    domains = collections.Counter()
    shapes = collections.Counter()
    hues = []
    augmentations = collections.Counter()
    tasks = set()
    for index in range(len(dataset)):
        episode = dataset.episode(index)
        tasks.add(episode["task_id"])
        for domain in ("human", "robot"):
            if f"{domain}_frames" in episode:
                domains[domain] += 1
        appearance = episode["task_appearance"]
        shapes[appearance["shape"]] += 1
        hues.append(appearance["hue"])
        if episode["augmentation"]:
            augmentations[episode["augmentation"]] += 1
    histogram, _ = np.histogram(hues, bins=12, range=(0.0, 1.0))
    return {
        "file": str(dataset.path),
        **dataset.attrs,
        "episodes": len(dataset),
        "tasks": len(tasks),
        "demos_by_domain": dict(domains),
        "target_shapes": dict(shapes),
        "target_hue_histogram_12_bins": histogram.tolist(),
        "augmentations": dict(augmentations),
    }


def inspect(args) -> int:
    from stack.contact_sheet import draw_contact_sheet

    with open_dataset(args.inspect) as dataset:
        summary = summarize(dataset)
        sheet = args.sheet or args.inspect.with_name(args.inspect.stem + "_sheet.png")
        draw_contact_sheet(dataset, sheet, args.rows)
    summary["contact_sheet"] = str(sheet)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
