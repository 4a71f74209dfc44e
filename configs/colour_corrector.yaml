# The shipped demo colour corrector's training config (learned/checkpoints/colour_corrector;
# docs/configs.md, section 2): every demo of the 300-task 64 px train split, 6000 steps of
# batch 32, Adam 1e-3 with a cosine decay, checkpoints every 500 steps, validated on the
# human demos of data64/val.h5. The data is made as docs/configs.md, section 2 shows; then
#
#   train-colour-corrector --config configs/colour_corrector.yaml --out out/colour_corrector
data: data64/train.h5
iterations: 6000
batch: 32
lr: 1.0e-3
seed: 0
save_every: 500
validation: data64/val.h5
