# The CPU table config of the paper's Tables I-III (docs/configs.md, section 1): on 128 px
# data, 32 channels, meta-batch 8, 1000 iterations, Adam 1e-3, checkpoint and validation on
# 64 pairs every 100 iterations. Each method keeps its own inner step (50 for mlma-*, 0.005
# for the others). table-runs trains every row of the tables with it (CPU_TABLE_CONFIG in
# learned/training/table_runs.py), each row adding its method, seed, data and options:
#
#   table-runs --runs runs/table128_final --train data128/train.h5 --val data128/val.h5 \
#       --val-robot data128/val3.h5 --test1 data128/test1.h5 --test2 data128/test2.h5 \
#       --test3 data128/test3.h5 --jobs 2
#
# One row by hand:
#   meta-train --config configs/table.yaml --method mlma-daml++ --n 3 --d 0.5 --seed 0 \
#       --data data128/train.h5 --val data128/val.h5 --out runs/table128_final/mlma-daml++_n3_d0.5/seed0
model:
  channels: 32
train:
  iterations: 1000
  batch: 8
  outer_lr: 1.0e-3
  save_every: 100
  validation_pairs: 64
