"""The configs (one set of defaults, YAML files, config.json) and the command lines built from them."""

import dataclasses
import importlib
import importlib.metadata
import json
import re
import sys
from pathlib import Path

import pytest
import yaml

from learned.config import ConfigError, as_mapping, check_mapping, dump_yaml, load_yaml, merged
from learned.methods.registry import DEFAULT_METHOD, inner_step_size, method_names
from learned.training.maml import InnerLoopConfig
from learned.training.runs import RunSpec, load_run, spec_from_mappings
from learned.training.train import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SHIPPED = ROOT / "learned" / "checkpoints"
# The command-line modules whose parsers this project builds (build_parser()).
PARSERS = ["learned.cli.meta_train", "learned.cli.train_colour_corrector", "learned.cli.table_runs",
           "stack.cli.pick_to_bin", "stack.cli.make_demos", "stack.cli.eval_offline", "stack.cli.closed_loop_table",
           "learned.cli.meta_eval", "learned.cli.factorial_table"]


def meta_train_args(*argv):
    from learned.cli.meta_train import build_parser

    return build_parser().parse_args(list(argv))


# ------------------------------------------------------------------------------------------------
# One set of defaults


@pytest.mark.parametrize("method", method_names())
def test_each_method_trains_and_benchmarks_with_the_registrys_inner_step(method, monkeypatch):
    from learned.cli.meta_train import spec_from_args

    expected = 1e-4 if method == "mlma-daml++-faithful" else 50.0 if method.startswith("mlma") else 0.005
    assert inner_step_size(method) == expected
    assert TrainConfig.for_method(method).inner.step_size == expected
    assert spec_from_args(meta_train_args("--method", method)).train.inner.step_size == expected
    # bench/bench_learned.py times the configuration meta-train trains.
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    bench = importlib.import_module("bench_learned")
    seen = []

    def recording_loss(model, batch, inner):
        seen.append(inner)
        return next(model.parameters()).sum() * 0

    monkeypatch.setattr(bench, "meta_loss", recording_loss)
    bench.training_throughput(method, 32, 1, 1)
    assert seen and all(inner == TrainConfig.for_method(method).inner for inner in seen)


def test_the_default_configs_are_the_default_methods_and_the_command_lines():
    from learned.cli.meta_train import spec_from_args

    assert TrainConfig() == TrainConfig.for_method(DEFAULT_METHOD)
    assert InnerLoopConfig().step_size == TrainConfig().inner.step_size == inner_step_size(DEFAULT_METHOD) == 50.0
    assert TrainConfig.for_method("mil").support_domain == "robot"
    for method in ("mlma-daml++", "daml", "mil"):
        spec = spec_from_args(meta_train_args("--method", method))
        assert spec.train == TrainConfig.for_method(method) and spec.model == {}


# ------------------------------------------------------------------------------------------------
# YAML


def test_yaml_round_trip_of_the_training_and_run_configs():
    train = dataclasses.replace(TrainConfig.for_method("daml"), batch=3, enhance_kinds=("rgb_transform",),
                                inner=InnerLoopConfig(steps=2, step_size=0.01, grad_clip=None))
    text = dump_yaml(as_mapping(train))
    assert merged(TrainConfig(), check_mapping(TrainConfig, load_yaml_text(text))) == train
    spec = spec_from_mappings({"method": "daml", "model": {"channels": 8}, "train": as_mapping(train),
                               "data": ["a.h5"], "val": "v.h5"})
    back = spec_from_mappings(load_yaml_text(dump_yaml(as_mapping(spec))))
    assert back == spec and back.data == [Path("a.h5")] and back.train == train


def load_yaml_text(text):
    import yaml

    return yaml.safe_load(text)


def test_command_line_overrides_the_file_which_overrides_the_defaults(tmp_path):
    from learned.cli.meta_train import spec_from_args

    config = tmp_path / "c.yaml"
    config.write_text("method: daml\nmodel: {channels: 8}\ntrain: {batch: 8, iterations: 5, outer_lr: 1e-4, "
                      "inner: {step_size: 0.1}}\ndata: [a.h5]\n")
    spec = spec_from_args(meta_train_args("--config", str(config), "--batch", "4", "--channels", "6"))
    assert spec.method == "daml" and spec.model == {"channels": 6} and spec.data == [Path("a.h5")]
    assert (spec.train.batch, spec.train.iterations, spec.train.outer_lr, spec.train.inner.step_size) == (4, 5, 1e-4, 0.1)
    assert spec.train.save_every == TrainConfig().save_every  # neither file nor command line: the default
    # A method named on the command line brings its own defaults, which the file still overrides.
    other = spec_from_args(meta_train_args("--config", str(config), "--method", "mlma-daml++", "--inner-lr", "7",
                                           "--no-enhance-images", "--inner-grad-clip", "none"))
    assert other.method == "mlma-daml++" and other.train.inner.step_size == 7.0 and other.train.inner.grad_clip is None
    assert other.train.batch == 8 and other.train.enhance_images is False


def test_print_config_writes_a_file_that_gives_the_same_run(tmp_path, capsys):
    from learned.cli.meta_train import spec_from_args, train_main

    argv = ["--config", str(CONFIGS / "table.yaml"), "--method", "mil", "--data", "t.h5", "--lr", "3e-4"]
    assert train_main([*argv, "--print-config"]) == 0
    printed = tmp_path / "printed.yaml"
    printed.write_text(capsys.readouterr().out)
    spec = spec_from_args(meta_train_args(*argv))
    assert spec_from_mappings(load_yaml(printed)) == spec
    assert spec.train.support_domain == "robot" and spec.train.inner.step_size == 0.005 and spec.train.outer_lr == 3e-4


def test_a_run_trained_from_a_config_file_records_it(train_file, tmp_path):
    from learned.cli.meta_train import train_main

    config = tmp_path / "tiny.yaml"
    config.write_text(f"model: {{channels: 4}}\ntrain: {{iterations: 1, batch: 1, save_every: 1, seed: 3}}\n"
                      f"data: [{train_file}]\n")
    assert train_main(["--config", str(config), "--out", str(tmp_path / "run"), "--batch", "2"]) == 0
    saved = json.loads((tmp_path / "run/config.json").read_text())
    assert saved["format_version"] == 3 and saved["model"]["channels"] == 4
    assert (saved["train"]["batch"], saved["train"]["seed"], saved["train"]["inner"]["step_size"]) == (2, 3, 50.0)
    _, train, _ = load_run(tmp_path / "run")
    assert train.batch == 2


BAD_FILES = {
    "train: [1, 2\n": "not valid YAML",
    "train: {batchsize: 3}\n": "train.batchsize: unknown field",
    "train: {batch: eight}\n": "train.batch: expected an integer",
    "train: {inner: {steps: 1.5}}\n": "train.inner.steps: expected an integer",
    "model: {hue_bins: 0, wings: 2}\n": "model.wings: unknown field",
    "- just\n- a list\n": "expected a mapping",
}


@pytest.mark.parametrize("text", BAD_FILES)
def test_a_bad_config_file_is_one_line_and_exit_2(text, tmp_path, capsys):
    from learned.cli.meta_train import train_main

    config = tmp_path / "bad.yaml"
    config.write_text(text)
    assert train_main(["--config", str(config), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("meta-train: error: ") and BAD_FILES[text] in err
    assert "Traceback" not in err and str(config) in err


def test_the_other_commands_refuse_a_bad_config_file_in_one_line(tmp_path, capsys):
    from learned.cli.table_runs import main as table_runs
    from learned.cli.train_colour_corrector import main as train_colour_corrector

    bad = tmp_path / "bad.yaml"
    bad.write_text("iterations: many\n")
    assert train_colour_corrector(["--config", str(bad), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "train-colour-corrector: error:" in err and "iterations: expected an integer" in err
    bad.write_text("train: {iterations: many}\n")
    assert table_runs(["--runs", str(tmp_path / "r"), "--train", "t.h5", "--train-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "table-runs: error:" in err and "train.iterations" in err
    assert not (tmp_path / "r").exists() and not (tmp_path / "c").exists()


def test_train_colour_corrector_reads_a_config_file_under_its_options(tmp_path):
    from learned.cli.train_colour_corrector import build_parser, config_from_args

    config = tmp_path / "c.yaml"
    config.write_text("data: d.h5\niterations: 10\nbatch: 4\n")
    args = build_parser().parse_args(["--config", str(config), "--out", str(tmp_path / "o"), "--batch", "2"])
    settings = config_from_args(args)
    assert (settings.data, settings.iterations, settings.batch, settings.lr) == (Path("d.h5"), 10, 2, 1e-3)


# ------------------------------------------------------------------------------------------------
# configs/


def test_every_config_file_loads_and_names_its_command():
    from learned.training.colour_corrector import CorrectorTrainConfig
    from learned.training.tuning import load_grid

    files = sorted(CONFIGS.glob("*.yaml"))
    assert [f.name for f in files] == ["colour_corrector.yaml", "daml.yaml", "factorial.yaml", "mil.yaml", "mlma_daml.yaml", "paper_gpu.yaml",
                                       "shipped.yaml", "table.yaml", "tar_mil.yaml", "tuning.yaml"]
    for path in files:
        header = [line for line in path.read_text().splitlines() if line.startswith("#")]
        assert header and any(f"--config configs/{path.name}" in line or "table-runs" in line
                              or f"--grid configs/{path.name}" in line for line in header)
        if path.name == "tuning.yaml":  # a grid of cells, each a run config over factorial.yaml
            assert load_grid(path).cells()
        elif path.name == "colour_corrector.yaml":
            check_mapping(CorrectorTrainConfig, load_yaml(path))
        elif path.name != "factorial.yaml":  # the factorial's config names no method: each cell adds its own
            assert spec_from_mappings(load_yaml(path), where=(str(path),)).method in method_names()


def test_the_colour_corrector_config_file_is_the_shipped_correctors():
    from learned.config import from_mapping
    from learned.training.colour_corrector import CorrectorTrainConfig

    shipped = json.loads((SHIPPED / "colour_corrector/config.json").read_text())["training"]
    assert from_mapping(CorrectorTrainConfig, load_yaml(CONFIGS / "colour_corrector.yaml")) == \
        from_mapping(CorrectorTrainConfig, shipped)


def test_the_table_config_file_is_the_cpu_table_config():
    from learned.training.table_runs import CPU_TABLE_CONFIG, TablePlan, TableRow, train_command

    assert CPU_TABLE_CONFIG == CONFIGS / "table.yaml"
    for method in ("mlma-daml++", "daml"):
        spec = spec_from_mappings(load_yaml(CPU_TABLE_CONFIG), {"method": method})
        train = spec.train
        assert spec.model == {"channels": 32}
        assert (train.iterations, train.batch, train.save_every, train.outer_lr, train.validation_pairs) == (
            1000, 8, 100, 1e-3, 64)
        assert train.inner == TrainConfig.for_method(method).inner  # each method keeps its inner step
    command = train_command(TableRow("daml", "daml"), 0, TablePlan(Path("runs"), [Path("t.h5")]))
    assert command[command.index("--config") + 1] == str(CPU_TABLE_CONFIG)


def test_the_shipped_config_file_is_the_shipped_checkpoints():
    spec = spec_from_mappings(load_yaml(CONFIGS / "shipped.yaml"))
    _, train, saved = load_run(SHIPPED / "mlma_daml_pp")
    assert spec.method == saved["method"] and spec.train == train
    assert all(saved["model"][k] == v for k, v in spec.model.items())
    assert [str(p) for p in spec.data] == saved["data"] and str(spec.val) == saved["val"]


def test_the_gpu_config_file_is_the_papers():
    spec = spec_from_mappings(load_yaml(CONFIGS / "paper_gpu.yaml"))
    assert (spec.model["num_heads"], spec.model["channels"], spec.model["resolution"], spec.train.iterations,
            spec.train.batch, spec.train.outer_lr, spec.device) == (7, 64, 256, 30000, 16, 1e-4, "cuda")
    assert spec.train.loader_workers > 0  # the 256 px train split streams


def test_check_config_validates_the_paper_config_without_data_or_training(capsys, tmp_path):
    from learned.cli.meta_train import train_main
    from learned.training.distributed import World
    from learned.training.runs import check_spec

    assert train_main(["--config", str(CONFIGS / "paper_gpu.yaml"), "--check-config", "--iterations", "1",
                       "--model-option", "resolution=32", "--channels", "8", "--n", "3"]) == 0
    report = yaml.safe_load(capsys.readouterr().out)
    assert report["resolution"] == 32 and report["data_missing"] == ["data256/train.h5"]
    assert report["cpu_meta_gradient_of_one_task_s"] >= 0
    spec = spec_from_mappings(load_yaml(CONFIGS / "paper_gpu.yaml"))
    full = check_spec(spec, World(0, 4, 0), step=False)  # the paper's size: built, not stepped
    assert (full["resolution"], full["tasks_per_rank"], full["parameters"] > 10**6) == (256, 4, True)
    with pytest.raises(ValueError, match="does not split"):
        check_spec(spec, World(0, 3, 0), step=False)
    assert train_main(["--config", str(CONFIGS / "paper_gpu.yaml"), "--check-config", "--batch", "0"]) == 2
    capsys.readouterr()
    # Neither data nor a resolution: one line, exit 2 (the factorial's config names no data).
    assert train_main(["--config", str(CONFIGS / "factorial.yaml"), "--method", "daml", "--check-config"]) == 2
    assert "give --data, or model.resolution" in capsys.readouterr().err
    # MIL's config adapts to robot demos: its check steps a task whose demo carries a place.
    assert train_main(["--config", str(CONFIGS / "mil.yaml"), "--check-config", "--model-option", "resolution=32",
                       "--channels", "8"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["method"] == "mil"
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------------
# config.json


def test_the_shipped_config_json_holds_every_field_and_no_scratch_path():
    from learned.methods.colour_constancy import load_corrector
    from learned.training.colour_corrector import CorrectorTrainConfig

    model, train, saved = load_run(SHIPPED / "mlma_daml_pp")
    assert saved["format_version"] == 2
    assert saved["model"] == dataclasses.asdict(model.config)
    assert saved["train"] == json.loads(json.dumps(as_mapping(train)))
    corrector = json.loads((SHIPPED / "colour_corrector/config.json").read_text())
    assert corrector["format_version"] == 2
    assert corrector["model"] == dataclasses.asdict(load_corrector(SHIPPED / "colour_corrector").config)
    assert set(corrector["training"]) == {f.name for f in dataclasses.fields(CorrectorTrainConfig)}
    for path in SHIPPED.glob("*/config.json"):
        assert not re.search(r'"(/|[A-Za-z]:\\\\)', path.read_text()), f"{path} names an absolute path"


def test_a_format_1_config_json_lacking_fields_loads_with_defaults(tmp_path):
    from learned.training.checkpoint import CheckpointError

    saved = json.loads((SHIPPED / "mlma_daml_pp/config.json").read_text())
    saved["format_version"] = 1
    for field in ("noise_aware_demos", "colour_corrected_demos"):
        del saved["model"][field]
    for field in ("enhance_fraction", "enhance_kinds", "validation_pairs"):
        del saved["train"][field]
    del saved["train"]["inner"]["grad_clip"]
    (tmp_path / "config.json").write_text(json.dumps(saved))
    model, train, _ = load_run(tmp_path)
    assert model.config.colour_corrected_demos is True
    assert train.enhance_fraction == TrainConfig().enhance_fraction and train.inner.grad_clip == 30.0
    assert train.inner.step_size == 50.0 and train.validation_pairs == TrainConfig().validation_pairs
    saved["format_version"] = 3
    (tmp_path / "config.json").write_text(json.dumps(saved))
    with pytest.raises(CheckpointError, match="format_version 3"):
        load_run(tmp_path)


# ------------------------------------------------------------------------------------------------
# Command lines


def console_scripts():
    entries = importlib.metadata.distribution("mlma-pick-to-bin").entry_points
    return {e.name: e for e in entries if e.group == "console_scripts"}


def test_every_console_script_is_listed():
    assert set(console_scripts()) == {"pick-to-bin", "make-demos", "eval-offline", "closed-loop-table", "meta-train",
                                      "meta-eval", "train-colour-corrector", "table-runs", "floor-battery",
                                      "factorial-table", "tune"}


def option_lines_without_help(text: str) -> list[str]:
    """The option lines of an argparse --help whose option has no help text."""
    lines = text.split("\n")
    start = next(i for i, line in enumerate(lines) if line.endswith(":") and not line.startswith("usage"))
    missing = []
    for index in range(start, len(lines)):
        line = lines[index]
        if not re.match(r"^  -", line):
            continue
        has_text = re.search(r"\S\s{2,}\S", line.strip()) is not None
        following = lines[index + 1] if index + 1 < len(lines) else ""
        if not has_text and not re.match(r"^ {6,}\S", following):
            missing.append(line.strip())
    return missing


@pytest.mark.parametrize("name", sorted(console_scripts()))
def test_every_console_script_helps_every_option(name, capsys):
    main = console_scripts()[name].load()
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: " + name)
    assert option_lines_without_help(text) == []


@pytest.mark.parametrize("module", PARSERS)
def test_every_option_shows_its_default_and_no_default_writes_into_the_source_tree(module):
    import argparse

    parser = importlib.import_module(module).build_parser()
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{module}: {action.option_strings} has no help"
        shown = formatter._get_help_string(action)
        default = action.default
        if not (default is None or default is False or default is argparse.SUPPRESS or default == []):
            assert "default" in shown, f"{module}: {action.option_strings} hides its default"
        if any(flag in action.option_strings for flag in ("--out", "--json", "--html", "--plot", "--sheet", "--markdown",
                                                          "--png")):
            assert default in (None, False) or str(default).startswith("out"), (module, action.option_strings)


def test_listing_needs_no_other_argument(capsys):
    from learned.cli.meta_train import train_main
    from stack.cli.pick_to_bin import main as pick_to_bin

    assert train_main(["--list-methods"]) == 0
    listed = capsys.readouterr().out.split("\n")
    assert [line.split()[0] for line in listed if line] == method_names()
    assert pick_to_bin(["--list-predictors"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.split("\n") if line]
    assert "mlma-daml++" in names and len(names) >= 3
