# The paper's full config, on a GPU (docs/configs.md, section 3): 256 px data (1920 tasks x 5
# scenes), MLMA-DAML++ with n = 7, d = 0.5, 64 channels, meta-batch 16, 30K iterations,
# Adam 1e-4. The train split (about 13 GB of frames) streams from its HDF5 file through 4
# DataLoader workers instead of being loaded into memory. The data is made as
# docs/configs.md, section 3 shows (sharded over machines: docs/dataset.md); then
#
#   meta-train --config configs/paper_gpu.yaml --out runs/paper --check-config   # validates, trains nothing
#   meta-train --config configs/paper_gpu.yaml --out runs/paper
#   torchrun --standalone --nproc_per_node 4 .venv/bin/meta-train --config configs/paper_gpu.yaml --out runs/paper
method: mlma-daml++
model:
  resolution: 256
  channels: 64
  num_heads: 7
  decay: 0.5
train:
  iterations: 30000
  batch: 16
  outer_lr: 1.0e-4
  save_every: 500
  loader_workers: 4
  maml_core: auto
  precision: bf16
data:
  - data256/train.h5
val: data256/val.h5
device: cuda
