"""Meta-training and evaluation of every method on the benchmark's splits: one MAML loop
(learned.training.maml) for all; methods without an inner loop read the demo in predict()."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from torch.func import functional_call

from learned.config import option
from learned.methods.registry import inner_step_size, method_entry
from learned.training.evaluation import SUCCESS_RADIUS
from learned.training.maml import (
    MAML_CORES,
    InnerLoopConfig,
    adapt,
    adapt_tasks,
    adapt_values,
    call,
    module_params,
    parameters_frozen,
    resolve_core,
)
from learned.training.precision import check_precision, full_precision
from learned.methods.base import MetaModel, SupportLabels, outer_loss
from learned.data.task_data import ENHANCEMENTS, MetaBatch, TaskData, batch_from_pairs, check_enhancements
from perception.calibration import CameraCalibration
from perception.grid import BIN_TOP_HEIGHT, cell_to_world, index_to_cell, peak_centroid
from perception.errors import UserError
# The CL head read at its heatmap's peak centroid instead of Eq. 11's argmax cell centre
# (peak_centroid_goal): scored beside C in every evaluation, never used to select a checkpoint.
PEAK_HEAD = "C-peak"


@dataclasses.dataclass
class TrainConfig:
    """How a method is meta-trained. The inner step size and the support domain depend on the
    method: `TrainConfig.for_method(method)` gives its defaults, `TrainConfig()` the default
    method's (learned.methods.registry.DEFAULT_METHOD)."""

    iterations: int = option(2000, "outer iterations; with --resume, extends the run to this many")
    batch: int = option(16, "tasks per meta-batch")
    outer_lr: float = option(1e-3, "Adam's step size", flags=("--lr",))
    seed: int = option(0, "seed of the model's initialisation and the batches")
    support_domain: str = option("human", "the demos adapted to: human, or robot (MIL, whose inner loss clones "
                                 "their actions); set by the method", cli=False)
    robot_demo_fraction: float = option(0.0, "the fraction of meta-batches (drawn at random, batch by batch) whose "
                                        "support demos are robot videos instead of the support domain's, so a "
                                        "method that adapts from human videos also meets Test Set 3's robot "
                                        "demos; refused for a method trained on robot demos (MIL)")
    enhance_images: bool = option(False, "the paper's image enhancement on support demos: noise or an RGB "
                                  "transformation at Test Set 2's levels")
    enhance_fraction: float = option(0.8, "the fraction of support demos enhanced, with --enhance-images")
    enhance_kinds: tuple[str, ...] = option(ENHANCEMENTS, "comma-separated enhancements to draw from")
    save_every: int = option(250, "checkpoint and validate every N iterations")
    validation_pairs: int = option(64, "pairs of --val scored at each validation")
    inner: InnerLoopConfig = option(factory=InnerLoopConfig, help="the inner loop")
    maml_core: str = option("auto", "the MAML core: loop (one task at a time), vmap (all tasks of a meta-batch at "
                            "once), auto (the faster measured for the device's type and the image size); same gradients")
    loader_workers: int = option(0, "DataLoader worker processes streaming meta-batches from the HDF5 file(s); 0: "
                                 "the split is loaded into memory")
    pretrain_matching_steps: int = option(0, "steps of pretraining on the method's auxiliary losses alone before "
                                          "meta-training (MLMA's appearance_matching, attribute_supervision and "
                                          "arrival_supervision; learned.training.pretrain); 0: none")
    pretrain_batch: int = option(32, "demo-query pairs per pretraining step")
    precision: str = option("fp32", "the meta-loss's arithmetic: fp32, or bf16 mixed precision (autocast; weights, "
                            "gradients and Adam stay float32; learned.training.precision)")

    def __post_init__(self):
        # config.json stores the kinds as a list; one check serves the CLI and a loaded run.
        self.enhance_kinds = tuple(self.enhance_kinds)
        check_enhancements(self.enhance_fraction, self.enhance_kinds)
        if not 0.0 <= self.robot_demo_fraction <= 1.0:
            raise UserError(f"robot_demo_fraction is a fraction of meta-batches, 0 to 1; got {self.robot_demo_fraction}")
        if self.robot_demo_fraction and self.support_domain == "robot":
            raise UserError("robot_demo_fraction mixes robot demos into a method trained on human videos; this "
                            "run's support_domain is robot already")
        if self.pretrain_matching_steps < 0:
            raise UserError(f"pretrain_matching_steps must be at least 0, got {self.pretrain_matching_steps}")
        for name in ("iterations", "batch", "save_every", "validation_pairs", "pretrain_batch"):
            if getattr(self, name) < 1:
                raise UserError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.outer_lr > 0:
            raise UserError(f"outer_lr must be positive, got {self.outer_lr}")
        if self.maml_core not in MAML_CORES:
            raise UserError(f"maml_core must be one of {', '.join(MAML_CORES)}, got {self.maml_core!r}")
        if self.loader_workers < 0:
            raise UserError(f"loader_workers must be at least 0, got {self.loader_workers}")
        check_precision(self.precision)

    @classmethod
    def for_method(cls, method: str, **fields) -> TrainConfig:
        """The defaults for `method` (its inner step size and support domain), then `fields`."""
        defaults = cls(support_domain=method_entry(method).model_type.training_domain,
                       inner=InnerLoopConfig(step_size=inner_step_size(method)))
        return dataclasses.replace(defaults, **fields)


def batch_domain(config: TrainConfig, rng: np.random.Generator) -> str:
    """The support domain of the next meta-batch: the config's, or robot for a fraction
    robot_demo_fraction of the batches. Draws from `rng` only where that fraction is above 0,
    so a run without it takes the batches it always took."""
    if config.robot_demo_fraction and rng.random() < config.robot_demo_fraction:
        return "robot"
    return config.support_domain


class TrainingDiverged(RuntimeError):
    """A loss or weight that is no longer finite: training stops at that step, and the last
    checkpoint written before it stays as it was."""


def check_finite(step: int, out, loss: torch.Tensor | None = None, model: torch.nn.Module | None = None) -> None:
    """Raises TrainingDiverged naming `step` and the last checkpoint in `out` when the loss
    or a weight of `model` is NaN or infinite."""
    from learned.training.checkpoint import read_manifest

    problem = None
    if loss is not None and not bool(torch.isfinite(loss).all()):
        problem = f"the loss is {loss.item()}"
    elif model is not None:
        broken = next((name for name, value in model.state_dict().items()
                       if value.is_floating_point() and not bool(torch.isfinite(value).all())), None)
        if broken:
            problem = f"weight '{broken}' holds NaN or inf"
    if problem is None:
        return
    try:
        manifest = read_manifest(out)
    except ValueError:
        manifest = None
    kept = f"{out} keeps the checkpoint of step {manifest['step']}" if manifest else f"{out} holds no checkpoint yet"
    raise TrainingDiverged(f"{problem} at step {step}: training stopped; {kept} (a lower --lr may help)")


def summary_writer(out, resume_step: int | None = None):
    """TensorBoard's writer for out/tensorboard. On a resume from `resume_step`, the events a
    killed run logged after that step are purged, so replayed steps are not held twice."""
    from torch.utils.tensorboard import SummaryWriter

    purge = resume_step + 1 if resume_step is not None else None
    return SummaryWriter(str(Path(out) / "tensorboard"), purge_step=purge)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _inner_loss(model: MetaModel):
    def inner_loss(params, buffers, support):
        demo, labels = support
        return call(model, params, buffers, demo, mode="inner", support=labels)

    return inner_loss


def adapt_to_demo(model: MetaModel, demo: torch.Tensor, labels: SupportLabels | None, inner: InnerLoopConfig,
                  training: bool):
    """phi for one demonstration (T x 3 x R x R); theta itself for methods without an inner
    loop. Outside training the inner step keeps no graph: evaluation needs phi's values only."""
    params, buffers = module_params(model)
    names = model.adapted_parameter_names()
    if not training:
        params = {k: v.detach() for k, v in params.items()}
    if not names or inner.steps == 0:
        return params, buffers
    if not training:
        return {**params, **_adapted_values(model, demo, labels, inner, names)}, buffers
    config = dataclasses.replace(inner, adapted=names)
    with full_precision(demo.device):
        return adapt(_inner_loss(model), params, buffers, (model.read_demo(demo), labels), config), buffers


def _adapted_values(model: MetaModel, demo: torch.Tensor, labels: SupportLabels | None, inner: InnerLoopConfig,
                    names: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """The adapted parameters after the inner loop, first order and on plain autograd
    (maml.adapt_values): the same values as `adapt` gives outside training."""
    config = dataclasses.replace(inner, adapted=names, first_order=True)
    with torch.no_grad():
        read = model.read_demo(demo)

    def inner_loss(adapted):
        return functional_call(model, adapted, (read,), {"mode": "inner", "support": labels}, tie_weights=False)

    with parameters_frozen(model), full_precision(demo.device):
        return adapt_values(inner_loss, {name: model.get_parameter(name) for name in names}, config)


def meta_loss(model: MetaModel, batch: MetaBatch, inner: InnerLoopConfig, cl_loss: str = "cross_entropy",
              core: str = "loop") -> torch.Tensor:
    """Mean over tasks of the outer loss on the query after adapting to the support, plus the
    method's auxiliary losses (on the support demo, and across the batch)."""
    return task_losses(model, batch, inner, cl_loss, core).mean() + model.batch_loss(batch.support, batch.query_demo)


def task_losses(model: MetaModel, batch: MetaBatch, inner: InnerLoopConfig, cl_loss: str = "cross_entropy",
                core: str = "loop") -> torch.Tensor:
    """Each task's loss (B): the outer loss on its query after adapting to its support, plus
    the method's support loss. `core` (learned.training.maml.MAML_CORES) computes phi one task
    at a time or all at once; the values and gradients agree to float rounding."""
    core = resolve_core(core, batch.query.device, batch.query.shape[-1], model)
    if core == "vmap" and model.adapted_parameter_names() and inner.steps > 0:
        return _task_losses_batched(model, batch, inner, cl_loss)
    params, buffers = module_params(model)
    losses = []
    for task in range(batch.support.shape[0]):
        labels = batch.support_labels.task(task) if batch.support_labels is not None else None
        demo = batch.support[task]
        phi, _ = adapt_to_demo(model, demo, labels, inner, training=True)
        outputs = call(model, phi, buffers, batch.query[task : task + 1], demo=demo)
        loss = outer_loss(outputs, batch.place_W[task : task + 1], batch.cell_index[task : task + 1], cl_loss)
        loss = loss + call(model, params, buffers, demo, mode="support", support=labels)
        losses.append(loss + _auxiliary_loss(model, params, buffers, batch, task))
    return torch.stack(losses)


def _auxiliary_loss(model: MetaModel, params, buffers, batch: MetaBatch, task: int) -> torch.Tensor:
    """The method's auxiliary losses on task `task`'s demo and query (and their bins), with theta."""
    if not (model.has_pair_loss or (model.has_attribute_loss and batch.bins is not None)):
        return batch.query.new_zeros(())
    labels = batch.support_labels.task(task) if batch.support_labels is not None else None
    bins = batch.bins.task(task) if batch.bins is not None else None
    return call(model, params, buffers, batch.query[task : task + 1], mode="auxiliary", demo=batch.support[task],
                support=labels, query_cell=batch.cell_index[task : task + 1], bins=bins)


def _task_losses_batched(model: MetaModel, batch: MetaBatch, inner: InnerLoopConfig, cl_loss: str) -> torch.Tensor:
    """task_losses with every task adapted and predicted at once (torch.func.vmap over tasks)."""
    from torch.func import vmap

    params, buffers = module_params(model)
    count = batch.support.shape[0]
    labels = batch.support_labels or SupportLabels(batch.place_W.new_full((count, 3), float("nan")),
                                                   batch.cell_index.new_full((count,), -1))
    def inner_loss(theta, buffers, support):
        demo, place_W, target_cell = support
        return call(model, theta, buffers, demo, mode="inner", support=SupportLabels(place_W, target_cell))

    config = dataclasses.replace(inner, adapted=model.adapted_parameter_names())
    with full_precision(batch.support.device):
        demos = torch.stack([model.read_demo(batch.support[task]) for task in range(count)])
        phi = adapt_tasks(inner_loss, params, buffers, (demos, labels.place_W, labels.target_cell), config)
    adapted = {name: phi[name] for name in config.adapted}
    shared = {name: value for name, value in phi.items() if name not in adapted}

    def query_loss(adapted_phi, query, demo, place_W, cell_index):
        outputs = call(model, {**shared, **adapted_phi}, buffers, query[None], demo=demo)
        return outer_loss(outputs, place_W[None], cell_index[None], cl_loss)

    losses = vmap(query_loss)(adapted, batch.query, batch.support, batch.place_W, batch.cell_index)
    # The support loss reads theta only (and may branch on its labels): one task at a time.
    support = [call(model, params, buffers, batch.support[task], mode="support",
                    support=batch.support_labels.task(task) if batch.support_labels is not None else None)
               for task in range(count)]
    pairs = [_auxiliary_loss(model, params, buffers, batch, task) for task in range(count)]
    return losses + torch.stack(support) + torch.stack(pairs)


@torch.no_grad()
def predict_adapted(model: MetaModel, phi: dict[str, torch.Tensor], query: torch.Tensor, demo: torch.Tensor | None):
    """The model's outputs with phi; only the adapted parameters are swapped in (the others
    are theta's values). No method ties weights, so the functional call skips its search for
    tied ones (a walk over every submodule, a millisecond a call)."""
    return functional_call(model, {name: phi[name] for name in model.adapted_parameter_names()}, (query,),
                           {"demo": demo}, tie_weights=False)


def evaluate_pairs(model: MetaModel, data: TaskData, pairs, domain: str, inner: InnerLoopConfig, device,
                   records: list | None = None) -> dict:
    """Success of each head within SUCCESS_RADIUS (table plane) of the target bin centre; a
    CL head also as PEAK_HEAD. With `records` (a list), one dict per pair is appended to it:
    the support and query episodes, their tasks, and each head's success and error."""
    if model.needs_demo_actions and domain != "robot":
        raise UserError(f"{model.config.method} adapts from a demo's actions; {data.split} has {domain} demos without them")
    results = {"F": [], "C": [], PEAK_HEAD: []}
    model.eval()
    for start in range(0, len(pairs), 16):
        chunk = pairs[start : start + 16]
        batch = batch_from_pairs(data, chunk, domain, device)
        for task, (_, query_id) in enumerate(chunk):
            demo = batch.support[task]
            phi, buffers = adapt_to_demo(model, demo, batch.support_labels.task(task), inner, training=False)
            outputs = predict_adapted(model, phi, batch.query[task : task + 1], demo)
            target = data.target_centre_W[query_id]
            errors = {head: float(np.linalg.norm(position[:2] - target[:2]))
                      for head, position in head_positions(outputs, data, query_id).items()}
            for head, error in errors.items():
                results[head].append(error <= SUCCESS_RADIUS)
            if records is not None:
                support_id = chunk[task][0]
                records.append({"support": int(support_id), "query": int(query_id),
                                "task_id": int(data.task_ids[support_id]), "query_task_id": int(data.task_ids[query_id]),
                                "success": {head: error <= SUCCESS_RADIUS for head, error in errors.items()},
                                "error_m": errors})
    model.train()
    return {head: float(np.mean(v)) for head, v in results.items() if v}


def grid_softmax(logits: torch.Tensor) -> torch.Tensor:
    """M x M logits -> the probability of each cell."""
    return torch.softmax(logits.flatten(), 0).reshape(logits.shape)


def selection_score(rates: dict[str, float]) -> float:
    """What picks RUN/best: the best of the model's own heads (F, C), so that the paper's
    methods are selected as the paper reads them, not by PEAK_HEAD."""
    return max(rate for head, rate in rates.items() if head != PEAK_HEAD)


def head_positions(outputs: dict, data: TaskData, query_id: int) -> dict[str, np.ndarray]:
    positions = {}
    if "position" in outputs:
        positions["F"] = outputs["position"][0].detach().cpu().numpy()
    if "grid_logits" in outputs:
        calibration = CameraCalibration(data.robot_K[query_id], data.robot_X_WC[query_id], data.resolution, data.resolution)
        logits = outputs["grid_logits"][0].cpu()
        positions["C"] = grid_goal(logits, calibration)
        positions[PEAK_HEAD] = peak_centroid_goal(grid_softmax(logits), calibration)
    return positions


def grid_goal(grid_scores: torch.Tensor | np.ndarray, calibration: CameraCalibration) -> np.ndarray:
    """P = T(argmax cell): the CL head's place position on the bin-top plane (Eq. 11)."""
    grid_size = grid_scores.shape[-1]
    cell = index_to_cell(int(np.argmax(np.asarray(grid_scores).reshape(-1))), grid_size)
    return cell_to_world(cell, calibration, BIN_TOP_HEIGHT, grid_size)


def peak_centroid_goal(cell_weights: torch.Tensor | np.ndarray, calibration: CameraCalibration) -> np.ndarray:
    """Our reading of the CL head, beside Eq. 11's (PEAK_HEAD): T at the centre of mass of the
    head's softmax `cell_weights` (M x M) around their peak (perception.grid.peak_centroid). A
    bin often spans two cells; the argmax then picks either, and its centre can lie more than
    8 cm from the bin's."""
    weights = np.asarray(cell_weights)
    return cell_to_world(peak_centroid(weights), calibration, BIN_TOP_HEIGHT, weights.shape[-1])


# How a predictor's head name reads an M x M grid of non-negative cell scores into a goal.
GRID_READINGS = {"C": grid_goal, PEAK_HEAD: peak_centroid_goal}
