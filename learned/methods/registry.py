"""The meta-learning methods by name: one explicit table, nothing registered by importing.

Listing the methods imports no model code; `method_entry` imports the one module it needs.
"""

from __future__ import annotations

import dataclasses
import importlib
import typing
from perception.errors import UserError

if typing.TYPE_CHECKING:
    from learned.methods.base import MetaModel


# The inner loop's step size by method, the default of every config that trains or adapts one
# (learned.training.train.TrainConfig.for_method). The MLMA methods adapt only their target
# prototypes, whose inner gradient is divided by the size of AO_k: a step of 50 (not the
# paper's 1e-4 over all weights) lets one step carry them most of the way to the demo's
# descriptor (validation C 83% at 50 and 82% at 200 alike). The others adapt all policy
# weights with MIL's step, 0.005.
MLMA_INNER_STEP_SIZE = 50.0
POLICY_INNER_STEP_SIZE = 0.005
# The paper's eta (its Eq. 6 and the sentence after it), for the faithful MLMA-DAML++.
PAPER_INNER_STEP_SIZE = 1e-4
# What meta-train trains when no method is named, and what the package ships a checkpoint of.
DEFAULT_METHOD = "mlma-daml++"


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    module: str  # where the model and config classes live
    model: str
    config: str
    description: str
    inner_step_size: float = POLICY_INNER_STEP_SIZE


_DAML = "learned.methods.daml"
_MLMA = "learned.methods.mlma_daml"
_CONTEXT = "learned.methods.context_methods"

BUILTIN_METHODS: dict[str, MethodSpec] = {
    "mil": MethodSpec("learned.methods.mil", "Mil", "MilConfig",
                      "MIL: behaviour-cloning inner loss on robot demos, bias transformation, two heads"),
    "daml": MethodSpec(_DAML, "Daml", "DamlConfig", "DAML: learned temporal adaptation loss on keypoints and hidden layer"),
    "daml-linear": MethodSpec(_DAML, "Daml", "DamlConfig", "DAML with the linear (per-frame) adaptation loss"),
    "daml-dagger": MethodSpec(_DAML, "Daml", "DamlConfig", "DAML with a 12-conv-layer ResNet trunk (the paper's ablation)"),
    "daml-star": MethodSpec(_DAML, "Daml", "DamlConfig", "DAML with an 18-conv-layer ResNet trunk (the paper's ablation)"),
    "tar-mil": MethodSpec(_DAML, "TarMil", "DamlConfig", "TaR-MIL: DAML plus a supervised target-recognition module"),
    "mlma-daml": MethodSpec(_MLMA, "MlmaDaml", "MlmaConfig",
                            "MLMA-DAML: n attention heads, weighted inner loss (Eq. 4-6), FCL head", MLMA_INNER_STEP_SIZE),
    "mlma-daml-dagger": MethodSpec(_MLMA, "MlmaDaml", "MlmaConfig",
                                   "MLMA-DAML with every head's kernel 3 (the paper's ablation)", MLMA_INNER_STEP_SIZE),
    "mlma-daml++": MethodSpec(_MLMA, "MlmaDaml", "MlmaConfig",
                              "MLMA-DAML++, prototype variant: attention heads, FCL and CL heads (Eq. 4-11); only "
                              "target prototypes adapt (step 50), designed hue histograms, object-hue prior, corrector "
                              "and denoiser", MLMA_INNER_STEP_SIZE),
    "mlma-daml++-faithful": MethodSpec("learned.methods.mlma_faithful", "MlmaDamlFaithful", "MlmaFaithfulConfig",
                                       "MLMA-DAML++ as the paper writes it: all policy weights adapted, eta 1e-4, "
                                       "Eq. 9's sum, Eq. 10's squared error, RGB only", PAPER_INNER_STEP_SIZE),
    "mlma-daml++c": MethodSpec(_MLMA, "MlmaDaml", "MlmaConfig", "MLMA-DAML++ with the CL head only (the paper's ablation)", MLMA_INNER_STEP_SIZE),
    "tecnets": MethodSpec(_CONTEXT, "TecNets", "ContextConfig", "TecNets: task embedding of the demo + control net, hinge loss"),
    "contextual": MethodSpec(_CONTEXT, "Contextual", "ContextConfig",
                             "contextual: demo's last frame and change stacked with the query"),
}


@dataclasses.dataclass(frozen=True)
class RegisteredMethod:
    name: str
    config_type: type
    model_type: type
    description: str


def method_names() -> list[str]:
    return sorted(BUILTIN_METHODS)


def method_description(name: str) -> str:
    return _spec(name).description


def inner_step_size(name: str) -> float:
    """The method's default inner step size (MLMA_INNER_STEP_SIZE or POLICY_INNER_STEP_SIZE)."""
    return _spec(name).inner_step_size


def method_entry(name: str) -> RegisteredMethod:
    """The method's config and model classes (imports its module)."""
    spec = _spec(name)
    module = importlib.import_module(spec.module)
    return RegisteredMethod(name, getattr(module, spec.config), getattr(module, spec.model), spec.description)


def build_model(method: str, **config_fields) -> MetaModel:
    entry = method_entry(method)
    config = entry.config_type(method=method, **config_fields)
    return entry.model_type(config)


def config_fields_of(method: str) -> set[str]:
    return {field.name for field in dataclasses.fields(method_entry(method).config_type)}


def _spec(name: str) -> MethodSpec:
    if name not in BUILTIN_METHODS:
        raise UserError(f"unknown method '{name}'; known: {', '.join(method_names())}")
    return BUILTIN_METHODS[name]
