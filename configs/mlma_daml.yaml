# The shipped MLMA-DAML checkpoint (learned/checkpoints/mlma_daml; docs/configs.md, section 4):
# the factorial's config (configs/factorial.yaml) with MLMA-DAML's F head reading its softmax
# logits times 10 (fcl_temperature) and its attention started on the cells that match the
# adapted prototype's hue (fcl_matching_init, a designed part), both chosen on the validation
# splits (without them the F head stays at the constant in 3 of 3 seeds; with the factor alone
# in 2 of 3). Its other designed parts are those of the prototype MLMA-DAML++ (hue histogram,
# object-hue prior, prototype step 50, colour corrector, denoiser). The final weights of seed 0
# are shipped.
#
#   meta-train --config configs/mlma_daml.yaml --out runs/mlma_daml
method: mlma-daml
model:
  channels: 32
  fcl_temperature: 10.0
  fcl_matching_init: true
train:
  iterations: 1500
  batch: 8
  outer_lr: 1.0e-3
  seed: 0
  save_every: 100
  validation_pairs: 96
  inner:
    steps: 1
    step_size: 50.0
data:
  - data64/paper_train.h5
val: data64/paper_val.h5
