"""Checkpoints as LeRobot keeps them: `config.json` (method, config, input size),
`model.safetensors` (weights, never unpickled), and the training state for an exact resume:
`training_state.safetensors` (optimizer tensors, torch RNG) plus `training_state.json`
(step, optimizer scalars, numpy RNG).

`manifest.json` ties the files to one save: the step and the SHA-256 of each file. A save is
one unit: every file is written under a temporary name, then `manifest.pending.json` (the new
manifest) commits the save, then the files are renamed into place and the pending manifest
becomes `manifest.json`. A save cut short before the commit leaves the previous checkpoint as
it was; one cut short after it is completed by the next load. On load each file is checked
against the manifest, so a flipped bit, a truncated copy or a file of another step is refused
with the file's name."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from perception.errors import UserError

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
STATE_TENSORS_FILE = "training_state.safetensors"
STATE_JSON_FILE = "training_state.json"
MANIFEST_FILE = "manifest.json"
PENDING_MANIFEST_FILE = "manifest.pending.json"
# config.json's format: 3 comes with a manifest.json; 2 stores every field of the configs the
# code reads; format 1 lacks some, which load with their defaults. Formats 1 and 2 without a
# manifest load unchecked, and cannot be resumed.
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
# The checkpoints shipped with the package (learned/checkpoints/<name>/).
SHIPPED_CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"


class CheckpointError(UserError):
    """A checkpoint that cannot be used or written; the message names the directory or file and the problem."""


def save_checkpoint(directory: Path, config: dict, model: torch.nn.Module, optimizer=None, step: int = 0,
                    numpy_rng: np.random.Generator | None = None) -> None:
    """Writes config.json, the weights and (with `optimizer`) the training state of `step` as
    one unit (the module's docstring). Weights that are not finite are refused; a write that
    fails (disk full, no permission) raises CheckpointError and leaves the files already in
    `directory` as they were."""
    directory = Path(directory)
    weights = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    for name, value in weights.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{directory}: not saving the checkpoint of step {step}: weight '{name}' holds "
                                  f"non-finite values (NaN or inf)")
    writers = {
        CONFIG_FILE: _json_writer({"format_version": FORMAT_VERSION, **config}),
        WEIGHTS_FILE: lambda path: save_file(weights, str(path)),
    }
    if optimizer is not None:
        tensors, scalars = _training_state(optimizer, step, numpy_rng)
        writers[STATE_TENSORS_FILE] = lambda path: save_file(tensors, str(path))
        writers[STATE_JSON_FILE] = _json_writer(scalars)
    written = []
    try:
        directory.mkdir(parents=True, exist_ok=True)
        _finish_interrupted_save(directory)
        digests = {}
        for name, write in writers.items():
            temporary = _temporary(directory, name)
            written.append(temporary)
            write(temporary)
            digests[name] = _sha256(temporary, sync=True)
        manifest = {"step": int(step), "files": digests}
        pending = directory / (PENDING_MANIFEST_FILE + ".tmp")
        written.append(pending)
        _json_writer(manifest)(pending)
        _fsync(pending)
        os.replace(pending, directory / PENDING_MANIFEST_FILE)  # the commit
    except (OSError, SafetensorError) as error:  # safetensors reports a failed write as its own error
        for path in written:
            path.unlink(missing_ok=True)
        reason = getattr(error, "strerror", None) or str(error)
        raise CheckpointError(f"{directory}: cannot write the checkpoint of step {step} ({reason}); the files "
                              f"already there are unchanged") from None
    try:
        _complete(directory, manifest)
    except OSError as error:
        raise CheckpointError(f"{directory}: the checkpoint of step {step} is committed but not yet in place "
                              f"({error.strerror or error}); the next load completes it") from None


def _training_state(optimizer, step: int, numpy_rng) -> tuple[dict, dict]:
    tensors, scalars = {}, {"step": int(step), "param_groups": optimizer.state_dict()["param_groups"], "state": {}}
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
    return tensors, scalars


def read_manifest(directory: Path) -> dict | None:
    """The checkpoint's manifest (step, and SHA-256 by file name), None where it has none
    (checkpoints of formats 1 and 2). A save interrupted after its commit is completed first."""
    directory = Path(directory)
    pending = directory / PENDING_MANIFEST_FILE
    if pending.is_file():
        manifest = _parse_manifest(pending)
        try:
            _complete(directory, manifest)
        except OSError as error:
            raise CheckpointError(f"{directory}: a save of step {manifest['step']} was interrupted and cannot be "
                                  f"completed here ({error.strerror or error})") from None
    path = directory / MANIFEST_FILE
    return _parse_manifest(path) if path.is_file() else None


def verify_file(directory: Path, name: str, manifest: dict | None) -> Path:
    """The path of checkpoint file `name`, checked against `manifest` (when there is one)."""
    path = Path(directory) / name
    if manifest is None:
        return path
    if name not in manifest["files"]:
        raise CheckpointError(f"{path}: not part of the checkpoint ({MANIFEST_FILE} of step {manifest['step']} "
                              f"does not list it)")
    if not path.is_file():
        raise CheckpointError(f"{path}: missing ({MANIFEST_FILE} lists it for step {manifest['step']})")
    if _sha256(path) != manifest["files"][name]:
        raise CheckpointError(f"{path}: its SHA-256 differs from the one {MANIFEST_FILE} holds for step "
                              f"{manifest['step']}: the file is corrupt (a flipped bit, a partial copy) or from "
                              f"another save")
    return path


def verify_checkpoint(directory: Path) -> dict | None:
    """Checks every file the manifest lists; returns the manifest (None where there is none)."""
    manifest = read_manifest(directory)
    for name in (manifest or {}).get("files", {}):
        verify_file(directory, name, manifest)
    return manifest


def load_config(directory: Path) -> dict:
    directory = Path(directory)
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{directory}: not a checkpoint (no {CONFIG_FILE})")
    manifest = read_manifest(directory)
    verify_file(directory, CONFIG_FILE, manifest)
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CheckpointError(f"{path}: corrupt JSON ({error})") from None
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: expected a JSON object of the run's config, got {type(config).__name__}")
    if config.get("format_version") not in READABLE_VERSIONS:
        raise CheckpointError(f"{path}: format_version {config.get('format_version')}, expected one of "
                              f"{', '.join(map(str, READABLE_VERSIONS))}")
    if manifest is None and config["format_version"] >= 3:
        raise CheckpointError(f"{directory}: no {MANIFEST_FILE} (format_version {config['format_version']} "
                              f"checkpoints carry one); the checkpoint is incomplete")
    return config


def load_weights(directory: Path, model: torch.nn.Module) -> dict | None:
    """Loads model.safetensors into `model`; a missing, corrupt or mismatched file is one error.
    Returns the manifest the weights were verified against (None: a checkpoint without one)."""
    path = Path(directory) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"{directory}: no {WEIGHTS_FILE}")
    manifest = read_manifest(directory)
    verify_file(directory, WEIGHTS_FILE, manifest)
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
    return manifest


def load_training_state(directory: Path, optimizer, numpy_rng: np.random.Generator | None = None) -> int:
    """Restores optimizer and RNG states; returns the step to continue from. The weights,
    config and training state must be those of one save (the manifest's step)."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    if manifest is None:
        raise CheckpointError(f"{directory}: no {MANIFEST_FILE} ties its weights and training state to one step "
                              f"(a run saved before checkpoints carried one); it cannot be resumed")
    for name in (CONFIG_FILE, WEIGHTS_FILE, STATE_TENSORS_FILE, STATE_JSON_FILE):
        verify_file(directory, name, manifest)
    json_path = directory / STATE_JSON_FILE
    try:
        tensors = load_file(str(directory / STATE_TENSORS_FILE))
        scalars = json.loads(json_path.read_text())
    except (SafetensorError, OSError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CheckpointError(f"{directory}: training state missing or corrupt ({error})") from None
    try:
        step = scalars["step"]
        if not isinstance(step, int) or isinstance(step, bool) or step < 0:
            raise UserError(f"'step' is {step!r}, expected a non-negative integer")
        if step != manifest["step"]:
            raise UserError(f"'step' is {step}, {MANIFEST_FILE}'s is {manifest['step']}")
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
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as error:
        problem = f"lacks {error}" if isinstance(error, KeyError) else str(error)
        raise CheckpointError(f"{json_path}: the training state does not fit this run ({problem})") from None
    return step


def _finish_interrupted_save(directory: Path) -> None:
    """Completes a committed save (read_manifest) and removes the temporaries of an uncommitted one."""
    read_manifest(directory)
    for temporary in directory.glob("*.tmp"):
        temporary.unlink()


def _complete(directory: Path, manifest: dict) -> None:
    for name in manifest["files"]:
        temporary = _temporary(directory, name)
        if temporary.is_file():
            os.replace(temporary, directory / name)
    os.replace(directory / PENDING_MANIFEST_FILE, directory / MANIFEST_FILE)


def _parse_manifest(path: Path) -> dict:
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest, dict) or not isinstance(manifest.get("step"), int):
            raise UserError("no integer 'step'")
        if not isinstance(manifest.get("files"), dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in manifest["files"].items()):
            raise UserError("no 'files' mapping names to SHA-256 digests")
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise CheckpointError(f"{path}: corrupt manifest ({error})") from None
    return manifest


def _temporary(directory: Path, name: str) -> Path:
    return directory / (name + ".tmp")


def _sha256(path: Path, sync: bool = False) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
        if sync:
            os.fsync(file.fileno())
    return digest.hexdigest()


def _fsync(path: Path) -> None:
    with open(path, "rb") as file:
        os.fsync(file.fileno())


def _json_writer(payload: dict):
    return lambda path: Path(path).write_text(json.dumps(payload, indent=2))


def write_manifest(directory: Path, step: int) -> dict:
    """A manifest for the files of a checkpoint written without one (format 1 or 2): the files
    as they are now, tied to `step`. Used once for the shipped checkpoints."""
    directory = Path(directory)
    names = [n for n in (CONFIG_FILE, WEIGHTS_FILE, STATE_TENSORS_FILE, STATE_JSON_FILE) if (directory / n).is_file()]
    manifest = {"step": int(step), "files": {name: _sha256(directory / name) for name in names}}
    _json_writer(manifest)(directory / MANIFEST_FILE)
    return manifest

