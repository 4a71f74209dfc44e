# The shipped DAML checkpoint (learned/checkpoints/daml; docs/configs.md, section 4): the
# factorial's config (configs/factorial.yaml) with the DAML cell chosen on the held-out-hue
# validation split (make-demos --split test1 --seed 1): the CL head on RGB + a 16-bin hue
# histogram, inner step 0.005, and the demo's target cell as an auxiliary task of the trunk
# (demo_recognition), trained 3000 iterations (twice the factorial's 1500: validation success
# was still rising at 1500; this length was chosen after the 1500-iteration cell's test1
# scores had been seen, docs/results.md says so). The final weights are shipped.
#
#   meta-train --config configs/daml.yaml --out runs/daml
method: daml
model:
  channels: 32
  head: CL
  hue_bins: 16
  demo_recognition: true
train:
  iterations: 3000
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
