# The shipped MIL checkpoint (learned/checkpoints/mil; docs/configs.md, section 4): the
# factorial's config (configs/factorial.yaml) with MIL's CL head on RGB, the demo's target as
# an auxiliary task of the trunk (demo_recognition, chosen on the validation split over the
# same cell without it), inner step 0.05 (the tuning sweep's choice, configs/tuning.yaml, read
# on validation), adapted from robot demos (its inner loss clones their actions) and validated
# on test3's seed-1 split (make-demos --split test3 --seed 1 --tasks 48). The final weights of
# seed 0 are shipped.
#
#   meta-train --config configs/mil.yaml --out runs/mil
method: mil
model:
  channels: 32
  head: CL
  demo_recognition: true
train:
  iterations: 1500
  batch: 8
  outer_lr: 1.0e-3
  seed: 0
  support_domain: robot
  save_every: 100
  validation_pairs: 96
  inner:
    steps: 1
    step_size: 0.05
data:
  - data64/paper_train.h5
val: data64/paper_test3_val.h5
