"""Why a learned row does or does not use the demo, measured on a split's pairs: how far the
inner step moves the output, how far another task's demo moves it, (grid heads) how often the
chosen cell is the same whichever demo is shown, and (F heads) how many units of the first
hidden layer are live: positive for at least one of the pairs' queries. A ReLU head whose
units are all dead outputs its last bias whatever the demo, and no gradient reaches what feeds
it (with leaky ReLUs, "live" still means positive, but a small gradient passes).

For the grid head, distances are the total variation between the cell distributions (0: the
same, 1: disjoint); for the F head, metres on the table plane.
"""

from __future__ import annotations

import numpy as np
import torch

from learned.data.task_data import TaskData, batch_from_pairs
from learned.training.evaluation import swapped_pairs
from learned.training.maml import InnerLoopConfig
from learned.training.train import adapt_to_demo, predict_adapted


def _output(model, phi, query, demo) -> tuple[str, np.ndarray]:
    outputs = predict_adapted(model, phi, query, demo)
    if "grid_logits" in outputs:
        return "C", torch.softmax(outputs["grid_logits"].flatten(1), dim=1)[0].cpu().numpy()
    return "F", outputs["position"][0, :2].cpu().numpy()


def _distance(head: str, a: np.ndarray, b: np.ndarray) -> float:
    return float(0.5 * np.abs(a - b).sum()) if head == "C" else float(np.linalg.norm(a - b))


def _first_activation(model) -> torch.nn.Module | None:
    layers = dict(model.named_modules()).get(model.position_hidden) if model.position_hidden else None
    if layers is None:  # no fully connected F layers (a model of the method without an F head)
        return None
    return next((m for m in layers.modules() if isinstance(m, (torch.nn.ReLU, torch.nn.LeakyReLU))), None)


def adaptation_diagnostics(model, data: TaskData, pairs: list[tuple[int, int]], domain: str, inner: InnerLoopConfig,
                           device="cpu", swap_seed: int = 0) -> dict:
    """Means over `pairs` of: inner_step (theta's output against phi's, own demo),
    demo_effect (phi of the own demo against phi of a swapped one), and for a grid head
    same_cell_when_swapped (the fraction of pairs whose argmax cell does not change); for a
    model with a fully connected F head (also beside a C head), live_units and units: the first
    hidden layer's units positive for at least one pair's query after adaptation to its own demo."""
    model.eval()
    live: list[torch.Tensor] = []
    activation = _first_activation(model)
    recording = [False]  # only the outputs adapted to the pair's own demo count

    def record_live_units(module, inputs, output):
        if recording[0]:
            live.append((output > 0).flatten(1).any(0))

    hook = activation.register_forward_hook(record_live_units) if activation is not None else None
    try:
        swapped = swapped_pairs(pairs, data.task_ids, swap_seed)
        inner_step, demo_effect, same_cell = [], [], []
        for (support, query), (other, _) in zip(pairs, swapped):
            batch = batch_from_pairs(data, [(support, query), (other, query)], domain, device)
            outputs = {}
            for index, name in enumerate(("own", "swapped")):
                demo = batch.support[index]
                phi, _ = adapt_to_demo(model, demo, batch.support_labels.task(index), inner, training=False)
                recording[0] = name == "own"
                head, outputs[name] = _output(model, phi, batch.query[:1], demo)
                recording[0] = False
                if name == "own":
                    theta = {k: v.detach() for k, v in dict(model.named_parameters()).items()}
                    _, outputs["theta"] = _output(model, theta, batch.query[:1], demo)
            inner_step.append(_distance(head, outputs["own"], outputs["theta"]))
            demo_effect.append(_distance(head, outputs["own"], outputs["swapped"]))
            if head == "C":
                same_cell.append(int(np.argmax(outputs["own"])) == int(np.argmax(outputs["swapped"])))
    finally:
        if hook is not None:
            hook.remove()
        model.train()
    result = {"head": head, "pairs": len(pairs), "inner_step": float(np.mean(inner_step)),
              "demo_effect": float(np.mean(demo_effect)),
              "unit": "total variation" if head == "C" else "metres"}
    if same_cell:
        result["same_cell_when_swapped"] = float(np.mean(same_cell))
    if live:  # an F head's, also beside a C head
        units = torch.stack(live).any(0)
        result["live_units"], result["units"] = int(units.sum()), int(units.numel())
    return result
