"""What a trained MLMA run's trunk holds of each bin, read where its auxiliary losses read it:
F_k's fused conv channels pooled over each bin's grid cell (MlmaDaml._cell_features). On every
evaluation pair of a split it reports
- matching: whether the demo's target cell (first frame) is most like the query's target bin
  among the query's bins in view, by cosine similarity (what appearance matching trains; the
  target is one of eight bins, chance 1/8, and a reader of the colour alone gets 1/4);
- hue_matching: the same with the cells' hue histograms' cosine similarity added to the conv
  channels' (MlmaDaml.matching_similarity; what matching_reads_hue trains): whether the conv
  channels tell apart the bins the colour leaves (half of a scene's eight share its colour);
- arrival: whether the attention the inner loss pools the demo's descriptor with (each head's,
  fused with alpha_k, summed per grid cell) peaks on the demo's target cell;
- attended_matching and adapted_matching: the matching above with the demo's descriptor pooled
  by that attention instead of at the true cell, and with the adapted prototypes' conv channels
  (what the head compares after the inner step);
- head_on_bins: the adapted CL head's choice among the query's bins in view (none for a method
  without a CL head);
- with `attribute_supervision` on, the accuracy of the run's attribute layer on the shape and
  the floor pattern of every bin in view in the query frames (four values of each in train
  and test1; chance 1/4), read at each cell's average (a run trained with attribute_reading
  "location" too), and read at each bin's centre pixel (shape_at_centre, pattern_at_centre:
  where a run trained with attribute_reading "centre" reads them).
Matching reads theta alone: it says whether the features the head compares hold the outline
and the floor; the later measures follow the demo's reading step by step to the head's choice.
Prints a results document (docs/results_schema.md).

    .venv/bin/python bench/attribute_readout.py --checkpoint runs/conjunction/RUN \\
        --data data64/conjunction_test1.h5 --out results/bench/attribute_readout_RUN.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from json_report import bench_document, emit
from mlma_run import load_mlma_run
from torch import nn
from torch.func import functional_call

from learned.config import HelpFormatter
from learned.data.task_data import TaskData, to_images
from learned.methods.mlma_daml import MlmaDaml, grid_cell_sums, read_at_pixels
from learned.training.maml import InnerLoopConfig
from learned.training.train import adapt_to_demo
from perception.errors import UserError
from perception.bin_attributes import SHAPES


@torch.no_grad()
def readout(model: MlmaDaml, data: TaskData, inner: InnerLoopConfig) -> dict:
    model.eval()
    counts = dict.fromkeys(("matching", "hue_matching", "arrival", "attended_matching", "adapted_matching",
                            "head_on_bins"), 0)
    shapes = patterns = centre_shapes = centre_patterns = bins_read = pairs_read = 0
    classifier = getattr(model, "attribute_classifier", None)
    c, m = model.config.channels, model.config.grid_size
    for support, query in data.pairs:
        target = int(data.demo_cell["human"][support])
        cells = data.bin_cells["query"][query]
        seen = cells >= 0
        if target < 0 or not seen.any():
            continue
        demo_frames = to_images(data.demos["human"][support], "cpu")
        query_image = to_images(data.queries[query][None], "cpu")
        read = model._read(demo_frames)
        demo_maps, query_maps = model._fused_conv(read[:1], query_image)
        demo_cells, query_cells = model._pooled(demo_maps), model._pooled(query_maps)
        candidates = nn.functional.normalize(query_cells[:, cells[seen]], dim=0)
        truth = int(data.cell_index[query])

        def chosen_right(descriptor: torch.Tensor) -> int:
            return int(cells[seen][int((nn.functional.normalize(descriptor, dim=0) @ candidates).argmax())] == truth)

        counts["matching"] += chosen_right(demo_cells[:, target])
        if model.config.hue_bins:  # the same with the cells' hue histograms added (matching_reads_hue's score)
            similarity = model.matching_similarity(demo_cells, query_cells, target, model._cell_hues(read[:1], query_image))
            counts["hue_matching"] += int(cells[seen][int(similarity[cells[seen]].argmax())] == truth)
        # Where the inner loss reads the demo: each head's attention, fused with alpha_k.
        attention, attended = 0.0, 0.0
        for k, (features, logits) in enumerate(model._demo_reading(read)):
            weights = torch.softmax(logits, dim=0)
            side = features.shape[-1]
            attention = attention + model.alphas[k] * grid_cell_sums(weights, side, m)
            attended = attended + model.alphas[k] * (features[0][:c].flatten(1) * weights).sum(dim=1)
        counts["arrival"] += int(int(attention.argmax()) == target)
        counts["attended_matching"] += chosen_right(attended)
        phi, buffers = adapt_to_demo(model, demo_frames, None, inner, training=False)
        counts["adapted_matching"] += chosen_right(sum(model.alphas[k] * phi[f"prototypes.{k}"][:c]
                                                       for k in range(len(model.prototypes))))
        outputs = functional_call(model, {**phi, **buffers}, (query_image,), {"mode": "predict"})
        if "grid_logits" in outputs:  # an F-only MLMA method has no CL head to read
            logits = outputs["grid_logits"].flatten()
            counts["head_on_bins"] += int(cells[seen][int(logits[cells[seen]].argmax())] == truth)
        pairs_read += 1
        if classifier is not None:
            logits = classifier(query_cells[:, cells[seen]].T)
            truth_attributes = data.bin_attributes[query][seen]
            shapes += int((logits[:, :len(SHAPES)].argmax(1).numpy() == truth_attributes[:, 0]).sum())
            patterns += int((logits[:, len(SHAPES):].argmax(1).numpy() == truth_attributes[:, 1]).sum())
            pixels = torch.as_tensor(data.bin_pixels["query"][query][seen], dtype=torch.float32)
            logits = classifier(read_at_pixels(query_maps, pixels, model.config.resolution))
            centre_shapes += int((logits[:, :len(SHAPES)].argmax(1).numpy() == truth_attributes[:, 0]).sum())
            centre_patterns += int((logits[:, len(SHAPES):].argmax(1).numpy() == truth_attributes[:, 1]).sum())
            bins_read += int(seen.sum())
    result = {"pairs": pairs_read, **{f"{name}_accuracy": count / max(pairs_read, 1) for name, count in counts.items()}}
    if not model.config.use_cl:
        result["head_on_bins_accuracy"] = None
    if not model.config.hue_bins:
        result["hue_matching_accuracy"] = None
    if classifier is not None:
        result |= {"bins": bins_read, "shape_accuracy": shapes / bins_read, "pattern_accuracy": patterns / bins_read,
                   "shape_at_centre_accuracy": centre_shapes / bins_read,
                   "pattern_at_centre_accuracy": centre_patterns / bins_read}
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    parser.add_argument("--checkpoint", type=Path, nargs="+", required=True, help="MLMA run folder(s) (required)")
    parser.add_argument("--data", type=Path, required=True, help="a conjunction-track split (required)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, help="also write the results document here (default: stdout only)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        data = TaskData.load(args.data)
    except (UserError, OSError) as error:
        print(f"attribute_readout: {error}", file=sys.stderr)
        return 2
    records = []
    for run in args.checkpoint:
        try:
            model, train_config, config = load_mlma_run(run)
        except UserError as error:
            print(f"attribute_readout: {error}", file=sys.stderr)
            return 2
        records.append({"run": str(run), "attribute_supervision": config["model"].get("attribute_supervision", 0.0),
                        "appearance_matching": config["model"].get("appearance_matching", 0.0),
                        "arrival_supervision": config["model"].get("arrival_supervision", 0.0),
                        "stem": config["model"].get("stem", "strided"),
                        "attribute_reading": config["model"].get("attribute_reading", "cell"),
                        "matching_reads_hue": config["model"].get("matching_reads_hue", False),
                        **readout(model, data, train_config.inner)})
    settings = {"data": str(args.data), "threads": args.threads, "chance": {"matching": 1 / 8, "attribute": 1 / 4}}
    emit(bench_document("attribute-readout", settings, records), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
