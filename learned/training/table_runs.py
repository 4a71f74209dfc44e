"""The runs behind the paper's Tables I-III, trained and evaluated resumably (`table-runs`).

    table-runs --runs runs/table128_final --train data128/train.h5 \
        --val data128/val.h5 --val-robot data128/val3.h5 \
        --test1 data128/test1.h5 --test2 data128/test2.h5 --test3 data128/test3.h5 --jobs 2

Each row of TABLE_ROWS is trained for seeds 0, 1, 2 with the CPU table config (configs/table.yaml) into
RUNS/<row>/seed<k>; a finished run is skipped, an interrupted one resumed; then each run's
final weights are scored on every test split into RUNS/<row>/seed<k>/eval_<split>.json.
`meta-eval --table RUNS` turns those into the tables.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from learned.reporting.results import checkpoint_evaluation
from learned.training.checkpoint import WEIGHTS_FILE
from learned.training.runs import run_is_locked
from perception.errors import UserError

SEEDS = (0, 1, 2)


@dataclasses.dataclass(frozen=True)
class TableRow:
    label: str  # the run directory's name
    method: str
    options: tuple[str, ...] = ()


# The paper's compared methods and our baselines, then the ablations and the n / d sweep.
MAIN_ROWS = (
    TableRow("daml", "daml"),
    TableRow("tar-mil", "tar-mil"),
    TableRow("mlma-daml_n3_d0.5", "mlma-daml", ("--n", "3", "--d", "0.5")),
    TableRow("mlma-daml++_n3_d0.5", "mlma-daml++", ("--n", "3", "--d", "0.5")),
    TableRow("mlma-daml++c_n3_d0.5", "mlma-daml++c", ("--n", "3", "--d", "0.5")),
    TableRow("tecnets", "tecnets"),
    TableRow("contextual", "contextual"),
    TableRow("mil", "mil"),
)
ABLATION_ROWS = (
    TableRow("mlma-daml_n5_d0.5", "mlma-daml", ("--n", "5", "--d", "0.5")),
    TableRow("mlma-daml_n3_d0.1", "mlma-daml", ("--n", "3", "--d", "0.1")),
    TableRow("mlma-daml_n3_d10", "mlma-daml", ("--n", "3", "--d", "10")),
    TableRow("mlma-daml-dagger_n3_d0.5", "mlma-daml-dagger", ("--n", "3", "--d", "0.5")),
    TableRow("mlma-daml++_n5_d0.5", "mlma-daml++", ("--n", "5", "--d", "0.5")),
    TableRow("mlma-daml++_n7_d0.5", "mlma-daml++", ("--n", "7", "--d", "0.5")),
    TableRow("mlma-daml++c_n7_d0.5", "mlma-daml++c", ("--n", "7", "--d", "0.5")),
    # Without the hue histogram in F_k (RGB only): what the colour encoding contributes.
    TableRow("mlma-daml++_n3_d0.5_rgb", "mlma-daml++", ("--n", "3", "--d", "0.5", "--model-option", "hue_bins=0")),
    # The CL head trained with the paper's squared error ||O_CL - m||^2 instead of our cross-entropy.
    TableRow("mlma-daml++_n3_d0.5_mse", "mlma-daml++", ("--n", "3", "--d", "0.5", "--model-option", "cl_loss=mse")),
    TableRow("daml-dagger", "daml-dagger"),
    TableRow("daml-star", "daml-star"),
)
TABLE_ROWS = MAIN_ROWS + ABLATION_ROWS

# The CPU table config, a meta-train --config file, on 128 px data: 32 channels, batch 8, 1000
# iterations, 9.5-20 minutes a run on one core for most rows (the n = 7 rows take 54-63), so that
# two runs share the 2 cores. 1000 iterations: MLMA-DAML++'s validation levels there
# (docs/configs.md).
CPU_TABLE_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "table.yaml"


# test2 holds 20 corrupted copies of each of test1's 160 demos; every 4th copy of each task,
# the start rotating over tasks (evaluation.spread_pairs), keeps all tasks and every corruption
# kind in its share while scoring 800 pairs, not 3200, per run.
TEST2_STRIDE = 4


def run_directory(runs: Path, row: TableRow, seed: int) -> Path:
    return runs / row.label / f"seed{seed}"


def finished(directory: Path) -> bool:
    state = directory / "training_state.json"
    config = directory / "config.json"
    if not (state.is_file() and config.is_file()):
        return False
    return json.loads(state.read_text())["step"] >= json.loads(config.read_text())["train"]["iterations"]


def train_command(row: TableRow, seed: int, args) -> list[str]:
    directory = run_directory(args.runs, row, seed)
    if (directory / "config.json").is_file():
        return [sys.executable, "-m", "learned.cli.meta_train", "--out", str(directory), "--resume"]
    val = args.val_robot if row.method == "mil" else args.val
    command = [sys.executable, "-m", "learned.cli.meta_train", "--config", str(args.config_file), "--method", row.method,
               "--data", *map(str, args.train), "--out", str(directory), "--seed", str(seed), *args.config, *row.options]
    return command + (["--val", str(val)] if val else [])


def evaluated_checkpoint(eval_json: Path) -> Path | None:
    try:
        return Path(checkpoint_evaluation(json.loads(eval_json.read_text()))["checkpoint"]).resolve()
    except (OSError, ValueError, KeyError, TypeError):
        return None  # unreadable: evaluate again


def eval_commands(row: TableRow, seed: int, args) -> list[list[str]]:
    directory = run_directory(args.runs, row, seed)
    # The paper's protocol: train the set number of iterations, then test the final weights.
    # RUN/best, chosen on 64 validation pairs, often holds steps 100-300, where the regression
    # heads have not learned yet; it is kept for users, not read by the tables.
    checkpoint = directory
    commands = []
    for split in ("test1", "test2", "test3"):
        data = getattr(args, split)
        out = directory / f"eval_{split}.json"
        if data is None or (row.method == "mil" and split != "test3"):
            continue  # MIL's inner loss needs a demo's actions: only test3's robot demos have them
        if out.is_file() and evaluated_checkpoint(out) == checkpoint.resolve():
            continue  # an evaluation of another checkpoint (e.g. RUN/best) is done again
        stride = ["--stride", str(TEST2_STRIDE)] if split == "test2" else []
        commands.append([sys.executable, "-m", "learned.cli.meta_eval", "--checkpoint", str(checkpoint),
                         "--data", str(data), "--json", str(out), *stride])
    return commands


def run_logged(commands: list[list[str]], log: Path) -> int:
    """Runs `commands` in turn, one thread each, appending their output to `log`; the first
    non-zero exit code, or 0."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as stream:
        if log.stat().st_size and log.read_bytes()[-1:] != b"\n":
            stream.write("\n")  # an interrupted run's progress bar left its line open
        for command in commands:
            stream.write("$ " + " ".join(command) + "\n")
            stream.flush()
            code = subprocess.run(command, check=False, stdout=stream, stderr=subprocess.STDOUT, env=env).returncode
            if code:
                return code
    return 0


@dataclasses.dataclass
class TablePlan:
    """Where the table runs live and the splits they train, validate and test on."""

    runs: Path
    train: list[Path]
    val: Path | None = None
    val_robot: Path | None = None  # robot demos, for MIL
    test1: Path | None = None
    test2: Path | None = None
    test3: Path | None = None
    config: list[str] = dataclasses.field(default_factory=list)  # meta-train options over config_file's
    config_file: Path = CPU_TABLE_CONFIG  # the meta-train --config of every run


def rows_named(labels: list[str] | None) -> list[TableRow]:
    """TABLE_ROWS, or those of `labels` (an unknown label is a ValueError)."""
    unknown = set(labels or ()) - {r.label for r in TABLE_ROWS}
    if unknown:
        raise UserError(f"unknown rows {sorted(unknown)}; known: {[r.label for r in TABLE_ROWS]}")
    return [r for r in TABLE_ROWS if not labels or r.label in labels]


def run_one(plan: TablePlan, row: TableRow, seed: int) -> int:
    """Trains (or resumes) one run, then scores its final weights; 0 when both succeeded."""
    directory = run_directory(plan.runs, row, seed)
    if directory.is_dir() and not (directory / "config.json").is_file() and not run_is_locked(directory):
        shutil.rmtree(directory)  # stopped before its first checkpoint: nothing to resume
    log = directory.parent / f"seed{seed}.log"
    code = 0 if finished(directory) else run_logged([train_command(row, seed, plan)], log)
    if code == 0:
        evaluations = eval_commands(row, seed, plan)
        # A record copied back without weights counts as done while its evaluations are current.
        if evaluations and not (directory / WEIGHTS_FILE).is_file():
            print(f"{row.label} seed {seed}: {directory} finished training but holds no {WEIGHTS_FILE} to "
                  "evaluate (a record copied without weights?); delete it to train it again",
                  file=sys.stderr, flush=True)
            return 1
        code = run_logged(evaluations, log)
    print(f"{row.label} seed {seed}: {'done' if code == 0 else f'failed ({code}), see the log'}", flush=True)
    return code


def run_table(plan: TablePlan, rows: list[TableRow], seeds=SEEDS, jobs: int = 2) -> int:
    """Every (row, seed), `jobs` at a time, seed-major (every row gets seed 0 before any gets
    seed 1); 0 when all succeeded."""
    items = [(row, seed) for seed in seeds for row in rows]
    with ThreadPoolExecutor(jobs) as pool:
        codes = list(pool.map(lambda item: run_one(plan, *item), items))
    return 0 if not any(codes) else 1
