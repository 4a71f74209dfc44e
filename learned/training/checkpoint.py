"""Checkpoints as LeRobot keeps them: `config.json` (method, config, input size),
`model.safetensors` (weights, never unpickled), and the training state for an exact resume:
`training_state.safetensors` (optimizer tensors, torch RNG) plus `training_state.json`
(step, optimizer scalars, numpy RNG)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
STATE_TENSORS_FILE = "training_state.safetensors"
STATE_JSON_FILE = "training_state.json"
# config.json's format: 2 stores every field of the configs the code reads; format 1 lacks
# some, which load with their defaults.
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
# The checkpoints shipped with the package (learned/checkpoints/<name>/).
SHIPPED_CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the directory and the problem."""


def save_checkpoint(directory: Path, config: dict, model: torch.nn.Module, optimizer=None, step: int = 0,
                    numpy_rng: np.random.Generator | None = None) -> None:
    """Writes every file through a temporary name and a rename."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _atomic_json(directory / CONFIG_FILE, {"format_version": FORMAT_VERSION, **config})
    weights = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    _atomic(directory / WEIGHTS_FILE, lambda path: save_file(weights, str(path)))
    if optimizer is None:
        return
    tensors, scalars = {}, {"step": step, "param_groups": optimizer.state_dict()["param_groups"], "state": {}}
    for index, state in optimizer.state_dict()["state"].items():
        scalars["state"][str(index)] = {}
        for key, value in state.items():
            if torch.is_tensor(value):
                tensors[f"optimizer.{index}.{key}"] = value.detach().contiguous().cpu()
            else:
                scalars["state"][str(index)][key] = value
    tensors["rng.torch"] = torch.get_rng_state()
    if numpy_rng is not None:
        scalars["rng.numpy"] = numpy_rng.bit_generator.state
    _atomic(directory / STATE_TENSORS_FILE, lambda path: save_file(tensors, str(path)))
    _atomic_json(directory / STATE_JSON_FILE, scalars)


def load_config(directory: Path) -> dict:
    directory = Path(directory)
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{directory}: not a checkpoint (no {CONFIG_FILE})")
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path}: corrupt JSON ({error})") from None
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: expected a JSON object of the run's config, got {type(config).__name__}")
    if config.get("format_version") not in READABLE_VERSIONS:
        raise CheckpointError(f"{path}: format_version {config.get('format_version')}, expected one of "
                              f"{', '.join(map(str, READABLE_VERSIONS))}")
    return config


def load_weights(directory: Path, model: torch.nn.Module) -> None:
    """Loads model.safetensors into `model`; a missing, corrupt or mismatched file is one error."""
    path = Path(directory) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"{directory}: no {WEIGHTS_FILE}")
    try:
        weights = load_file(str(path))
    except (SafetensorError, OSError) as error:
        raise CheckpointError(f"{path}: corrupt weights ({error})") from None
    expected = model.state_dict()
    missing, unexpected = set(expected) - set(weights), set(weights) - set(expected)
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: weights do not fit this model (missing {sorted(missing)[:3]}, unexpected {sorted(unexpected)[:3]})"
        )
    for name, value in weights.items():
        if value.shape != expected[name].shape:
            raise CheckpointError(f"{path}: '{name}' has shape {tuple(value.shape)}, the model needs {tuple(expected[name].shape)}")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{path}: '{name}' holds non-finite values (NaN or inf); the weights are broken")
    model.load_state_dict(weights)


def load_training_state(directory: Path, optimizer, numpy_rng: np.random.Generator | None = None) -> int:
    """Restores optimizer and RNG states; returns the step to continue from."""
    directory = Path(directory)
    try:
        tensors = load_file(str(directory / STATE_TENSORS_FILE))
        scalars = json.loads((directory / STATE_JSON_FILE).read_text())
    except (SafetensorError, OSError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{directory}: training state missing or corrupt ({error})") from None
    state = {}
    for index, entries in scalars["state"].items():
        state[int(index)] = dict(entries)
    for key, value in tensors.items():
        if key.startswith("optimizer."):
            _, index, name = key.split(".", 2)
            state.setdefault(int(index), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": scalars["param_groups"]})
    torch.set_rng_state(tensors["rng.torch"])
    if numpy_rng is not None and "rng.numpy" in scalars:
        numpy_rng.bit_generator.state = scalars["rng.numpy"]
    return int(scalars["step"])


def _atomic(path: Path, write) -> None:
    temporary = path.with_name(path.name + ".tmp")
    write(temporary)
    os.replace(temporary, path)


def _atomic_json(path: Path, payload: dict) -> None:
    _atomic(path, lambda p: Path(p).write_text(json.dumps(payload, indent=2)))
