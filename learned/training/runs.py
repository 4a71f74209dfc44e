"""A training run on disk: its directory (config.json, weights, training state, RUN/best,
TensorBoard), how to read one back, and the meta-training loop that writes it."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

from learned.data.dataset import DatasetError
from learned.data.streaming import EpisodeIndex, StreamSettings, batch_loader, to_device
from learned.data.task_data import TaskData, enhance_images, sample_meta_batch
from learned.methods.base import MetaModel
from learned.training import distributed
from learned.training.maml import resolve_core
from learned.config import ConfigError, check_mapping, merged, option
from learned.methods.registry import DEFAULT_METHOD, build_model, method_entry, method_names
from learned.training.checkpoint import (
    CheckpointError,
    load_config,
    load_training_state,
    load_weights,
    read_manifest,
    save_checkpoint,
)
from learned.training.pretrain import check_pretrainable, pretrain_matching
from learned.training.evaluation import SUPPORT_DOMAIN, EvalConfig, spread_pairs, swapped_pairs
from learned.training.train import (TrainConfig, batch_domain, check_finite, evaluate_pairs, pick_device, selection_score,
                                    summary_writer)
from perception.errors import UserError
from perception.file_lock import held_lock, is_locked


def load_run(directory: Path) -> tuple[MetaModel, TrainConfig, dict]:
    """The untrained model a run describes (load_weights fills it), its training config and
    the raw config.json. Fields a config.json lacks take their defaults for its method."""
    directory = Path(directory)
    config = load_config(directory)
    method = config.get("method")
    if method not in method_names():
        raise CheckpointError(f"{directory}: unknown method '{method}' (known: {', '.join(method_names())})")
    try:
        model_fields = {k: v for k, v in config["model"].items() if k != "method"}
        model_fields = check_mapping(method_entry(method).config_type, model_fields, "model")
        model = build_model(method, **model_fields)
        train_config = merged(TrainConfig.for_method(method), check_mapping(TrainConfig, config["train"], "train"))
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{directory}: config.json does not describe a run ({error})") from None
    return model, train_config, config


def model_options(method: str, options: list[str]) -> dict:
    """FIELD=VALUE strings -> config fields, each converted to its field's type."""
    types = {f.name: f.type for f in dataclasses.fields(method_entry(method).config_type)}
    parsed = {}
    for option in options:
        name, separator, text = option.partition("=")
        if not separator or name not in types or name == "method":
            raise UserError(f"--model-option {option!r}: expected FIELD=VALUE with FIELD one of {sorted(set(types) - {'method'})}")
        kind = types[name] if isinstance(types[name], str) else types[name].__name__
        if kind == "bool":
            if text.lower() not in ("true", "false"):
                raise UserError(f"--model-option {option!r}: {name} is true or false")
            parsed[name] = text.lower() == "true"
        else:
            convert = {"int": int, "float": float}.get(kind, str)
            try:
                parsed[name] = convert(text)
            except ValueError:
                raise UserError(f"--model-option {option!r}: {name} is {'an' if kind == 'int' else 'a'} {kind}") from None
    return parsed


def best_score(run_directory: Path) -> float:
    path = Path(run_directory) / "best" / "config.json"
    if not path.is_file():
        return -1.0
    return selection_score(json.loads(path.read_text())["validation"])


@dataclasses.dataclass
class RunSpec:
    """What a new run trains: the method, its config's fields, the training config and the
    data. `meta-train --config FILE` reads one from YAML (spec_from_mapping), with the keys of
    a run's config.json."""

    method: str = option(DEFAULT_METHOD, "the method to train (meta-train --list-methods)")
    model: dict = option(factory=dict, help="fields of the method's config (resolution and grid_size: the data's)",
                         cli=False)
    train: TrainConfig = option(factory=TrainConfig, help="the training config")
    data: list[Path] = option(factory=list, help="train split file(s) of one resolution", cli=False)
    val: Path | None = option(None, "a split to report validation success on", cli=False)
    device: str = option("auto", "torch device: auto picks cuda when present, else cpu", cli=False)


def spec_from_mappings(*mappings: dict, where: tuple[str, ...] = ()) -> RunSpec:
    """A RunSpec from partial mappings of its fields (a YAML file's, then the command line's),
    later ones overriding earlier ones, over the defaults of the method they name (its inner
    step size and support domain). `where` names each mapping in errors."""
    where = where or tuple(f"mapping {i}" for i in range(len(mappings)))
    checked = []
    for mapping, source in zip(mappings, where):
        try:
            checked.append(check_mapping(RunSpec, mapping, "") if mapping else {})
        except ConfigError as error:
            raise ConfigError(f"{source}: {error}") from None
    method = next((m["method"] for m in reversed(checked) if "method" in m), DEFAULT_METHOD)
    if method not in method_names():
        source = next(w for m, w in zip(reversed(checked), reversed(where)) if "method" in m)
        raise ConfigError(f"{source}: method: unknown method '{method}' (known: {', '.join(method_names())})")
    spec = RunSpec(method=method, train=TrainConfig.for_method(method))
    config_type = method_entry(method).config_type
    for mapping, source in zip(checked, where):
        if "model" in mapping:
            if "method" in mapping["model"]:
                raise ConfigError(f"{source}: model.method: the method is set by 'method', not in 'model'")
            try:
                mapping = {**mapping, "model": check_mapping(config_type, mapping["model"], "model")}
            except ConfigError as error:
                raise ConfigError(f"{source}: {error}") from None
        spec = merged(spec, mapping)
    return spec


def resume_spec(out: Path, iterations: int | None = None) -> RunSpec:
    """The spec of the run in `out`, optionally extended to `iterations`."""
    _, train_config, saved = load_run(out)
    saved_data = saved["data"] if isinstance(saved["data"], list) else [saved["data"]]
    fields = {k: v for k, v in saved["model"].items() if k != "method"}
    if iterations:
        train_config = dataclasses.replace(train_config, iterations=iterations)
    return RunSpec(saved["method"], fields, train_config, [_resolve(out, p) for p in saved_data],
                   _resolve(out, saved["val"]) if saved.get("val") else None)


def check_new_run_directory(out: Path) -> None:
    """A new run needs an empty or missing directory (its lock file aside: rank 0 of a torchrun
    launch may already hold it); a UserError otherwise."""
    out = Path(out)
    if out.exists() and any(path.name != LOCK_FILE for path in out.iterdir()):
        raise UserError(f"{out} is not empty; use --resume or another --out")


def check_spec(spec: RunSpec, world: distributed.World | None = None, step: bool = True) -> dict:
    """What a run of `spec` would train, checked without training: the model its config
    builds (its size), the split of the meta-batch over `world`'s ranks, the device, the
    data files (read when present: their resolution must be the model's), the memory of the
    train split's frames held in memory against streamed. With `step`, one second-order
    meta-gradient of one random task on CPU at the config's size, timed. A spec that cannot
    run is a ValueError (ConfigError, DatasetError) naming the field."""
    import resource
    import time

    from learned.data.dataset import open_dataset
    from learned.data.task_data import MetaBatch
    from learned.methods.base import SupportLabels
    from learned.training.precision import gradient_agreement
    from learned.training.train import task_losses

    world = world or distributed.launched_world()
    distributed.check_divides(spec.train.batch, world.size)
    model_fields = dict(spec.model)
    present = [Path(p) for p in spec.data if Path(p).is_file()]
    missing = [str(p) for p in spec.data if not Path(p).is_file()]
    episodes = 0
    for path in present:
        with open_dataset(path) as dataset:
            resolution, grid = int(dataset.attrs["resolution"]), int(dataset.attrs["grid_size"])
            episodes += len(dataset)
        model_fields.setdefault("resolution", resolution)
        model_fields.setdefault("grid_size", grid)
        if model_fields["resolution"] != resolution:
            raise UserError(f"{path} is {resolution} px; the config's model is {model_fields['resolution']} px")
    if "resolution" not in model_fields:
        raise UserError("the model's resolution is the data's: give --data, or model.resolution in the config, "
                        "for --check-config")
    model = build_model(spec.method, **model_fields)
    resolution = model.config.resolution
    device = pick_device(spec.device)
    report = {
        "method": spec.method, "resolution": resolution, "parameters": sum(p.numel() for p in model.parameters()),
        "iterations": spec.train.iterations, "batch": spec.train.batch, "world_size": world.size,
        "tasks_per_rank": spec.train.batch // world.size,
        "maml_core": resolve_core(spec.train.maml_core, device, resolution, model),
        "device": spec.device, "cuda_available": torch.cuda.is_available(),
        "data_present": [str(p) for p in present], "data_missing": missing,
        "loader_workers": spec.train.loader_workers, "precision": spec.train.precision,
    }
    if present:
        # Every episode: query + a human and a robot demo of 3 frames, uint8 RGB.
        report["train_frames_in_memory_gb"] = round(episodes * 7 * resolution * resolution * 3 / 1e9, 2)
        report["episodes"] = episodes
    if spec.train.loader_workers == 0 and not present:
        report["note"] = "loader_workers 0 loads the whole train split into memory"
    if step:
        generator = torch.Generator().manual_seed(0)
        # A robot demo carries its place position (MIL's inner loss clones it); a human video none.
        demo_place = 0.4 if spec.train.support_domain == "robot" else float("nan")
        batch = MetaBatch(support=torch.rand(1, model.config.frames, 3, resolution, resolution, generator=generator),
                          query=torch.rand(1, 3, resolution, resolution, generator=generator),
                          place_W=torch.full((1, 3), 0.4), cell_index=torch.zeros(1, dtype=torch.long),
                          support_labels=SupportLabels(torch.full((1, 3), demo_place), torch.full((1,), -1)))
        start = time.perf_counter()
        loss = task_losses(model, batch, spec.train.inner, model.config.cl_loss, "loop").mean()
        loss.backward()
        report["cpu_meta_gradient_of_one_task_s"] = round(time.perf_counter() - start, 2)
        report["cpu_peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
        if not bool(torch.isfinite(loss)):
            raise ValueError(f"the config's model gives a non-finite loss ({float(loss)}) on a random task")
        if spec.train.precision != "fp32":
            # The same task's meta-gradient in the config's precision against float32's (on CPU).
            report["precision_agreement"] = gradient_agreement(
                model, lambda: task_losses(model, batch, spec.train.inner, model.config.cl_loss, "loop").mean(),
                spec.train.precision, "cpu")
    return report


LOCK_FILE = ".lock"


def run_is_locked(out: Path) -> bool:
    """Whether a process holds RUN/.lock, i.e. is training that run (or a sweep is scoring it) now."""
    return is_locked(Path(out) / LOCK_FILE)


def run_lock(out: Path, doing: str = "trained"):
    """Holds RUN/.lock while a run trains (or, `doing="scored"`, while a sweep scores it), so
    that a second process on the same directory is refused instead of writing over the first
    one's checkpoints or evaluations (perception.file_lock). A run that stops before its first
    checkpoint leaves no lock file behind."""
    out.mkdir(parents=True, exist_ok=True)
    return held_lock(out / LOCK_FILE,
                     lambda holder: f"{out} is being {doing} by another process (pid {holder}); "
                                    "wait for it to finish or stop it",
                     remove=lambda: not (out / "config.json").is_file())


def train_run(spec: RunSpec, out: Path, resume: bool = False, device: str | None = None,
              data: TaskData | None = None) -> None:
    """Meta-trains spec's method into `out` (refused while another process trains it):
    checkpoints every `save_every` iterations (and RUN/best by validation success),
    TensorBoard curves in out/tensorboard, a progress bar. With `resume`, continues exactly
    where the run in `out` stopped. `device` (default: spec.device) is where it trains.

    Launched by torchrun with several ranks (learned.training.distributed), each rank computes
    its share of every meta-batch's tasks and rank 0 alone writes (and holds the lock). With
    `spec.train.loader_workers` > 0 the batches stream from the HDF5 files
    (learned.data.streaming) instead of a split held in memory."""
    out = Path(out)
    if not resume:
        check_new_run_directory(out)
    if distributed.launched_world().is_main:
        with run_lock(out):
            _train_run(spec, out, resume, device, data)
    else:
        _train_run(spec, out, resume, device, data)


def _train_run(spec: RunSpec, out: Path, resume: bool, device: str | None, data: TaskData | None) -> None:
    """train_run's body, under its lock."""
    from tqdm import tqdm

    world = distributed.launched_world()
    train_config = spec.train
    distributed.check_divides(train_config.batch, world.size)
    streaming = train_config.loader_workers > 0
    if streaming:
        data = EpisodeIndex.load_all(spec.data)
    else:
        data = data or TaskData.load_all(spec.data)
    device = distributed.device_of(pick_device(device or spec.device), world)
    torch.manual_seed(train_config.seed)
    rng = np.random.default_rng(train_config.seed)
    model = build_model(spec.method, **spec.model).to(device)
    model_config = model.config
    if data.resolution != model_config.resolution:
        raise UserError(f"{spec.data[0]} is {data.resolution} px, the run expects {model_config.resolution}")
    if not data.has_demo[train_config.support_domain].any():
        raise UserError(f"{spec.method} trains on {train_config.support_domain} demos; the data has none")
    if train_config.robot_demo_fraction:
        # (A robot support domain is refused by TrainConfig; a config file can still set MIL's to human.)
        if model.needs_demo_actions:
            raise UserError(f"robot_demo_fraction mixes robot demos into a method trained on human videos; "
                            f"{spec.method} trains on robot demos, whose actions its inner loss clones")
        if streaming:
            raise UserError("robot_demo_fraction draws each meta-batch's domain from the split in memory: use it "
                            "with loader_workers 0")
        if not data.has_demo["robot"].any():
            raise UserError(f"robot_demo_fraction mixes in robot demos; {spec.data[0]} has none")
    core = resolve_core(train_config.maml_core, device, model_config.resolution, model)
    pretraining = train_config.pretrain_matching_steps if not resume else 0
    check_pretrainable(model, pretraining)
    if pretraining and streaming:
        raise UserError("pretrain_matching_steps reads the split in memory: use it with loader_workers 0")
    if model.has_attribute_loss and streaming:
        raise UserError("attribute_supervision reads each bin's labels from the split in memory: use it with "
                        "loader_workers 0")
    val = TaskData.load(spec.val) if spec.val and world.is_main else None
    val_domain = SUPPORT_DOMAIN[val.split] if val else None
    if val is not None and model.needs_demo_actions and val_domain != "robot":
        raise UserError(f"{spec.method} adapts from a robot demo's actions: validate on a split of robot demos (test3)")
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.outer_lr)
    step = 0
    if resume:
        load_weights(out, model)
        step = load_training_state(out, optimizer, rng)
        before = load_config(out).get("world_size_of_last_run", 1)
        if before != world.size and world.is_main:
            print(f"meta-train: note: the run trained on {before} rank(s) and resumes on {world.size}: the same "
                  "batches, gradients equal to float rounding, not bit for bit", file=sys.stderr)
    run_config = {
        "method": model_config.method, "model": dataclasses.asdict(model_config), "heads": list(model.output_heads),
        "train": dataclasses.asdict(train_config), "data": [_relative(out, p) for p in spec.data],
        "val": _relative(out, spec.val) if spec.val else None, "device_of_last_run": str(device),
        "world_size_of_last_run": world.size,
    }
    # A method with a loss across the whole meta-batch (TecNets') needs every task on rank 0.
    whole_batch = type(model).batch_loss is not MetaModel.batch_loss
    distributed.start(world, device)
    progress = writer = None
    try:
        writer = summary_writer(out, step if resume else None) if world.is_main else None
        if pretraining and world.is_main:
            # Rank 0 pretrains; the broadcast below hands its weights to the other ranks.
            progress = tqdm(total=pretraining, desc=f"{model_config.method} pretraining", unit="step")
            pretrain_matching(model, data, pretraining, train_config.pretrain_batch, train_config.outer_lr,
                              train_config.seed, train_config.support_domain, device, writer, progress)
            progress.close()
        distributed.broadcast_parameters(model, world)
        if pretraining and world.is_main:
            # A resume starts from the pretrained weights, at iteration 0.
            save_checkpoint(out, run_config, model, optimizer, step, rng)
        domain = train_config.support_domain
        mine = world.tasks(train_config.batch)
        batches = None
        if streaming:
            settings = StreamSettings(train_config.batch, domain, train_config.seed,
                                      slice(None) if whole_batch else mine,
                                      train_config.enhance_fraction if train_config.enhance_images else None,
                                      tuple(train_config.enhance_kinds))
            batches = iter(batch_loader(data, settings, step, train_config.iterations, train_config.loader_workers))
        progress = tqdm(total=train_config.iterations, initial=step, desc=model_config.method, unit="it",
                        disable=not world.is_main)
        while step < train_config.iterations:
            if streaming:
                # The loader reads this rank's tasks only, unless the method needs the whole batch.
                batch = to_device(next(batches), device)
                tasks = mine if whole_batch else slice(None)
            else:
                batch = sample_meta_batch(data, rng, train_config.batch, batch_domain(train_config, rng), device)
                if train_config.enhance_images:
                    batch = enhance_images(batch, rng, train_config.enhance_fraction, train_config.enhance_kinds)
                tasks = mine
            optimizer.zero_grad()
            loss = distributed.meta_backward(model, batch, tasks, train_config.batch, train_config.inner,
                                             model_config.cl_loss, core, world, train_config.precision)
            if world.size == 1:
                check_finite(step + 1, out, loss=loss)
            optimizer.step()
            step += 1
            if world.size > 1:  # every rank holds the same weights: all stop together
                check_finite(step, out, model=model)
            if not world.is_main:
                continue
            progress.update(1)
            progress.set_postfix(loss=f"{loss.item():.3f}")
            writer.add_scalar("loss/outer", loss.item(), step)
            if step % train_config.save_every == 0 or step == train_config.iterations:
                check_finite(step, out, model=model)
                if val is not None:
                    pairs = validation_pairs(val, train_config.validation_pairs)
                    rates = evaluate_pairs(model, val, pairs, val_domain, train_config.inner, device)
                    for head, rate in rates.items():
                        writer.add_scalar(f"validation/success_{head}", rate, step)
                        progress.write(f"step {step}: validation success ({head} head) {rate:.3f}")
                    append_validation(out, step, rates, len(pairs))
                    # RUN/best keeps the weights with the best validation success so far.
                    if selection_score(rates) > best_score(out):
                        save_checkpoint(out / "best", {**run_config, "validation": rates, "step": step}, model, step=step)
                save_checkpoint(out, run_config, model, optimizer, step, rng)
        distributed.barrier(world)
    finally:
        # Closed before a failure's message is printed, so the bar's last redraw comes first.
        if progress is not None:
            progress.close()
        if writer is not None:
            writer.close()
        distributed.stop(world)


VALIDATION_LOG = "validation.jsonl"


def validation_pairs(val: TaskData, count: int) -> list[tuple[int, int]]:
    """About `count` of the split's pairs, spread over all its tasks (spread_pairs), so that a
    validation reads every task rather than the first few."""
    stride = max(1, -(-len(val.pairs) // count))
    return spread_pairs(val.pairs, val.task_ids, stride)[:count]


def append_validation(out: Path, step: int, rates: dict, pairs: int) -> None:
    """One line of out/validation.jsonl, the run's learning curve; a resumed run first drops
    the lines of steps it replays."""
    path = Path(out) / VALIDATION_LOG
    lines = path.read_text().splitlines() if path.is_file() else []
    kept = [line for line in lines if line.strip() and json.loads(line)["step"] < step]
    kept.append(json.dumps({"step": step, "pairs": pairs, "success": rates}))
    path.write_text("".join(line + "\n" for line in kept))


def read_validation(out: Path) -> list[dict]:
    path = Path(out) / VALIDATION_LOG
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def _relative(out: Path, path: Path | str) -> str:
    """A data path as config.json stores it: relative to the run directory, so that a run
    directory and its data can move together."""
    return os.path.relpath(Path(path).resolve(), Path(out).resolve())


def _resolve(out: Path, stored: str) -> Path:
    """A stored data path back to one that opens from here: relative to the run directory,
    or (runs written before paths were stored that way) relative to the working directory."""
    path = Path(stored)
    if path.is_absolute():
        return path
    beside_run = Path(out) / path
    return beside_run if beside_run.exists() or not path.exists() else path


def evaluate_checkpoint(checkpoint: Path, data_path: Path, config: EvalConfig | None = None) -> dict:
    """A checkpoint's success per head on a split's pairs (every `stride`-th of each task, the
    first `limit`); with `swap_demos`, each query adapts to another task's demo (the
    swapped-demo control). "records" holds one entry per pair."""
    config = config or EvalConfig()
    limit, domain, stride = config.limit, config.domain, config.stride
    swap_demos, swap_seed, device = config.swap_demos, config.swap_seed, config.device
    model, train_config, _ = load_run(checkpoint)
    device = pick_device(device)
    model = model.to(device)
    load_weights(checkpoint, model)
    data = TaskData.load(data_path)
    if data.resolution != model.config.resolution:
        raise UserError(f"{data_path} is {data.resolution} px; the checkpoint expects {model.config.resolution}")
    pairs = spread_pairs(data.pairs, data.task_ids, stride)[:limit]
    if swap_demos:
        pairs = swapped_pairs(pairs, data.task_ids, swap_seed)
    domain = domain or SUPPORT_DOMAIN[data.split]
    if domain not in data.has_demo or not data.has_demo[domain].any():
        raise UserError(f"{data_path} holds no {domain} demos (its split, {data.split}, has "
                         f"{', '.join(d for d, has in data.has_demo.items() if has.any()) or 'none'})")
    records: list[dict] = []
    rates = evaluate_pairs(model, data, pairs, domain, train_config.inner, device, records)
    return {"checkpoint": str(checkpoint), "data": str(data_path), "split": data.split, "method": model.config.method,
            "domain": domain, "pairs": len(pairs), "stride": stride, "swap_demos": swap_demos,
            "swap_seed": swap_seed if swap_demos else None, "success": rates, "records": records}


def export_weights(run: Path, out: Path, note: dict | None = None, **fields) -> None:
    """The weights of `run`'s last save as a checkpoint of its own in `out` (config.json,
    model.safetensors and their manifest, no training state): how a run becomes a shipped
    checkpoint. `note` (e.g. which run and step) is added to its config.json as "exported";
    `fields` replace top-level keys of the config (e.g. data paths as the docs name them)."""
    model, _, config = load_run(Path(run))
    load_weights(Path(run), model)
    manifest = read_manifest(Path(run))
    config = {k: v for k, v in config.items() if k != "format_version"}
    if note:
        config["exported"] = note
    config.update(fields)
    save_checkpoint(Path(out), config, model, step=int(manifest["step"]) if manifest else 0)
