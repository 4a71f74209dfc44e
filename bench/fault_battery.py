"""The fault battery: bad inputs and faults against the installed commands, each in its own
process, sorted by how the command took it. A results document (kind "bench-fault-battery")
on stdout, and in --out when given.

    python bench/fault_battery.py --out results/fault_battery.json

Outcomes: "clear" (the exit code expected, and for an error one line `PROG: error: ...` naming
what the case names, no traceback); "vague" (the right kind of exit, another message);
"traceback"; "abort" (ended by a signal it was not sent); "hang" (past its time limit);
"silent" (exit 0 where the input is wrong, or a wrong result). The cases follow the thirteen
groups of issue 26; each one's group is in its record.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from json_report import bench_document, emit  # noqa: E402

BIN = Path(sys.executable).parent
OUTCOMES = ("clear", "vague", "traceback", "abort", "hang", "silent")


@dataclasses.dataclass
class Case:
    group: int
    name: str
    argv: list[str]
    says: str = ""  # a piece of the one error line; "" for a case that must succeed
    code: int = 2  # the exit code expected
    timeout: float = 300.0
    check: object = None  # callable(result) -> None or the reason the result is wrong
    preexec: object = None


def run(case: Case, cwd: Path) -> dict:
    prog = case.argv[0]
    start = time.monotonic()
    try:
        result = subprocess.run([str(BIN / prog), *case.argv[1:]], cwd=cwd, capture_output=True, text=True,
                                timeout=case.timeout, preexec_fn=case.preexec)
    except subprocess.TimeoutExpired:
        return {"outcome": "hang", "seconds": round(time.monotonic() - start, 1)}
    return classify(case, result.returncode, result.stdout, result.stderr, time.monotonic() - start)


def classify(case: Case, code: int, stdout: str, stderr: str, seconds: float) -> dict:
    prog = case.argv[0]
    errors = [line for line in stderr.splitlines() if line.startswith(f"{prog}: error: ")]
    record = {"exit_code": code, "seconds": round(seconds, 1), "error": errors[-1] if errors else None}
    wrong = case.check(stdout, stderr) if case.check and code == case.code else None
    if "Traceback (most recent call last)" in stderr:
        outcome = "traceback"
    elif code < 0:
        outcome = "abort"
    elif code == 0 and case.code != 0 or wrong:
        outcome = "silent"
        record["wrong"] = wrong
    elif code == case.code and (case.code == 0 or (len(errors) == 1 and case.says in errors[0]
                                                   and stderr.strip().endswith(errors[0]))):
        outcome = "clear"
    else:
        outcome = "vague"
        record["stderr_tail"] = stderr.strip()[-300:]
    record["outcome"] = outcome
    return record


def make_demos_args(out: Path, split: str = "train", tasks: int = 1, workers: int = 1) -> list[str]:
    scenes = ["--scenes-per-task", "2"] if split == "train" else []
    return ["make-demos", "--split", split, "--tasks", str(tasks), *scenes, "--resolution", "32", "--out", str(out),
            "--workers", str(workers), "--chunk", "1"]


def quiet(argv: list[str], cwd: Path) -> None:
    subprocess.run([str(BIN / argv[0]), *argv[1:]], cwd=cwd, check=True, capture_output=True)


def tiny_run(data: Path, out: Path, method: str = "daml", iterations: int = 1, cwd: Path | None = None) -> Path:
    quiet(["meta-train", "--method", method, "--data", str(data), "--out", str(out), "--iterations", str(iterations),
           "--batch", "1", "--channels", "8", "--save-every", "1"], cwd)
    return out


def flip_bit(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))


def nan_weights(run_dir: Path) -> None:
    import torch
    from safetensors.torch import load_file, save_file

    from learned.training.checkpoint import write_manifest

    weights = load_file(str(run_dir / "model.safetensors"))
    save_file({k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in weights.items()},
              str(run_dir / "model.safetensors"))
    write_manifest(run_dir, json.loads((run_dir / "manifest.json").read_text())["step"])


def edit_h5(source: Path, target: Path, edit) -> Path:
    import h5py

    shutil.copy(source, target)
    with h5py.File(target, "a") as file:
        edit(file, sorted(file["episodes"])[0])
    return target


def scenario_file(directory: Path, name: str, **changes) -> Path:
    import yaml

    from stack.benchmark.scenario_sampler import sample_scenario
    from stack.sim.scenario import scenario_to_yaml_text

    scenario = yaml.safe_load(scenario_to_yaml_text(sample_scenario(0)))
    for key, change in changes.items():
        scenario[key] = change(scenario[key]) if callable(change) else change
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(scenario))
    return path


def disk_full_after(limit_bytes: int):
    """A child whose files cannot grow past limit_bytes: writes past it fail with EFBIG."""
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return preexec


def build_cases(work: Path) -> list[Case]:
    train = work / "train.h5"
    test1 = work / "test1.h5"
    quiet(make_demos_args(train), work)
    quiet(make_demos_args(test1, "test1"), work)
    daml = tiny_run(train, work / "daml")
    nan_run = tiny_run(train, work / "nan_mlma", method="mlma-daml++")
    nan_weights(nan_run)
    flipped_weights = tiny_run(train, work / "flipped_weights")
    flip_bit(flipped_weights / "model.safetensors", -3)
    flipped_state = tiny_run(train, work / "flipped_state")
    flip_bit(flipped_state / "training_state.safetensors", -3)
    no_step = tiny_run(train, work / "no_step")
    state = json.loads((no_step / "training_state.json").read_text())
    del state["step"]
    (no_step / "training_state.json").write_text(json.dumps(state))
    from learned.training.checkpoint import write_manifest

    write_manifest(no_step, 1)
    mixed = tiny_run(train, work / "mixed")
    kept = {n: (mixed / n).read_bytes() for n in ("training_state.json", "training_state.safetensors")}
    quiet(["meta-train", "--out", str(mixed), "--resume", "--iterations", "3"], work)
    for name, data in kept.items():
        (mixed / name).write_bytes(data)
    disk_full = tiny_run(train, work / "disk_full")
    listed = work / "listed"
    listed.mkdir()
    (listed / "config.json").write_text("[1, 2]")
    wrong_type = tiny_run(train, work / "wrong_type")
    config = json.loads((wrong_type / "config.json").read_text())
    config["model"]["resolution"] = "sixty-four"
    (wrong_type / "config.json").write_text(json.dumps(config))
    write_manifest(wrong_type, 1)
    empty = work / "empty.yaml"
    empty.write_text("\n")
    out_dir = work / "a_directory"
    out_dir.mkdir()
    bad = {
        "nan_label": lambda f, e: f["episodes"][e]["target_centre_W"].__setitem__(0, float("nan")),
        "target_99": lambda f, e: f["episodes"][e].attrs.__setitem__("target_index", 99),
        "cell_99": lambda f, e: f["episodes"][e]["grid_cell"].__setitem__(slice(None), [99, -5]),
        "res_20000": lambda f, e: f.attrs.__setitem__("resolution", 20000),
    }
    broken = {name: edit_h5(test1, work / f"{name}.h5", edit) for name, edit in bad.items()}
    scenarios = {
        "camera_100000": ({"camera": lambda c: {**c, "width": 100000, "height": 100000}}, "at most 1024"),
        "distractors_2320": ({"distractors": lambda d: d + [dict(d[0], x=0.3) for _ in range(2320)]}, "at most 30"),
        "mass_1e6": ({"object": lambda o: {**o, "mass": 1e6}}, "at most 5"),
        "table_0.2": ({"table_size": [0.2, 0.2]}, "table_size[0]"),
        "bin_off_table": ({"bins": lambda b: [{**b[0], "x": 2.5}] + b[1:]}, "does not lie on the table"),
        "bin_on_base": ({"bins": lambda b: [{**b[0], "x": 0.0, "y": 0.0}] + b[1:]}, "lies on the robot base"),
        "joint_past_limit": ({"ur5_initial_positions": [0.0, -2.0, 4.0, -1.47, -1.5708, 0.0]}, "the URDF allows"),
    }
    shadow = work / "shadow"
    (shadow / "multiprocessing").mkdir(parents=True)
    (shadow / "multiprocessing" / "__init__.py").write_text("raise SystemExit('the working directory was imported')\n")

    def finite_file(path: Path):
        return lambda out, err: None if path.is_file() else f"{path} was not written"

    train_run = ["meta-train", "--method", "daml", "--data", str(train), "--batch", "1", "--channels", "8"]
    pick = ["pick-to-bin", "--no-meshcat"]
    cases = [
        Case(1, "pick-to-bin --checkpoint with all-NaN weights", [*pick, "--checkpoint", str(nan_run)],
             str(nan_run / "model.safetensors")),
        Case(1, "meta-eval of a checkpoint with a flipped bit in its weights",
             ["meta-eval", "--checkpoint", str(flipped_weights), "--data", str(test1)], "model.safetensors: its SHA-256"),
        Case(1, "resume with a flipped bit in training_state.safetensors",
             ["meta-train", "--out", str(flipped_state), "--resume", "--iterations", "2"], "training_state.safetensors"),
        Case(2, "meta-train --iterations 0", [*train_run, "--out", str(work / "r_i0"), "--iterations", "0"],
             "iterations must be at least 1"),
        Case(2, "meta-train --iterations -5", [*train_run, "--out", str(work / "r_im5"), "--iterations", "-5"],
             "iterations must be at least 1"),
        Case(2, "make-demos --tasks 0", ["make-demos", "--split", "train", "--tasks", "0", "--out",
                                         str(work / "t0.h5")], "--tasks must be at least 1"),
        Case(2, "make-demos --scenes-per-task 0", ["make-demos", "--split", "train", "--tasks", "1",
                                                   "--scenes-per-task", "0", "--out", str(work / "s0.h5")],
             "--scenes-per-task must be at least 1"),
        Case(4, "make-demos with a multiprocessing/ folder in the working directory",
             [*make_demos_args(work / "shadowed.h5", tasks=2, workers=2)], code=0, check=finite_file(work / "shadowed.h5")),
        *[Case(5, f"scenario: {name}", [*pick, "--predictor", "oracle", "--scenario",
                                          str(scenario_file(work, name, **changes))], says, timeout=120)
          for name, (changes, says) in scenarios.items()],
        Case(6, "meta-eval of a split with a NaN label", ["meta-eval", "--checkpoint", str(daml), "--data",
                                                           str(broken["nan_label"])], "holds non-finite"),
        *[Case(6, f"eval-offline --predictor oracle of a split with {name}",
               ["eval-offline", "--predictor", "oracle", "--data", str(broken[name])], says)
          for name, says in (("target_99", "'target_index' is 99"), ("cell_99", "'grid_cell' is [99, -5]"),
                             ("res_20000", "'resolution' is 20000 px"))],
        Case(7, "meta-train --save-every 0", [*train_run, "--out", str(work / "r_se0"), "--save-every", "0"],
             "save_every must be at least 1"),
        Case(7, "meta-train --batch 0", [*train_run, "--out", str(work / "r_b0"), "--batch", "0"],
             "batch must be at least 1"),
        Case(7, "train-colour-corrector --batch 0", ["train-colour-corrector", "--data", str(train), "--out",
                                                     str(work / "c_b0"), "--batch", "0"], "batch must be at least 1"),
        Case(7, "make-demos --seed 2**70", [*make_demos_args(work / "big_seed.h5"), "--seed", str(2**70)],
             "--seed must lie in"),
        Case(7, "meta-eval --domain robot on a human-only split",
             ["meta-eval", "--checkpoint", str(daml), "--data", str(test1), "--domain", "robot"], "holds no robot demos"),
        Case(7, "a config.json that is a list", ["meta-eval", "--checkpoint", str(listed), "--data", str(test1)],
             "expected a JSON object"),
        Case(7, "--predictor learned.predictors.interface:GoalPredictor",
             [*pick, "--predictor", "learned.predictors.interface:GoalPredictor"], "abstract"),
        Case(7, "a training_state.json without step", ["meta-train", "--out", str(no_step), "--resume",
                                                       "--iterations", "2"], "lacks 'step'"),
        Case(7, "a checkpoint write that fails (file size limit: EFBIG)",
             ["meta-train", "--out", str(disk_full), "--resume", "--iterations", "2"],
             "cannot write the checkpoint of step 2", preexec=disk_full_after(40_000),
             check=lambda out, err: None if json.loads((disk_full / "manifest.json").read_text())["step"] == 1
             else "the step-1 checkpoint was replaced"),
        Case(8, "resume with step-3 weights and step-1 training state",
             ["meta-train", "--out", str(mixed), "--resume", "--iterations", "4"], "SHA-256 differs"),
        Case(8, "a NaN loss (--lr 1e30)", [*train_run, "--out", str(work / "r_nan"), "--iterations", "20",
                                           "--save-every", "1", "--lr", "1e30"], "training stopped", code=1),
        Case(9, "pick-to-bin --json DIR", [*pick, "--predictor", "oracle", "--json", str(out_dir)], "is a directory"),
        Case(9, "make-demos --out DIR", [*make_demos_args(out_dir)], "is a directory"),
        Case(11, "--predictor os:abort", [*pick, "--predictor", "os:abort"], "not a GoalPredictor subclass"),
        Case(12, "make-demos --seed -1", [*make_demos_args(work / "neg.h5"), "--seed", "-1"], "--seed must lie in"),
        Case(12, "make-demos --chunk 0", [*make_demos_args(work / "c0.h5"), "--chunk", "0"], "--chunk must be at least 1"),
        Case(12, "--model-option num_heads=abc", ["meta-train", "--data", str(train), "--out", str(work / "r_mo"),
                                                  "--model-option", "num_heads=abc"], "num_heads is an int"),
        Case(12, "an empty scenario file", [*pick, "--scenario", str(empty)], "the scenario file is empty"),
        Case(12, "a checkpoint with resolution 'sixty-four'",
             ["meta-eval", "--checkpoint", str(wrong_type), "--data", str(test1)], "model.resolution"),
    ]
    return cases


def worker_kill_cases(work: Path) -> list[dict]:
    """Groups 3, 10 and 12 by hand: kill -9 of one make-demos worker (exit within 30 s, rerun
    equal to a clean run); a part with a flipped bit; a second writer; a stale lock."""
    records = []
    clean = work / "clean" / "k.h5"
    clean.parent.mkdir()
    argv = make_demos_args(clean, tasks=6, workers=2)
    quiet(argv, work)
    out = work / "k.h5"
    argv = make_demos_args(out, tasks=6, workers=2)
    case = Case(3, "kill -9 of one make-demos worker", argv, "a worker process died", code=1)
    process = subprocess.Popen([str(BIN / argv[0]), *argv[1:]], cwd=work, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    parts = out.with_name(out.name + ".parts")
    for _ in range(1500):
        if list(parts.glob("part_*.h5")) or process.poll() is not None:
            break
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True, text=True).stdout.split()
    workers = [int(p) for p in children if "spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
    killed = time.monotonic()
    if workers:
        os.kill(workers[0], signal.SIGKILL)
    try:
        stdout, stderr = process.communicate(timeout=30)
        record = classify(case, process.returncode, stdout, stderr, time.monotonic() - killed)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        record = {"outcome": "hang", "seconds": 30.0}
    records.append({"group": 3, "case": case.name, "seconds_to_exit": record["seconds"], **record})

    # Group 10: a part with a flipped bit, then the rerun.
    part = sorted(parts.glob("part_*.h5"))[0] if parts.is_dir() and list(parts.glob("part_*.h5")) else None
    if part is not None:
        flip_bit(part, len(part.read_bytes()) // 2)
    rerun = Case(10, "rerun after the kill, one part with a flipped bit", argv, code=0,
                 check=lambda o, e: None if out.read_bytes() == clean.read_bytes() and (part is None or
                                                                                       f"{part} is corrupt" in o)
                 else "the rerun's file differs from a clean run's, or the corrupt part was not named")
    records.append({"group": 10, "case": rerun.name, **run(rerun, work)})

    from stack.benchmark.generate import output_lock

    locked = work / "locked.h5"
    with output_lock(locked):
        second = Case(10, "a second make-demos on a --out being written", make_demos_args(locked),
                      "being written by another make-demos")
        records.append({"group": 10, "case": second.name, **run(second, work)})
    stale = work / "stale.h5"
    (work / "stale.h5.lock").write_text("999999\n")
    records.append({"group": 10, "case": "make-demos with a stale lock of a dead pid",
                    **run(Case(10, "stale lock", make_demos_args(stale), code=0,
                               check=lambda o, e: None if stale.is_file() else "no file"), work)})
    return records


def interrupt_cases(work: Path) -> list[dict]:
    """Group 13: Ctrl+C after the first of three episodes; then Ctrl+C twice in a row."""
    records = []
    for presses in (1, 2):
        out = work / f"interrupted_{presses}.json"
        argv = ["pick-to-bin", "--no-meshcat", "--predictor", "oracle", "--episodes", "3", "--json", str(out)]
        process = subprocess.Popen([str(BIN / argv[0]), *argv[1:]], cwd=work, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        line = process.stdout.readline()  # "episode 1/3 ..." once the first episode is done
        process.send_signal(signal.SIGINT)
        sent = time.monotonic()
        if presses == 2:
            time.sleep(0.05)
            process.send_signal(signal.SIGINT)
        try:
            stdout, stderr = process.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            records.append({"group": 13, "case": f"{presses} Ctrl+C", "outcome": "hang"})
            continue
        took = time.monotonic() - sent
        if presses == 1:
            kept = out.is_file() and len(json.loads(out.read_text())["records"]) == 1
            fine = process.returncode == 130 and kept and "interrupted after 1 of 3" in stderr
        else:
            fine = process.returncode in (130, -signal.SIGINT) and took < 5
        outcome = "traceback" if "Traceback" in stderr else "clear" if fine else "silent"
        records.append({"group": 13, "case": f"Ctrl+C x{presses} during a batch of pick-to-bin",
                        "first_line": line.strip()[:60], "exit_code": process.returncode,
                        "seconds_to_exit": round(took, 2), "outcome": outcome})
    return records


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, help="also write the results document here")
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    args = parser.parse_args(argv)
    with contextlib.ExitStack() as stack:
        work = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="fault_battery_")))
        work.mkdir(parents=True, exist_ok=True)
        records = []
        for case in build_cases(work):
            cwd = work / "shadow" if case.group == 4 else work
            records.append({"group": case.group, "case": case.name, **run(case, cwd)})
            print(f"{records[-1]['outcome']:9s} group {case.group:2d}: {case.name}", file=sys.stderr)
        for record in worker_kill_cases(work) + interrupt_cases(work):
            records.append(record)
            print(f"{record['outcome']:9s} group {record['group']:2d}: {record['case']}", file=sys.stderr)
    counts = {outcome: sum(r["outcome"] == outcome for r in records) for outcome in OUTCOMES}
    groups = sorted({r["group"] for r in records})
    metrics = {"tried": len(records), **counts, "groups_covered": groups}
    emit(bench_document("fault-battery", {"work": str(args.keep) if args.keep else None}, records, None, metrics),
         args.out)
    return 0 if counts["clear"] == len(records) else 1


if __name__ == "__main__":
    sys.exit(main())
