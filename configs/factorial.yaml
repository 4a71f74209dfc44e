# The short CPU config every cell of the factorial trains with (docs/configs.md, section 4;
# docs/results.md, "The factorial"): 64 px paper-track data (300 tasks x 4 scenes, --seed 0;
# validation: a train split of 48 tasks x 4 scenes, --seed 1), 32 channels, meta-batch 8,
# 1500 iterations, Adam 1e-3, validation on 96 pairs spread over every task each 100
# iterations. Each cell adds its method, head, input and inner step, for example
#
#   meta-train --config configs/factorial.yaml --method daml --model-option head=CL \
#       --model-option hue_bins=16 --inner-lr 0.005 --data data64/paper_train.h5 \
#       --val data64/paper_val.h5 --out runs/factorial/daml_cl_hue_eta0.005
model:
  channels: 32
train:
  iterations: 1500
  batch: 8
  outer_lr: 1.0e-3
  save_every: 100
  validation_pairs: 96
