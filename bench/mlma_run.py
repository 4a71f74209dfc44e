"""The MLMA run a reading benchmark (attribute_readout, probe_frozen_features) reads: its model
with the run's weights, in eval mode, or one UserError naming what is wrong."""

from __future__ import annotations

from pathlib import Path

from learned.methods.mlma_daml import MlmaDaml
from learned.training.checkpoint import CheckpointError, load_weights
from learned.training.runs import load_run
from perception.errors import UserError


def load_mlma_run(run: Path) -> tuple[MlmaDaml, object, dict]:
    """(model, its TrainConfig, the run's config.json) of an MLMA run folder."""
    try:
        model, train_config, config = load_run(run)
        load_weights(run, model)
    except CheckpointError as error:
        raise UserError(str(error)) from None
    if not isinstance(model, MlmaDaml):
        raise UserError(f"{run} is a {config.get('method')} run; this reads MLMA runs")
    model.eval()
    return model, train_config, config
