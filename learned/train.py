"""Meta-training and evaluation of the MLMA methods on the benchmark's splits."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from learned.evaluation import SUCCESS_RADIUS
from learned.maml import InnerLoopConfig, adapt, call, module_params
from learned.mlma_daml import MlmaDaml, outer_loss
from learned.task_data import MetaBatch, TaskData, batch_from_pairs
from perception.calibration import CameraCalibration
from perception.grid import cell_to_world, index_to_cell

BIN_TOP_HEIGHT = 0.08


@dataclasses.dataclass
class TrainConfig:
    iterations: int = 2000
    batch: int = 16
    outer_lr: float = 1e-3
    seed: int = 0
    support_domain: str = "human"
    save_every: int = 250
    validate_every: int = 250
    validation_pairs: int = 64
    # The inner loop adapts the heads' gains, which are O(1): a step of 1 (not the paper's
    # 1e-4 over all weights) lets one step move them.
    inner: InnerLoopConfig = dataclasses.field(
        default_factory=lambda: InnerLoopConfig(steps=1, step_size=1.0, grad_clip=30.0)
    )


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _inner_loss(model: MlmaDaml):
    def inner_loss(params, buffers, demo):
        return call(model, params, buffers, demo, inner=True)

    return inner_loss


def adapt_to_demo(model: MlmaDaml, demo: torch.Tensor, inner: InnerLoopConfig, training: bool):
    """phi for one demonstration (T x 3 x R x R). Outside training the inner step keeps no
    graph: evaluation needs phi's values only."""
    params, buffers = module_params(model)
    config = dataclasses.replace(inner, adapted=MlmaDaml.adapted_parameter_names(model))
    if not training:
        config = dataclasses.replace(config, first_order=True)
        params = {k: v.detach() for k, v in params.items()}
    return adapt(_inner_loss(model), params, buffers, demo, config), buffers


def meta_loss(model: MlmaDaml, batch: MetaBatch, inner: InnerLoopConfig) -> torch.Tensor:
    """Mean over tasks of the outer loss on the query after adapting to the support."""
    losses = []
    for task in range(batch.support.shape[0]):
        phi, buffers = adapt_to_demo(model, batch.support[task], inner, training=True)
        outputs = call(model, phi, buffers, batch.query[task : task + 1])
        losses.append(
            outer_loss(model.config, outputs, batch.place_W[task : task + 1], batch.cell_index[task : task + 1])
        )
    return torch.stack(losses).mean()


@torch.no_grad()
def _predict(model, phi, buffers, query):
    return call(model, phi, buffers, query)


def evaluate_pairs(model: MlmaDaml, data: TaskData, pairs, domain: str, inner: InnerLoopConfig, device) -> dict:
    """Success of each head within SUCCESS_RADIUS (table plane) of the target bin centre."""
    results = {"F": [], "C": []}
    model.eval()
    for start in range(0, len(pairs), 16):
        chunk = pairs[start : start + 16]
        batch = batch_from_pairs(data, chunk, domain, device)
        for task, (_, query_id) in enumerate(chunk):
            with torch.enable_grad():
                phi, buffers = adapt_to_demo(model, batch.support[task], inner, training=False)
            outputs = _predict(model, phi, buffers, batch.query[task : task + 1])
            target = data.target_centre_W[query_id]
            for head, position in head_positions(model, outputs, data, query_id).items():
                results[head].append(bool(np.linalg.norm(position[:2] - target[:2]) <= SUCCESS_RADIUS))
    model.train()
    return {head: float(np.mean(v)) for head, v in results.items() if v}


def head_positions(model: MlmaDaml, outputs: dict, data: TaskData, query_id: int) -> dict[str, np.ndarray]:
    positions = {}
    if "position" in outputs:
        positions["F"] = outputs["position"][0].detach().cpu().numpy()
    if "grid_logits" in outputs:
        calibration = CameraCalibration(data.robot_K[query_id], data.robot_X_WC[query_id], data.resolution, data.resolution)
        positions["C"] = grid_goal(outputs["grid_logits"][0], calibration)
    return positions


def grid_goal(grid_scores: torch.Tensor | np.ndarray, calibration: CameraCalibration) -> np.ndarray:
    """P = T(argmax cell): the CL head's place position on the bin-top plane (Eq. 11)."""
    grid_size = grid_scores.shape[-1]
    cell = index_to_cell(int(np.argmax(np.asarray(grid_scores).reshape(-1))), grid_size)
    return cell_to_world(cell, calibration, BIN_TOP_HEIGHT, grid_size)

