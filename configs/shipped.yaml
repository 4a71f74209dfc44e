# The longer CPU config of the shipped MLMA-DAML++ checkpoint (learned/checkpoints/mlma_daml_pp;
# docs/configs.md, section 2): 600 tasks (two seeds of 300) at 64 px, n = 3, d = 0.5,
# 32 channels, meta-batch 8, inner step 50, Adam 1e-3, validation on 160 pairs every 100
# iterations. The data is made as docs/configs.md, section 2 shows; then
#
#   meta-train --config configs/shipped.yaml --out runs/shipped
#   meta-train --out runs/shipped --resume --iterations 2600
#
# RUN/best of the first command (step 1800) is the shipped checkpoint; the second extends the
# run to 2600 iterations, as it was run.
method: mlma-daml++
model:
  channels: 32
  num_heads: 3
  decay: 0.5
  hue_saturation_floor: 0.4
train:
  iterations: 1800
  batch: 8
  outer_lr: 1.0e-3
  seed: 0
  save_every: 100
  validation_pairs: 160
  inner:
    steps: 1
    step_size: 50.0
data:
  - data64/train.h5
  - data64/train_s1.h5
val: data64/val.h5
