"""Peak memory of a short meta-training run with the train split held in memory
(loader_workers 0) against streamed from its HDF5 file by DataLoader workers. Each mode runs
`meta-train` in a fresh process; its peak resident set (resource.getrusage: ru_maxrss of the
process, and the largest of its reaped worker processes) and wall time are recorded. Prints a
results document (docs/results_schema.md).

    .venv/bin/python bench/bench_stream_memory.py --data data256/train.h5 --out results/bench/stream_memory.json
    .venv/bin/python bench/bench_stream_memory.py --make-copies 50 --data base.h5 --copied big.h5 ...
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from json_report import bench_document, emit

from learned.config import HelpFormatter

CHILD = """
import json, resource, sys, time
from learned.cli.meta_train import train_main
start = time.perf_counter()
code = train_main(sys.argv[1:])
print(json.dumps({"code": code, "seconds": time.perf_counter() - start,
                  "main_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "largest_worker_peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))
"""


def copy_split(source: Path, out: Path, copies: int) -> None:
    """A bigger split for the measurement: `copies` copies of every episode of `source`, each
    copy's tasks renumbered apart (the frames repeat; their size is what is measured)."""
    import h5py

    with h5py.File(source, "r") as src, h5py.File(out, "w") as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        tasks = int(src.attrs["num_tasks"])
        dst.attrs["num_tasks"] = tasks * copies
        group = dst.create_group("episodes")
        names = sorted(src["episodes"])
        number = 0
        for copy in range(copies):
            for name in names:
                target = f"{number:06d}"
                src.copy(src["episodes"][name], group, name=target)
                group[target].attrs["task_id"] = int(src["episodes"][name].attrs["task_id"]) + copy * tasks
                number += 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="the train split to train on")
    parser.add_argument("--make-copies", type=int, default=0,
                        help="first write --copied with this many copies of --data's episodes, and train on it")
    parser.add_argument("--copied", type=Path, help="where --make-copies writes the bigger split")
    parser.add_argument("--method", default="daml", help="the method trained")
    parser.add_argument("--channels", type=int, default=8, help="conv channels (the memory measured is the data's)")
    parser.add_argument("--iterations", type=int, default=3, help="meta-iterations of each run")
    parser.add_argument("--batch", type=int, default=4, help="tasks per meta-batch")
    parser.add_argument("--workers", type=int, default=2, help="DataLoader workers of the streamed run")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    data = args.data
    if args.make_copies:
        if not args.copied:
            parser.error("--make-copies needs --copied FILE.h5")
        copy_split(args.data, args.copied, args.make_copies)
        data = args.copied
    records = []
    with tempfile.TemporaryDirectory() as scratch:
        for mode, workers in (("in_memory", 0), ("streamed", args.workers)):
            argv = ["--method", args.method, "--data", str(data), "--out", str(Path(scratch) / mode),
                    "--iterations", str(args.iterations), "--batch", str(args.batch), "--channels", str(args.channels),
                    "--loader-workers", str(workers), "--save-every", str(args.iterations)]
            done = subprocess.run([sys.executable, "-c", CHILD, *argv], capture_output=True, text=True,
                                  env={**os.environ, "OMP_NUM_THREADS": "1"})
            if done.returncode:
                sys.exit(f"bench_stream_memory: the {mode} run failed: {done.stderr.strip().splitlines()[-1]}")
            records.append({"mode": mode, "loader_workers": workers, **json.loads(done.stdout.strip().splitlines()[-1])})
            print(records[-1], file=sys.stderr)
    import h5py

    with h5py.File(data, "r") as file:
        episodes, resolution = len(file["episodes"]), int(file.attrs["resolution"])
    settings = {"data": str(data), "episodes": episodes, "resolution": resolution,
                "file_gb": round(data.stat().st_size / 1e9, 3), "copies_of": str(args.data) if args.make_copies else None,
                "method": args.method, "channels": args.channels, "iterations": args.iterations, "batch": args.batch,
                "machine": {"cpus": os.cpu_count(), "python": platform.python_version()}}
    emit(bench_document("stream-memory", settings, records), args.out)


if __name__ == "__main__":
    main()
