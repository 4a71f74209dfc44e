"""Benchmark of the MAML core: one second-order meta-gradient (forward and backward) of a
DAML-sized policy (5 conv x 64 channels, 3-frame support demo, one query per task) for a
meta-batch, computed by the project's cores ("loop": one task at a time; "vmap": all
tasks at once; learned.training.maml) and by the `higher` library, on the same policy,
data and parameters, at each resolution and thread count. Prints a results document
(docs/results_schema.md): each case's median seconds, the ratios to `higher`, and the
gradients' agreement (max over parameters of max |g - g_higher| / max |g_higher|).

`higher` is installed for this benchmark only (`pip install higher`); without it (or with
--reference autograd) the reference is the same algorithm written directly with
torch.autograd.grad(create_graph=True), as `higher` computes it.

    .venv/bin/python bench/bench_maml_core.py --out results/bench/maml_core.json
    .venv/bin/python bench/bench_maml_core.py --resolutions 64 --threads 1 --repeats 3
    .venv/bin/python bench/bench_maml_core.py --device cuda --threads 1   # on a GPU machine

Timings are only as good as the machine is idle: the document records how many cores other
processes kept busy while it ran (settings.machine.other_processes_cores), and --note what they
were.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import torch
from json_report import OtherLoad, bench_document, emit, machine_settings

from learned.config import HelpFormatter
from learned.data.streaming import to_device
from learned.data.task_data import MetaBatch, random_meta_batch
from learned.methods.base import outer_loss
from learned.methods.registry import build_model
from learned.training.train import TrainConfig, task_losses


def random_batch(batch: int, resolution: int, seed: int = 0) -> MetaBatch:
    """Random frames, places and cells; no demo labels (a human demo's)."""
    return random_meta_batch(batch, resolution, seed, query_demo=False, labels=False)


def core_gradient(core: str):
    def run(model, batch, inner):
        model.zero_grad(set_to_none=True)
        task_losses(model, batch, inner, core=core).mean().backward()
        return [p.grad for p in model.parameters()]

    return run


def _adapted_step(grads, inner):
    return [inner.step_size * g.clamp(-inner.grad_clip, inner.grad_clip) for g in grads]


def higher_gradient(model, batch, inner):
    """MAML as `higher`'s documentation writes it: a functional (monkey-patched) copy of
    the module, the inner gradient by torch.autograd.grad(create_graph=True)."""
    import higher

    model.zero_grad(set_to_none=True)
    fmodel = higher.monkeypatch(model, copy_initial_weights=False, track_higher_grads=True)
    names = [name for name, _ in model.named_parameters()]
    adapted = set(model.adapted_parameter_names())
    params = list(model.parameters())
    losses = []
    for task in range(batch.query.shape[0]):
        demo = batch.support[task]
        inner_loss = fmodel(demo, mode="inner", params=params)
        moving = [p for n, p in zip(names, params) if n in adapted]
        steps = iter(_adapted_step(torch.autograd.grad(inner_loss, moving, create_graph=True,
                                                             allow_unused=True, materialize_grads=True), inner))
        phi = [p - next(steps) if n in adapted else p for n, p in zip(names, params)]
        outputs = fmodel(batch.query[task : task + 1], demo=demo, params=phi)
        losses.append(outer_loss(outputs, batch.place_W[task : task + 1], batch.cell_index[task : task + 1]))
    torch.stack(losses).mean().backward()
    return [p.grad for p in model.parameters()]


def autograd_gradient(model, batch, inner):
    """The same algorithm with torch.func.functional_call and torch.autograd.grad."""
    from torch.func import functional_call

    model.zero_grad(set_to_none=True)
    theta = dict(model.named_parameters())
    buffers = dict(model.named_buffers())
    adapted = [n for n in theta if n in set(model.adapted_parameter_names())]
    losses = []
    for task in range(batch.query.shape[0]):
        demo = batch.support[task]
        inner_loss = functional_call(model, {**theta, **buffers}, (demo,), {"mode": "inner"})
        steps = _adapted_step(torch.autograd.grad(inner_loss, [theta[n] for n in adapted], create_graph=True,
                                                  allow_unused=True, materialize_grads=True), inner)
        phi = {**theta, **{n: theta[n] - s for n, s in zip(adapted, steps)}}
        outputs = functional_call(model, {**phi, **buffers}, (batch.query[task : task + 1],), {"demo": demo})
        losses.append(outer_loss(outputs, batch.place_W[task : task + 1], batch.cell_index[task : task + 1]))
    torch.stack(losses).mean().backward()
    return [p.grad for p in model.parameters()]


def relative_difference(grads, reference) -> float:
    worst = 0.0
    for g, r in zip(grads, reference):
        g = torch.zeros_like(r) if g is None else g
        scale = float(r.abs().max())
        if scale > 0:
            worst = max(worst, float((g - r).abs().max()) / scale)
    return worst


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_cases(cases: dict, model, batch, inner, repeats: int, device: torch.device) -> dict:
    """name -> (median seconds, every time, gradients). The cases take turns, one meta-
    gradient each per round, so that a change in the machine's load falls on all alike."""
    grads = {name: [g.clone() for g in run(model, batch, inner)] for name, run in cases.items()}  # warm-up
    times = {name: [] for name in cases}
    for round_ in range(repeats):
        names = list(cases) if round_ % 2 == 0 else list(reversed(cases))
        for name in names:
            synchronize(device)
            start = time.perf_counter()
            cases[name](model, batch, inner)
            synchronize(device)
            times[name].append(time.perf_counter() - start)
    return {name: (statistics.median(times[name]), times[name], grads[name]) for name in cases}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 128], help="image sides, pixels")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts")
    parser.add_argument("--batch", type=int, default=8, help="tasks per meta-batch")
    parser.add_argument("--channels", type=int, default=64, help="conv channels of the DAML policy")
    parser.add_argument("--repeats", type=int, default=5, help="timed meta-gradients per case, after one warm-up")
    parser.add_argument("--reference", choices=("higher", "autograd"), default="higher",
                        help="the library core compared against (autograd: torch.autograd.grad written out)")
    parser.add_argument("--device", default="cpu", help="torch device the cores run on (cuda: a GPU's)")
    parser.add_argument("--note", default="", help="what else ran on the machine, for the record")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args()
    try:
        device = torch.device(args.device)
        torch.empty(0, device=device)
    except (RuntimeError, AssertionError) as error:
        raise SystemExit(f"bench_maml_core: device {args.device!r} is not usable here: {error}")
    reference = args.reference
    if reference == "higher":
        try:
            import higher  # noqa: F401
        except ImportError:
            print("bench_maml_core: higher is not installed; the reference is torch.autograd.grad written out",
                  file=sys.stderr)
            reference = "autograd"
    cases = {"loop": core_gradient("loop"), "vmap": core_gradient("vmap"),
             reference: higher_gradient if reference == "higher" else autograd_gradient}
    if reference == "higher":
        cases["autograd"] = autograd_gradient
    records = []
    load = OtherLoad()
    for resolution in args.resolutions:
        torch.manual_seed(0)
        model = build_model("daml", resolution=resolution, channels=args.channels).to(device)
        inner = dataclasses.replace(TrainConfig.for_method("daml").inner)
        batch = to_device(random_batch(args.batch, resolution), device)
        for threads in args.threads:
            torch.set_num_threads(threads)
            timed = time_cases(cases, model, batch, inner, args.repeats, device)
            base, _, base_grads = timed[reference]
            record = {"resolution": resolution, "threads": threads, "reference": reference,
                      "seconds": {name: t for name, (t, _, _) in timed.items()},
                      "all_seconds": {name: times for name, (_, times, _) in timed.items()},
                      "min_seconds": {name: min(times) for name, (_, times, _) in timed.items()},
                      "speedup_over_reference": {name: base / t for name, (t, _, _) in timed.items() if name != reference},
                      "speedup_over_reference_of_min": {name: min(timed[reference][1]) / min(times)
                                                        for name, (_, times, _) in timed.items() if name != reference},
                      "max_relative_gradient_difference": {name: relative_difference(g, base_grads)
                                                           for name, (_, _, g) in timed.items() if name != reference}}
            records.append(record)
            print({k: record[k] for k in ("resolution", "threads", "seconds", "speedup_over_reference")}, file=sys.stderr)
    settings = {"method": "daml", "channels": args.channels, "batch": args.batch, "support_frames": 3,
                "resolutions": args.resolutions, "threads": args.threads, "repeats": args.repeats,
                "reference": reference, "second_order": True, "device": str(device),
                "machine": machine_settings(load, args.note, torch=torch.__version__,
                                            gpu=torch.cuda.get_device_name(device) if device.type == "cuda" else None),
                "statistic": "median of the repeats"}
    emit(bench_document("maml-core", settings, records), args.out)


if __name__ == "__main__":
    main()
