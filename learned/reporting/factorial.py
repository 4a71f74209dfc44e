"""The factorial of learned methods (method x head x input x inner step), each run scored with
its own demos and with another task's, beside the nothing-learned floors on the same split; one
compact record per run, the table regenerated from it, and paired tests between rows.

A record (one JSON line) holds the run's cell (method, head, hue bins, designed parts, inner
step, outer learning rate, iterations, seed), the split it was scored on, and per pair the
success of its main head (C if it has one, else F), own and swapped, as strings of 0 and 1 in
the evaluation's pair order, so that any two rows scored on the same pairs can be compared by
McNemar's exact test without the run directories.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from learned.reporting.intervals import wilson_interval
from perception.errors import UserError

# The floors that read no demo (the nothing-learned battery's others read it).
DEMO_FREE = ("constant", "bin-centroid", "random", "random-cell")
# The nothing-learned predictors of the battery that read the demo.
READERS = ("color-match", "hue-histogram", "shape-pattern")
# What MLMA-DAML++'s prototype variant switches on that no other method has.
DESIGNED_PARTS = {"mlma-daml++": ("hue histogram", "object-hue prior", "prototype step", "corrector", "denoiser"),
                  "mlma-daml++c": ("hue histogram", "object-hue prior", "prototype step", "corrector", "denoiser"),
                  "mlma-daml": ("hue histogram", "object-hue prior", "prototype step", "corrector", "denoiser")}


def _bits(document: dict, head: str) -> tuple[str, list[int]]:
    records = document.get("records") or []
    if not records:
        raise UserError(f"{document.get('settings', {}).get('checkpoint')}: the evaluation holds no per-pair records")
    return "".join("1" if r["success"][head] else "0" for r in records), [int(r["query"]) for r in records]


def switches_of(model: dict) -> list[str]:
    """The factorial's switches a run's model config turns on (besides head and input)."""
    switches = []
    if model.get("bias_transformation"):
        switches.append(f"bias transformation {model['bias_transformation']}")
    if model.get("demo_recognition"):
        switches.append("demo recognition (auxiliary)")
    if model.get("fcl_temperature", 1.0) != 1.0:
        switches.append(f"FCL softmax temperature {model['fcl_temperature']:g}")
    if model.get("fcl_negative_slope", 0.0):
        switches.append(f"FCL leaky ReLU {model['fcl_negative_slope']:g}")
    if model.get("appearance_matching"):
        hue = " with the hue histograms" if model.get("matching_reads_hue") else ""
        switches.append(f"appearance matching {model['appearance_matching']:g}{hue} (auxiliary)")
    if model.get("attribute_supervision"):
        where = {"location": " at each location", "centre": " at each bin's centre"}.get(model.get("attribute_reading", "cell"), "")
        switches.append(f"attribute supervision {model['attribute_supervision']:g}{where} (auxiliary)")
    if model.get("arrival_supervision"):
        switches.append(f"arrival supervision {model['arrival_supervision']:g} (auxiliary)")
    if model.get("stem", "strided") != "strided":
        switches.append(f"{model['stem']}-resolution stem")
    if model.get("fcl_matching_init"):
        switches.append("FCL attention started on matches (designed)")
    return switches


def main_head(heads: list[str]) -> str:
    return "C" if "C" in heads else "F"


def run_record(run: Path, own: dict, swapped: dict, label: str | None = None, heldout: tuple[dict, dict] | None = None,
               final: tuple[dict, dict] | None = None) -> dict:
    """The compact record of one run from its config.json and its two meta-eval documents
    (and, with `heldout`, the own and swapped documents of a validation split of held-out
    hues: `make-demos --split test1 --seed 1`; with `final`, those of the final scoring on
    the method's test split, test1 or test3, once its config is frozen)."""
    config = json.loads((Path(run) / "config.json").read_text())
    model, train = config["model"], config["train"]
    head = main_head(config["heads"])
    own_bits, own_queries = _bits(own, head)
    swapped_bits, swapped_queries = _bits(swapped, head)
    if own_queries != swapped_queries:
        raise UserError(f"{run}: the own-demo and swapped-demo evaluations score different queries")
    settings = own["settings"]
    return {
        "label": label or Path(run).name,
        "method": config["method"], "head": model.get("head", "+".join(config["heads"])),
        "hue_bins": model.get("hue_bins", 0), "designed": [part for part in DESIGNED_PARTS.get(config["method"], ())
                     if part != "hue histogram" or model.get("hue_bins", 0)],
        "switches": switches_of(model),
        "inner_step": train["inner"]["step_size"], "inner_steps": train["inner"]["steps"],
        "outer_lr": train["outer_lr"], "iterations": train["iterations"], "batch": train["batch"],
        "seed": train["seed"], "channels": model["channels"], "resolution": model["resolution"],
        "split": settings.get("split"), "data": settings.get("data"), "main_head": head,
        "own": own_bits, "swapped": swapped_bits, "run": str(run),
    } | ({"pretrain_matching_steps": train["pretrain_matching_steps"], "pretrain_batch": train.get("pretrain_batch")}
         if train.get("pretrain_matching_steps") else {}) \
      | ({"robot_demo_fraction": train["robot_demo_fraction"]} if train.get("robot_demo_fraction") else {}) \
      | ({"heldout": _scored(heldout, head)} if heldout else {}) | ({"final": _scored(final, head)} if final else {})


def _scored(documents: tuple[dict, dict], head: str) -> dict:
    own, swapped = documents
    return {"data": own["settings"].get("data"), "split": own["settings"].get("split"),
            "own": _bits(own, head)[0], "swapped": _bits(swapped, head)[0]}


def read_records(path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def write_records(path: Path, records: list[dict]) -> None:
    """Replaces records of the same label and seed, keeps the others."""
    path = Path(path)
    old = read_records(path) if path.is_file() else []
    new = {(r["label"], r["seed"]) for r in records}
    merged = sorted([r for r in old if (r["label"], r["seed"]) not in new] + records,
                    key=lambda r: (r["method"], r["label"], r["seed"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text("".join(json.dumps(r) + "\n" for r in merged))
    temporary.replace(path)


def rate(bits: str) -> float:
    return 100.0 * bits.count("1") / len(bits) if bits else float("nan")


def mcnemar_exact(a: str, b: str) -> tuple[int, int, float]:
    """McNemar's exact test on paired outcomes a, b (strings of 0/1 over the same pairs): the
    discordant counts (a only, b only) and the two-sided p-value of the binomial sign test."""
    if len(a) != len(b):
        raise ValueError("paired outcomes of different lengths")
    only_a = sum(x == "1" and y == "0" for x, y in zip(a, b))
    only_b = sum(x == "0" and y == "1" for x, y in zip(a, b))
    n = only_a + only_b
    if n == 0:
        return only_a, only_b, 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1)) / 2**n
    return only_a, only_b, min(1.0, 2 * tail)


def _heldout_cell(heldout: dict | None) -> str:
    if not heldout:
        return ""
    return f"{rate(heldout['own']):.1f} / {rate(heldout['swapped']):.1f}"


def _heldout_floor(floor: dict, floors: list[dict], heldout_data: set) -> str:
    """The same predictor's own / swapped on the runs' held-out validation split, if recorded."""
    match = [f for f in floors if f["predictor"] == floor["predictor"] and f.get("data") in heldout_data]
    if not match:
        return ""
    return f"{100 * match[0]['own'][0] / match[0]['own'][1]:.1f} / {100 * match[0]['swapped'][0] / match[0]['swapped'][1]:.1f}"


def _diagnostics_cells(diagnostics: dict | None) -> str:
    """The diagnostics' four cells: TV distance (grid head) or metres (F head), the same cell
    when swapped (grid head), the F head's live first-layer units (F heads, when recorded)."""
    if not diagnostics:
        return " | | | "
    unit = "" if diagnostics["head"] == "C" else " m"
    same = diagnostics.get("same_cell_when_swapped")
    live = f"{diagnostics['live_units']} / {diagnostics['units']}" if "live_units" in diagnostics else ""
    return (f"{diagnostics['inner_step']:.3f}{unit} | {diagnostics['demo_effect']:.3f}{unit} | "
            + (f"{100 * same:.0f}%" if same is not None else "") + f" | {live}")


def _main_data(records: list[dict]) -> str | None:
    """The split file most records were scored on (None for no records)."""
    datas = [r["data"] for r in records]
    return max(set(datas), key=datas.count) if datas else None


def factorial_markdown(records: list[dict], floors: list[dict]) -> str:
    """The floors (own / swapped on the split the runs were scored on), then one line per
    run: own demo, swapped demo, their gap and McNemar's p of own against swapped, then each
    row against the best floor."""
    lines = []
    if not records:
        return "No factorial runs recorded."
    # The floors are those of the split most rows were scored on; a row scored on another
    # split (MIL's, of robot demos) says so in its label.
    main_data = _main_data(records)
    floor_rows = [f for f in floors if f.get("data") == main_data or main_data is None]
    heldout_data = {r["heldout"]["data"] for r in records if r.get("heldout") and r["data"] == main_data}
    pairs = len(next(r for r in records if r["data"] == main_data)["own"])
    lines.append(f"Scored on {main_data} ({pairs} pairs; validation only) unless a row names its split. "
                 "Own demo / swapped demo, % success of the main head (C if the row has one, else F); gap = own - swapped; "
                 "p: McNemar's exact test of own against swapped on the same pairs. The last four columns "
                 "(learned.reporting.diagnostics, on 64 of the pairs): how far the inner step moves the output from "
                 "theta's, how far another task's demo moves the adapted output (total variation of the cell "
                 "distribution for C, metres for F), how often the chosen cell stays the same with another task's demo, "
                 "and how many units of the F head's first hidden layer are live (positive for at least one query).")
    lines.append("")
    lines.append("| row | head | input | designed parts and switches | inner step | iterations | seed | own | swapped | gap | "
                 "p (own vs swapped) | held-out hues: own / swapped | inner-step change | swapped-demo change | same cell swapped | live F units |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in floor_rows:
        own = 100.0 * f["own"][0] / f["own"][1]
        swapped = 100.0 * f["swapped"][0] / f["swapped"][1]
        low, high = wilson_interval(*f["own"])
        lines.append(f"| floor: {f['predictor']} | | | | | | | {own:.1f} [{100 * low:.0f}-{100 * high:.0f}] | "
                     f"{swapped:.1f} | {own - swapped:+.1f} | | {_heldout_floor(f, floors, heldout_data)} | | | | |")
    for r in records:
        own, swapped = rate(r["own"]), rate(r["swapped"])
        low, high = wilson_interval(r["own"].count("1"), len(r["own"]))
        _, _, p = mcnemar_exact(r["own"], r["swapped"])
        shown_input = "RGB + hue" if r["hue_bins"] else "RGB"
        label = r["label"] if r["data"] == main_data else f"{r['label']} (scored on {r['data']}, {len(r['own'])} pairs)"
        switches = r["designed"] + r.get("switches", []) + training_switches(r)
        lines.append(f"| {label} | {r['head']} | {shown_input} | {', '.join(switches) or 'none'} | "
                     f"{r['inner_step']:g} | {r['iterations']} | {r['seed']} | {own:.1f} [{100 * low:.0f}-{100 * high:.0f}] | "
                     f"{swapped:.1f} | {own - swapped:+.1f} | {p:.2g} | {_heldout_cell(r.get('heldout'))} | "
                     f"{_diagnostics_cells(r.get('diagnostics'))} |")
    lines.append("")
    lines += paired_tests(records, floor_rows)
    return "\n".join(lines)


def paired_tests(records: list[dict], floors: list[dict]) -> list[str]:
    """McNemar's exact test of every learned row (own demo) against the best demo-free floor
    and the best demo reader among the floors that carry per-pair outcomes, on the same pairs."""
    with_bits = [f for f in floors if f.get("own_bits")]
    references = []
    free = [f for f in with_bits if f["predictor"] in DEMO_FREE]
    readers = [f for f in with_bits if f["predictor"] in READERS]
    for group in (free, readers):
        if group:
            references.append(max(group, key=lambda f: f["own"][0]))
    if not references:
        return []
    lines = ["Paired tests (own demo, same pairs; McNemar's exact test): pairs only the row gets right / "
             "only the floor gets right, and p.", "",
             "| row | " + " | ".join(f"vs {f['predictor']} ({rate(f['own_bits']):.1f}%)" for f in references) + " |",
             "|---|" + "---|" * len(references)]
    for r in records:
        cells = []
        for f in references:
            if len(f["own_bits"]) != len(r["own"]):
                cells.append("other pairs")
                continue
            only_row, only_floor, p = mcnemar_exact(r["own"], f["own_bits"])
            cells.append(f"{only_row} / {only_floor}, p = {p:.2g}")
        lines.append(f"| {r['label']} seed {r['seed']} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def plot_curves(records: list[dict], path: Path, floors: list[dict] | None = None) -> None:
    """Every run's validation success (main head) against iteration in one panel, with each
    run's final own-demo and swapped-demo scores marked at its last iteration and the floors as
    horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(10, 6))
    colours = plt.get_cmap("tab20")
    main_data = _main_data(records)
    for index, r in enumerate(records):
        # 20 colours, then the same colours dashed, dotted, dash-dotted: the first 80 runs each
        # get a line of their own.
        colour, style = colours(index % 20), ("-", "--", ":", "-.")[(index // 20) % 4]
        curve = [(step, 100 * value) for step, value in r.get("curve", []) if value is not None]
        if curve:
            axis.plot(*zip(*curve), color=colour, linestyle=style, marker=".",
                      label=f"{r['label']} seed {r['seed']}")
        axis.scatter([r["iterations"]], [rate(r["own"])], color=colour, marker="o", zorder=3)
        axis.scatter([r["iterations"]], [rate(r["swapped"])], color=colour, marker="x", zorder=3)
    for floor in [f for f in floors or [] if f.get("data") == main_data]:
        axis.axhline(100 * floor["own"][0] / floor["own"][1], color="grey", linestyle="--", linewidth=1)
        axis.annotate(floor["predictor"], (0, 100 * floor["own"][0] / floor["own"][1]), fontsize=7, color="grey")
    axis.set_xlabel("outer iteration")
    axis.set_ylabel("validation success within 8 cm (%)")
    axis.set_title("Learning curves (line: validation pairs during training; o own demo, x swapped demo, all pairs)")
    axis.set_ylim(0, 100)
    axis.grid(alpha=0.3)
    # Beside the panel, so that it hides no curve; a column per 30 runs.
    axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1), borderaxespad=0,
                ncol=1 + (len(records) - 1) // 30)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(figure)


# A method reads the demo (the methods issue's criterion) when, on its test split, its own-demo
# success beats the best demo-free floor by this many points and its own-minus-swapped gap is
# at least as large.
READS_DEMO_MARGIN = 15.0


# The factorial config's outer learning rate (configs/factorial.yaml); a run at another one
# says so beside its switches.
FACTORIAL_OUTER_LR = 1e-3


def training_switches(record: dict) -> list[str]:
    """The training settings a run changes from the factorial config's, as switch names."""
    outer_lr = record.get("outer_lr", FACTORIAL_OUTER_LR)
    switches = [] if outer_lr == FACTORIAL_OUTER_LR else [f"outer learning rate {outer_lr:g}"]
    if record.get("pretrain_matching_steps"):
        batch = f", batch {record['pretrain_batch']}" if record.get("pretrain_batch") else ""
        losses = [name for name in ("appearance matching", "attribute supervision")
                  if any(switch.startswith(name) for switch in record.get("switches", []))]
        switches.append(f"pretrained on {' and '.join(losses or ['appearance matching'])} "
                        f"({record['pretrain_matching_steps']} steps{batch})")
    if record.get("robot_demo_fraction"):
        switches.append(f"robot demos in {100 * record['robot_demo_fraction']:g}% of meta-batches")
    return switches


def cell_of(record: dict) -> tuple:
    """What a run's row is, seeds aside: method, head, input, switches (training's too), inner
    step and iterations."""
    return (record["method"], record["head"], record["hue_bins"],
            tuple(record.get("switches", []) + training_switches(record)), record["inner_step"], record["iterations"])


def final_markdown(records: list[dict], floors: list[dict]) -> str:
    """The final scores: each frozen cell's seeds on its test split (own, swapped, gap), the
    best demo-free floor of that split, McNemar's test against it on the same pairs, and how
    many seeds meet the criterion (own >= floor + 15 points and gap >= 15 points); where the
    floors hold a nothing-learned demo reader of that split, the test against the best of them,
    and where the records carry them, which attributes the chosen bin shares with the target."""
    scored = [r for r in records if r.get("final")]
    if not scored:
        return "No run has a final score yet."
    # Two optional columns: the row against the best nothing-learned demo reader of its split
    # (where the floors carry that reader's per-pair outcomes), and which attributes the chosen
    # bin shares with the target (conjunction-track runs scored with eval-offline).
    finals = {r["final"]["data"] for r in scored}
    with_readers = any(_best_reader(floors, data) and _best_reader(floors, data).get("own_bits") for data in finals)
    with_attributes = any(r["final"].get("attributes") for r in scored)
    header = ["cell", "split", "seed (run)", "own", "swapped", "gap", "best demo-free floor", "vs floor"]
    header += ["vs best nothing-learned reader"] if with_readers else []
    header += ["chosen bin shares colour / shape / pattern"] if with_attributes else []
    lines = [f"Final scoring on the test splits (seed 0 files), after each config was frozen. A seed reads the demo "
             f"when its own-demo success beats the split's best demo-free floor ({', '.join(DEMO_FREE)}) by at "
             f"least {READS_DEMO_MARGIN:.0f} points and its own - swapped gap is at least {READS_DEMO_MARGIN:.0f} "
             "points. vs floor: McNemar's exact test of the row (own demo) against that floor on the same pairs "
             "(pairs only the row gets right / only the floor gets right, p)"
             + ("; the same against the best of the nothing-learned demo readers (" + ", ".join(READERS) + ")"
                if with_readers else "")
             + ("; of the pairs whose goal lies within 8 cm of a bin centre (their share in brackets), the share "
                "whose nearest bin has the target's colour / shape / pattern (about 50% for an attribute the row "
                "does not read: each scene holds two values of each)" if with_attributes else "") + ".", "",
             "| " + " | ".join(header + ["reads the demo"]) + " |", "|" + "---|" * (len(header) + 1)]
    # A cell scored on two test splits (human demos on test1, robot demos on test3) counts its
    # seeds on each split apart; the cells in the order they first appear, each split beside the other.
    cells: dict[tuple, dict[str, list[dict]]] = {}
    for r in scored:
        cells.setdefault(cell_of(r), {}).setdefault(r["final"]["split"], []).append(r)
    summary = []
    groups = [(split, runs, len(splits)) for splits in cells.values() for split, runs in sorted(splits.items())]
    for split, runs, split_count in groups:
        passed = 0
        for r in sorted(runs, key=lambda r: r["seed"]):
            final = r["final"]
            own, swapped = rate(final["own"]), rate(final["swapped"])
            free = [f for f in floors if f["predictor"] in DEMO_FREE and f.get("data") == final["data"]]
            best = max(free, key=lambda f: f["own"][0] / f["own"][1]) if free else None
            floor_rate = 100.0 * best["own"][0] / best["own"][1] if best else None
            versus = ""
            if best and best.get("own_bits") and len(best["own_bits"]) == len(final["own"]):
                only_row, only_floor, p = mcnemar_exact(final["own"], best["own_bits"])
                versus = f"{only_row} / {only_floor}, p = {p:.2g}"
            reads = floor_rate is not None and own - floor_rate >= READS_DEMO_MARGIN and own - swapped >= READS_DEMO_MARGIN
            passed += reads
            low, high = wilson_interval(final["own"].count("1"), len(final["own"]))
            shown_floor = f"{best['predictor']} {floor_rate:.1f}" if best else "not recorded"
            extra = []
            if with_readers:
                extra.append(_versus_reader(final, floors))
            if with_attributes:
                extra.append(_attributes_cell(final.get("attributes")))
            lines.append(f"| {_cell_name(r)} | {final['split']} ({len(final['own'])} pairs) | {r['seed']} ({r['label']}) | "
                         f"{own:.1f} [{100 * low:.0f}-{100 * high:.0f}] | {swapped:.1f} | {own - swapped:+.1f} | "
                         f"{shown_floor} | {versus} | " + "".join(f"{cell} | " for cell in extra)
                         + f"{'yes' if reads else 'no'} |")
        on = f" on {split}" if split_count > 1 else ""
        summary.append(f"- {_cell_name(runs[0])}{on}: {passed} of {len(runs)} seeds read the demo.")
    return "\n".join(lines + [""] + summary)


def _best_reader(floors: list[dict], data: str) -> dict | None:
    """The best nothing-learned demo reader scored on `data`, if any."""
    readers = [f for f in floors if f["predictor"] in READERS and f.get("data") == data]
    return max(readers, key=lambda f: f["own"][0] / f["own"][1]) if readers else None


def _versus_reader(final: dict, floors: list[dict]) -> str:
    reader = _best_reader(floors, final["data"])
    if reader is None:
        return "not recorded"
    shown = f"{reader['predictor']} {100.0 * reader['own'][0] / reader['own'][1]:.1f}"
    if not reader.get("own_bits"):
        return f"{shown}: no per-pair outcomes"
    if len(reader["own_bits"]) != len(final["own"]):
        return f"{shown}: other pairs"
    only_row, only_floor, p = mcnemar_exact(final["own"], reader["own_bits"])
    return f"{shown}: {only_row} / {only_floor}, p = {p:.2g}"


def _attributes_cell(attributes: dict | None) -> str:
    if not attributes:
        return "not scored"
    if not attributes.get("on_a_bin"):
        return "no goal on a bin"
    shares = attributes["same_as_target"]
    return (" / ".join(f"{100 * shares[name]:.0f}%" for name in ("colour", "shape", "pattern"))
            + f" ({100 * attributes['on_a_bin']:.0f}%)")


def _cell_name(record: dict) -> str:
    shown_input = "RGB + hue" if record["hue_bins"] else "RGB"
    designed = [f"designed: {', '.join(record['designed'])}"] if record.get("designed") else []
    parts = ([record["method"], record["head"], shown_input] + designed + record.get("switches", [])
             + training_switches(record) + [f"step {record['inner_step']:g}", f"{record['iterations']} iterations"])
    return ", ".join(parts)
