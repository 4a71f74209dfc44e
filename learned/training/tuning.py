"""The tuning sweep of the factorial (`tune`): every method gets the same budget, a grid of
its adaptation scale x the outer learning rate on short runs, scored on validation only.

    tune --grid configs/tuning.yaml --runs runs/tuning --train data64/paper_train.h5 \
        --val data64/paper_val.h5 --val-robot data64/paper_test3_val.h5 --jobs 2

A grid file (configs/tuning.yaml) names, for each method, the model options of its frozen
cell, one axis (`inner_lr`, the inner step size, or a field of the method's config such as
TecNets' `margin`) with its values, and shares the outer learning rates, the iterations and the
seed. Each cell trains with `meta-train --config TRAIN_CONFIG` into RUNS/<method>/<cell>, is
resumed when interrupted, and its final weights are scored with the cell's own demos and with
another task's (`meta-eval --swap-demos`) on the validation split; learned.reporting.tuning
then reads each method's choice from the scores.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from learned.config import ConfigError, load_yaml
from learned.methods.registry import method_entry, method_names
from learned.training.runs import model_options, run_is_locked, run_lock, spec_from_mappings
from learned.training.table_runs import evaluated_checkpoint, finished, run_logged
from perception.errors import UserError

INNER_LR = "inner_lr"  # the axis that is the inner loop's step size, not a model field
EVALUATIONS = (("eval_own.json", ()), ("eval_swapped.json", ("--swap-demos",)))


@dataclasses.dataclass(frozen=True)
class MethodGrid:
    method: str
    options: tuple[str, ...]  # FIELD=VALUE model options of the method's frozen cell
    axis: str  # inner_lr or a field of the method's config
    values: tuple[float, ...]
    robot_demos: bool = False  # validated on robot demos (MIL's inner loss reads their actions)


@dataclasses.dataclass(frozen=True)
class Cell:
    grid: MethodGrid
    value: float
    outer_lr: float

    @property
    def name(self) -> str:
        return f"{'step' if self.grid.axis == INNER_LR else self.grid.axis}{self.value:g}_lr{self.outer_lr:g}"


@dataclasses.dataclass(frozen=True)
class TuningGrid:
    train_config: Path
    iterations: int
    seed: int
    outer_lr: tuple[float, ...]
    methods: tuple[MethodGrid, ...]

    def cells(self, methods: list[str] | None = None) -> list[Cell]:
        """Every cell, method by method in the file's order (only `methods` when given)."""
        return [Cell(grid, value, lr) for grid in self.methods if not methods or grid.method in methods
                for value in grid.values for lr in self.outer_lr]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers(value, where: str) -> tuple[float, ...]:
    """A non-empty list of positive numbers, integers kept as integers (an integer field's axis)."""
    if not isinstance(value, list) or not value or not all(_is_number(v) and v > 0 for v in value):
        raise UserError(f"{where}: expected a non-empty list of positive numbers, got {value!r} "
                        "(YAML reads 1e-3 as text: write 1.0e-3)")
    if len(set(value)) != len(value):
        raise UserError(f"{where}: {value!r} lists a value twice")
    return tuple(value)


def load_grid(path: Path) -> TuningGrid:
    """The grid of a YAML file; a wrong key, method, axis or value is a UserError naming it."""
    path = Path(path)
    try:
        mapping = load_yaml(path)
    except (OSError, ConfigError) as error:
        raise UserError(str(error) if str(path) in str(error) else f"{path}: {error}") from None
    known = {"train_config", "iterations", "seed", "outer_lr", "methods"}
    if not isinstance(mapping, dict) or set(mapping) - known or "methods" not in mapping:
        raise UserError(f"{path}: expected a mapping of {sorted(known)} (with 'methods')")
    iterations, seed = mapping.get("iterations", 500), mapping.get("seed", 0)
    if not (isinstance(iterations, int) and not isinstance(iterations, bool) and iterations >= 1
            and isinstance(seed, int) and not isinstance(seed, bool)):
        raise UserError(f"{path}: iterations must be a positive integer and seed an integer")
    outer = tuple(float(v) for v in _numbers(mapping.get("outer_lr", [1e-3]), f"{path}: outer_lr"))
    train_config = mapping.get("train_config", "factorial.yaml")
    if not isinstance(train_config, str) or not train_config:
        raise UserError(f"{path}: train_config: expected a file name, got {train_config!r}")
    train_config = (path.parent / train_config).resolve()
    if not train_config.is_file():
        raise UserError(f"{path}: train_config {train_config} is not a file")
    grids = []
    methods = mapping["methods"]
    if not isinstance(methods, dict) or not methods:
        raise UserError(f"{path}: methods: expected a mapping of method names to their grids")
    for method, entry in methods.items():
        where = f"{path}: methods.{method}"
        if method not in method_names():
            raise UserError(f"{where}: unknown method (known: {', '.join(method_names())})")
        if not isinstance(entry, dict) or set(entry) - {"options", "axis", "values", "robot_demos"}:
            raise UserError(f"{where}: expected options, axis, values and optionally robot_demos")
        axis = entry.get("axis", INNER_LR)
        fields = {f.name for f in dataclasses.fields(method_entry(method).config_type)}
        if not isinstance(axis, str) or (axis != INNER_LR and axis not in fields):
            raise UserError(f"{where}: axis '{axis}' is neither {INNER_LR} nor a field of {method}'s config")
        options = entry.get("options") or []
        if not isinstance(options, list) or not all(isinstance(o, str) for o in options):
            raise UserError(f"{where}: options: expected a list of FIELD=VALUE strings")
        values = _numbers(entry.get("values"), f"{where}.values")
        if axis == INNER_LR:
            values = tuple(float(v) for v in values)
        grids.append(MethodGrid(method, tuple(options), axis, values, bool(entry.get("robot_demos", False))))
    grid = TuningGrid(train_config, iterations, seed, outer, tuple(grids))
    names: dict[str, Cell] = {}
    for cell in grid.cells():
        check_cell(grid, cell)  # a switch the method cannot use fails here, before any training
        key = f"{cell.grid.method}/{cell.name}"
        if key in names:  # values that print alike would share a run directory
            raise UserError(f"{path}: cells {names[key].value!r} and {cell.value!r} of {cell.grid.method} "
                            f"both name the run {key}")
        names[key] = cell
    return grid


def cell_mapping(grid: TuningGrid, cell: Cell) -> dict:
    """The run config fields of a cell, over the train config file's."""
    model = model_options(cell.grid.method, list(cell.grid.options))
    train: dict = {"iterations": grid.iterations, "seed": grid.seed, "outer_lr": cell.outer_lr}
    if cell.grid.axis == INNER_LR:
        train["inner"] = {"step_size": cell.value}
    else:
        model[cell.grid.axis] = model_options(cell.grid.method, [f"{cell.grid.axis}={cell.value}"])[cell.grid.axis]
    return {"method": cell.grid.method, "model": model, "train": train}


def check_cell(grid: TuningGrid, cell: Cell) -> None:
    """Builds the cell's method config as meta-train would (a UserError naming the cell if it
    cannot be built: a switch its method does not have, a value out of range)."""
    try:
        spec = spec_from_mappings(load_yaml(grid.train_config), cell_mapping(grid, cell),
                                  where=(str(grid.train_config), "the grid"))
        method_entry(spec.method).config_type(**{"resolution": 64, **spec.model, "method": spec.method})
    except (UserError, ConfigError, TypeError, ValueError) as error:
        raise UserError(f"cell {cell.grid.method}/{cell.name}: {error}") from None


@dataclasses.dataclass
class TuningPlan:
    grid: TuningGrid
    runs: Path
    train: list[Path]
    val: Path | None = None  # needed to train and score; reading the scores back needs neither
    val_robot: Path | None = None

    def directory(self, cell: Cell) -> Path:
        return self.runs / cell.grid.method / cell.name

    def validation(self, cell: Cell) -> Path:
        if cell.grid.robot_demos:
            if self.val_robot is None:
                raise UserError(f"{cell.grid.method} validates on robot demos: pass --val-robot")
            return self.val_robot
        if self.val is None:
            raise UserError("--val is required to train and score the cells")
        return self.val


def check_run_matches(plan: TuningPlan, cell: Cell) -> None:
    """A cell's existing run must be the one the grid describes now (a grid edited after
    the run started would otherwise have the old run skipped as done and recorded as new)."""
    config_path = plan.directory(cell) / "config.json"
    if not config_path.is_file():
        return
    config = json.loads(config_path.read_text())
    mapping = cell_mapping(plan.grid, cell)
    expected = {"method": mapping["method"], "train.iterations": plan.grid.iterations, "train.seed": plan.grid.seed,
                "train.outer_lr": cell.outer_lr,
                **{f"model.{k}": v for k, v in mapping["model"].items()}}
    if cell.grid.axis == INNER_LR:
        expected["train.inner.step_size"] = cell.value
    for key, value in expected.items():
        found = config
        for part in key.split("."):
            found = found.get(part) if isinstance(found, dict) else None
        if found != value:
            raise UserError(f"{plan.directory(cell)}: its run has {key} = {found!r} where the grid gives {value!r} "
                            "(remove the run, or use another --runs)")


def train_command(plan: TuningPlan, cell: Cell) -> list[str]:
    directory = plan.directory(cell)
    if (directory / "config.json").is_file():
        return [sys.executable, "-m", "learned.cli.meta_train", "--out", str(directory), "--resume"]
    mapping = cell_mapping(plan.grid, cell)
    command = [sys.executable, "-m", "learned.cli.meta_train", "--config", str(plan.grid.train_config),
               "--method", cell.grid.method, "--data", *map(str, plan.train), "--val", str(plan.validation(cell)),
               "--out", str(directory), "--seed", str(plan.grid.seed), "--iterations", str(plan.grid.iterations),
               "--lr", repr(cell.outer_lr)]
    if "inner" in mapping["train"]:
        command += ["--inner-lr", repr(cell.value)]
    for field, value in mapping["model"].items():
        command += ["--model-option", f"{field}={str(value).lower() if isinstance(value, bool) else value}"]
    return command


def eval_commands(plan: TuningPlan, cell: Cell) -> list[list[str]]:
    directory = plan.directory(cell)
    commands = []
    for name, extra in EVALUATIONS:
        out = directory / name
        if (out.is_file() and evaluated_checkpoint(out) == directory.resolve()
                and evaluated_data(out) == plan.validation(cell).resolve()):
            continue  # scored, on this split: an evaluation of another split is done again
        commands.append([sys.executable, "-m", "learned.cli.meta_eval", "--checkpoint", str(directory),
                         "--data", str(plan.validation(cell)), "--json", str(out), *extra])
    return commands


def evaluated_data(eval_json: Path) -> Path | None:
    try:
        return Path(json.loads(eval_json.read_text())["settings"]["data"]).resolve()
    except (OSError, ValueError, KeyError, TypeError):
        return None  # unreadable: evaluate again


def run_cell(plan: TuningPlan, cell: Cell) -> int:
    directory = plan.directory(cell)
    log = directory.parent / f"{cell.name}.log"
    if directory.is_dir() and not (directory / "config.json").is_file() and not run_is_locked(directory):
        shutil.rmtree(directory)  # stopped before its first checkpoint: nothing to resume
    code = 0 if finished(directory) else run_logged([train_command(plan, cell)], log)
    if code == 0:
        with contextlib.ExitStack() as held:
            try:  # one scorer at a time: a second sweep on the same runs leaves this cell to the first
                held.enter_context(run_lock(directory, doing="scored"))
            except UserError as error:
                print(f"{cell.grid.method} {cell.name}: skipped, {error}", flush=True)
                return 1
            code = run_logged(eval_commands(plan, cell), log)
    print(f"{cell.grid.method} {cell.name}: {'done' if code == 0 else f'failed ({code}), see {log}'}", flush=True)
    return code


def run_tuning(plan: TuningPlan, methods: list[str] | None = None, jobs: int = 2) -> int:
    """Every cell of the grid, `jobs` at a time; a finished cell is skipped, an interrupted one
    resumed; 0 when all succeeded."""
    cells = plan.grid.cells(methods)
    for cell in cells:  # before anything runs: a missing split, a run of another grid
        plan.validation(cell)
        check_run_matches(plan, cell)
    with ThreadPoolExecutor(jobs) as pool:
        codes = list(pool.map(lambda cell: run_cell(plan, cell), cells))
    return 0 if not any(codes) else 1
