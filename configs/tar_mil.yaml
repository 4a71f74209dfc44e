# The shipped TaR-MIL checkpoint (learned/checkpoints/tar_mil; docs/configs.md, section 4):
# the factorial's config (configs/factorial.yaml) with the cell chosen on the held-out-hue
# validation split (make-demos --split test1 --seed 1): the CL head on RGB, inner step 0.005.
# The final weights are shipped.
#
#   meta-train --config configs/tar_mil.yaml --out runs/tar_mil
method: tar-mil
model:
  channels: 32
  head: CL
  hue_bins: 0
train:
  iterations: 1500
  batch: 8
  outer_lr: 1.0e-3
  seed: 0
  save_every: 100
  validation_pairs: 96
  inner:
    steps: 1
    step_size: 0.005
data:
  - data64/paper_train.h5
val: data64/paper_val.h5
