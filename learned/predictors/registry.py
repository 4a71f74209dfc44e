"""Goal predictors by name: one explicit table of the built-ins, nothing registered by importing.

    from learned.predictors.registry import make_goal_predictor
    predictor = make_goal_predictor("color-match")

A built-in's module is imported only when it is built. Outside predictors are named
'module:Class' (a GoalPredictor subclass), or added with `register_goal_predictor` (a class or
a factory).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from collections.abc import Callable

from learned.methods.registry import method_description, method_names
from learned.predictors.interface import GoalPredictor
from perception.errors import UserError


@dataclasses.dataclass(frozen=True)
class PredictorSpec:
    target: str  # "module:attribute" of the factory
    description: str


_FIXED: dict[str, PredictorSpec] = {
    "oracle": PredictorSpec("learned.predictors.baselines:OraclePredictor",
                            "the true target (privileged): the ceiling"),
    "oracle-cell": PredictorSpec("learned.predictors.baselines:OracleCellPredictor",
                                 "the centre of the true target's grid cell (privileged): Eq. 11's ceiling"),
    "random": PredictorSpec("learned.predictors.baselines:RandomBinPredictor",
                            "a uniformly random bin of the scene (privileged bin centres): chance"),
    "constant": PredictorSpec("learned.predictors.floors:ConstantPredictor",
                              "one place position for every query (position= or data=TRAIN.h5's mean target)"),
    "bin-centroid": PredictorSpec("learned.predictors.floors:BinCentroidPredictor",
                                  "the centroid of the scene's bin centres (privileged bin centres)"),
    "random-cell": PredictorSpec("learned.predictors.floors:RandomCellPredictor",
                                 "a uniformly random grid cell read by Eq. 11's T: a CL head's chance"),
    "hue-histogram": PredictorSpec("learned.predictors.hue_histogram:HueHistogramMatch",
                                   "MLMA-DAML++'s colour pathway with nothing learned"),
    "color-match": PredictorSpec("learned.predictors.color_match:ColorMatchPredictor",
                                 "OpenCV colour matching of the demo's target colour, nothing learned"),
    "shape-pattern": PredictorSpec("learned.predictors.shape_pattern:ShapePatternPredictor",
                                   "OpenCV outline (Hu moments) and floor-pattern matching of the demo's target bin, "
                                   "no colour, nothing learned"),
}
_META = "learned.predictors.meta_predictor:predictor_class"

# Predictors added at run time by register_goal_predictor (empty unless a user adds one).
_ADDED: dict[str, Callable[..., GoalPredictor]] = {}


def builtin_goal_predictors() -> dict[str, str]:
    """name -> one-line description of every built-in (imports nothing)."""
    described = {name: spec.description for name, spec in _FIXED.items()}
    described.update({name: f"meta-learned: {method_description(name)}" for name in method_names()})
    return dict(sorted(described.items()))


def available_goal_predictors() -> list[str]:
    return sorted({*builtin_goal_predictors(), *_ADDED})


def register_goal_predictor(name: str, factory: Callable[..., GoalPredictor]) -> None:
    """Adds a predictor under `name` (an explicit call; nothing registers itself on import)."""
    if name in available_goal_predictors():
        raise UserError(f"goal predictor '{name}' is already registered")
    _ADDED[name] = factory


def goal_predictor_factory(name: str) -> Callable[..., GoalPredictor]:
    """The class or factory `make_goal_predictor(name)` calls (imports its module)."""
    if ":" in name:
        factory = _load(name, f"cannot load goal predictor '{name}'")
        # Checked before anything is called: an outside name must be a GoalPredictor class.
        if not (isinstance(factory, type) and issubclass(factory, GoalPredictor)):
            raise UserError(f"'{name}' is not a GoalPredictor subclass")
        if inspect.isabstract(factory):
            raise UserError(f"'{name}' is abstract (it does not implement predict)")
        return factory
    if name in _ADDED:
        return _ADDED[name]
    if name in _FIXED:
        return _load(_FIXED[name].target, f"built-in goal predictor '{name}' failed to load")
    if name in method_names():
        return _load(_META, "the meta-learned predictors failed to load")(name)
    raise UserError(f"unknown goal predictor '{name}'; known: {', '.join(available_goal_predictors())}")


def make_goal_predictor(name: str, **kwargs) -> GoalPredictor:
    """A predictor by registry name, or an outside one given as 'module:Class'."""
    factory = goal_predictor_factory(name)
    predictor = _construct(name, factory, kwargs)
    if not isinstance(predictor, GoalPredictor):
        raise UserError(f"'{name}' is not a GoalPredictor")
    if ":" not in name:
        predictor.name = name
    return predictor


def _load(target: str, message: str):
    module_name, _, attribute = target.partition(":")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as error:
        if module_name.startswith("learned."):  # a broken built-in is a bug: keep its traceback
            raise
        raise UserError(f"{message}: {error}") from None


def _construct(name: str, factory, kwargs: dict) -> GoalPredictor:
    """factory(**kwargs), with options it does not take (--head or --checkpoint for a predictor
    that has none) as one clear error instead of a TypeError."""
    signature = inspect.signature(factory)
    try:
        signature.bind(**kwargs)
    except TypeError as error:
        refused = sorted(set(kwargs) - set(signature.parameters))
        if not refused:  # every option is known; the call fails for another reason
            raise UserError(f"goal predictor '{name}': {error}") from None
        raise UserError(f"goal predictor '{name}' takes no option {', '.join(refused)} "
                         f"(its options: {', '.join(signature.parameters) or 'none'})") from None
    return factory(**kwargs)
