# The paper's full config, on a GPU (docs/configs.md, section 3): 256 px data (1920 tasks x 5
# scenes), MLMA-DAML++ with n = 7, d = 0.5, 64 channels, meta-batch 16, 30K iterations,
# Adam 1e-4. The data is made as docs/configs.md, section 3 shows; then
#
#   meta-train --config configs/gpu.yaml --out runs/paper
method: mlma-daml++
model:
  channels: 64
  num_heads: 7
  decay: 0.5
train:
  iterations: 30000
  batch: 16
  outer_lr: 1.0e-4
data:
  - data256/train.h5
val: data256/val.h5
device: cuda
