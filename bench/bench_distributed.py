"""Benchmark of meta-training on several CPU ranks: tasks per second of the training step
(meta-gradient of the rank's share of the meta-batch, the all-reduce, Adam) with torchrun at
each world size, one thread a rank, at equal global batch, on the same model and random
batches. Prints a results document (docs/results_schema.md) with the speed-up over one rank.

    .venv/bin/python bench/bench_distributed.py --ranks 1 2 --out results/bench/distributed.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def rank_main(args) -> None:
    """One rank of a torchrun launch: times `iterations` training steps."""
    import torch

    from learned.data.task_data import MetaBatch
    from learned.methods.base import SupportLabels
    from learned.methods.registry import build_model
    from learned.training import distributed
    from learned.training.train import TrainConfig

    torch.set_num_threads(1)
    world = distributed.launched_world()
    distributed.start(world, torch.device("cpu"))
    torch.manual_seed(0)
    model = build_model(args.method, resolution=args.resolution, channels=args.channels)
    distributed.broadcast_parameters(model, world)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    inner = TrainConfig.for_method(args.method).inner
    generator = torch.Generator().manual_seed(0)
    b, r = args.batch, args.resolution
    times = []
    for step in range(args.iterations + 1):
        batch = MetaBatch(torch.rand(b, 3, 3, r, r, generator=generator), torch.rand(b, 3, r, r, generator=generator),
                          torch.rand(b, 3, generator=generator), torch.randint(0, 64, (b,), generator=generator),
                          SupportLabels(torch.full((b, 3), float("nan")), torch.full((b,), -1)))
        distributed.barrier(world)
        start = time.perf_counter()
        optimizer.zero_grad()
        distributed.meta_backward(model, batch, world.tasks(b), b, inner, "cross_entropy", args.core, world)
        optimizer.step()
        distributed.barrier(world)
        if step:  # the first step warms up
            times.append(time.perf_counter() - start)
    if world.is_main:
        Path(args.result).write_text(json.dumps({"seconds_per_iteration": statistics.median(times), "times": times}))
    distributed.stop(world)


def main() -> None:
    from json_report import OtherLoad, bench_document, emit, machine_settings

    from learned.config import HelpFormatter

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="world sizes to time")
    parser.add_argument("--method", default="daml", help="the method trained")
    parser.add_argument("--resolution", type=int, default=64, help="image side, pixels")
    parser.add_argument("--channels", type=int, default=64, help="conv channels")
    parser.add_argument("--batch", type=int, default=8, help="global meta-batch (a multiple of every world size)")
    parser.add_argument("--iterations", type=int, default=5, help="timed iterations after one warm-up")
    parser.add_argument("--core", default="loop", help="the MAML core (loop, vmap, auto)")
    parser.add_argument("--rank-result", dest="result", help=argparse.SUPPRESS)
    parser.add_argument("--note", default="", help="what else ran on the machine, for the record")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    if args.result:
        return rank_main(args)
    load = OtherLoad()
    records = []
    with tempfile.TemporaryDirectory() as scratch:
        for ranks in args.ranks:
            result = Path(scratch) / f"{ranks}.json"
            command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(ranks),
                       __file__, "--method", args.method, "--resolution", str(args.resolution), "--channels",
                       str(args.channels), "--batch", str(args.batch), "--iterations", str(args.iterations),
                       "--core", args.core, "--rank-result", str(result)]
            subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True)
            timing = json.loads(result.read_text())
            records.append({"ranks": ranks, "threads_per_rank": 1, **timing,
                            "tasks_per_second": args.batch / timing["seconds_per_iteration"]})
            print({k: records[-1][k] for k in ("ranks", "seconds_per_iteration", "tasks_per_second")}, file=sys.stderr)
    one = next((r for r in records if r["ranks"] == 1), None)
    metrics = {f"speedup_{r['ranks']}_ranks_over_1": r["tasks_per_second"] / one["tasks_per_second"]
               for r in records if one and r["ranks"] != 1}
    settings = {key: getattr(args, key) for key in ("ranks", "method", "resolution", "channels", "batch", "iterations", "core")}
    settings["machine"] = machine_settings(load, args.note)
    settings["statistic"] = "median of the iterations"
    emit(bench_document("distributed", settings, records, metrics=metrics), args.out)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    main()
